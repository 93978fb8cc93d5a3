"""Imaging parameters in one place, with their allowed ranges (the node and CLI mirror them)."""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields, replace

SEQUENCING_CHOICES = ("likelihood", "largest_first")
SENSITIVITY_CHOICES = ("analytic", "uniform")


@dataclass(frozen=True)
class ImagingConfig:
    # sky grid
    resolution_deg: float = 2.0
    # energy windows: half-width in FWHM of a 2-interaction event at the line energy
    window_fwhm: float = 1.5
    min_line_intensity: float = 0.05  # lines emitted less often per decay are not imaged
    # per-interaction resolution FWHM(E) = sqrt(a^2 + b E + (c E)^2) keV (physics.md s.1)
    fwhm_a_kev: float = 2.5
    fwhm_b_kev: float = 0.008
    fwhm_c: float = 0.0125  # as the simulator's DetectorResponse (~1.2 % FWHM at 662 keV)
    # crystal (gamma_camera frame, centred) and event sanity limits
    crystal_half_size_m: tuple[float, float, float] = (0.010, 0.010, 0.0075)
    position_tolerance_m: float = 0.5e-3
    max_hit_energy_kev: float = 3500.0
    max_imaged_hits: int = 5  # sequencing tries m! orders; longer events are counted, not imaged
    # position uncertainty of one interaction (pixel pitch and depth resolution)
    pixel_pitch_m: float = 1.72e-3
    depth_sigma_m: float = 0.21e-3
    min_lever_arm_m: float = 1.0e-3
    # side-neighbour pixels this close in depth are one interaction (imaging/neighbours.py; 0: off)
    neighbour_merge_dz_m: float = 1.0e-3
    # cone width: floor (Doppler broadening etc.) and cut
    doppler_sigma_deg: float = 0.8
    max_sigma_deg: float = 30.0
    sequencing: str = "likelihood"
    # MLEM
    kernel_cutoff_sigma: float = 2.0  # 2.5 gave the same images with 23 % more non-zeros
    klein_nishina_weight: bool = True
    sensitivity: str = "analytic"
    iterations: int = 30
    tolerance: float = 0.0  # stop when sum|delta image| / events falls below it (0: never)
    # peaks
    peak_min_separation_deg: float = 20.0
    peak_min_relative: float = 0.2
    peak_radius_deg: float = 20.0
    max_peaks: int = 5

    def validate(self) -> ImagingConfig:
        for name, (lo, hi) in RANGES.items():
            v = getattr(self, name)
            if not (lo <= v <= hi):
                raise ValueError(f"{name}: {v!r} is outside the allowed range [{lo:g}, {hi:g}]")
        if self.sequencing not in SEQUENCING_CHOICES:
            raise ValueError(f"sequencing: {self.sequencing!r} not in {SEQUENCING_CHOICES}")
        if self.sensitivity not in SENSITIVITY_CHOICES:
            raise ValueError(f"sensitivity: {self.sensitivity!r} not in {SENSITIVITY_CHOICES}")
        if len(self.crystal_half_size_m) != 3 or min(self.crystal_half_size_m) <= 0:
            raise ValueError("crystal_half_size_m: expected 3 positive values")
        return self

    def with_(self, **changes) -> ImagingConfig:
        return replace(self, **changes).validate()

    def as_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, values: dict) -> ImagingConfig:
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ValueError(f"unknown imaging parameter(s): {', '.join(unknown)}")
        v = dict(values)
        if "crystal_half_size_m" in v:
            v["crystal_half_size_m"] = tuple(float(x) for x in v["crystal_half_size_m"])
        return cls(**v).validate()


# Allowed ranges (inclusive) of the numeric parameters; also used for the node's descriptors.
RANGES: dict[str, tuple[float, float]] = {
    "resolution_deg": (0.5, 10.0),
    "window_fwhm": (0.3, 10.0),
    "min_line_intensity": (0.0, 1.0),
    "fwhm_a_kev": (0.0, 50.0),
    "fwhm_b_kev": (0.0, 1.0),
    "fwhm_c": (0.0, 0.1),
    "position_tolerance_m": (0.0, 0.01),
    "max_hit_energy_kev": (100.0, 20000.0),
    "max_imaged_hits": (2, 7),
    "pixel_pitch_m": (1e-5, 0.01),
    "depth_sigma_m": (0.0, 0.01),
    "min_lever_arm_m": (0.0, 0.02),
    "neighbour_merge_dz_m": (0.0, 0.02),
    "doppler_sigma_deg": (0.0, 10.0),
    "max_sigma_deg": (1.0, 90.0),
    "kernel_cutoff_sigma": (1.0, 5.0),
    "iterations": (1, 1000),
    "tolerance": (0.0, 1.0),
    "peak_min_separation_deg": (1.0, 180.0),
    "peak_min_relative": (0.0, 1.0),
    "peak_radius_deg": (1.0, 90.0),
    "max_peaks": (1, 50),
}
