"""The source table: one :class:`SourceEstimate` per source, the output of every mapper mode.

Every consumer (planner, ``demo``, ``eval``, the tools) reads sources only through this type and
its message (``/radiation_map/estimates``, :mod:`msg_adapters.estimates`). The *spread* figure is
defined here, once (DESIGN.md s.7):

    spread_m = sqrt(largest eigenvalue of the position covariance)

For an occupancy component the covariance is the probability-weighted second moment of its voxel
centres (+ voxel^2 / 12); for a list-mode fit it is the Fisher covariance of the position.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


def spread_of(covariance: np.ndarray) -> float:
    """The spread figure of a source estimate: sqrt of the largest covariance eigenvalue, m
    (inf when the covariance is not finite)."""
    cov = np.asarray(covariance, dtype=np.float64)
    if not np.isfinite(cov).all():
        return math.inf
    eig = np.linalg.eigvalsh(0.5 * (cov + cov.T))
    return float(np.sqrt(max(float(eig[-1]), 0.0)))


def position_fields(position, isotope: str) -> dict:
    """``{"x", "y", "z", "isotope"}`` of an estimate: the common head of every source's dict."""
    x, y, z = (float(v) for v in np.asarray(position, dtype=np.float64).reshape(3))
    return {"x": x, "y": y, "z": z, "isotope": isotope}


def _isotropic(spread_m: float) -> np.ndarray:
    return np.diag(np.full(3, spread_m * spread_m if math.isfinite(spread_m) else math.inf))


@dataclass(frozen=True)
class SourceEstimate:
    position: np.ndarray  # (3,) map frame, m
    spread_m: float  # the stop-rule figure: spread_of(covariance)
    isotope: str = ""
    covariance: np.ndarray | None = None  # (3, 3) m^2; None -> spread_m^2 * I
    confidence: float = 1.0  # 0..1: occupancy peak m_p; 1 for a fitted source
    activity_uci: float = math.nan  # NaN when the mode does not estimate it
    activity_sigma_uci: float = math.nan
    n_events: int = 0  # imaged events the estimate rests on (0: not counted)
    n_voxels: int = 0  # occupancy component size (not carried by the table message)
    extra: dict = field(default_factory=dict, compare=False, repr=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "position", np.asarray(self.position, dtype=np.float64))
        cov = _isotropic(float(self.spread_m)) if self.covariance is None else self.covariance
        object.__setattr__(self, "covariance", np.asarray(cov, dtype=np.float64).reshape(3, 3))

    @classmethod
    def from_covariance(cls, position, covariance, **kw) -> SourceEstimate:
        """An estimate whose spread is that of its covariance."""
        return cls(position, spread_of(covariance), covariance=covariance, **kw)

    def as_dict(self) -> dict:
        x, y, z = (float(v) for v in self.position)
        out = {
            "x": x,
            "y": y,
            "z": z,
            "isotope": self.isotope,
            "spread_m": float(self.spread_m),
            "confidence": float(self.confidence),
        }
        if self.n_voxels:
            out["n_voxels"] = int(self.n_voxels)
        if math.isfinite(self.activity_uci):
            out["activity_uCi"] = float(self.activity_uci)
            out["activity_sigma_uCi"] = float(self.activity_sigma_uci)
        if self.n_events:
            out["n_events"] = int(self.n_events)
        return out
