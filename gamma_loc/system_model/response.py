"""Absolute response of the camera for imaged events: effective area per decay, per window.

Expected imaged events per second from a point source of A becquerel at distance r, seen along
the unit vector w (camera frame, from the camera to the source):

    rate = A * (f0 + f1 |w_z| + f2 w_z^2 + f3 |w_x w_y|) * exp(-mu_air r) / (4 pi r^2)

On the Monte Carlo camera the imaged-event rate is nearly isotropic (within ~10 %: a Compton
event needs two interactions and full absorption, which favours long chords, not large faces):
the projected-area model (4|w_z| + 3|w_x| + 3|w_y| cm^2) is off by up to 35 % along the
diagonals, this low-order form fits 13 directions within 3 %. The coefficients (m^2 per decay,
all lines of the isotope in the window) are calibrated on the Monte Carlo camera: a source at
1 m in 13 directions of the crystal's symmetry domain (the 2 x 2 x 1.5 cm box is symmetric under
x -> -x, y -> -y, z -> -z and x <-> y), no air, no background; least squares on the cone rates.
A second step makes the list-mode fit self-consistent: fitted at the true position with a free
background, the calibration data must return the true activity; the median ratio (the share of
a source's cones the ring kernel claims, rather than the flat background term) scales f. Fixed
seeds make a calibration reproducible; results are cached per process and on disk.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from gamma_loc.imaging.cones import build_cones
from gamma_loc.imaging.config import ImagingConfig
from gamma_loc.imaging.pipeline import resolve_window
from gamma_loc.physics.isotopes import UCI_TO_BQ
from gamma_loc.physics.materials import get_material
from gamma_loc.system_model.settings import ModelSettings


def _symmetry_domain_directions() -> np.ndarray:
    """13 unit vectors over the crystal's symmetry domain (w_z >= 0, 0 <= azimuth <= 45 deg)."""
    dirs = []
    for cz in np.linspace(0.0, 1.0, 5):
        for az in np.linspace(0.0, np.pi / 4, 3 if cz < 1 else 1):
            st = np.sqrt(1 - cz * cz)
            dirs.append([st * np.cos(az), st * np.sin(az), cz])
    return np.asarray(dirs)


CALIBRATION_DIRECTIONS = _symmetry_domain_directions()


def _pose_facing(w_cam: np.ndarray) -> np.ndarray:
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


def area_design(w_cam: np.ndarray) -> np.ndarray:
    """(..., 4) regressors (1, |w_z|, w_z^2, |w_x w_y|) of the effective-area model."""
    w = np.asarray(w_cam, dtype=np.float64)
    az = np.abs(w[..., 2])
    return np.stack([np.ones_like(az), az, az * az, np.abs(w[..., 0] * w[..., 1])], axis=-1)


@dataclass(frozen=True)
class ResponseModel:
    label: str  # window label (isotope name)
    area_m2: tuple[float, float, float, float]  # f0..f3 (see the module doc), m^2 per decay
    mu_air_per_m: float  # air attenuation at the window's mean line
    line_kev: float
    kernel_capture: float = 1.0  # share of the source's cones the kernel claims (step 2)

    @property
    def f(self) -> np.ndarray:
        return np.asarray(self.area_m2, dtype=np.float64)

    def effective_area(self, w_cam: np.ndarray) -> np.ndarray:
        """m^2 for camera-frame unit vectors (..., 3)."""
        return np.maximum(area_design(w_cam) @ self.f, 1e-12)

    def rate_per_bq(self, r_m: np.ndarray, w_cam: np.ndarray) -> np.ndarray:
        r = np.asarray(r_m, dtype=np.float64)
        return self.effective_area(w_cam) * np.exp(-self.mu_air_per_m * r) / (4 * np.pi * r * r)

    def as_dict(self) -> dict:
        return {
            "label": self.label,
            "area_m2": list(self.area_m2),
            "mu_air_per_m": self.mu_air_per_m,
            "line_kev": self.line_kev,
            "kernel_capture": self.kernel_capture,
        }


CALIBRATION_VERSION = 2  # bump when the calibration procedure changes (invalidates disk caches)


def _config_key(config: ImagingConfig) -> tuple:
    return tuple(
        sorted((k, tuple(v) if isinstance(v, list) else v) for k, v in config.as_dict().items())
    )


def cache_dir() -> Path:
    """Where calibrations are kept between processes (``GAMMA_LOC_CACHE_DIR`` overrides)."""
    return Path(os.environ.get("GAMMA_LOC_CACHE_DIR", "~/.cache/gamma_loc")).expanduser()


def calibrate_response(
    isotope: str,
    config: ImagingConfig | None = None,
    settings: ModelSettings | None = None,
    self_consistent: bool = True,
    use_disk_cache: bool = True,
) -> ResponseModel:
    """The :class:`ResponseModel` of an isotope's window (cached in the process and on disk;
    a few seconds the first time)."""
    config = (config or ImagingConfig()).validate()
    settings = settings or ModelSettings()
    return _calibrate(
        isotope, _config_key(config), settings, bool(self_consistent), bool(use_disk_cache)
    )


@lru_cache(maxsize=64)
def _calibrate(
    isotope: str, key: tuple, settings: ModelSettings, self_consistent: bool, use_disk_cache: bool
) -> ResponseModel:
    digest = hashlib.sha256(
        repr((CALIBRATION_VERSION, isotope, key, settings, self_consistent)).encode()
    ).hexdigest()[:20]
    path = cache_dir() / "response" / f"{digest}.json"
    if use_disk_cache:
        with contextlib.suppress(OSError, ValueError, KeyError, TypeError):
            d = json.loads(path.read_text())
            return ResponseModel(
                d["label"],
                tuple(float(v) for v in d["area_m2"]),
                float(d["mu_air_per_m"]),
                float(d["line_kev"]),
                float(d["kernel_capture"]),
            )
    model = _run_calibration(
        isotope, ImagingConfig.from_dict(dict(key)), settings, self_consistent
    )
    if use_disk_cache:
        with contextlib.suppress(OSError):
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_suffix(f".{os.getpid()}.tmp")
            tmp.write_text(json.dumps(model.as_dict()))
            os.replace(tmp, path)
    return model


def _run_calibration(
    isotope: str, config: ImagingConfig, settings: ModelSettings, self_consistent: bool
) -> ResponseModel:
    from gamma_loc.sim.camera import CameraSimulator
    from gamma_loc.sim.world import PointSource, World

    window = resolve_window(isotope, config)
    activity_bq = 1000.0 * UCI_TO_BQ
    duration = 20.0
    rates = []
    parts = []
    for k, w in enumerate(CALIBRATION_DIRECTIONS):
        world = World(sources=[PointSource(isotope, activity_bq, w)], air=None)
        cam = CameraSimulator(world, np.random.default_rng([20250611, k]))
        hits, _ = cam.simulate(np.eye(4), duration, t0=k * duration)
        cones, _ = build_cones(hits, window, config)
        rates.append(len(cones) / duration)
        parts.append(cones)
    rates = np.asarray(rates)
    design = area_design(CALIBRATION_DIRECTIONS) * activity_bq / (4 * np.pi)
    coef, *_ = np.linalg.lstsq(design, rates, rcond=None)
    mu = float(get_material("air").linear_attenuation(np.array([window.mean_line_kev]))[0])
    model = ResponseModel(
        window.label, tuple(float(c) for c in coef), mu, float(window.mean_line_kev)
    )
    if not self_consistent:
        return model
    from gamma_loc.estimation.likelihood import known_position_activity
    from gamma_loc.geometry.trajectory import Trajectory
    from gamma_loc.imaging.world_cones import WorldCones, cones_with_pose

    # step 2: the fit at the true position must give back the true activity. The directions
    # are pooled by turning each one's camera so that the source sits at (1, 0, 0) in the map.
    poses = [_pose_facing(w_dir) for w_dir in CALIBRATION_DIRECTIONS]
    wc = WorldCones.concatenate([cones_with_pose(c, p) for c, p in zip(parts, poses, strict=True)])
    traj = Trajectory.from_poses(poses, [duration] * len(poses))
    est = known_position_activity(wc, traj, model, np.array([1.0, 0.0, 0.0]), settings)
    capture = float(np.clip(est / activity_bq, 0.3, 1.5))
    f = tuple(float(v * capture) for v in model.area_m2)
    return ResponseModel(model.label, f, mu, model.line_kev, capture)


def load_response(
    isotope: str, config: ImagingConfig | None = None, settings: ModelSettings | None = None
) -> ResponseModel:
    """The response model the pipeline (nodes, online mappers, planners) uses for a window."""
    return calibrate_response(isotope, config, settings)
