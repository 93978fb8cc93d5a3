"""Joint 3D list-mode MLEM on Monte Carlo data: a source in the map, coarse to fine, on scale."""

from __future__ import annotations

import numpy as np
import pytest

from gamma_loc.geometry import make_pose, rpy_to_matrix
from gamma_loc.mapping.mlem3d.mlem import Mlem3dConfig, VoxelSet, reconstruct
from gamma_loc.mapping.mlem3d.offline import data_from_dwells
from gamma_loc.mapping.mlem3d.peaks import map_peaks
from gamma_loc.physics.isotopes import UCI_TO_BQ
from gamma_loc.sim.camera import CameraSimulator
from gamma_loc.sim.world import PointSource, World

BOUNDS = np.array([[0.0, 0.0, 0.0], [5.0, 4.0, 2.5]])
SOURCE = np.array([3.1, 3.2, 1.1])


pytestmark = pytest.mark.usefixtures("private_calibration_cache")


@pytest.fixture(scope="module")
def reconstruction():
    world = World(sources=[PointSource("Cs-137", 150 * UCI_TO_BQ, SOURCE)], background_cps=5.0)
    cam = CameraSimulator(world, 31)
    poses, parts = [], []
    for k, x in enumerate(np.linspace(0.8, 4.2, 5)):
        pose = make_pose([x, 1.5, 0.5], rpy_to_matrix(0.0, 0.0, 0.5 * k))
        parts.append(cam.simulate(pose, 40.0, 100.0 * k)[0])
        poses.append(pose)
    data = data_from_dwells(parts, poses, [40.0] * 5, "Cs-137")
    cfg = Mlem3dConfig()
    return data, cfg, reconstruct(data, BOUNDS, cfg, "Cs-137")


def test_the_source_is_the_strongest_peak(reconstruction):
    _, _, res = reconstruction
    peaks = map_peaks(res)
    assert peaks, "no peak"
    assert np.linalg.norm(peaks[0].position - SOURCE) < 0.15
    assert peaks[0].isotope == "Cs-137"
    # the map is on an absolute scale: the peak's cluster holds the source's activity, within
    # the share of cones the truncated core kernel leaves to the background
    assert 0.5 * 150 < peaks[0].activity_uci < 1.3 * 150


def test_the_grid_is_refined_where_the_source_is(reconstruction):
    _, cfg, res = reconstruction
    vox = res.voxels
    near = np.linalg.norm(vox.centres - SOURCE, axis=1) < 0.2
    assert vox.size[near].min() == pytest.approx(cfg.final_voxel_m)
    far = np.linalg.norm(vox.centres - SOURCE, axis=1) > 2.0
    assert np.median(vox.size[far]) == pytest.approx(cfg.coarse_voxel_m)
    assert [lv["voxels"] for lv in res.levels] == sorted(lv["voxels"] for lv in res.levels)
    # the refined set still tiles the box: volumes add up to the coarse grid's
    coarse = VoxelSet.grid(BOUNDS, cfg.coarse_voxel_m)
    assert (vox.size**3).sum() == pytest.approx((coarse.size**3).sum(), rel=1e-9)


def test_mlem_likelihood_increases_within_each_level(reconstruction):
    _, _cfg, res = reconstruction
    ll = np.asarray(res.log_likelihood)
    start = 0
    for lv in res.levels:
        seg = ll[start : start + lv["iterations"]]
        assert np.all(np.diff(seg) > -1e-6 * np.abs(seg[:-1])), lv
        start += lv["iterations"]


def test_split_children_partition_their_parent():
    vox = VoxelSet.grid(np.array([[0, 0, 0], [1.0, 1.0, 1.0]]), 0.5)
    new, parent = vox.split(np.array([3]))
    assert len(new) == 8 - 1 + 8
    kids = parent == 3
    np.testing.assert_allclose(new.centres[kids].mean(axis=0), vox.centres[3])
    assert np.all(new.size[kids] == 0.25)


def test_bad_settings_are_refused():
    with pytest.raises(ValueError):
        Mlem3dConfig(coarse_voxel_m=0.0)
    with pytest.raises(ValueError):
        Mlem3dConfig(refine_mass=0.0)
