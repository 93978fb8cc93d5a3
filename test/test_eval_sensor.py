"""The campaigns' in-process sensor: dwell policy, counts, cropped extraction, peak rule."""

from __future__ import annotations

import numpy as np
import pytest

from gamma_loc.eval.sensor import (
    ActiveSensor,
    DwellPolicy,
    MappingSensor,
    cropped_sources,
    window_counts,
)
from gamma_loc.geometry import make_pose, rpy_to_matrix
from gamma_loc.imaging.pipeline import image_dwell
from gamma_loc.mapping.occupancy.sources import extract_sources
from gamma_loc.sim.world import PointSource, World

SOURCE = np.array([7.5, 7.5, 7.5])
BOUNDS = np.array([[0.0, 0.0, 0.0], [15.0, 15.0, 15.0]])


def _world() -> World:
    return World([PointSource("Cs-137", 500 * 3.7e4, SOURCE)], background_cps=5.0)


def test_window_counts_equal_the_imagers_counts():
    sensor = MappingSensor(_world(), BOUNDS, ["Cs-137"], np.random.default_rng(1))
    hits = sensor.record(make_pose(SOURCE + np.array([3.0, 0.5, -1.0])), 20.0, 0.0)
    res = image_dwell(hits, "Cs-137", sensor.grid, sensor.imaging)
    assert res.counts > 50
    assert window_counts(hits, sensor.windows["Cs-137"], sensor.imaging) == res.counts


def test_dwell_stops_once_enough_cones_and_feeds_the_map():
    policy = DwellPolicy(min_cones=60, chunk_s=5.0, min_dwell_s=5.0, max_dwell_s=200.0)
    mapping = MappingSensor(_world(), BOUNDS, ["Cs-137"], np.random.default_rng(2))
    sensor = ActiveSensor(mapping, "Cs-137", policy)
    near_pose = make_pose(SOURCE + np.array([0.0, -2.0, 0.0]), rpy_to_matrix(0.0, 0.0, 0.7))
    far_pose = make_pose(SOURCE + np.array([0.0, -6.0, 0.0]))
    near, est = sensor.dwell(near_pose, 0.0)
    far, _ = sensor.dwell(far_pose, near.end)
    for obs in (near, far):
        assert obs.imaged_events >= 60
        assert obs.duration % 5.0 == pytest.approx(0.0, abs=1e-9)
    # photons fall off as 1/r^2: the far dwell must take several chunks more
    assert far.duration >= 3 * near.duration
    # the peak points at the source (map frame) within a few degrees
    u = (SOURCE - near.position) / np.linalg.norm(SOURCE - near.position)
    assert np.degrees(np.arccos(np.clip(near.peak_direction @ u, -1, 1))) < 6.0
    assert mapping.map["Cs-137"].dwells == 2
    assert est and est[0].isotope == "Cs-137"  # the source table, most confident first


def test_max_dwell_caps_a_dwell_without_photons():
    policy = DwellPolicy(min_cones=10_000, chunk_s=10.0, max_dwell_s=30.0)
    mapping = MappingSensor(_world(), BOUNDS, ["Cs-137"], np.random.default_rng(3))
    obs, _ = ActiveSensor(mapping, "Cs-137", policy).dwell(make_pose([1.0, 1.0, 1.0]), 100.0)
    assert obs.start == 100.0 and obs.duration == pytest.approx(30.0)
    assert obs.imaged_events < 10_000


def test_cropped_extraction_equals_the_full_one():
    mapping = MappingSensor(_world(), BOUNDS, ["Cs-137"], np.random.default_rng(4))
    sensor = ActiveSensor(mapping, "Cs-137", DwellPolicy(min_cones=40))
    t = 0.0
    for offset in ([-4.0, -3.0, 1.0], [3.0, -3.5, -1.0], [0.5, 4.0, 2.0]):
        obs, _ = sensor.dwell(make_pose(SOURCE + offset), t)
        t = obs.end
        grid = mapping.map["Cs-137"]
        full = extract_sources(grid)
        crop = cropped_sources(grid)
        assert len(full) == len(crop) >= 1
        for a, b in zip(full, crop, strict=True):
            assert np.allclose(a.position, b.position, atol=1e-9)
            assert np.allclose(a.covariance, b.covariance, atol=1e-12)
            assert a.n_voxels == b.n_voxels and a.confidence == b.confidence
    found = sensor.mapping.sources("Cs-137")
    assert [s.confidence for s in found] == sorted((s.confidence for s in found), reverse=True)


def test_dwell_policy_rejects_nonsense():
    with pytest.raises(ValueError):
        DwellPolicy(chunk_s=0.0)
    with pytest.raises(ValueError):
        DwellPolicy(min_dwell_s=500.0, max_dwell_s=100.0)


def test_lazy_cone_building_equals_chunk_by_chunk():
    """The dwell builds cones only when the candidate bound allows a stop; a reference loop that
    builds them after every chunk must end the dwell at the same chunk with the same image."""
    from gamma_loc.imaging.cones import ConeSet, Selection, build_cones

    policy = DwellPolicy(min_cones=80, chunk_s=5.0, min_dwell_s=10.0, max_dwell_s=300.0)
    pose = make_pose(SOURCE + np.array([2.0, -3.0, 1.0]))
    mapping = MappingSensor(_world(), BOUNDS, ["Cs-137"], np.random.default_rng(9))
    obs, _ = ActiveSensor(mapping, "Cs-137", policy).dwell(pose, 0.0)

    ref = MappingSensor(_world(), BOUNDS, ["Cs-137"], np.random.default_rng(9))
    parts, sel, n, t = [], Selection(), 0, 0.0
    while True:
        hits = ref.record(pose, policy.chunk_s, t)
        t += policy.chunk_s
        cones, sel = build_cones(hits, ref.windows["Cs-137"], ref.imaging, sel)
        parts.append(cones)
        n += len(cones)
        if t >= policy.max_dwell_s or (t >= policy.min_dwell_s and n >= policy.min_cones):
            break
    res = ref.image("Cs-137", ConeSet.concatenate(parts), sel)
    assert obs.end == pytest.approx(t) and obs.imaged_events == res.cones
    assert obs.counts == res.counts and t > policy.min_dwell_s
    d = mapping.map["Cs-137"]
    assert d.dwells == 1 and d.total_counts == res.counts


def test_table1_extraction_rules_on_a_painted_map():
    from gamma_loc.eval.sensor import ExtractionSettings

    mapping = MappingSensor(World([]), BOUNDS, ["Cs-137"], np.random.default_rng(0))
    grid = mapping.map.grid("Cs-137")
    for centre, value in (
        ((3.0, 3.0, 3.0), 0.40),
        ((3.5, 3.0, 3.0), 0.30),
        ((9.0, 9.0, 9.0), 0.25),
    ):
        i, j, k = grid.index_of(np.array([centre]))[0]
        grid.prob[i - 1 : i + 2, j - 1 : j + 2, k - 1 : k + 2] = value
    # the node's absolute rule (0.5) sees nothing in this faint map
    assert mapping.sources("Cs-137", ExtractionSettings()) == []
    half = mapping.sources("Cs-137", ExtractionSettings(threshold_of_max=0.5))
    assert [round(s.confidence, 2) for s in half] == [0.40, 0.30, 0.25]
    assert np.allclose(half[2].position, [9.05, 9.05, 9.05])  # voxel centre of (9, 9, 9)
    low = mapping.sources("Cs-137", ExtractionSettings(threshold_of_max=0.7))
    assert [round(s.confidence, 2) for s in low] == [0.40, 0.30]
    assert ExtractionSettings(threshold_of_max=0.5).kwargs(grid)["threshold"] == pytest.approx(0.2)
    with pytest.raises(ValueError):
        ExtractionSettings(threshold_of_max=1.5)
