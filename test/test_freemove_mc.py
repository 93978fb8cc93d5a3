"""Free-moving imaging on Monte Carlo data: events posed per event localize; ignoring the motion
does not; motion-compensated pseudo-dwells keep the sky image sharp while the robot turns."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gamma_loc.estimation.apsl import FitConfig, fit_sources
from gamma_loc.geometry import make_pose, rpy_to_matrix
from gamma_loc.geometry.poses import PoseBuffer
from gamma_loc.geometry.trajectory import Trajectory
from gamma_loc.imaging.cones import build_cones
from gamma_loc.imaging.config import ImagingConfig
from gamma_loc.imaging.moving import pseudo_dwells
from gamma_loc.imaging.pipeline import image_cones, resolve_window
from gamma_loc.imaging.sky_grid import SkyGrid
from gamma_loc.imaging.world_cones import cones_with_pose
from gamma_loc.listmode import concat
from gamma_loc.mapping.mlem3d.offline import data_from_stream
from gamma_loc.physics.isotopes import UCI_TO_BQ
from gamma_loc.sim.camera import CameraSimulator
from gamma_loc.sim.paths import MotionPlan
from gamma_loc.sim.world import PointSource, World
from gamma_loc.system_model.data import ListModeData
from gamma_loc.system_model.response import load_response

BOUNDS = np.array([[0.0, 0.0, 0.0], [5.0, 4.0, 2.5]])
SOURCE = np.array([2.4, 3.0, 1.0])


pytestmark = pytest.mark.usefixtures("private_calibration_cache")


def _record(plan: MotionPlan, world: World, seed: int):
    cam = CameraSimulator(world, seed)
    parts, t = [], plan.t0
    while t < plan.t_end - 1e-9:
        dt = min(20.0, plan.t_end - t)
        parts.append(cam.simulate(plan.camera_pose, dt, t)[0])
        t += dt
    times, base = plan.odometry(20.0)
    buf = PoseBuffer(max_gap_s=1.0)
    buf.extend(times, [b @ plan.mount for b in base])
    return concat(parts), buf


@pytest.fixture(scope="module")
def drive():
    world = World(sources=[PointSource("Cs-137", 150 * UCI_TO_BQ, SOURCE)], background_cps=5.0)
    mount = make_pose([0.0, 0.0, 0.5])
    plan = MotionPlan(
        [[0.5, 1.5, 0.0], [4.5, 1.5, 0.0]], 0.3, mount, back_and_forth=True, duration=150.0
    )
    hits, buf = _record(plan, world, 41)
    return plan, hits, buf


def test_events_posed_at_their_own_time_localize_the_source(drive):
    plan, hits, buf = drive
    data, dropped = data_from_stream(hits, buf, "Cs-137", intervals=[(plan.t0, plan.t_end)])
    assert dropped == 0 and data.n > 300
    assert data.live_s == pytest.approx(plan.duration)
    res = fit_sources(data, BOUNDS, FitConfig(), isotope="Cs-137")
    assert res.k == 1
    assert np.linalg.norm(res.sources[0].position - SOURCE) < 0.10
    assert res.sources[0].activity_uci == pytest.approx(150.0, rel=0.30)


def test_ignoring_the_motion_does_not(drive):
    """The same events as if the camera had stood at its mean pose: the fit is far worse."""
    plan, hits, buf = drive
    config = ImagingConfig()
    cones, _ = build_cones(hits, resolve_window("Cs-137", config), config)
    mean_pose = buf.pose(0.5 * (plan.t0 + plan.t_end))
    wc = cones_with_pose(cones, mean_pose)
    traj = Trajectory.from_poses([mean_pose], [plan.duration])
    data = ListModeData(wc, traj, load_response("Cs-137"))
    res = fit_sources(data, BOUNDS, FitConfig(), isotope="Cs-137")
    err = min((np.linalg.norm(s.position - SOURCE) for s in res.sources), default=np.inf)
    assert err > 0.3


def test_pseudo_dwells_compensate_the_rotation():
    """A robot turning on the spot (0.4 rad/s) for 40 s: one pseudo-dwell of the whole turn,
    axes turned to the middle pose, images the source where it is; without the compensation
    the same cones smear around the sky."""
    world = World(sources=[PointSource("Cs-137", 300 * UCI_TO_BQ, [2.0, 0.0, 0.5])])

    def pose(t: float) -> np.ndarray:
        return make_pose([0.0, 0.0, 0.0], rpy_to_matrix(0.0, 0.0, 0.4 * t))

    hits, _ = CameraSimulator(world, 5).simulate(pose, 40.0, 0.0)
    buf = PoseBuffer.from_function(pose, 0.0, 40.0, rate_hz=20.0)
    config = ImagingConfig()
    window = resolve_window("Cs-137", config)
    grid = SkyGrid.from_resolution(4.0)
    pd = pseudo_dwells(hits, buf, {"Cs-137": window}, config, 0.0, 40.0, slice_s=40.0, grid=grid)
    assert len(pd) == 1
    res = pd[0].results["Cs-137"]
    truth = pd[0].pose[:3, :3].T @ np.array([2.0, 0.0, 0.5]) / math.hypot(2.0, 0.5)
    peak = grid.directions[int(np.argmax(res.image))]
    assert np.degrees(np.arccos(np.clip(peak @ truth, -1, 1))) < 10.0
    raw, sel = build_cones(hits, window, config)
    plain = image_cones(raw, window, grid, config, sel)

    def share_near_truth(image):
        near = grid.directions @ truth > np.cos(np.radians(15.0))
        return image.reshape(-1)[near].sum() / image.sum()

    assert share_near_truth(res.image) > 0.4
    assert share_near_truth(plain.image) < 0.5 * share_near_truth(res.image)
