"""fim_planner and sim_robot as real processes over DDS."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry
from ros_harness import ConsoleProcess, spin_until
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Image

from gamma_loc.estimation.table import SourceEstimate
from gamma_loc.geometry import make_pose
from gamma_loc.imaging.dwell import DwellImage
from gamma_loc.imaging.sky_grid import SkyGrid
from gamma_loc.nodes.common import latched_qos
from msg_adapters.dwell import dwell_to_messages
from msg_adapters.estimates import estimates_message
from msg_adapters.mission import state_from_message
from msg_adapters.stamps import from_sec, to_sec
from msg_adapters.transforms import matrix_to_odometry

pytestmark = pytest.mark.ros

SOURCE = np.array([7.5, 7.5, 7.5])
SKY = SkyGrid.from_resolution(3.0)


class Watch:
    def __init__(self, node) -> None:
        self.goals: list[PoseStamped] = []
        self.states: list[dict[str, str]] = []
        self.odom: list[Odometry] = []
        q = latched_qos(1)
        node.create_subscription(PoseStamped, "/goal_pose", self.goals.append, q)
        on_state = lambda m: self.states.append(state_from_message(m))  # noqa: E731
        node.create_subscription(DiagnosticArray, "/mission/state", on_state, q)
        node.create_subscription(Odometry, "/odom", self.odom.append, 50)

    def goal(self, k: int = -1) -> np.ndarray:
        p = self.goals[k].pose.position
        return np.array([p.x, p.y, p.z])


def _dwell(n: int, position, t_end: float) -> DwellImage:
    pose = make_pose(position)
    d = SOURCE - pose[:3, 3]
    d /= np.linalg.norm(d)
    img = 50.0 * np.exp((SKY.directions @ d - 1.0) / 0.004) + 0.2
    return DwellImage(
        n,
        "Cs-137",
        t_end - 30.0,
        t_end,
        pose,
        1200,
        400,
        img.reshape(SKY.shape).astype(np.float32),
    )


class Feeder:
    """Plays the imager and the mapper (its source table) towards the planner."""

    def __init__(self, node) -> None:
        from sensor_msgs.msg import PointCloud2

        self.node = node
        q16 = latched_qos(16)
        self.img = node.create_publisher(Image, "/gamma_camera/image", q16)
        self.rec = node.create_publisher(DiagnosticArray, "/gamma_camera/dwell", q16)
        q1 = latched_qos(1)
        self.table = node.create_publisher(PointCloud2, "/radiation_map/estimates", q1)
        self.odom = node.create_publisher(Odometry, "/odom", 10)

    def dwell(self, d: DwellImage) -> None:
        images, record = dwell_to_messages([d])
        for im in images:
            self.img.publish(im)
        self.rec.publish(record)

    def map(self, estimates: list[SourceEstimate], t: float) -> None:
        self.table.publish(estimates_message(estimates, "map", from_sec(t)))

    def pose(self, position) -> None:
        self.odom.publish(matrix_to_odometry(make_pose(position)))


def _estimate(spread: float, offset=0.2) -> SourceEstimate:
    """An occupancy component's row of the source table (no activity)."""
    cov = np.eye(3) * spread**2
    return SourceEstimate.from_covariance(
        SOURCE + offset, cov, isotope="Cs-137", confidence=0.95, n_voxels=12
    )


def _planner(state_file, *extra: str) -> ConsoleProcess:
    args = [
        "--ros-args",
        "-p", f"state_file:={state_file}",
        "-p", "map_wait:=1.0",
        "-p", "q0:=626.0",
        "-p", "state_period:=0.2",
    ]  # fmt: skip
    for e in extra:
        args += ["-p", e]
    return ConsoleProcess("fim_planner", args)


# The feeder's estimates are map rows (no fit, no activity sigma): the paper's spread rule stops
# on them; the default "sigma" rule waits for a fitted row (planning/stop.py).
PAPER_STOP = ("stop_rule:=spread", "stop_spread:=0.15")


def test_planner_bootstraps_uses_the_map_resumes_after_a_crash_and_stops(ros_node, tmp_path):
    watch = Watch(ros_node)
    feed = Feeder(ros_node)
    state_file = tmp_path / "planner.json"
    # Dwells on a ring 2.5 m around the source (where the robot "was" is up to this test): a
    # geometry whose bearings can support a 0.15 m estimate, so the stop guard lets it stop.
    ring = np.array([[5.0, 7.5, 7.5], [8.75, 9.67, 8.5], [8.75, 5.33, 6.5]])
    p0 = ring[0]
    now = time.time()
    planner = _planner(state_file, *PAPER_STOP)
    try:
        assert spin_until(ros_node, lambda: bool(watch.states), 30.0), planner.output()
        feed.pose(p0)
        feed.dwell(_dwell(0, p0, now))
        # No map yet: after map_wait it bootstraps from the image peak.
        assert spin_until(ros_node, lambda: len(watch.goals) >= 1, 60), planner.output()
        st = watch.states[-1]
        g1 = watch.goal()
        assert 0.1 <= np.linalg.norm(g1 - p0) <= 6.0
        assert spin_until(ros_node, lambda: watch.states[-1].get("target_kind") == "peak_ray")
        # The imager's next dwell at the old place (begun before the goal went out) is more
        # data there, not a new waypoint: no new goal.
        feed.dwell(_dwell(7, p0, time.time() + 0.5))
        assert spin_until(ros_node, lambda: "not a new waypoint" in planner.output(), 60), (
            planner.output()
        )
        spin_until(ros_node, lambda: False, 0.5)  # a (wrong) goal after it would come now
        assert len(watch.goals) == 1 and watch.states[-1]["waypoints"] == "1"
        # Dwell 2 at the goal, then its map: the planner aims at the map's estimate.
        feed.pose(ring[1])
        feed.dwell(_dwell(1, ring[1], now + 60))
        feed.map([_estimate(0.6)], now + 61)
        assert spin_until(ros_node, lambda: len(watch.goals) >= 2, 60), planner.output()
        assert spin_until(ros_node, lambda: watch.states[-1].get("target_kind") == "map")
        st = watch.states[-1]
        assert st["waypoints"] == "2" and float(st["spread_m"]) == pytest.approx(0.6)
        assert np.allclose(
            [float(st[k]) for k in ("target_x", "target_y", "target_z")], SOURCE + 0.2
        )
    finally:
        planner.kill()  # SIGKILL: a crash
    assert state_file.exists()

    watch.states.clear()
    planner = _planner(state_file, *PAPER_STOP)
    try:
        # The restarted planner restored both dwells and does not re-plan them.
        assert spin_until(ros_node, lambda: bool(watch.states), 30.0), planner.output()
        st = watch.states[-1]
        assert st["waypoints"] == "2" and st["decisions"] == "2", st
        feed.pose(ring[2])
        feed.dwell(_dwell(2, ring[2], now + 120))
        feed.map([_estimate(0.12, offset=0.05)], now + 121)
        assert spin_until(
            ros_node, lambda: watch.states[-1].get("stop_reason") == "converged", 20.0
        ), planner.output()
        st = watch.states[-1]
        assert st["phase"] == "stopped" and st["waypoints"] == "3"
        assert float(st["geometry_sd_m"]) < 0.15
        assert float(st["dwell_s"]) == pytest.approx(90.0)
        n_goals = len(watch.goals)
        spin_until(ros_node, lambda: False, 1.0)
        assert len(watch.goals) == n_goals  # no goal after the stop
    finally:
        planner.stop()


def test_planner_rejects_a_bad_parameter_with_its_name(tmp_path):
    with _planner(tmp_path / "s.json", "step_mode:=sideways") as bad:
        bad.proc.wait(timeout=30)
        assert bad.proc.returncode == 2
        assert "step_mode" in bad.output() and "adaptive" in bad.output()


def test_sim_robot_drives_straight_at_its_speed_on_simulated_time(ros_node):
    watch = Watch(ros_node)
    clock = ros_node.create_publisher(Clock, "/clock", 10)
    goal_pub = ros_node.create_publisher(PoseStamped, "/goal_pose", latched_qos(1))
    args = ["--ros-args", "-p", "use_sim_time:=true", "-p", "start:=[1.0, 2.0, 3.0]"]
    args += ["-p", "speed:=0.5"]
    t_sim = 100.0

    def tick(n: int) -> None:
        nonlocal t_sim
        for _ in range(n):
            t_sim += 0.01
            clock.publish(Clock(clock=from_sec(t_sim)))
            spin_until(ros_node, lambda: False, 0.002, step=0.001)

    with ConsoleProcess("sim_robot", args) as robot:
        ok = False
        for _ in range(300):
            tick(5)
            if watch.odom:
                ok = True
                break
        assert ok, robot.output()
        goal = PoseStamped()
        goal.header.frame_id = "map"
        goal.pose.position.x, goal.pose.position.y, goal.pose.position.z = 4.0, 6.0, 3.0
        goal_pub.publish(goal)
        spin_until(ros_node, lambda: False, 0.5)
        start_count = len(watch.odom)
        tick(400)  # 4 s of simulated time at 0.5 m/s: 2 m of the 5 m leg
        spin_until(ros_node, lambda: False, 0.3)
        recent = watch.odom[start_count:]
        assert len(recent) > 20, robot.output()
        stamps = np.array([to_sec(m.header.stamp) for m in recent])
        pos = np.array([[m.pose.pose.position.x, m.pose.pose.position.y] for m in recent])
        # Odometry follows /clock, not the wall clock, and arrives every 1/20 s of it.
        assert 100.0 < stamps[-1] <= t_sim + 1e-6
        assert np.median(np.diff(stamps)) == pytest.approx(0.05, abs=0.011)
        moving = np.linalg.norm(np.diff(pos, axis=0), axis=1) > 0
        speed = np.linalg.norm(pos[-1] - pos[np.argmax(moving)]) / (
            stamps[-1] - stamps[np.argmax(moving)]
        )
        assert speed == pytest.approx(0.5, rel=0.1)
        # Straight at the goal, at a constant height, facing the direction of travel.
        heading = (pos[-1] - pos[0]) / np.linalg.norm(pos[-1] - pos[0])
        assert np.allclose(heading, [0.6, 0.8], atol=0.02)
        q = recent[-1].pose.pose.orientation
        assert math.isclose(2 * math.atan2(q.z, q.w), math.atan2(0.8, 0.6), abs_tol=1e-6)
        assert recent[-1].pose.pose.position.z == pytest.approx(3.0)
        assert recent[-1].child_frame_id == "base_link" and recent[-1].header.frame_id == "odom"
        assert recent[-1].twist.twist.linear.x == pytest.approx(0.5)
