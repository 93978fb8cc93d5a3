"""Snapshots: round trip, continuing after a reload, atomic replacement, corrupt files."""

from __future__ import annotations

import numpy as np
import pytest

from gamma_loc.geometry import make_pose, rpy_to_matrix
from gamma_loc.imaging.dwell import DwellImage
from gamma_loc.imaging.sky_grid import SkyGrid
from gamma_loc.mapping.occupancy import persistence
from gamma_loc.mapping.occupancy.persistence import (
    SnapshotError,
    load_snapshot,
    save_snapshot,
)
from gamma_loc.mapping.occupancy.radiation_map import RadiationMap

BOUNDS = np.array([[0.0, 0.0, 0.0], [2.0, 1.5, 1.0]])
SKY = SkyGrid.from_resolution(6.0)


def _dwell(n: int, isotope: str, counts: int) -> DwellImage:
    rng = np.random.default_rng(n)
    pose = make_pose([0.2 + 0.4 * n, -0.5, 0.3], rpy_to_matrix(0.0, 0.1 * n, 0.3 * n))
    img = rng.uniform(0, 1, SKY.shape).astype(np.float32)
    return DwellImage(n, isotope, 70.0 * n, 70.0 * n + 60.0, pose, counts, counts, img)


def _mapped(n_dwells: int) -> RadiationMap:
    rmap = RadiationMap(BOUNDS, 0.1, occupancy_threshold=0.6)
    for n in range(n_dwells):
        rmap.update(_dwell(n, "Cs-137", 100 + 10 * n))
        rmap.update(_dwell(n, "Co-60", 30))
    return rmap


def test_round_trip_keeps_maps_and_algorithm_state(tmp_path):
    rmap = _mapped(3)
    path = save_snapshot(rmap, tmp_path / "sub" / "map.npz", extra={"note": "x"})
    back, extra = load_snapshot(path)
    assert extra == {"note": "x"}
    assert back.isotopes == rmap.isotopes
    assert back.occupancy_threshold == 0.6 and back.shape == rmap.shape
    for iso in rmap.isotopes:
        a, b = rmap[iso], back[iso]
        np.testing.assert_array_equal(a.prob, b.prob)
        assert a.state() == b.state()
    assert back.dwell_count == 3
    assert list(tmp_path.joinpath("sub").iterdir()) == [path]  # no temporary file left


def test_a_reloaded_map_continues_exactly_like_the_original(tmp_path):
    rmap = _mapped(2)
    save_snapshot(rmap, tmp_path / "m.npz")
    back, _ = load_snapshot(tmp_path / "m.npz")
    for m in (rmap, back):
        rep = m.update(_dwell(5, "Cs-137", 80))
        assert rep.applied and not rep.first
        assert not m.update(_dwell(1, "Cs-137", 110)).applied  # already applied before the save
    np.testing.assert_array_equal(rmap["Cs-137"].prob, back["Cs-137"].prob)


def test_failed_write_leaves_the_previous_snapshot(tmp_path, monkeypatch):
    target = tmp_path / "m.npz"
    save_snapshot(_mapped(1), target)
    before = target.read_bytes()

    def broken_savez(fh, **arrays):
        fh.write(b"PK\x03\x04 half a zip")
        raise OSError("disk full")

    monkeypatch.setattr(persistence.np, "savez", broken_savez)
    with pytest.raises(OSError, match="disk full"):
        save_snapshot(_mapped(2), target)
    assert target.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["m.npz"]


def test_corrupt_snapshot_names_the_file(tmp_path):
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"definitely not a zip")
    with pytest.raises(SnapshotError, match=r"bad\.npz"):
        load_snapshot(bad)
    other = tmp_path / "other.npz"
    np.savez(other, meta=np.array('{"format": "something else", "version": 1}'))
    with pytest.raises(SnapshotError, match=r"other\.npz.*format"):
        load_snapshot(other)
    with pytest.raises(FileNotFoundError):
        load_snapshot(tmp_path / "missing.npz")
