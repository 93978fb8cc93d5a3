"""Offline passive mapping (no ROS): dwells of list-mode hits -> per-isotope images -> the
occupancy core (:class:`gamma_loc.mapping.occupancy.core.OccupancyMapper`).

``gamma-loc map BAG`` reads the bag and finds the dwells (``gamma_loc.imaging.dwells``); this
module does the rest, so that evaluation campaigns can map without a bag.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np

from gamma_loc.imaging.config import ImagingConfig
from gamma_loc.imaging.dwells import Dwell
from gamma_loc.imaging.pipeline import image_dwell, to_dwell_image
from gamma_loc.imaging.selection import window_for_isotope
from gamma_loc.imaging.sky_grid import SkyGrid
from gamma_loc.listmode import event_energies
from gamma_loc.mapping.occupancy.core import OccupancyMapper


@dataclass
class LineEvidence:
    isotope: str
    in_window: int
    background: float  # expected from the sidebands
    significance: float  # (in - background) / sigma

    @property
    def net(self) -> float:
        return self.in_window - self.background


def line_evidence(
    hits: np.ndarray, isotope: str, config: ImagingConfig | None = None
) -> LineEvidence:
    """Net events in an isotope's imaging window over two sidebands of the same width each."""
    config = config or ImagingConfig()
    window = window_for_isotope(isotope, config)
    e = event_energies(hits) if hits.size else np.zeros(0)
    n_in = 0
    bkg = 0.0
    var = 0.0
    for lo, hi in window.intervals:
        w = hi - lo
        inside = int(np.count_nonzero((e >= lo) & (e <= hi)))
        side = int(np.count_nonzero((e >= lo - w) & (e < lo)))
        side += int(np.count_nonzero((e > hi) & (e <= hi + w)))
        n_in += inside
        bkg += side / 2.0
        var += inside + side / 4.0
    sig = (n_in - bkg) / np.sqrt(var) if var > 0 else 0.0
    return LineEvidence(window.label, n_in, bkg, float(sig))


def present_isotopes(
    hits: np.ndarray,
    candidates: Sequence[str] | None = None,
    config: ImagingConfig | None = None,
    min_significance: float = 5.0,
    min_net: float = 20.0,
) -> list[LineEvidence]:
    """Isotopes whose lines stand out of the spectrum, strongest evidence first."""
    from gamma_loc.physics.isotopes import ISOTOPES

    names = list(candidates) if candidates else list(ISOTOPES)
    found = [line_evidence(hits, n, config) for n in names]
    found = [f for f in found if f.significance >= min_significance and f.net >= min_net]
    return sorted(found, key=lambda f: -f.significance)


@dataclass
class DwellSummary:
    dwell_id: int
    start: float
    end: float
    position: tuple[float, float, float]
    reason: str
    counts: dict[str, int] = field(default_factory=dict)
    cones: dict[str, int] = field(default_factory=dict)

    def as_dict(self) -> dict:
        x, y, z = self.position
        return {
            "id": self.dwell_id,
            "start": self.start,
            "end": self.end,
            "duration_s": self.end - self.start,
            "x": x,
            "y": y,
            "z": z,
            "reason": self.reason,
            "counts": dict(self.counts),
            "cones": dict(self.cones),
        }


def map_dwells(
    core: OccupancyMapper,
    dwells: Iterable[Dwell],
    isotopes: Sequence[str],
    config: ImagingConfig | None = None,
    on_image: Callable[[], None] | None = None,
) -> list[DwellSummary]:
    """Image every dwell for every isotope and apply it to the occupancy core; one summary per
    dwell (raises ValueError for a dwell the map refuses)."""
    config = (config or ImagingConfig()).validate()
    grid = SkyGrid.from_resolution(config.resolution_deg)
    out = []
    for d in dwells:
        pos = tuple(float(v) for v in d.camera_pose[:3, 3])
        summary = DwellSummary(d.dwell_id, float(d.start), float(d.end), pos, d.reason)
        for iso in isotopes:
            result = image_dwell(d.hits, iso, grid, config)
            core.add_dwell(to_dwell_image(result, d.dwell_id, d.start, d.end, d.camera_pose))
            summary.counts[iso] = int(result.counts)
            summary.cones[iso] = int(result.cones)
            if on_image is not None:
                on_image()
        report = core.update()
        if report.errors:
            raise ValueError("; ".join(report.errors))
        out.append(summary)
    return out


def auto_bounds(
    positions: np.ndarray, margin: float, voxel: float
) -> tuple[np.ndarray, np.ndarray]:
    """The camera positions' box grown by ``margin`` (m), snapped outwards to the voxel."""
    p = np.asarray(positions, dtype=float).reshape(-1, 3)
    lo = np.floor((p.min(0) - margin) / voxel) * voxel
    hi = np.ceil((p.max(0) + margin) / voxel) * voxel
    return lo, hi
