"""Nodes killed (SIGKILL) and restarted, each against inputs this test plays, as real processes.

- the mapper killed while the imager goes on: the dwell published while it was down (latched,
  as the imager publishes) is applied after the restart, on top of the restored snapshot;
- the imager killed mid-dwell: the restarted imager redoes the dwell from new events only
  (none from before the kill), and its image is whole;
- the planner fed by a restarted imager, whose dwell ids start again at 0: the new dwells are
  new waypoints, not "already seen".

The whole closed loop with these faults is in ``test_faults_mission.py`` (``-m long``).
"""

from __future__ import annotations

import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseArray, PoseStamped
from nav_msgs.msg import Odometry
from ros_harness import ConsoleProcess, spin_until
from sensor_msgs.msg import Image, PointCloud2

from gamma_loc.geometry import make_pose, rpy_to_matrix
from gamma_loc.imaging.dwell import DwellImage
from gamma_loc.imaging.sky_grid import SkyGrid
from gamma_loc.listmode import event_slices
from gamma_loc.nodes.common import latched_qos, reliable_qos
from msg_adapters.dwell import dwell_statuses, dwell_to_messages
from msg_adapters.events import hits_to_pointcloud2
from msg_adapters.stamps import from_sec
from msg_adapters.transforms import matrix_to_odometry

pytestmark = pytest.mark.ros

SOURCE = np.array([3.2, 2.6, 1.1])
SKY = SkyGrid.from_resolution(3.0)
BOUNDS = "[0.0, 0.0, 0.0, 5.0, 4.0, 3.0]"


def node(name: str, *params: str) -> ConsoleProcess:
    args = ["--ros-args"]
    for p in params:
        args += ["-p", p]
    return ConsoleProcess(name, args)


def synthetic_dwell(
    n: int, dwell_id: int | None = None, start: float | None = None, duration: float = 60.0
) -> DwellImage:
    """A sharp sky image of SOURCE from the n-th pose on a straight path."""
    pose = make_pose([0.8 + 1.2 * n, 0.8, 0.4], rpy_to_matrix(0.0, 0.0, 0.3 * n))
    d = pose[:3, :3].T @ (SOURCE - pose[:3, 3])
    d /= np.linalg.norm(d)
    img = 100.0 * np.exp((SKY.directions @ d - 1.0) / 0.004) + 0.5
    start = 1000.0 + 80.0 * n if start is None else start
    return DwellImage(
        n if dwell_id is None else dwell_id, "Cs-137", start, start + duration, pose,
        900 + 50 * n, 700, img.reshape(SKY.shape).astype(np.float32),
    )  # fmt: skip


class ImagerSide:
    """Publishes dwells the way mlem_imager does: latched, depth 1 (one isotope)."""

    def __init__(self, ros_node) -> None:
        q = latched_qos(1)
        self.img = ros_node.create_publisher(Image, "/gamma_camera/image", q)
        self.rec = ros_node.create_publisher(DiagnosticArray, "/gamma_camera/dwell", q)

    def publish(self, d: DwellImage) -> None:
        images, record = dwell_to_messages([d])
        self.img.publish(images[0])
        self.rec.publish(record)


def test_mapper_killed_applies_the_dwell_made_while_it_was_down(ros_node, tmp_path):
    snapshot = tmp_path / "map.npz"
    sources: list[PoseArray] = []
    ros_node.create_subscription(
        PoseArray, "/radiation_map/sources", sources.append, latched_qos()
    )
    imager = ImagerSide(ros_node)
    params = (f"bounds:={BOUNDS}", f"snapshot_path:={snapshot}")
    first = node("radiation_mapper", *params)
    try:
        assert first.wait_for_output("ready:", 60), first.output()
        for n in (0, 1):
            imager.publish(synthetic_dwell(n))
            assert spin_until(ros_node, lambda n=n: f"{n + 1} dwells" in first.output(), 30), (
                first.output()
            )
        first.kill()  # SIGKILL
    finally:
        first.stop()
    imager.publish(synthetic_dwell(2))  # the imager goes on while the mapper is down
    n_before = len(sources)
    second = node("radiation_mapper", *params)
    try:
        ok = spin_until(ros_node, lambda: "3 dwells" in second.output(), 60)
        out = second.output()
        assert ok, out
        assert "2 dwell(s) restored" in out and "dwell 2 Cs-137 applied" in out, out
        assert spin_until(ros_node, lambda: len(sources) > n_before and sources[-1].poses, 60)
        p = sources[-1].poses[0].position
        assert np.linalg.norm([p.x - SOURCE[0], p.y - SOURCE[1], p.z - SOURCE[2]]) < 0.15
    finally:
        second.stop()
    from gamma_loc.mapping.occupancy.persistence import load_snapshot

    assert load_snapshot(snapshot)[0].dwell_count == 3


class Camera:
    """Monte Carlo events of a camera standing near a Cs-137 source, published as the driver
    would (ROS-time stamps, 10 Hz), with odometry at 20 Hz."""

    def __init__(self, ros_node, seconds: float = 60.0) -> None:
        from gamma_loc.sim.camera import CameraSimulator
        from gamma_loc.sim.scenario import parse_scenario

        sc = parse_scenario(
            {
                "bounds": [[0, 0, 0], [6, 5, 3]],
                "sources": [
                    {"isotope": "Cs-137", "activity_uCi": 2000.0, "position": [3.0, 2.5, 1.0]}
                ],
                "background_cps": 5.0,
            }
        )
        self.pose = make_pose([1.5, 2.5, 1.0])
        self.hits, _ = CameraSimulator(sc.world(), 7).simulate(self.pose, seconds)
        starts, counts = event_slices(self.hits)
        self.starts, self.counts = starts, counts
        self.ev_t = self.hits["t"][starts]  # 0 .. seconds
        self.node = ros_node
        self.events = ros_node.create_publisher(
            PointCloud2, "/gamma_camera/events", reliable_qos()
        )
        self.odom = ros_node.create_publisher(Odometry, "/odom", 50)
        self.t0: float | None = None  # ROS time of camera time 0
        self.sent_until = 0.0  # camera time
        self.published: list[tuple[float, int]] = []  # (ROS time, event index) of sent events
        self._next_odom = 0.0

    def now(self) -> float:
        return time.time()

    def tick(self) -> None:
        now = self.now()
        if self.t0 is None:
            self.t0 = now
        if now >= self._next_odom:
            self.odom.publish(matrix_to_odometry(self.pose, stamp=from_sec(now)))
            self._next_odom = now + 0.05
        t_cam = now - self.t0
        if t_cam - self.sent_until < 0.1:
            return
        i0, i1 = np.searchsorted(self.ev_t, [self.sent_until, t_cam])
        self.sent_until = t_cam
        if i1 <= i0:
            return
        lo, hi = self.starts[i0], self.starts[i1 - 1] + self.counts[i1 - 1]
        batch = self.hits[lo:hi].copy()
        batch["t"] += self.t0
        self.events.publish(hits_to_pointcloud2(batch))
        self.published += [(float(self.t0 + self.ev_t[i]), i) for i in range(i0, i1)]

    def run(self, cond, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            self.tick()
            if cond():
                return True
            spin_until(self.node, lambda: False, 0.02, step=0.01)
        return False


def _record_values(msg: DiagnosticArray) -> dict[str, str]:
    (status,) = dwell_statuses(msg)
    return {kv.key: kv.value for kv in status.values}


def test_imager_killed_mid_dwell_redoes_the_dwell_from_new_events(ros_node):
    records: list[dict[str, str]] = []
    images: list[Image] = []
    diags: list[dict[str, str]] = []
    ros_node.create_subscription(
        DiagnosticArray, "/gamma_camera/dwell", lambda m: records.append(_record_values(m)),
        latched_qos(),
    )  # fmt: skip
    ros_node.create_subscription(Image, "/gamma_camera/image", images.append, latched_qos())

    def on_diag(msg) -> None:
        for st in msg.status:
            if st.name.endswith("mlem_imager"):
                diags.append({kv.key: kv.value for kv in st.values})

    ros_node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 20)
    cam = Camera(ros_node)
    params = ("min_cones:=150", "settle_time:=0.5", "max_dwell:=60.0", "diagnostics_period:=0.2")
    first = node("mlem_imager", *params)
    try:
        assert cam.run(lambda: bool(diags), 60), first.output()
        # Mid-dwell: some imageable events in, far from the 150 that complete it.
        ok = cam.run(lambda: 20 <= int(diags[-1].get("imageable_in_current_dwell", 0)) < 120, 30)
        assert ok, (diags[-1:], first.output())
        assert not records, "a dwell completed before the kill"
        first.kill()  # SIGKILL mid-dwell
    finally:
        first.stop()
    t_kill = time.time()
    cam.run(lambda: False, 1.0)  # the camera goes on while the imager is down
    second = node("mlem_imager", *params)
    try:
        # The image and the record travel on separate topics: wait for both halves.
        assert cam.run(lambda: bool(records) and bool(images), 60), second.output()
    finally:
        second.stop()
    rec = records[0]
    start, end = float(rec["start"]), float(rec["end"])
    # Redone: only events from after the restart (the robot has to be seen still again) ...
    assert start > t_kill, (start, t_kill)
    assert rec["dwell_id"] == "0"  # a fresh imager counts from 0 again
    # ... all of those events (the record's own count), and a whole image of its cones.
    sent = sum(1 for t, _ in cam.published if start <= t <= end)
    assert abs(float(rec["extra.events"]) - sent) <= max(2, 0.01 * sent), (rec, sent)
    # An imageable event can still give no cone (no hit order below the Compton edge, hits too
    # close, cone too wide): a few of the 150 may not reach MLEM.
    assert int(rec["imaged_events"]) >= 140, rec
    from msg_adapters.image import image_to_array

    img = np.asarray(image_to_array(images[-1]))
    assert np.isfinite(img).all() and img.min() >= 0
    assert img.sum() == pytest.approx(int(rec["imaged_events"]), rel=0.02)


def test_a_restarted_subscriber_gets_the_dwells_it_missed_not_only_the_last(ros_node):
    """What a mapper (or planner) restarted after a crash receives from the imager's latched
    history (16 dwells deep): here a subscriber that joins after two dwells were made. Found by
    the mission tests: with depth 1 a mapper down for two dwells lost the first."""
    made: list[dict[str, str]] = []
    ros_node.create_subscription(
        DiagnosticArray, "/gamma_camera/dwell", lambda m: made.append(_record_values(m)),
        latched_qos(16),
    )  # fmt: skip
    cam = Camera(ros_node)
    imager = node("mlem_imager", "min_cones:=150", "settle_time:=0.5", "max_dwell:=60.0")
    try:
        assert cam.run(lambda: len(made) >= 2, 90), imager.output()
        late: list[dict[str, str]] = []
        ros_node.create_subscription(
            DiagnosticArray, "/gamma_camera/dwell", lambda m: late.append(_record_values(m)),
            latched_qos(16),
        )  # fmt: skip
        cam.run(lambda: {"0", "1"} <= {r["dwell_id"] for r in late}, 60)
    finally:
        imager.stop()
    got = {r["dwell_id"] for r in late}
    assert {"0", "1"} <= got, (got, [r["dwell_id"] for r in made])


def test_planner_takes_dwells_of_a_restarted_imager_as_new_waypoints(ros_node, tmp_path):
    """A restarted imager numbers its dwells from 0 again; the planner must not take them for
    dwells it has already seen (the mapper tells dwells apart by id *and* time span)."""
    states: list[dict[str, str]] = []
    goals: list[PoseStamped] = []

    def on_state(msg) -> None:
        for s in msg.status:
            if s.name == "gamma_loc/mission":
                states.append({kv.key: kv.value for kv in s.values})

    ros_node.create_subscription(DiagnosticArray, "/mission/state", on_state, latched_qos())
    ros_node.create_subscription(PoseStamped, "/goal_pose", goals.append, latched_qos())
    imager = ImagerSide(ros_node)
    planner = node(
        "fim_planner", f"state_file:={tmp_path / 'p.json'}", "map_wait:=0.5", "q0:=626.0",
        "state_period:=0.2", "bounds:=[0.0, 0.0, 0.0, 6.0, 5.0, 3.0]",
    )  # fmt: skip
    try:
        assert spin_until(ros_node, lambda: bool(states), 60), planner.output()
        for k, (n, dwell_id) in enumerate([(0, 0), (1, 1), (2, 0), (3, 1)]):
            # dwells 0, 1 of the first imager, then 0, 1 of the restarted one, each begun
            # after the goal before it was published (the planner checks that)
            spin_until(ros_node, lambda: False, 0.2)
            start = time.time()
            spin_until(ros_node, lambda: False, 0.3)
            imager.publish(synthetic_dwell(n, dwell_id, start=start, duration=0.3))
            ok = spin_until(ros_node, lambda k=k: len(goals) >= k + 1, 60)
            assert ok, (k, states[-1:], planner.output())
        assert states[-1]["waypoints"] == "4"
    finally:
        planner.stop()
