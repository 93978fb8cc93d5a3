"""Free-moving dwells for the imager (``motion: free``): the stream cut into time slices, every
event posed at its own time. Pure core: the slicing bookkeeping on synthetic streams, then the
Monte Carlo camera on a turning and driving robot through :class:`ImagerCore`."""

from __future__ import annotations

import math

import numpy as np
import pytest
from helpers.compton_pairs import compton_pairs

from gamma_loc.geometry import make_pose, rpy_to_matrix
from gamma_loc.imaging.dwells import DwellConfig
from gamma_loc.imaging.imager import ImagerCore
from gamma_loc.imaging.pipeline import image_dwell
from gamma_loc.imaging.slicer import SliceConfig, SliceTracker
from gamma_loc.listmode import event_slices
from gamma_loc.physics.isotopes import UCI_TO_BQ
from gamma_loc.sim.camera import CameraSimulator
from gamma_loc.sim.world import PointSource, World


def _pose(t: float) -> np.ndarray:
    return make_pose([0.1 * t, 0.0, 0.0], rpy_to_matrix(0.0, 0.0, 0.05 * t))


def test_every_event_lands_in_exactly_one_slice_in_any_interleaving():
    rng = np.random.default_rng(3)
    ev_t = np.sort(rng.uniform(95.0, 125.0, 3000))  # events from before the odometry starts
    hits = compton_pairs(ev_t)
    mount = make_pose([0.0, 0.0, 0.5])
    tracker = SliceTracker(SliceConfig(slice_s=10.0), camera_mount=mount)
    dwells = []
    starts, counts = event_slices(hits)
    t_odom = 100.0 + 0.05 * np.arange(501)
    k = 0
    for t in t_odom:  # odometry at 20 Hz, events in 0.3 s batches lagging the odometry
        dwells += tracker.add_odometry(t, _pose(t))
        while k < starts.size and ev_t[k] < t - 0.3:
            j = min(k + int(rng.integers(1, 40)), starts.size)
            dwells += tracker.add_events(hits[starts[k] : starts[j - 1] + counts[j - 1]])
            k = j
    dwells += tracker.add_events(hits[starts[k] :] if k < starts.size else hits[:0])
    assert [d.reason for d in dwells] == ["slice", "slice"]
    dwells += tracker.flush()
    assert [d.dwell_id for d in dwells] == [0, 1, 2]
    assert [(d.start, d.end) for d in dwells] == [(100.0, 110.0), (110.0, 120.0), (120.0, 125.0)]
    assert dwells[-1].reason == "flush"
    for d in dwells:
        mid = 0.5 * (d.start + d.end)
        assert np.allclose(d.pose, _pose(mid), atol=1e-9)
        assert np.allclose(d.camera_pose, _pose(mid) @ mount, atol=1e-9)
        assert d.hits["t"].min() >= d.start and d.hits["t"].max() < max(d.end, 125.0)
        lo, hi = d.motion.span
        assert lo <= d.start and hi >= d.end  # the poses cover the whole slice
        assert np.allclose(d.motion.pose(d.start + 1.0), _pose(d.start + 1.0) @ mount, atol=1e-6)
        # the counts are the tracker's own (every event here is imageable: two hits, 662 keV)
        assert d.imageable == event_slices(d.hits)[0].size
    n_sliced = sum(event_slices(d.hits)[0].size for d in dwells)
    before = int(np.count_nonzero(ev_t < 100.0))
    assert n_sliced == ev_t.size - before
    assert tracker.unused_events == before


def test_a_slice_without_odometry_is_skipped_not_posed_at_a_guess():
    tracker = SliceTracker(SliceConfig(slice_s=2.0, max_gap_s=0.5))
    out = []
    for t in np.arange(0.0, 2.01, 0.1):
        out += tracker.add_odometry(t, _pose(t))
    out += tracker.add_events(compton_pairs(np.linspace(0.0, 9.9, 100)))
    for t in np.arange(8.0, 10.01, 0.1):  # odometry back after 6 s of nothing
        out += tracker.add_odometry(t, _pose(t))
    out += tracker.flush()
    spans = [(round(d.start, 6), round(d.end, 6)) for d in out]
    # the slices 2-4, 4-6 and 6-8 have their middle in the odometry's 6 s gap: skipped
    assert spans == [(0.0, 2.0), (8.0, 10.0)]
    assert tracker.discarded == 3
    assert tracker.unused_events == 60  # the events of the skipped slices


def test_bad_slice_settings_are_refused_with_the_range():
    with pytest.raises(ValueError, match=r"slice_s.*\[0\.1, 3600\]"):
        SliceConfig(slice_s=0.0).validate()


SOURCE = np.array([2.0, 1.0, 0.8])


def _mc_stream(pose_of_t, seconds: float, seed: int):
    world = World(sources=[PointSource("Cs-137", 400 * UCI_TO_BQ, SOURCE)], background_cps=5.0)
    hits, _ = CameraSimulator(world, seed).simulate(pose_of_t, seconds, 0.0)
    return hits


def _feed(core: ImagerCore, hits: np.ndarray, pose_of_t, seconds: float) -> list:
    """Odometry at 20 Hz and the events in 0.5 s clouds, as the node gets them."""
    out = []
    for t in np.arange(0.0, seconds + 1e-9, 0.05):
        out += core.add_odometry(float(t), pose_of_t(float(t)))
        if abs((t / 0.5) - round(t / 0.5)) < 1e-6 and t > 0:
            sel = (hits["t"] >= t - 0.5) & (hits["t"] < t)
            out += core.add_events(hits[sel])
    return out + core.flush()


def _peak_error_deg(result, camera_pose) -> float:
    truth = camera_pose[:3, :3].T @ (SOURCE - camera_pose[:3, 3])
    truth /= np.linalg.norm(truth)
    p = result.peaks[0]
    az, el = math.radians(p.azimuth_deg), math.radians(p.elevation_deg)
    peak = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
    return math.degrees(math.acos(float(np.clip(peak @ truth, -1.0, 1.0))))


def test_the_imager_images_a_turning_robot_in_sharp_slices():
    """A robot turning on the spot at 0.3 rad/s (17 deg/s) for 40 s: the stop-and-dwell tracker
    never sees it still and images nothing; motion free gives 4 slices of 10 s, each with its
    peak on the source seen from the slice's middle pose, although the camera turned by 170 deg
    within each."""

    def pose(t: float) -> np.ndarray:
        return make_pose([0.0, 0.0, 0.5], rpy_to_matrix(0.0, 0.0, 0.3 * t))

    hits = _mc_stream(pose, 40.0, seed=8)
    still = ImagerCore(["Cs-137"], dwell=DwellConfig(min_cones=50))
    assert _feed(still, hits, pose, 40.0) == []
    free = ImagerCore(["Cs-137"], slices=SliceConfig(slice_s=10.0))
    dwells = _feed(free, hits, pose, 40.0)
    # the last slice ends with the data (flush), the others when the odometry passed their end
    assert [d.reason for d in dwells] == ["slice", "slice", "slice", "flush"]
    for d in dwells:
        ((image, result),) = free.image(d)
        assert image.imaged_events > 30 and result.peaks
        assert _peak_error_deg(result, d.camera_pose) < 8.0, (d.dwell_id, result.peaks[0])
        assert image.start == d.start and image.end == d.end


def _share_near_source(result, camera_pose, grid, within_deg: float = 15.0) -> float:
    truth = camera_pose[:3, :3].T @ (SOURCE - camera_pose[:3, 3])
    near = grid.directions @ (truth / np.linalg.norm(truth)) > math.cos(math.radians(within_deg))
    image = result.image.reshape(-1)
    return float(image[near].sum() / image.sum())


def test_driving_and_turning_slices_beat_the_same_slices_imaged_as_if_still():
    """Driving past the source at 0.1 m/s while turning at 0.4 rad/s: each 5 s slice (0.5 m of
    travel and 115 deg of turn, the source 1.5-2.5 m away) images it where it is seen from the
    slice's middle; the same events imaged as if the camera had stood at that pose (what the
    stop-and-dwell imager would make of them) smear it around the sky."""

    def pose(t: float) -> np.ndarray:
        return make_pose([0.5 + 0.1 * t, -0.3, 0.5], rpy_to_matrix(0.0, 0.0, 0.4 * t))

    hits = _mc_stream(pose, 30.0, seed=9)
    core = ImagerCore(["Cs-137"], slices=SliceConfig(slice_s=5.0))
    dwells = _feed(core, hits, pose, 30.0)
    assert len(dwells) == 6
    errors, posed, as_if_still = [], [], []
    for d in dwells:
        ((_, result),) = core.image(d)
        errors.append(_peak_error_deg(result, d.camera_pose))
        posed.append(_share_near_source(result, d.camera_pose, core.grid))
        still = image_dwell(d.hits, core.windows[0], core.grid, core.imaging)
        as_if_still.append(_share_near_source(still, d.camera_pose, core.grid))
    assert np.median(errors) < 8.0, errors
    # image within 15 deg of the source (seeds 9-13: 0.53-0.61 posed, 0.12-0.21 as if still)
    assert np.mean(posed) > 0.45, posed
    assert np.mean(posed) > 2.0 * np.mean(as_if_still), (posed, as_if_still)
