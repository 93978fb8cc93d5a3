"""Both mapper cores behind ``make_mapper`` and the one protocol, without ROS: inputs, update,
the source table, voxels, snapshots (round trip, mismatch), reset; and the runner's worker and
shutdown path (the final snapshot written on close, the thread ended)."""

from __future__ import annotations

import dataclasses
import threading

import numpy as np
import pytest
from helpers.mapper_inputs import MLEM3D_PARAMS, camera_stops, sharp_dwell

from gamma_loc.estimation.table import SourceEstimate, spread_of
from gamma_loc.imaging.cones import build_cones
from gamma_loc.imaging.config import ImagingConfig
from gamma_loc.imaging.dwell import DwellImage
from gamma_loc.imaging.pipeline import resolve_window
from gamma_loc.mapping.factory import MODES, make_mapper, mapper_settings
from gamma_loc.mapping.mlem3d.online import OnlineSettings
from gamma_loc.mapping.occupancy.core import OccupancySettings
from gamma_loc.mapping.protocol import (
    VOXEL_DTYPE,
    MapperCore,
    SnapshotError,
    SnapshotMismatchError,
    SourceSelection,
    UnsupportedInputError,
)
from gamma_loc.mapping.runner import MapperRunner

SOURCE = np.array([3.2, 2.6, 1.1])
PARAMS = {  # the node's parameter values, as a plain dict
    "bounds": [0.0, 0.0, 0.0, 5.0, 4.0, 3.0],
    "voxel_size": 0.1,
    "occupancy_threshold": 0.5,
    "alpha_mode": "moving_average",
    "source_threshold": 0.5,
    "source_relative_threshold": 0.7,
    "min_source_voxels": 1,
    "max_sources": 10,
    **MLEM3D_PARAMS,
    "mlem3d_update_period": 2.0,
}


class Log:
    def __init__(self) -> None:
        self.lines: list[tuple[str, str]] = []

    def info(self, msg: str) -> None:
        self.lines.append(("info", msg))

    def warning(self, msg: str) -> None:
        self.lines.append(("warning", msg))

    def error(self, msg: str) -> None:
        self.lines.append(("error", msg))


def _dwell(n: int) -> DwellImage:
    return sharp_dwell(n, SOURCE)


@pytest.fixture(scope="module")
def events():
    return camera_stops(SOURCE)


def _feed(core: MapperCore, events) -> None:
    for t, pose, hits in events:
        core.add_events(hits)  # before its odometry: it waits for it
        for tt in np.arange(t - 1.0, t + 31.0, 0.5):
            core.add_pose(float(tt), pose)


def _check_voxels(core: MapperCore) -> None:
    pts = core.voxel_points(0.5, 7)
    assert pts.dtype == VOXEL_DTYPE and 0 < len(pts) <= 7
    assert (pts["intensity"] >= 0.5).all()
    everything = core.voxel_points(0.0, 10**9)
    assert pts["intensity"].min() >= np.sort(everything["intensity"])[-7]  # the strongest kept


def test_factory_modes_settings_and_inputs():
    assert MODES == ("occupancy", "mlem3d")
    occ, m3 = make_mapper("occupancy", PARAMS), make_mapper("mlem3d", PARAMS)
    assert isinstance(occ, MapperCore) and isinstance(m3, MapperCore)
    assert (occ.inputs, m3.inputs) == ("dwells", "events")
    assert occ.update_period_s is None and m3.update_period_s == 2.0
    assert isinstance(mapper_settings("occupancy", PARAMS), OccupancySettings)
    assert mapper_settings("mlem3d", PARAMS).mlem.levels == 2
    assert isinstance(make_mapper("mlem3d", OnlineSettings()), MapperCore)
    with pytest.raises(ValueError, match="occupancy, mlem3d"):
        make_mapper("voxels", PARAMS)
    with pytest.raises(TypeError):
        make_mapper("occupancy", OnlineSettings())
    with pytest.raises(UnsupportedInputError):  # the paper's estimate needs no events
        make_mapper("occupancy", {**PARAMS, "estimator": "map"}).add_events(np.zeros(0))
    assert occ.takes_events  # the default estimate is the list-mode fit: events and poses too
    with pytest.raises(UnsupportedInputError):
        m3.add_dwell(_dwell(0))
    for core in (occ, m3):
        assert not core.dirty and core.estimates() == [] and len(core.voxel_points(0.0, 5)) == 0


def test_occupancy_core_maps_dwells_and_survives_a_snapshot(tmp_path):
    core = make_mapper("occupancy", PARAMS)
    for n in range(3):
        core.add_dwell(_dwell(n))
    assert core.dirty and core.data_time is None
    report = core.update()
    assert report.changed and not core.dirty and core.unsaved and report.summary == "3 dwells"
    assert core.data_time == _dwell(2).end  # the map holds every dwell up to the latest's end
    assert sum(" applied: " in line for line in report.notes) == 3
    table = core.estimates()
    assert table and all(isinstance(s, SourceEstimate) for s in table)
    assert np.linalg.norm(table[0].position - SOURCE) < 0.15 and table[0].isotope == "Cs-137"
    assert len(core.estimates(SourceSelection(threshold=0.99, relative=0.0))) <= len(table)
    _check_voxels(core)
    path = core.save(core.snapshot_file(tmp_path / "m.npz"))
    assert path == tmp_path / "m.npz" and not core.unsaved
    (tmp_path / ".m.npz.abc123.tmp").write_bytes(b"half")  # a killed writer's temporary
    again = make_mapper("occupancy", PARAMS)
    assert again.load(path) and again.summary() == "3 dwells"
    assert again.data_time == _dwell(2).end
    assert not (tmp_path / ".m.npz.abc123.tmp").exists()
    np.testing.assert_array_equal(again.voxel_points(0.5, 100), core.voxel_points(0.5, 100))
    again.add_dwell(_dwell(1))  # replayed: already in the map
    replay = again.update()
    assert not replay.changed and "already in the map" in replay.notes[0]
    other = make_mapper("occupancy", {**PARAMS, "voxel_size": 0.2})
    with pytest.raises(SnapshotMismatchError, match="another grid"):
        other.load(path)
    assert not other.load(tmp_path / "missing.npz")
    (tmp_path / "bad.npz").write_bytes(b"not a zip")
    with pytest.raises(SnapshotError, match=r"bad\.npz"):
        other.load(tmp_path / "bad.npz")
    again.reset()
    assert again.estimates() == [] and again.summary() == "0 dwells" and again.unsaved
    assert again.data_time is None


def test_mlem3d_core_fits_the_source_and_survives_a_snapshot(events, tmp_path):
    core = make_mapper("mlem3d", PARAMS)
    _feed(core, events)
    assert core.dirty and core.unsaved and core.data_time is None
    report = core.update()
    last_stop = events[-1][0]
    assert last_stop + 29.0 < core.data_time < last_stop + 30.0  # the newest event reconstructed
    assert report.changed and not core.dirty and "1 source(s)" in report.summary
    assert not core.update().changed  # nothing new: no recompute
    (best,) = core.estimates(SourceSelection(max_sources=1))
    assert np.linalg.norm(best.position - SOURCE) < 0.2 and best.spread_m < 0.15
    assert best.activity_uci == pytest.approx(400.0, rel=0.4) and best.n_events > 0
    np.testing.assert_allclose(best.covariance, best.covariance.T, atol=1e-15)
    _check_voxels(core)
    path = core.save(core.snapshot_file(tmp_path / "m.npz"))
    assert path.name == "m.mlem3d.npz" and not core.unsaved
    again = make_mapper("mlem3d", PARAMS)
    assert again.load(path) and again.event_count == core.event_count and again.dirty
    other = make_mapper("mlem3d", {**PARAMS, "bounds": [0.0, 0.0, 0.0, 9.0, 9.0, 9.0]})
    with pytest.raises(SnapshotMismatchError, match="bounds"):
        other.load(path)
    core.reset()
    assert core.estimates() == [] and sum(core.event_count.values()) == 0
    assert core.data_time is None


def test_runner_updates_on_its_thread_and_publishes():
    core = make_mapper("occupancy", PARAMS)
    published = threading.Event()
    runner = MapperRunner(core, None, Log(), publish=published.set)
    runner.start()
    core.add_dwell(_dwell(0))
    runner.wake()
    assert published.wait(60) and core.summary() == "1 dwells"
    assert "worker stopped" in runner.close() and not runner.alive()


def test_runner_close_writes_the_final_snapshot_no_update_made(events, tmp_path):
    """The shutdown path: inputs no update has used yet are in the snapshot written on close."""
    core = make_mapper("mlem3d", {**PARAMS, "mlem3d_update_period": 3600.0})
    runner = MapperRunner(core, tmp_path / "map.npz", Log())
    runner.start()
    _feed(core, events[:1])  # no update runs: the period is an hour
    assert core.dirty and core.unsaved and not (tmp_path / "map.mlem3d.npz").exists()
    said = runner.close()
    snapshot = tmp_path / "map.mlem3d.npz"
    assert not runner.alive() and f"worker stopped, final snapshot {snapshot}" in said, said
    assert snapshot.exists()
    again = make_mapper("mlem3d", PARAMS)
    assert again.load(snapshot) and again.event_count == core.event_count
    assert sum(again.event_count.values()) > 20


def test_occupancy_core_reports_the_list_mode_fit_seeded_by_its_components(events):
    """estimator fit (the default): the table rows are the fit of every event, with the
    activity and the Fisher covariance, where the map's component only says where to look;
    estimator map: the component itself (no activity), as in the paper."""
    fit, plain = (
        make_mapper("occupancy", PARAMS),
        make_mapper("occupancy", {**PARAMS, "estimator": "map"}),
    )
    _feed(fit, events)
    window = resolve_window("Cs-137", ImagingConfig())
    for n, (t, pose, hits) in enumerate(events):
        # the map's dwells at the stops' times and poses: the fit takes the events inside them,
        # posed by the record (the robot stood still there)
        cones = len(build_cones(hits, window, ImagingConfig())[0])
        dwell = dataclasses.replace(
            sharp_dwell(n, SOURCE, pose), start=t, end=t + 30.0, imaged_events=cones
        )
        fit.add_dwell(dwell)
        plain.add_dwell(dwell)
    # a dwell whose events never came: left out of the fit (its live time would bias it)
    lost = dataclasses.replace(_dwell(3), start=events[-1][0] + 40.0, end=events[-1][0] + 70.0)
    fit.add_dwell(lost)
    report = fit.update()
    plain.update()
    assert any(
        line.startswith("fit Cs-137:") and "(3 of 4 dwells)" in line for line in report.notes
    ), report.notes
    (row,) = fit.estimates()
    assert np.isfinite(row.activity_uci) and row.activity_sigma_uci < 0.3 * row.activity_uci
    assert row.spread_m == pytest.approx(spread_of(row.covariance)) and 0 < row.spread_m < 0.1
    assert np.linalg.norm(row.position - SOURCE) < max(5 * row.spread_m, 0.05)
    comp = plain.estimates()[0]
    assert np.isnan(comp.activity_uci) and not np.allclose(comp.position, row.position)
    fit.reset()
    assert fit.estimates() == [] and fit.events.held_events == 0
