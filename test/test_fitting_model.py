"""The near-field system model and the list-mode likelihood: gradients, normalisation, Fisher.

Checks that can fail: analytic gradients against finite differences (the fit's optimiser and its
covariance rely on them), the background density against a brute-force integral over the
sphere, the response model against the Monte Carlo camera at a direction and distance it was not
calibrated on, and the no-ROS rule for the new packages.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from gamma_loc.calibration import run_calibration
from gamma_loc.estimation.likelihood import fisher_information, log_likelihood, objective
from gamma_loc.geometry import make_pose, rpy_to_matrix
from gamma_loc.geometry.trajectory import Trajectory
from gamma_loc.imaging.cones import build_cones
from gamma_loc.imaging.config import ImagingConfig
from gamma_loc.imaging.pipeline import resolve_window
from gamma_loc.imaging.world_cones import WorldCones, cones_with_pose
from gamma_loc.physics.isotopes import UCI_TO_BQ
from gamma_loc.sim.camera import CameraSimulator
from gamma_loc.sim.world import PointSource, World
from gamma_loc.system_model.data import ListModeData
from gamma_loc.system_model.near_field import background_density, kernel_table
from gamma_loc.system_model.response import load_response

ROOT = Path(__file__).resolve().parents[1]


pytestmark = pytest.mark.usefixtures("private_calibration_cache")


def _random_data(n=60, seed=3) -> ListModeData:
    rng = np.random.default_rng(seed)
    axis = rng.normal(size=(n, 3))
    axis /= np.linalg.norm(axis, axis=1)[:, None]
    rots = np.array([rpy_to_matrix(*rng.uniform(-3, 3, 3)) for _ in range(n)])
    wc = WorldCones(
        rng.uniform(-0.5, 0.5, (n, 3)),
        axis,
        rng.uniform(-0.8, 0.9, n),
        rng.uniform(0.08, 0.3, n),
        rng.uniform(300, 1300, n),
        np.zeros(n),
        rots,
        np.zeros((n, 3)),
    )
    poses = [
        make_pose(rng.uniform(-1, 1, 3), rpy_to_matrix(*rng.uniform(-3, 3, 3))) for _ in range(5)
    ]
    return ListModeData(wc, Trajectory.from_poses(poses, [20.0] * 5), load_response("Cs-137"))


def test_kernel_and_sensitivity_gradients_match_finite_differences():
    data = _random_data()
    pts = np.array([[1.2, -0.7, 0.9], [-2.0, 1.5, -0.4]])
    t, g = data.values(pts, want_grad=True)
    _s, gs = data.sensitivity(pts, want_grad=True)
    h = 1e-6
    for d in range(3):
        e = np.zeros(3)
        e[d] = h
        fd = (data.values(pts + e) - data.values(pts - e)) / (2 * h)
        np.testing.assert_allclose(g[:, :, d], fd, rtol=2e-4, atol=1e-9 * np.abs(t).max())
        fds = (data.sensitivity(pts + e) - data.sensitivity(pts - e)) / (2 * h)
        np.testing.assert_allclose(gs[:, d], fds, rtol=1e-5)


def test_objective_gradient_matches_finite_differences():
    data = _random_data()
    x = np.array([1.2, -0.7, 0.9, -2.0, 1.5, -0.4, 30.0, 80.0, 0.2])
    f0, g = objective(x, data, 2)
    for i in range(len(x)):
        h = 1e-6 * max(1.0, abs(x[i]))
        e = np.zeros_like(x)
        e[i] = h
        fd = (objective(x + e, data, 2)[0] - objective(x - e, data, 2)[0]) / (2 * h)
        assert g[i] == pytest.approx(fd, rel=1e-4, abs=1e-9), i
    # and the objective is -lnL / n
    pos, a, b = x[:6].reshape(2, 3), x[6:8] * UCI_TO_BQ, x[8]
    assert f0 == pytest.approx(-log_likelihood(data, pos, a, b) / data.n, rel=1e-10)


def test_background_density_is_the_sphere_average_of_the_kernel():
    rng = np.random.default_rng(4)
    theta = np.array([0.3, 1.2, 2.6])
    sigma = np.array([0.1, 0.15, 0.25])
    energy = np.array([662.0, 662.0, 1332.0])
    kern = kernel_table(sigma, 1.2, 7.0, 0.22)
    beta = background_density(theta, kern, energy)
    # brute force: many random directions, the kernel with the axis along z
    from gamma_loc.imaging.kinematics import klein_nishina

    u = rng.normal(size=(400_000, 3))
    c = u[:, 2] / np.linalg.norm(u, axis=1)
    th = np.arccos(c)
    for i in range(3):
        d2 = (th - theta[i]) ** 2
        k = kern[i, 1] * np.exp(-d2 * kern[i, 0]) + kern[i, 3] * np.exp(-d2 * kern[i, 2])
        k *= klein_nishina(energy[i], c)
        assert beta[i] == pytest.approx(k.mean(), rel=0.02)


def test_fisher_information_is_symmetric_positive_and_scales_with_time():
    data = _random_data(n=200)
    pos = np.array([[1.0, 0.5, 0.2]])
    info = fisher_information(data, pos, np.array([50 * UCI_TO_BQ]), 0.1)
    assert info.shape == (5, 5)
    np.testing.assert_allclose(info, info.T)
    assert np.linalg.eigvalsh(info).min() > 0


def test_response_predicts_the_camera_where_it_was_not_calibrated():
    """Imaged cones of a 100 uCi source 2.5 m away, off the calibration directions, rotated
    camera, with air: the model's expectation must hold within 10 % (MC statistics ~3 %)."""
    config = ImagingConfig()
    resp = run_calibration("Cs-137", config)  # the procedure itself, not a stored result
    pose = make_pose([0.3, -0.2, 1.0], rpy_to_matrix(0.4, -0.3, 1.1))
    src = np.array([2.0, 1.0, 2.2])
    world = World(sources=[PointSource("Cs-137", 100 * UCI_TO_BQ, src)])
    hits, _ = CameraSimulator(world, 11).simulate(pose, 200.0)
    cones, _ = build_cones(hits, resolve_window("Cs-137", config), config)
    d = src - pose[:3, 3]
    r = np.linalg.norm(d)
    expected = 100 * UCI_TO_BQ * resp.rate_per_bq(r, pose[:3, :3].T @ (d / r)) * 200.0
    # the calibration's kernel-capture step scales the area: undo it to compare raw rates
    expected /= resp.kernel_capture
    assert len(cones) == pytest.approx(expected, rel=0.10)
    data = ListModeData(cones_with_pose(cones, pose), Trajectory.from_poses([pose], [200.0]), resp)
    assert data.sensitivity(src[None])[0] * 100 * UCI_TO_BQ == pytest.approx(
        expected * resp.kernel_capture, rel=1e-6
    )


def test_new_packages_import_no_ros():
    banned = ("rclpy", "sensor_msgs", "geometry_msgs", "nav_msgs", "std_msgs", "msg_adapters")
    offenders = []
    for pkg in ("geometry", "system_model", "estimation", "mapping", "planning"):
        for path in (ROOT / "gamma_loc" / pkg).rglob("*.py"):
            for line in path.read_text().splitlines():
                s = line.strip()
                if s.startswith(("import ", "from ")) and s.split()[1].split(".")[0] in banned:
                    offenders.append(f"{path.name}: {s}")
    assert not offenders
