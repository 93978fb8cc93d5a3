"""Algorithm 1 and eq. 2 checked against the paper's equations, written out here independently.

The oracle below works voxel by voxel in float64 with plain Python: voxel centres from the bounds,
the direction from the camera rotated into the camera frame, the image value from the shared
SkyGrid contract (bilinear), eq. 2 with the image maximum, then lines 2-12 of Algorithm 1 with
T_t the cumulative dwell time, in both readings of its weights: "listing" (the printed index
bounds: sums over k = 1..t-1 and T_t - T_1), "moving_average" (sums over k = 1..t, T_t - T_0)
and "counts" (the absence term weighted by counts like the presence term).
Nothing here calls the mapping code's internals.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from gamma_loc.geometry import make_pose, rpy_to_matrix
from gamma_loc.imaging.dwell import DwellImage
from gamma_loc.imaging.sky_grid import SkyGrid
from gamma_loc.mapping.occupancy.grid import VoxelGrid
from gamma_loc.mapping.occupancy.radiation_map import RadiationMap

BOUNDS = np.array([[0.0, 0.0, 0.0], [0.6, 0.4, 0.3]])  # 6 x 4 x 3 voxels of 10 cm
THRESHOLD = 0.5
SKY = SkyGrid(18, 36)  # 10 deg pixels: many voxels share a pixel, interpolation matters


def _voxel_centres() -> list[tuple[int, int, int, np.ndarray]]:
    out = []
    for i in range(6):
        for j in range(4):
            for k in range(3):
                out.append((i, j, k, np.array([0.05 + 0.1 * i, 0.05 + 0.1 * j, 0.05 + 0.1 * k])))
    return out


def _paper_p(image: np.ndarray, pose: np.ndarray, counts: int) -> dict[tuple, float]:
    """Eq. 2 per voxel: lambda along the voxel's direction / max lambda; 0 with no counts."""
    result = {}
    for i, j, k, c in _voxel_centres():
        if counts == 0:
            result[(i, j, k)] = 0.0
            continue
        d_cam = pose[:3, :3].T @ (c - pose[:3, 3])
        lam = float(SKY.sample(image, d_cam[None, :])[0])
        result[(i, j, k)] = lam / float(image.max())
    return result


def _image(seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.uniform(0.0, 10.0, SKY.shape).astype(np.float32)


def _poses() -> list[np.ndarray]:
    return [
        make_pose([-1.0, 0.2, 0.4], rpy_to_matrix(0.2, -0.3, 0.5)),
        make_pose([0.3, -1.2, 0.1], rpy_to_matrix(-0.4, 0.1, 2.0)),
        make_pose([1.5, 1.4, 0.9], rpy_to_matrix(0.0, 0.6, -2.5)),
        make_pose([0.9, 0.5, -0.8], rpy_to_matrix(1.0, 0.0, 0.0)),
    ]


def _pick_images(poses, counts) -> list[np.ndarray]:
    """Images whose voxel p stay 1e-3 away from the threshold (so float32 cannot flip a class)."""
    images = []
    seed = 0
    for pose, c in zip(poses, counts, strict=True):
        while True:
            img = _image(seed)
            seed += 1
            p = np.array(list(_paper_p(img, pose, c).values()))
            if np.all(np.abs(p - THRESHOLD) > 1e-3) and (c == 0 or (p >= THRESHOLD).any()):
                break
        images.append(img)
    return images


def _paper_map(dwells: list[tuple[np.ndarray, np.ndarray, int, float]], reading: str) -> list:
    """Maps m^(1..n) by Algorithm 1 (the first dwell initialises)."""
    maps = []
    m: dict[tuple, float] = {}
    counts_hist: list[int] = []
    T: list[float] = [0.0]  # T_0 = 0, then cumulative dwell time at the end of each dwell
    for image, pose, counts, duration in dwells:
        T.append(T[-1] + duration)
        p = _paper_p(image, pose, counts)
        if not counts_hist:
            m = dict(p)
        else:
            if reading == "listing":
                total_counts = sum(counts_hist)  # line 3: sum over k = 1 .. t-1
                alpha_t = (T[-1] - T[-2]) / (T[-1] - T[1])  # line 5
            else:
                total_counts = sum(counts_hist) + counts
                alpha_t = (T[-1] - T[-2]) / (T[-1] - T[0])
            alpha_c = min(1.0, counts / total_counts) if total_counts else 1.0  # line 4
            if reading == "counts":  # absence weighted by counts, as presence
                alpha_t = counts / total_counts if counts else 0.0
            for key, pj in p.items():  # lines 6-12
                a = alpha_c if pj >= THRESHOLD else alpha_t
                m[key] = m[key] + a * (pj - m[key])
        counts_hist.append(counts)
        maps.append(dict(m))
    return maps


def _as_array(m: dict) -> np.ndarray:
    out = np.zeros((6, 4, 3))
    for key, v in m.items():
        out[key] = v
    return out


# Hand-computed weights. counts 400, 300, 0, 140; durations 60, 45, 30, 60 s -> T = 60, 105,
# 135, 195. listing: t=2: 300/400, 45/45; t=3: -, 30/75; t=4: 140/700, 60/135.
# moving average: t=2: 300/700, 45/105; t=3: -, 30/135; t=4: 140/840, 60/195.
WEIGHTS = {
    "listing": [(0.75, 1.0), (0.0, 0.4), (0.2, 60 / 135)],
    "moving_average": [(300 / 700, 45 / 105), (0.0, 30 / 135), (140 / 840, 60 / 195)],
    "counts": [(300 / 700, 300 / 700), (0.0, 0.0), (140 / 840, 140 / 840)],
}
READINGS = ["listing", "moving_average", "counts"]


@pytest.mark.parametrize("reading", READINGS)
def test_three_dwells_first_normal_and_no_counts_follow_the_paper(reading):
    poses = _poses()[:3]
    counts = [400, 300, 0]
    durations = [60.0, 45.0, 30.0]
    images = _pick_images(poses, counts)
    expected = _paper_map(list(zip(images, poses, counts, durations, strict=True)), reading)

    grid = VoxelGrid(
        BOUNDS, 0.10, occupancy_threshold=THRESHOLD, alpha_mode=reading, isotope="Cs-137"
    )
    assert grid.shape == (6, 4, 3)
    reports = []
    t0 = 0.0
    for n in range(3):
        dwell = DwellImage(
            n, "Cs-137", t0, t0 + durations[n], poses[n], counts[n], counts[n], images[n]
        )
        t0 += durations[n] + 20.0  # travel between dwells is not measurement time
        reports.append(grid.update(dwell))
        np.testing.assert_allclose(grid.prob, _as_array(expected[n]), atol=2e-5, rtol=0)

    assert reports[0].first
    assert reports[1].alpha_c == pytest.approx(WEIGHTS[reading][0][0])
    assert reports[1].alpha_t == pytest.approx(WEIGHTS[reading][0][1])
    assert reports[2].alpha_t == pytest.approx(WEIGHTS[reading][1][1])
    assert reports[2].positive_voxels == 0
    # No counts: p = 0 everywhere, so the map decays by (1 - alpha_t) and nothing else.
    decay = 1.0 - WEIGHTS[reading][1][1]
    np.testing.assert_allclose(grid.prob, decay * _as_array(expected[1]), atol=2e-5)
    assert grid.dwells == 3 and grid.total_counts == 700 and grid.total_time == 135.0


@pytest.mark.parametrize("reading", READINGS)
def test_fourth_dwell_after_no_counts_uses_all_prior_counts_and_time(reading):
    poses = _poses()
    counts = [400, 300, 0, 140]
    durations = [60.0, 45.0, 30.0, 60.0]
    images = _pick_images(poses, counts)
    expected = _paper_map(list(zip(images, poses, counts, durations, strict=True)), reading)
    grid = VoxelGrid(BOUNDS, 0.10, occupancy_threshold=THRESHOLD, alpha_mode=reading)
    t0 = 100.0
    last = None
    for n in range(4):
        dwell = DwellImage(n, "x", t0, t0 + durations[n], poses[n], counts[n], 0, images[n])
        t0 += durations[n]
        last = grid.update(dwell)
    assert last.alpha_c == pytest.approx(WEIGHTS[reading][2][0])
    assert last.alpha_t == pytest.approx(WEIGHTS[reading][2][1])
    assert 0 < last.positive_voxels < grid.size
    np.testing.assert_allclose(grid.prob, _as_array(expected[3]), atol=2e-5, rtol=0)


@pytest.mark.parametrize("reading", READINGS)
def test_first_dwell_without_counts_then_counts_initialise_positive_voxels(reading):
    poses = _poses()[:2]
    images = _pick_images(poses, [0, 50])
    grid = VoxelGrid(BOUNDS, 0.10, occupancy_threshold=THRESHOLD, alpha_mode=reading)
    grid.update(DwellImage(0, "x", 0.0, 60.0, poses[0], 0, 0, images[0]))
    assert not grid.prob.any()  # p^(1) = 0: the map starts empty
    rep = grid.update(DwellImage(1, "x", 70.0, 130.0, poses[1], 50, 50, images[1]))
    # listing: 50 / 0 -> clipped to 1, and 60 / 60; moving average: 50 / 50 and 60 / 120;
    # counts: 50 / 50 twice.
    assert rep.alpha_c == 1.0
    assert rep.alpha_t == (0.5 if reading == "moving_average" else 1.0)
    p = _as_array(_paper_p(images[1], poses[1], 50))
    want = np.where(p >= THRESHOLD, p, rep.alpha_t * p)
    np.testing.assert_allclose(grid.prob, want, atol=2e-5)


def test_alpha_c_above_one_is_clipped_so_the_map_stays_a_probability():
    poses = _poses()[:2]
    images = _pick_images(poses, [10, 1000])
    grid = VoxelGrid(BOUNDS, 0.10, occupancy_threshold=THRESHOLD, alpha_mode="listing")
    grid.update(DwellImage(0, "x", 0.0, 60.0, poses[0], 10, 10, images[0]))
    rep = grid.update(DwellImage(1, "x", 70.0, 130.0, poses[1], 1000, 900, images[1]))
    assert rep.alpha_c == 1.0  # 1000 / 10 = 100 in the listing's formula
    assert grid.prob.min() >= 0.0 and grid.prob.max() <= 1.0


def test_moving_average_is_the_count_and_time_weighted_mean():
    # With the sums including the current dwell, every voxel whose class never changes is the
    # counts- (or time-) weighted mean of its p's. Use images constant over the sky.
    poses = _poses()[:3]
    grid = VoxelGrid(BOUNDS, 0.10, occupancy_threshold=THRESHOLD, alpha_mode="moving_average")
    weights = [(100, 60.0), (300, 30.0), (200, 90.0)]
    for n, (c, d) in enumerate(weights):
        img = np.full(SKY.shape, 9.0 + n, np.float32)
        grid.update(DwellImage(n, "x", 100.0 * n, 100.0 * n + d, poses[n], c, c, img))
    # p = 1 for every voxel in every dwell (constant images): all positive, the mean is 1.
    np.testing.assert_allclose(grid.prob, 1.0, atol=1e-6)
    # Now one no-count dwell of 60 s: negatives weighted by 60 / (60 + 30 + 90 + 60).
    grid.update(DwellImage(9, "x", 900.0, 960.0, poses[0], 0, 0, np.ones(SKY.shape, np.float32)))
    np.testing.assert_allclose(grid.prob, 1.0 - 60.0 / 240.0, atol=1e-6)


def test_a_dwell_applied_twice_counts_once():
    poses = _poses()[:1]
    images = _pick_images(poses, [10])
    rmap = RadiationMap(BOUNDS, 0.10, occupancy_threshold=THRESHOLD)
    d = DwellImage(3, "Cs-137", 5.0, 65.0, poses[0], 10, 10, images[0])
    assert rmap.update(d).applied
    before = rmap["Cs-137"].prob.copy()
    again = rmap.update(d)
    assert not again.applied
    np.testing.assert_array_equal(rmap["Cs-137"].prob, before)
    assert rmap["Cs-137"].dwells == 1 and rmap.dwell_count == 1
    # The same id at another time (imager restarted) is a new dwell.
    assert rmap.update(DwellImage(3, "Cs-137", 500.0, 560.0, poses[0], 10, 10, images[0])).applied


def test_one_map_per_isotope():
    poses = _poses()[:2]
    images = _pick_images(poses, [10, 10])
    rmap = RadiationMap(BOUNDS, 0.10, occupancy_threshold=THRESHOLD)
    rmap.update(DwellImage(0, "Cs-137", 0.0, 60.0, poses[0], 10, 10, images[0]))
    rmap.update(DwellImage(0, "Co-60", 0.0, 60.0, poses[0], 0, 0, images[1]))
    assert sorted(rmap.isotopes) == ["Co-60", "Cs-137"]
    assert rmap["Cs-137"].prob.any() and not rmap["Co-60"].prob.any()
    assert rmap.dwell_count == 1  # one dwell, imaged for two isotopes


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"bounds": [[0, 0, 0], [1, 1]]}, "bounds"),
        ({"bounds": [[0, 0, 0], [1, -1, 1]]}, "exceed"),
        ({"voxel": 0.0}, "voxel"),
        ({"voxel": math.nan}, "voxel"),
        ({"occupancy_threshold": 0.0}, "occupancy_threshold"),
        ({"alpha_mode": "bogus"}, "alpha_mode"),
        ({"voxel": 0.005, "bounds": [[0, 0, 0], [100, 100, 100]]}, "exceeds"),
    ],
)
def test_bad_configuration_is_refused_with_its_name(kwargs, match):
    args = {"bounds": BOUNDS, "voxel": 0.1, **kwargs}
    with pytest.raises(ValueError, match=match):
        VoxelGrid(args.pop("bounds"), **args)


def test_bad_images_are_refused():
    grid = VoxelGrid(BOUNDS, 0.10)
    pose = _poses()[0]
    bad = np.ones(SKY.shape, np.float32)
    bad[2, 2] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        grid.update(DwellImage(0, "x", 0.0, 1.0, pose, 5, 5, bad))
    with pytest.raises(ValueError, match="2-D"):
        grid.update(DwellImage(0, "x", 0.0, 1.0, pose, 5, 5, np.ones(10, np.float32)))
    assert grid.dwells == 0
