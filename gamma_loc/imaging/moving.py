"""Free-moving events for the paper's 2D pipeline: motion-compensated pseudo-dwells.

The occupancy map (Algorithm 1) takes one sky image per dwell. A moving camera is cut into
time slices; in each, every cone's axis is turned from the camera frame at its own event time to
the camera frame at the slice's middle (axis' = R_ref^T R_i axis), so the image is sharp despite
the robot turning; the slice then goes to the map as a dwell at the middle pose. Translation
within a slice is not compensated (a sky image has no range): keep ``slice_s * speed`` small
next to the distance to the sources (10 s at 0.3 m/s = 3 m of travel blurs a source 3 m away by
up to ~30 deg, so slices of a few seconds suit close sources; the default is a compromise).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gamma_loc.geometry.poses import PoseBuffer
from gamma_loc.imaging.cones import ConeSet, build_cones
from gamma_loc.imaging.config import ImagingConfig
from gamma_loc.imaging.pipeline import ImagingResult, image_cones, to_dwell_image
from gamma_loc.imaging.selection import EnergyWindow
from gamma_loc.imaging.sky_grid import SkyGrid


@dataclass
class PseudoDwell:
    index: int
    start: float
    end: float
    pose: np.ndarray  # 4x4 camera pose at the slice's middle
    results: dict[str, ImagingResult]

    def dwell_images(self):
        return {
            iso: to_dwell_image(r, self.index, self.start, self.end, self.pose)
            for iso, r in self.results.items()
        }


def compensate(cones: ConeSet, rotations: np.ndarray, reference: np.ndarray) -> ConeSet:
    """Cone axes turned into the reference camera frame (rotations: camera -> map per cone)."""
    world_axis = np.einsum("nij,nj->ni", rotations, cones.axis)
    out = cones.subset(np.arange(len(cones)))
    out.axis = world_axis @ np.asarray(reference, dtype=np.float64)[:3, :3]
    return out


def image_moving(
    hits: np.ndarray,
    window: EnergyWindow,
    buffer: PoseBuffer,
    reference: np.ndarray,
    grid: SkyGrid,
    config: ImagingConfig,
) -> ImagingResult:
    """The sky image, in the ``reference`` camera frame, of events recorded while the camera
    moved: every cone's axis is turned with the camera pose at its own time (``buffer``).
    Cones whose time the buffer does not cover are dropped (reason ``unposed``)."""
    cones, sel = build_cones(hits, window, config)
    if len(cones):
        _, rot, posed = buffer.at(cones.time)
        if not posed.all():
            sel.drop("unposed", int(np.count_nonzero(~posed)))
            keep = np.flatnonzero(posed)
            cones, rot = cones.subset(keep), rot[keep]
        cones = compensate(cones, rot, reference)
    return image_cones(cones, window, grid, config, sel)


def pseudo_dwells(
    hits: np.ndarray,
    buffer: PoseBuffer,
    windows: dict[str, EnergyWindow],
    config: ImagingConfig | None = None,
    t0: float | None = None,
    t1: float | None = None,
    slice_s: float = 10.0,
    grid: SkyGrid | None = None,
) -> list[PseudoDwell]:
    """Sky images of a moving camera in slices of ``slice_s`` (see the module docstring)."""
    if not slice_s > 0:
        raise ValueError(f"slice_s must be > 0, got {slice_s}")
    config = (config or ImagingConfig()).validate()
    grid = grid or SkyGrid.from_resolution(config.resolution_deg)
    times = hits["t"]
    if hits.size == 0:
        return []
    a = float(np.nanmin(times)) if t0 is None else float(t0)
    b = float(np.nanmax(times)) if t1 is None else float(t1)
    edges = np.arange(a, b + 1e-9, slice_s)
    if edges[-1] < b:
        edges = np.append(edges, b)
    out = []
    for k in range(len(edges) - 1):
        lo, hi = edges[k], edges[k + 1]
        if hi - lo < 0.25 * slice_s and out:
            continue  # a stub at the end: too short to image
        sel = (times >= lo) & (times < hi) if k < len(edges) - 2 else (times >= lo)
        part = hits[sel]
        ref = buffer.pose(0.5 * (lo + hi))
        results = {
            iso: image_moving(part, w, buffer, ref, grid, config) for iso, w in windows.items()
        }
        out.append(PseudoDwell(k, float(lo), float(hi), ref, results))
    return out
