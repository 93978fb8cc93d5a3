"""Calibrate the camera's absolute response on the Monte Carlo camera (a
:class:`~gamma_loc.system_model.response.ResponseModel` per isotope window) and keep it in the
disk cache.

Step 1: a source of 1000 uCi at 1 m in the 13 directions of the crystal's symmetry domain (no
air, no background, 20 s each): least squares of the imaged-cone rates on the area model's
regressors (:func:`gamma_loc.system_model.area.area_design`). Step 2 (``self_consistent``): the
pooled calibration data fitted at the true position with a free background
(:func:`gamma_loc.estimation.likelihood.fit_activities`) must give back the true activity; the
ratio (the share of a source's cones the ring kernel claims) scales the area. Fixed seeds make it
reproducible: the calibrations shipped with the package are what this computes for the default
imaging config and model settings (:mod:`gamma_loc.calibration.shipped`).
"""

from __future__ import annotations

import json

import numpy as np

from gamma_loc.atomic_write import atomic_write_text
from gamma_loc.estimation.likelihood import fit_activities
from gamma_loc.geometry.trajectory import Trajectory
from gamma_loc.imaging.cones import build_cones
from gamma_loc.imaging.config import ImagingConfig
from gamma_loc.imaging.pipeline import resolve_window
from gamma_loc.imaging.world_cones import WorldCones, cones_with_pose
from gamma_loc.physics.isotopes import UCI_TO_BQ
from gamma_loc.physics.materials import get_material
from gamma_loc.sim.camera import CameraSimulator
from gamma_loc.sim.world import PointSource, World
from gamma_loc.system_model.area import area_design
from gamma_loc.system_model.data import ListModeData
from gamma_loc.system_model.response import (
    NotCalibratedError,
    ResponseModel,
    cache_path,
    cached_response,
    calibration_digest,
    isotope_label,
    load_response,
)
from gamma_loc.system_model.settings import ModelSettings

ACTIVITY_BQ = 1000.0 * UCI_TO_BQ
DWELL_S = 20.0
SEED = 20250611


def _symmetry_domain_directions() -> np.ndarray:
    """13 unit vectors over the crystal's symmetry domain (w_z >= 0, 0 <= azimuth <= 45 deg)."""
    dirs = []
    for cz in np.linspace(0.0, 1.0, 5):
        for az in np.linspace(0.0, np.pi / 4, 3 if cz < 1 else 1):
            st = np.sqrt(1 - cz * cz)
            dirs.append([st * np.cos(az), st * np.sin(az), cz])
    return np.asarray(dirs)


CALIBRATION_DIRECTIONS = _symmetry_domain_directions()


def pose_facing(w_cam: np.ndarray) -> np.ndarray:
    """A camera pose (rotation only) that sees the map point (1, 0, 0) along ``w_cam``."""
    w = np.asarray(w_cam, dtype=np.float64) / np.linalg.norm(w_cam)
    ex = np.array([1.0, 0.0, 0.0])
    v = np.cross(w, ex)
    c = float(w @ ex)
    if np.linalg.norm(v) < 1e-12:
        rot = np.eye(3) if c > 0 else np.diag([-1.0, -1.0, 1.0])
    else:
        vx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
        rot = np.eye(3) + vx + vx @ vx / (1.0 + c)
    pose = np.eye(4)
    pose[:3, :3] = rot
    return pose


def known_position_activity(
    cones: WorldCones,
    trajectory: Trajectory,
    response: ResponseModel,
    position: np.ndarray,
    settings: ModelSettings | None = None,
) -> float:
    """Activity (Bq) of one source at a known position with a free background."""
    data = ListModeData(cones, trajectory, response, settings or ModelSettings())
    a, _, _ = fit_activities(data, np.asarray(position, dtype=np.float64).reshape(1, 3))
    return float(a[0])


def run_calibration(
    isotope: str,
    config: ImagingConfig | None = None,
    settings: ModelSettings | None = None,
    self_consistent: bool = True,
) -> ResponseModel:
    """The Monte Carlo calibration of an isotope's window (see the module doc); caches nothing."""
    config = (config or ImagingConfig()).validate()
    settings = settings or ModelSettings()
    window = resolve_window(isotope_label(isotope), config)
    rates = []
    parts = []
    for k, w in enumerate(CALIBRATION_DIRECTIONS):
        world = World(sources=[PointSource(window.label, ACTIVITY_BQ, w)], air=None)
        cam = CameraSimulator(world, np.random.default_rng([SEED, k]))
        hits, _ = cam.simulate(np.eye(4), DWELL_S, t0=k * DWELL_S)
        cones, _ = build_cones(hits, window, config)
        rates.append(len(cones) / DWELL_S)
        parts.append(cones)
    design = area_design(CALIBRATION_DIRECTIONS) * ACTIVITY_BQ / (4 * np.pi)
    coef, *_ = np.linalg.lstsq(design, np.asarray(rates), rcond=None)
    mu = float(get_material("air").linear_attenuation(np.array([window.mean_line_kev]))[0])
    model = ResponseModel(
        window.label, tuple(float(c) for c in coef), mu, float(window.mean_line_kev)
    )
    if not self_consistent:
        return model
    # step 2: the fit at the true position must give back the true activity. The directions
    # are pooled by turning each one's camera so that the source sits at (1, 0, 0) in the map.
    poses = [pose_facing(w_dir) for w_dir in CALIBRATION_DIRECTIONS]
    wc = WorldCones.concatenate([cones_with_pose(c, p) for c, p in zip(parts, poses, strict=True)])
    traj = Trajectory.from_poses(poses, [DWELL_S] * len(poses))
    est = known_position_activity(wc, traj, model, np.array([1.0, 0.0, 0.0]), settings)
    capture = float(np.clip(est / ACTIVITY_BQ, 0.3, 1.5))
    f = tuple(float(v * capture) for v in model.area_m2)
    return ResponseModel(model.label, f, mu, model.line_kev, capture)  # type: ignore[arg-type]


def calibrate_response(
    isotope: str,
    config: ImagingConfig | None = None,
    settings: ModelSettings | None = None,
    self_consistent: bool = True,
    force: bool = False,
) -> ResponseModel:
    """The calibrated response of an isotope's window: what :func:`load_response` finds (disk
    cache, shipped data), else (or with ``force``) :func:`run_calibration`, written to the disk
    cache (seconds)."""
    config = (config or ImagingConfig()).validate()
    settings = settings or ModelSettings()
    label = isotope_label(isotope)
    digest = calibration_digest(label, config, settings, self_consistent)
    if not force:
        if self_consistent:
            try:
                return load_response(label, config, settings)
            except NotCalibratedError:
                pass
        else:
            found = cached_response(digest)
            if found is not None:
                return found
    model = run_calibration(label, config, settings, self_consistent)
    atomic_write_text(cache_path(digest), json.dumps(model.as_dict()))
    return model
