"""Source extraction: components, weighted moments, the spread figure, ordering."""

from __future__ import annotations

import numpy as np
import pytest

from gamma_loc.mapping.occupancy.grid import VoxelGrid
from gamma_loc.mapping.occupancy.radiation_map import RadiationMap
from gamma_loc.mapping.occupancy.sources import extract_sources, spread_of

BOUNDS = np.array([[0.0, 0.0, 0.0], [3.0, 2.0, 1.5]])


def _blob(grid: VoxelGrid, centre, sigma: float, peak: float) -> np.ndarray:
    gx, gy, gz = np.meshgrid(*(a.astype(np.float64) for a in grid.axes), indexing="ij")
    r2 = (gx - centre[0]) ** 2 + (gy - centre[1]) ** 2 + (gz - centre[2]) ** 2
    return peak * np.exp(-0.5 * r2 / sigma**2)


def test_spread_is_sqrt_of_largest_eigenvalue():
    rot = np.linalg.qr(np.random.default_rng(0).normal(size=(3, 3)))[0]
    cov = rot @ np.diag([0.01, 0.04, 0.09]) @ rot.T
    assert spread_of(cov) == pytest.approx(0.3)
    assert spread_of(np.zeros((3, 3))) == 0.0


def test_two_blobs_give_two_sources_at_their_centres_strongest_first():
    grid = VoxelGrid(BOUNDS, 0.1, isotope="Na-22")
    a, b = np.array([0.83, 0.71, 0.62]), np.array([2.21, 1.34, 0.96])
    grid.prob[...] = np.maximum(_blob(grid, a, 0.15, 0.85), _blob(grid, b, 0.12, 0.97))
    found = extract_sources(grid, threshold=0.5, relative=0.0)  # whole components
    assert len(found) == 2
    assert [s.isotope for s in found] == ["Na-22", "Na-22"]
    strong, weak = found
    # Centroid of a symmetric blob clipped by a threshold: within a few mm of the centre.
    assert np.linalg.norm(strong.position - b) < 0.02
    assert np.linalg.norm(weak.position - a) < 0.02
    assert strong.confidence > weak.confidence
    assert strong.confidence <= 0.97 and weak.confidence <= 0.85
    # The weighted covariance computed here from the voxels themselves, plus voxel^2/12.
    mask = grid.prob >= 0.5
    idx = np.argwhere(mask)
    pts = BOUNDS[0] + (idx + 0.5) * 0.1
    w = grid.prob[mask].astype(np.float64)
    near_b = np.linalg.norm(pts - b, axis=1) < 0.6
    pw, ww = pts[near_b], w[near_b]
    mu = (ww[:, None] * pw).sum(0) / ww.sum()
    cov = ((pw - mu).T * ww) @ (pw - mu) / ww.sum() + np.eye(3) * 0.01 / 12
    np.testing.assert_allclose(strong.covariance, cov, atol=1e-9)
    assert strong.n_voxels == int(near_b.sum())
    assert strong.spread_m == pytest.approx(spread_of(cov))


def test_26_neighbourhood_and_minimum_size():
    grid = VoxelGrid(BOUNDS, 0.1)
    grid.prob[5, 5, 5] = 0.9
    grid.prob[6, 6, 6] = 0.95  # touches the first only at a corner: same component
    grid.prob[20, 15, 10] = 0.99  # an isolated voxel
    found = extract_sources(grid, threshold=0.8, relative=0.0)
    assert [s.n_voxels for s in found] == [1, 2]  # the 0.99 single voxel is most confident
    single = found[0]
    assert single.spread_m == pytest.approx(0.1 / np.sqrt(12))  # a voxel's own extent
    assert extract_sources(grid, threshold=0.8, relative=0.0, min_voxels=2)[0].n_voxels == 2
    assert extract_sources(grid, threshold=0.999) == []
    assert len(extract_sources(grid, threshold=0.8, max_sources=1)) == 1


def test_a_weaker_source_of_the_same_isotope_is_not_hidden():
    grid = VoxelGrid(BOUNDS, 0.1, isotope="Cs-137")
    a, b = np.array([0.65, 0.65, 0.65]), np.array([1.05, 0.65, 0.65])
    c = np.array([2.45, 1.45, 1.05])
    # a and b overlap above the 0.5 floor (one component) but have separate cores; c is weak.
    grid.prob[...] = np.maximum.reduce(
        [_blob(grid, a, 0.2, 0.95), _blob(grid, b, 0.2, 0.9), _blob(grid, c, 0.15, 0.65)]
    )
    floor = extract_sources(grid, threshold=0.5, relative=0.0)
    assert len(floor) == 2  # a+b merged, c
    found = extract_sources(grid, threshold=0.5, relative=0.85)
    assert len(found) == 3
    for s, truth in zip(found, (a, b, c), strict=True):  # strongest first
        assert np.linalg.norm(s.position - truth) < 0.06
    # A relative threshold over the whole map would hide c (0.65 < 0.85 x 0.95).
    assert found[2].confidence < 0.85 * found[0].confidence


def test_radiation_map_sources_merge_isotopes_by_confidence():
    rmap = RadiationMap(BOUNDS, 0.1)
    cs, co = rmap.grid("Cs-137"), rmap.grid("Co-60")
    cs.prob[...] = _blob(cs, [1.0, 1.0, 0.5], 0.1, 0.9)
    co.prob[...] = _blob(co, [2.0, 0.5, 1.0], 0.1, 0.95)
    found = rmap.sources(threshold=0.6)
    assert [s.isotope for s in found] == ["Co-60", "Cs-137"]
    assert found[0].as_dict()["isotope"] == "Co-60"
    assert set(found[0].as_dict()) >= {"x", "y", "z", "isotope", "spread_m"}


def test_bad_extraction_arguments():
    grid = VoxelGrid(BOUNDS, 0.1)
    with pytest.raises(ValueError, match="threshold"):
        extract_sources(grid, threshold=0.0)
    with pytest.raises(ValueError, match="relative"):
        extract_sources(grid, threshold=0.5, relative=1.5)
    with pytest.raises(ValueError, match="min_voxels"):
        extract_sources(grid, threshold=0.5, min_voxels=0)
