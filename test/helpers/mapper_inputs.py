"""Inputs for the mapper tests (no ROS): sharp synthetic dwell images for the occupancy core,
Monte Carlo stops of a camera (events + poses) for the mlem3d core."""

from __future__ import annotations

import numpy as np

from gamma_loc.geometry import make_pose, rpy_to_matrix
from gamma_loc.imaging.dwell import DwellImage
from gamma_loc.imaging.sky_grid import SkyGrid
from gamma_loc.physics.isotopes import UCI_TO_BQ

SKY = SkyGrid.from_resolution(3.0)

MLEM3D_PARAMS = {  # a small, quick mlem3d configuration (radiation_mapper parameter values)
    "mlem3d_isotopes": ["Cs-137"],
    "mlem3d_camera_mount": [0.0] * 6,
    "mlem3d_coarse_voxel": 0.5,
    "mlem3d_levels": 2,
    "mlem3d_iterations": 10,
    "mlem3d_fine_iterations": 8,
    "mlem3d_max_events": 20000,
    "fit_max_sources": 3,
    "fit_criterion": "bic",
}


def sharp_dwell(n: int, source: np.ndarray, pose: np.ndarray | None = None) -> DwellImage:
    """A sharp sky image of ``source`` seen from the n-th pose on a straight path (or
    ``pose``)."""
    if pose is None:
        pose = make_pose([0.8 + 1.5 * n, 0.8, 0.4], rpy_to_matrix(0.0, 0.0, 0.3 * n))
    d = pose[:3, :3].T @ (source - pose[:3, 3])
    d /= np.linalg.norm(d)
    img = 100.0 * np.exp((SKY.directions @ d - 1.0) / 0.004) + 0.5
    return DwellImage(
        n, "Cs-137", 80.0 * n, 80.0 * n + 60.0, pose, 900 + 50 * n, 700,
        img.reshape(SKY.shape).astype(np.float32),
    )  # fmt: skip


def camera_stops(
    source: np.ndarray, t0: float = 1000.0
) -> list[tuple[float, np.ndarray, np.ndarray]]:
    """Three 30 s stops near a 400 uCi Cs-137 source, the robot turning between them:
    [(start time, base_link pose, hits)]."""
    from gamma_loc.sim.camera import CameraSimulator
    from gamma_loc.sim.world import PointSource, World

    world = World(sources=[PointSource("Cs-137", 400 * UCI_TO_BQ, source)], background_cps=5.0)
    cam = CameraSimulator(world, 17)
    out = []
    for k, x in enumerate((0.8, 2.4, 4.2)):
        pose = make_pose([x, 1.0, 0.5], rpy_to_matrix(0.0, 0.0, 0.8 * k))
        t = t0 + 40.0 * k
        out.append((t, pose, cam.simulate(pose, 30.0, t)[0]))
    return out
