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
seeds make a calibration reproducible.

This module holds the model and reads calibrations; it never runs the Monte Carlo. The procedure
is :mod:`gamma_loc.calibration.response` (``gamma-loc calibrate``), which writes its results to
the disk cache (``GAMMA_LOC_CACHE_DIR``, default ``~/.cache/gamma_loc``). :func:`load_response`
reads that cache first, then the calibrations shipped with the package (every isotope of
:mod:`gamma_loc.physics.isotopes`, default imaging config and model settings:
``responses.json`` beside this module), and otherwise raises :class:`NotCalibratedError`.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
from dataclasses import dataclass, fields
from functools import lru_cache
from pathlib import Path

import numpy as np

from gamma_loc.imaging.config import ImagingConfig
from gamma_loc.physics.isotopes import get_isotope
from gamma_loc.system_model.area import effective_area
from gamma_loc.system_model.settings import ModelSettings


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
        return effective_area(w_cam, self.f)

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

    @classmethod
    def from_dict(cls, d: dict) -> ResponseModel:
        area = tuple(float(v) for v in d["area_m2"])
        if len(area) != 4:
            raise ValueError(f"area_m2: expected 4 coefficients, got {len(area)}")
        return cls(
            str(d["label"]),
            area,  # type: ignore[arg-type]
            float(d["mu_air_per_m"]),
            float(d["line_kev"]),
            float(d["kernel_capture"]),
        )


CALIBRATION_VERSION = 3  # bump when the calibration or the camera physics changes (caches)
SHIPPED_RESPONSES = Path(__file__).with_name("responses.json")


class NotCalibratedError(ValueError):
    """No calibration of this isotope window for this imaging config and these model settings
    (neither in the disk cache nor shipped with the package)."""


def isotope_label(isotope: str) -> str:
    """The canonical name of an isotope ('cs137' -> 'Cs-137'); ValueError when unknown."""
    try:
        return get_isotope(isotope).name
    except KeyError as err:
        raise ValueError(f"response models are calibrated per isotope: {err.args[0]}") from None


def _config_key(config: ImagingConfig) -> tuple:
    return tuple(
        sorted((k, tuple(v) if isinstance(v, list) else v) for k, v in config.as_dict().items())
    )


def calibration_digest(
    isotope: str, config: ImagingConfig, settings: ModelSettings, self_consistent: bool = True
) -> str:
    """The key of one calibration: procedure version, isotope, imaging config, model settings."""
    key = (CALIBRATION_VERSION, isotope, _config_key(config), settings, bool(self_consistent))
    return hashlib.sha256(repr(key).encode()).hexdigest()[:20]


def cache_dir() -> Path:
    """Where calibrations are kept between processes (``GAMMA_LOC_CACHE_DIR`` overrides)."""
    return Path(os.environ.get("GAMMA_LOC_CACHE_DIR", "~/.cache/gamma_loc")).expanduser()


def cache_path(digest: str) -> Path:
    return cache_dir() / "response" / f"{digest}.json"


@lru_cache(maxsize=1)
def shipped_responses() -> dict[str, ResponseModel]:
    """The calibrations shipped with the package, by :func:`calibration_digest`."""
    try:
        doc = json.loads(SHIPPED_RESPONSES.read_text())
    except FileNotFoundError:
        return {}
    if doc.get("version") != CALIBRATION_VERSION:
        return {}
    return {k: ResponseModel.from_dict(v) for k, v in doc["responses"].items()}


def cached_response(digest: str) -> ResponseModel | None:
    """The calibration ``digest`` from the disk cache, or None."""
    with contextlib.suppress(OSError, ValueError, KeyError, TypeError):
        return ResponseModel.from_dict(json.loads(cache_path(digest).read_text()))
    return None


def _changed(current, default) -> list[str]:
    out = []
    for f in fields(current):
        value = getattr(current, f.name)
        if value != getattr(default, f.name):
            text = ",".join(f"{v:g}" for v in value) if isinstance(value, tuple) else value
            out.append(f"{f.name}={text}")
    return out


def calibrate_command(isotope: str, config: ImagingConfig, settings: ModelSettings) -> str:
    """The ``gamma-loc calibrate`` command line that calibrates this window."""
    words = ["gamma-loc", "calibrate", "--isotope", isotope]
    for item in _changed(config, ImagingConfig()):
        words += ["--imaging", item]
    for item in _changed(settings, ModelSettings()):
        words += ["--model", item]
    return " ".join(words)


def load_response(
    isotope: str, config: ImagingConfig | None = None, settings: ModelSettings | None = None
) -> ResponseModel:
    """The response model the pipeline (nodes, online and offline mappers, planners) uses for
    an isotope's window: from the disk cache, else shipped with the package, else
    :class:`NotCalibratedError` naming the command that calibrates it. Never runs the
    Monte Carlo."""
    config = (config or ImagingConfig()).validate()
    settings = settings or ModelSettings()
    label = isotope_label(isotope)
    digest = calibration_digest(label, config, settings)
    found = cached_response(digest) or shipped_responses().get(digest)
    if found is None:
        raise NotCalibratedError(
            f"no calibrated response for {label} with this imaging config and these model "
            f"settings (not in {cache_dir() / 'response'}, not shipped with gamma_loc): run "
            f"`{calibrate_command(label, config, settings)}`"
        )
    return found
