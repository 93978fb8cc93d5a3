"""DwellTracker: dwells from odometry + events, with Monte Carlo events of a moving camera."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from gamma_loc.geometry import make_pose, pose_from_xyz_rpy, rpy_to_matrix
from gamma_loc.imaging.config import ImagingConfig
from gamma_loc.imaging.dwells import DwellConfig, DwellTracker
from gamma_loc.imaging.imager import ImagerCore
from gamma_loc.imaging.selection import window_for_isotope
from gamma_loc.listmode import event_slices
from gamma_loc.physics.isotopes import UCI_TO_BQ
from gamma_loc.sim.camera import CameraSimulator
from gamma_loc.sim.world import PointSource, World

CONFIG = ImagingConfig()
WINDOW = window_for_isotope("Cs-137", CONFIG)
MOUNT = pose_from_xyz_rpy([0.1, 0.0, 0.4, 0.0, 0.3, 0.2])
SOURCE = np.array([2.5, 1.0, 1.2])


def robot_pose(t: float) -> np.ndarray:
    """Still at A until 30 s, drives 2 s to B (turning), still at B until 60 s, then leaves."""
    a, b = np.array([0.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])
    if t < 30.0:
        return make_pose(a)
    if t < 32.0:
        u = (t - 30.0) / 2.0
        return make_pose(a + u * (b - a), rpy_to_matrix(0.0, 0.0, 0.5 * u))
    if t < 60.0:
        return make_pose(b, rpy_to_matrix(0.0, 0.0, 0.5))
    return make_pose(b + np.array([(t - 60.0) * 0.5, 0.0, 0.0]), rpy_to_matrix(0.0, 0.0, 0.5))


@pytest.fixture(scope="module")
def stream():
    world = World(sources=[PointSource("Cs-137", 300 * UCI_TO_BQ, SOURCE)])
    sim = CameraSimulator(world, 9, pose_dt=0.05)
    hits, truth = sim.simulate(lambda t: robot_pose(t) @ MOUNT, 64.0)
    return hits, truth


def _feed(tracker, hits, odom_dt=0.1, batch_dt=0.5, odom_lag=0.0, t_end=64.0):
    """Interleave odometry (10 Hz) and event batches (2 Hz) as a node would see them."""
    out = []
    t_odom, t_batch = 0.0, 0.0
    while t_odom < t_end or t_batch < t_end:
        if t_odom <= t_batch + odom_lag:
            out += tracker.add_odometry(t_odom, robot_pose(t_odom))
            t_odom += odom_dt
        else:
            sel = (hits["t"] >= t_batch) & (hits["t"] < t_batch + batch_dt)
            out += tracker.add_events(hits[sel])
            t_batch += batch_dt
    return out


def test_dwells_follow_stops_cones_and_moves(stream):
    hits, _ = stream
    tracker = DwellTracker(DwellConfig(settle_time=1.0, min_cones=300, max_dwell=20.0),
                           [WINDOW], CONFIG, MOUNT)  # fmt: skip
    dwells = _feed(tracker, hits) + tracker.flush()
    assert dwells, "no dwell found"
    at_a = [d for d in dwells if d.end <= 30.0 + 1e-6]
    at_b = [d for d in dwells if d.start >= 32.0]
    assert at_a and at_b and len(at_a) + len(at_b) == len(dwells)
    assert at_a[0].start == pytest.approx(1.0)  # settle_time after the first still sample
    assert at_b[0].start == pytest.approx(33.0, abs=0.11)  # stopped at 32 s, +1 s settle
    for d in dwells:
        assert d.reason in ("min_cones", "max_dwell", "moved")
        assert np.all((d.hits["t"] >= d.start) & (d.hits["t"] <= d.end))
        if d.reason == "min_cones":
            assert d.imageable == 300
        if d.reason == "max_dwell":
            assert d.duration == pytest.approx(20.0) and d.imageable < 300
        expected = robot_pose(0.5 * (d.start + d.end)) @ MOUNT
        assert np.allclose(d.camera_pose, expected, atol=1e-9)
    # consecutive dwells at one stop touch; the move ends the last dwell at A
    assert at_a[-1].reason == "moved" or at_a[-1].end <= 30.0
    for a, b in itertools.pairwise(at_a):
        assert b.start == pytest.approx(a.end)
    # every event is in exactly one dwell, counted as unused or still waiting for odometry
    used = sum(event_slices(d.hits)[0].size for d in dwells)
    n_events = event_slices(hits)[0].size
    assert used + tracker.unused_events + tracker.pending_events == n_events
    assert tracker.pending_events < 50  # only the last moments after the last odometry
    # nothing imaged while driving (30..33 s and after 60 s)
    assert not any((d.start < 33.0 and d.end > 30.0 + 1e-6) or d.end > 60.0 + 0.11 for d in dwells)


def test_the_dwells_image_the_source_in_the_camera_frame(stream):
    hits, _ = stream
    core = ImagerCore(["Cs-137"], CONFIG, DwellConfig(min_cones=300, max_dwell=25.0), MOUNT)
    dwells = []
    t = 0.0
    while t < 64.0:
        dwells += core.add_odometry(t, robot_pose(t))
        dwells += core.add_events(hits[(hits["t"] >= t) & (hits["t"] < t + 0.1)])
        t += 0.1
    dwells += core.flush()
    assert len(dwells) >= 3
    for d in dwells:
        (di, res), = core.image(d)  # fmt: skip
        cam = di.camera_pose
        truth = cam[:3, :3].T @ (SOURCE - cam[:3, 3])
        truth /= np.linalg.norm(truth)
        err = np.degrees(np.arccos(np.clip(res.peaks[0].direction @ truth, -1, 1)))
        # a dwell cut short by the move (26-30 s at A) has ~10 cones: only a rough direction
        bound = 8.0 if res.cones >= 100 else 25.0
        assert err < bound, (d.dwell_id, d.reason, res.cones, err)
        assert di.imaged_events == res.cones and di.counts >= res.cones
        assert di.image.sum() == pytest.approx(res.cones, rel=1e-3)
    assert core.counters.images == len(dwells)


def test_events_before_the_odometry_and_out_of_order_batches(stream):
    hits, _ = stream
    # odometry lags the events by 2 s and batches arrive shuffled within a window
    tracker = DwellTracker(DwellConfig(min_cones=300, max_dwell=20.0), [WINDOW], CONFIG, MOUNT)
    lagged = _feed(tracker, hits, odom_lag=-2.0) + tracker.flush()
    ref = DwellTracker(DwellConfig(min_cones=300, max_dwell=20.0), [WINDOW], CONFIG, MOUNT)
    normal = _feed(ref, hits) + ref.flush()
    assert [(d.start, d.reason) for d in lagged][:3] == [(d.start, d.reason) for d in normal][:3]
    shuffled = hits[np.argsort(-hits["t"], kind="stable")][:2000]  # reversed time order
    t2 = DwellTracker(DwellConfig(min_cones=10_000, max_dwell=100.0), None, CONFIG)
    t2.add_odometry(0.0, np.eye(4))
    t2.add_odometry(5.0, np.eye(4))
    t2.add_events(shuffled)
    assert t2.state == "dwelling"
    (d,) = t2.flush(t=100.0)
    assert np.all(np.diff(d.hits["t"]) >= 0)  # re-ordered by time


def test_bad_inputs_are_ignored_not_fatal():
    tracker = DwellTracker(DwellConfig(settle_time=0.5, min_duration=0.0))
    assert tracker.add_odometry(0.0, np.full((4, 4), np.nan)) == []
    assert tracker.add_odometry(float("nan"), np.eye(4)) == []
    assert tracker.add_odometry(0.0, np.eye(3)) == []
    assert tracker.state == "moving"
    tracker.add_odometry(1.0, np.eye(4))
    tracker.add_odometry(0.5, make_pose([5.0, 0.0, 0.0]))  # older than the last: ignored
    tracker.add_odometry(2.0, np.eye(4))
    assert tracker.state == "dwelling"
    with pytest.raises(ValueError, match="min_cones"):
        DwellConfig(min_cones=0).validate()


def test_event_ids_restarting_per_batch_do_not_merge_events(stream):
    hits, _ = stream
    cfg = DwellConfig(min_cones=300, max_dwell=20.0)
    ref = DwellTracker(cfg, [WINDOW], CONFIG, MOUNT)
    restart = DwellTracker(cfg, [WINDOW], CONFIG, MOUNT)
    a = _feed(ref, hits) + ref.flush()

    class Restarting:
        """Ids that repeat across batches: every batch starts and ends with event id 7, as a
        wire whose 32-bit ids wrap or a driver that restarts its counter can make happen."""

        def add_odometry(self, t, pose):
            return restart.add_odometry(t, pose)

        def add_events(self, h):
            h = h.copy()
            if h.size:
                starts, counts = event_slices(h)
                ids = 7 + (np.arange(starts.size) % 2)
                ids[-1] = 7
                if ids.size >= 2 and ids[-2] == 7:
                    ids[-2] = 9
                h["event"] = np.repeat(ids, counts)
            return restart.add_events(h)

    b = _feed(Restarting(), hits) + restart.flush()
    assert [(d.start, d.end, d.imageable) for d in a] == [(d.start, d.end, d.imageable) for d in b]
    assert [event_slices(d.hits)[0].size for d in a] == [event_slices(d.hits)[0].size for d in b]


def test_a_dwell_floor_makes_fewer_fuller_dwells_and_loses_no_event(stream):
    """Near a hot source ``min_cones`` fills in a fraction of a second; with ``dwell_floor``
    every dwell goes on to the floor instead, and the events are the same, only fewer dwells."""
    hits, _ = stream

    def dwells_at_a(floor: float):
        cfg = DwellConfig(settle_time=1.0, min_cones=8, max_dwell=20.0, dwell_floor=floor)
        tracker = DwellTracker(cfg, [WINDOW], CONFIG, MOUNT)
        return [d for d in _feed(tracker, hits) + tracker.flush() if d.end <= 30.0 + 1e-6]

    quick, floored = dwells_at_a(0.0), dwells_at_a(10.0)
    assert np.median([d.duration for d in quick]) < 5.0  # without the floor: short dwells
    assert len(floored) < len(quick) / 2
    for d in floored:
        if d.reason == "min_cones":
            assert d.duration == pytest.approx(10.0) and d.imageable >= 8
        else:
            assert d.reason == "moved" and d.duration <= 10.0 + 1e-9
    for a, b in itertools.pairwise(floored):
        assert b.start == pytest.approx(a.end)  # back to back: nothing in between is lost
    assert floored[0].start == quick[0].start
    t0, t1 = floored[0].start, floored[-1].end
    stream_hits = int(np.count_nonzero((hits["t"] >= t0) & (hits["t"] <= t1)))
    assert sum(len(d.hits) for d in floored) == stream_hits
