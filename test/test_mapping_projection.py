"""Projection of a sky image into the voxel grid: geometry, interpolation, and the numba kernel."""

from __future__ import annotations

import numpy as np

from gamma_loc.geometry import make_pose, rpy_to_matrix
from gamma_loc.imaging.sky_grid import SkyGrid
from gamma_loc.mapping.occupancy.algorithm1 import occupancy_image
from gamma_loc.mapping.occupancy.grid import VoxelGrid
from gamma_loc.mapping.occupancy.kernels import fast_atan2, reference_update


def _atan2_all(y: np.ndarray, x: np.ndarray) -> np.ndarray:
    from numba import njit

    @njit
    def run(y, x, out):
        for i in range(y.size):
            out[i] = fast_atan2(y[i], x[i])

    out = np.empty(y.size, np.float32)
    run(y.astype(np.float32), x.astype(np.float32), out)
    return out


def test_fast_atan2_matches_libm_everywhere():
    rng = np.random.default_rng(0)
    y = np.concatenate([rng.normal(size=200_000), [0, 0, 1, -1, 1, -1, 0, 2, -2]])
    x = np.concatenate([rng.normal(size=200_000), [1, -1, 0, 0, 1, -1, -3, 2, 2]])
    err = np.abs(_atan2_all(y, x) - np.arctan2(y.astype(np.float32), x.astype(np.float32)))
    err = np.minimum(err, 2 * np.pi - err)  # +pi and -pi are the same azimuth
    assert err.max() < 5e-6


def _rotated_pose() -> np.ndarray:
    return make_pose([1.3, 0.7, 0.45], rpy_to_matrix(0.4, -0.7, 2.2))


def test_projection_matches_skygrid_sample_on_every_voxel():
    sky = SkyGrid.from_resolution(3.0)
    rng = np.random.default_rng(1)
    image = rng.uniform(0, 1, sky.shape).astype(np.float32)
    grid = VoxelGrid(np.array([[0.0, -0.5, 0.0], [2.5, 2.0, 1.5]]), 0.1)
    pose = _rotated_pose()
    got = grid.project(image, pose)
    gx, gy, gz = np.meshgrid(*(a.astype(np.float64) for a in grid.axes), indexing="ij")
    world = np.stack([gx, gy, gz], -1).reshape(-1, 3)
    cam_dirs = (world - pose[:3, 3]) @ pose[:3, :3]  # R^T (c - t) for every row
    want = sky.sample(image, cam_dirs).reshape(grid.shape)
    np.testing.assert_allclose(got, want, atol=2e-4)


def test_a_peak_seen_by_the_camera_lands_on_its_world_ray():
    sky = SkyGrid.from_resolution(2.0)
    az, el = np.radians(35.0), np.radians(-20.0)
    d_cam = sky.direction(az, el)
    image = np.exp((sky.directions @ d_cam - 1.0) / 0.002).reshape(sky.shape).astype(np.float32)
    pose = _rotated_pose()
    grid = VoxelGrid(np.array([[-4.0, -4.0, -4.0], [4.0, 4.0, 4.0]]), 0.1)
    proj = grid.project(image, pose)
    ray = pose[:3, :3] @ d_cam  # the same direction in the map frame
    centres = grid.centres(np.argwhere(proj >= 0.9 * float(proj.max())))
    rel = centres - pose[:3, 3]
    along = rel @ ray
    off_ray = np.linalg.norm(rel - along[:, None] * ray, axis=1)
    assert len(centres) > 10
    assert np.all(along > 0)  # in front, not behind
    assert np.all(off_ray <= 0.07 * along + 0.09)  # inside a ~4 deg cone around the ray


def test_kernel_update_equals_numpy_reference():
    sky = SkyGrid.from_resolution(4.0)
    rng = np.random.default_rng(2)
    image = rng.uniform(0, 5, sky.shape).astype(np.float32)
    p_image = occupancy_image(image, counts=10)
    grid = VoxelGrid(np.array([[0.0, 0.0, 0.0], [1.6, 1.2, 0.8]]), 0.05)
    start = rng.uniform(0, 1, grid.shape).astype(np.float32)
    pose = _rotated_pose()
    from gamma_loc.mapping.occupancy.kernels import project_update

    for thr, a_pos, a_neg in [(0.5, 0.3, 0.3), (0.6, 0.8, 0.1)]:
        ours = start.copy()
        rot_t = np.ascontiguousarray(pose[:3, :3].T, dtype=np.float32)
        cam = pose[:3, 3].astype(np.float32)
        n_ours = project_update(
            ours,
            *grid.axes,
            rot_t,
            cam,
            p_image,
            np.float32(thr),
            np.float32(a_pos),
            np.float32(a_neg),
        )
        ref = start.copy()
        n_ref = reference_update(ref, grid.axes, pose, p_image, thr, a_pos, a_neg)
        p = grid.project(p_image, pose)
        near = np.abs(p - thr) < 1e-4  # float32 vs float64 may classify these differently
        np.testing.assert_allclose(ours[~near], ref[~near], atol=1e-4)
        assert abs(n_ours - n_ref) <= near.sum()
        assert 0 < n_ours < grid.size


def test_no_count_dwell_image_is_all_zero():
    img = np.ones((10, 20), np.float32)
    assert not occupancy_image(img, counts=0).any()
    assert not occupancy_image(np.zeros((10, 20), np.float32), counts=5).any()
    p = occupancy_image(img * 3, counts=5)
    assert p.max() == 1.0 and p.dtype == np.float32
