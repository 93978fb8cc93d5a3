"""No event is lost on the way into the mapper's fit while a slow fit runs (issue 15).

The node graph at 10x simulated time sends ~100 event batches a wall second; a mapper whose
callbacks wait for a running fit (or build cones) loses what its subscription cannot hold. Here
the real ``radiation_mapper`` process (``estimator: fit``) runs with every fit held for seconds
(``helpers/slow_fit_mapper.py``); while the first fit runs, a second dwell's record comes in and
then a third dwell's 400 event batches. Every dwell must reach the fit with all its events.
The core half (no ROS): :class:`InputQueue` keeps order and never blocks its callers, and the
occupancy core takes a dwell while its fit runs.
"""

from __future__ import annotations

import threading
from pathlib import Path

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from nav_msgs.msg import Odometry
from ros_harness import ConsoleProcess, spin_until, wait_until
from sensor_msgs.msg import Image, PointCloud2

from gamma_loc.geometry import make_pose
from gamma_loc.imaging.pipeline import image_dwell, to_dwell_image
from gamma_loc.listmode import event_slices
from gamma_loc.mapping.intake import InputQueue
from gamma_loc.nodes.common import latched_qos, reliable_qos
from msg_adapters.dwell import dwell_to_messages
from msg_adapters.events import hits_to_pointcloud2
from msg_adapters.stamps import from_sec
from msg_adapters.transforms import matrix_to_odometry

SOURCE = [3.0, 2.5, 1.0]
BOUNDS = "[0.0, 0.0, 0.0, 6.0, 5.0, 3.0]"
SLOW_FIT = str(Path(__file__).parent / "helpers" / "slow_fit_mapper.py")
DEADLINE_S = 180.0


def _stops():
    """Three stops (start, seconds, base pose) near a 2000 uCi Cs-137 source, their hits."""
    from gamma_loc.sim.camera import CameraSimulator
    from gamma_loc.sim.scenario import parse_scenario

    sc = parse_scenario(
        {
            "bounds": [[0, 0, 0], [6, 5, 3]],
            "sources": [{"isotope": "Cs-137", "activity_uCi": 2000.0, "position": SOURCE}],
            "background_cps": 5.0,
        }
    )
    cam = CameraSimulator(sc.world(), 11)
    out = []
    for k, (t0, seconds, x) in enumerate(
        ((100.0, 20.0, 1.2), (130.0, 20.0, 1.6), (160.0, 40.0, 4.6))
    ):
        pose = make_pose([x, 1.2 + 0.3 * k, 1.0])
        hits, _ = cam.simulate(pose, seconds, t0)
        res = image_dwell(hits, "Cs-137")
        dwell = to_dwell_image(res, k, res.start, res.end, pose)
        out.append((t0, seconds, pose, hits, dwell))
    return out


class Sender:
    def __init__(self, node) -> None:
        self.node = node
        self.events = node.create_publisher(
            PointCloud2, "/gamma_camera/events", reliable_qos(1000)
        )
        self.odom = node.create_publisher(Odometry, "/odom", 50)
        q = latched_qos(16)
        self.image = node.create_publisher(Image, "/gamma_camera/image", q)
        self.record = node.create_publisher(DiagnosticArray, "/gamma_camera/dwell", q)
        self.batches = 0

    def stop(self, t0: float, seconds: float, pose, hits) -> None:
        """The stop's events in 0.1 s batches with odometry at 10 Hz, as fast as they go out."""
        starts, counts = event_slices(hits)
        t_ev = hits["t"][starts]
        for k in range(int(round(seconds * 10))):
            lo, hi = t0 + 0.1 * k, t0 + 0.1 * (k + 1)
            self.odom.publish(matrix_to_odometry(pose, stamp=from_sec(lo)))
            i0, i1 = np.searchsorted(t_ev, [lo, hi])
            if i1 > i0:
                a, b = starts[i0], starts[i1 - 1] + counts[i1 - 1]
                self.events.publish(hits_to_pointcloud2(hits[a:b]))
                self.batches += 1
        self.odom.publish(matrix_to_odometry(pose, stamp=from_sec(t0 + seconds + 0.1)))

    def dwell(self, dwell) -> None:
        images, record = dwell_to_messages([dwell])
        self.record.publish(record)
        for im in images:
            self.image.publish(im)


@pytest.mark.ros
def test_every_dwell_reaches_the_fit_complete_while_a_slow_fit_runs(ros_node):
    stops = _stops()
    mapper = ConsoleProcess(
        "python",
        [SLOW_FIT, "--ros-args", "-p", f"bounds:={BOUNDS}", "-p", "snapshot_path:=''",
         "-p", "estimator:=fit"],
        env={"SLOW_FIT_S": "6"},
    )  # fmt: skip
    send = Sender(ros_node)
    try:
        assert mapper.wait_for_output("ready:", timeout=120), mapper.output()
        spin_until(ros_node, lambda: ros_node.count_subscribers("/gamma_camera/events") > 0, 30)
        (ta, sa, pa, ha, da), (tb, sb, pb, hb, db), (tc, sc, pc, hc, dc) = stops
        send.stop(ta, sa, pa, ha)
        send.dwell(da)
        assert spin_until(ros_node, lambda: "slow fit begins" in mapper.output(), DEADLINE_S), (
            mapper.output()
        )
        # While the first fit runs: the second stop, its record, then the third stop's events.
        send.stop(tb, sb, pb, hb)
        send.dwell(db)
        send.stop(tc, sc, pc, hc)
        assert send.batches >= 700
        n_fits = mapper.output().count("slow fit ends")
        assert spin_until(
            ros_node, lambda: mapper.output().count("slow fit ends") >= n_fits + 2, DEADLINE_S
        ), mapper.output()
        send.dwell(dc)
        done = "(3 of 3 dwells)"
        assert spin_until(ros_node, lambda: done in mapper.output(), DEADLINE_S), mapper.output()
        out = mapper.output()
        assert "left out" not in out, out
        assert "lost on the way in so far" not in out, out
        line = next(ln for ln in out.splitlines() if done in ln)
        cones = int(line.split("fit Cs-137: ")[1].split(" cones")[0])
        assert cones == sum(d.imaged_events for d in (da, db, dc)), (line, da, db, dc)
    finally:
        mapper.stop(timeout=30)
    closed = mapper.output()
    assert "0 dropped (queue full)" in closed and "lost on the way in: 0" in closed, closed


def _returns_while_held(call) -> bool:
    """Whether ``call()`` (in a thread) returns within the deadline."""
    done = threading.Event()
    threading.Thread(target=lambda: (call(), done.set()), daemon=True).start()
    return done.wait(DEADLINE_S)


def test_input_queue_never_blocks_its_callers_and_keeps_order():
    release = threading.Event()
    seen: list = []

    def slow_events(hits):
        release.wait(DEADLINE_S)  # the core busy for as long as the test likes
        seen.append(("events", int(hits[0])))

    q = InputQueue(slow_events, lambda t, pose: seen.append(("pose", t)), on_error=print)
    q.start()

    def put_all():
        for k in range(500):
            q.put_events(np.array([k]))
            q.put_pose(float(k), np.eye(4))

    try:
        assert _returns_while_held(put_all)  # while the core still holds the first batch
        assert not q.wait_drained(0.2) and q.backlog > 0
    finally:
        release.set()
    assert q.wait_drained(DEADLINE_S)
    assert seen == [x for k in range(500) for x in (("events", k), ("pose", float(k)))]
    assert q.counts.applied == q.counts.received == 1000 and q.counts.dropped == 0
    q.close()


def test_occupancy_core_takes_dwells_while_its_fit_runs(monkeypatch):
    from helpers.mapper_inputs import sharp_dwell

    from gamma_loc.mapping.estimate import SourceFitter
    from gamma_loc.mapping.occupancy.core import OccupancyMapper, OccupancySettings

    fitting, release = threading.Event(), threading.Event()
    real = SourceFitter.fit

    def held_fit(self, data, seeds, isotope):
        fitting.set()
        release.wait(DEADLINE_S)
        return real(self, data, seeds, isotope)

    monkeypatch.setattr(SourceFitter, "fit", held_fit)
    stops = _stops()
    core = OccupancyMapper(OccupancySettings(bounds=(0, 0, 0, 6, 5, 3)))
    for *_, hits, dwell in stops[:2]:
        core.add_events(hits)
        core.add_dwell(dwell)
    reports: list = []
    worker = threading.Thread(target=lambda: reports.append(core.update()))
    worker.start()
    try:
        assert fitting.wait(DEADLINE_S)
        # while the fit is held: a dwell, events and the outputs, none waiting for it
        assert _returns_while_held(lambda: core.add_dwell(sharp_dwell(5, np.array(SOURCE))))
        assert _returns_while_held(lambda: core.add_events(stops[2][3]))
        assert _returns_while_held(core.estimates) and core.dirty
    finally:
        release.set()
        worker.join(DEADLINE_S)
    assert not worker.is_alive()
    assert any("(2 of 2 dwells)" in note for note in reports[0].notes), reports[0]


def test_a_record_that_overtakes_its_last_events_waits_for_them():
    """On a loaded machine the dwell record's callback can run while the dwell's last event
    batches still wait in their subscription: the update waits for them (outside the map's
    lock) instead of leaving the dwell out of the fit."""
    from gamma_loc.mapping.occupancy.core import OccupancyMapper, OccupancySettings

    (_, _, _, hits, dwell), *_ = _stops()
    starts, _ = event_slices(hits)
    cut = int(starts[len(starts) // 3])  # a third of the dwell's events came in before its record
    core = OccupancyMapper(OccupancySettings(bounds=(0, 0, 0, 6, 5, 3)))
    core.add_events(hits[:cut])
    core.add_dwell(dwell)
    reports: list = []
    worker = threading.Thread(target=lambda: reports.append(core.update()))
    worker.start()
    try:
        assert wait_until(lambda: core.events._waited, DEADLINE_S), "the update never waited"
        assert _returns_while_held(core.estimates)  # the outputs stay readable meanwhile
        core.add_events(hits[cut:])  # the rest of the dwell arrives
    finally:
        worker.join(DEADLINE_S)
    assert not worker.is_alive()
    report = reports[0]
    assert not any("left out" in w for w in report.warnings), report.warnings
    assert any("waited" in note and "last events" in note for note in report.notes), report
    fit = next(note for note in report.notes if note.startswith("fit "))
    assert f"{dwell.imaged_events} cones (1 of 1 dwells)" in fit, (fit, dwell.imaged_events)
