"""``fim_planner`` with ``strategy: multi`` as a real process over DDS.

This test plays the imager (dwell records) and the ``mlem3d`` mapper (its fitted sources as the
source table ``/radiation_map/estimates``, positions with covariances and activities: what
``FittedSource.as_estimate`` makes of a fit), and checks the three decisions of the multi-source
planner in turn:

1. one source imprecise, one precise: the goal serves the imprecise one;
2. both precise, but the space is not yet observed (two 10 s dwells): the goal explores;
3. both precise and the space observed (a long dwell in the middle): the mission stops,
   ``converged``; a restarted planner restores the dwells and the stop.

Throughout, a third, imprecise "source" on a face of the bounds (a fit artifact) is left out.

A dwell that began before the last goal went out (the robot waited for it) is data, not a new
waypoint.
"""

from __future__ import annotations

import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from ros_harness import ConsoleProcess, spin_until
from sensor_msgs.msg import Image, PointCloud2

from gamma_loc.estimation.apsl import FittedSource
from gamma_loc.geometry import make_pose
from gamma_loc.imaging.dwell import DwellImage
from gamma_loc.imaging.sky_grid import SkyGrid
from gamma_loc.nodes.common import latched_qos
from msg_adapters.dwell import dwell_to_messages
from msg_adapters.estimates import estimates_message
from msg_adapters.stamps import from_sec

pytestmark = pytest.mark.ros

A = np.array([1.5, 1.5, 1.0])
B = np.array([4.5, 4.5, 1.5])
WALL = np.array([0.0, 3.0, 1.0])  # a fit artifact pinned to the bounds (x = 0)
SKY = SkyGrid.from_resolution(6.0)


def _source(position, sigma_m: float, activity: float) -> FittedSource:
    cov = np.diag([sigma_m**2] * 3 + [(0.05 * activity) ** 2])
    return FittedSource(np.asarray(position, dtype=float), activity, cov, "Cs-137")


class MapperAndImager:
    def __init__(self, node) -> None:
        q = latched_qos(1)
        self.node = node
        self.img = node.create_publisher(Image, "/gamma_camera/image", q)
        self.rec = node.create_publisher(DiagnosticArray, "/gamma_camera/dwell", q)
        self.table = node.create_publisher(PointCloud2, "/radiation_map/estimates", q)
        self.n = 0

    def dwell(self, position, start: float, duration: float) -> None:
        image = np.full(SKY.shape, 0.5, dtype=np.float32)
        d = DwellImage(
            self.n, "Cs-137", start, start + duration, make_pose(position), 500, 300, image
        )
        self.n += 1
        images, record = dwell_to_messages([d])
        self.img.publish(images[0])
        self.rec.publish(record)
        spin_until(self.node, lambda: False, 0.3)

    def sources(self, fitted: list[FittedSource], stamp: float) -> None:
        table = [s.as_estimate() for s in fitted]
        self.table.publish(estimates_message(table, "map", from_sec(stamp)))


WALL_SOURCE = _source(WALL, 0.8, 5.0)


def _planner(state_file) -> ConsoleProcess:
    params = [
        "strategy:=multi",
        "bounds:=[0.0, 0.0, 0.0, 6.0, 6.0, 3.0]",
        "standoff:=1.0",
        "map_wait:=30.0",
        f"state_file:={state_file}",
    ]
    args = ["--ros-args"]
    for p in params:
        args += ["-p", p]
    return ConsoleProcess("fim_planner", args)


def test_multi_strategy_serves_explores_and_stops(ros_node, tmp_path):
    # Dwells on the node's clock, a little ahead of it: a dwell that began before the last goal
    # went out is data about the old waypoint, not a new one (tested in step 2b).
    T0 = time.time() + 5.0
    goals: list[np.ndarray] = []
    states: list[dict[str, str]] = []

    def on_goal(msg: PoseStamped) -> None:
        p = msg.pose.position
        goals.append(np.array([p.x, p.y, p.z]))

    def on_state(msg: DiagnosticArray) -> None:
        states.append({kv.key: kv.value for kv in msg.status[0].values})

    ros_node.create_subscription(PoseStamped, "/goal_pose", on_goal, latched_qos(1))
    ros_node.create_subscription(DiagnosticArray, "/mission/state", on_state, latched_qos(1))
    world = MapperAndImager(ros_node)
    state_file = tmp_path / "multi.json"
    with _planner(state_file) as planner:
        assert planner.wait_for_output("ready: strategy multi", 60), planner.output()
        assert spin_until(ros_node, lambda: world.rec.get_subscription_count() > 0, 60)
        assert spin_until(ros_node, lambda: world.table.get_subscription_count() > 0, 60)

        # 1. A is imprecise (0.3 m), B is done (0.02 m): serve A.
        world.dwell([3.0, 3.0, 1.0], T0, 10.0)
        world.sources([_source(A, 0.3, 200.0), _source(B, 0.02, 100.0), WALL_SOURCE], T0 + 10.5)
        assert spin_until(ros_node, lambda: len(goals) >= 1, 60), planner.output()
        assert spin_until(ros_node, lambda: states[-1]["decisions"] == "1", 60)
        st = states[-1]
        assert st["strategy"] == "multi" and st["target_kind"] == "serve", st
        target = np.array([float(st[f"target_{k}"]) for k in "xyz"])
        assert np.allclose(target, A), st
        # the wall "source" (the least certain of all) is left out
        assert st["sources"] == "2" and st["sources_on_bounds"] == "1", st
        assert float(st["spread_m"]) == pytest.approx(0.3, rel=1e-6)
        assert np.linalg.norm(goals[-1] - A) >= 1.0 - 1e-6  # the stand-off

        # 2a. More of the old waypoint, begun before the goal went out: no new decision.
        world.dwell([3.0, 3.0, 1.0], time.time() - 3.0, 2.0)
        data_only = "began before the last goal: data only"
        assert spin_until(ros_node, lambda: data_only in planner.output(), 60), planner.output()
        spin_until(ros_node, lambda: False, 0.5)  # a (wrong) decision after it would come now
        assert len(goals) == 1 and states[-1]["decisions"] == "1", states[-1]

        # 2. Both done, but two 10 s looks have not observed the whole room: explore.
        world.dwell(goals[-1], T0 + 30.0, 10.0)
        world.sources([_source(A, 0.03, 200.0), _source(B, 0.02, 100.0), WALL_SOURCE], T0 + 40.5)
        assert spin_until(ros_node, lambda: len(goals) >= 2, 60), planner.output()
        assert spin_until(ros_node, lambda: states[-1]["decisions"] == "2", 60)
        assert states[-1]["waypoints"] == "3"  # the data-only dwell counts as data
        st = states[-1]
        assert st["target_kind"] == "explore", st
        assert 0.0 < float(st["observed_fraction"]) < 1.0, st

        # 3. An hour in the middle observes everything: converged.
        world.dwell([3.0, 3.0, 1.5], T0 + 60.0, 3600.0)
        world.sources([_source(A, 0.03, 200.0), _source(B, 0.02, 100.0), WALL_SOURCE], T0 + 3661.0)
        assert spin_until(ros_node, lambda: states[-1]["stop_reason"] == "converged", 60), (
            states[-1],
            planner.output(),
        )
        assert states[-1]["phase"] == "stopped" and float(states[-1]["observed_fraction"]) == 1.0
        assert len(goals) == 2  # no goal after the stop
        assert planner.alive(), planner.output()

    # A restarted planner restores the mission, stop included.
    with _planner(state_file) as again:
        assert again.wait_for_output("4 dwell(s) restored", 60), again.output()
        n = len(states)
        ok = spin_until(ros_node, lambda: len(states) > n and states[-1]["waypoints"] == "4", 30)
        assert ok, again.output()
        assert states[-1]["stop_reason"] == "converged", states[-1]
