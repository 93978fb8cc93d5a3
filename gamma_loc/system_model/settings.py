"""System-model settings shared by the 3D MLEM, the point-source fit and the calibration."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class ModelSettings:
    """System-model choices shared by the 3D MLEM and the point-source fit."""

    # ring profile in units of the imager's per-cone sigma: core width, tail width, tail share
    # (fitted to the Monte Carlo camera's pulls: 1.15-1.24, 6.4-10.6, 0.18-0.30 over isotopes)
    sigma_scale: float = 1.2
    tail_scale: float = 7.0
    tail_weight: float = 0.22
    sigma_floor_deg: float = 1.0  # no cone narrower than this
    klein_nishina: bool = True
    r_min_m: float = 0.05  # distances below this are clamped (nothing sits inside the camera)

    def __post_init__(self) -> None:
        if not (0.1 <= self.sigma_scale <= 10 and 0 <= self.sigma_floor_deg <= 30):
            raise ValueError("sigma_scale must be in [0.1, 10], sigma_floor_deg in [0, 30]")
        if not (1.0 <= self.tail_scale <= 50 and 0.0 <= self.tail_weight < 1.0):
            raise ValueError("tail_scale must be in [1, 50] and tail_weight in [0, 1)")
        if not 0.001 <= self.r_min_m <= 1.0:
            raise ValueError("r_min_m must be in [0.001, 1] m")
