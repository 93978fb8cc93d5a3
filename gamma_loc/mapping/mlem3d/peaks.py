"""Source estimates from a 3D MLEM map: activity clusters, strongest first.

Greedy: the seed is the free voxel with the most activity *around* it (within ``peak_m``: the
adaptive grid splits a source over many small voxels, so a lone coarse voxel of noise may hold
more than any one of them); the estimate is the activity-weighted centroid of the voxels within
``centroid_m`` of it, moved there a few times (mean shift: the sharp core of the blob, not its
halo); every free voxel within ``suppress_m`` belongs to the cluster (activity summed); repeat
while a cluster holds at least ``min_fraction`` of the strongest one's activity. The spread is
sqrt of the largest eigenvalue of the core's weighted covariance plus the voxel's own extent
(h^2 / 12), as :func:`gamma_loc.mapping.spread_of`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from gamma_loc.estimation.table import position_fields, spread_of
from gamma_loc.mapping.mlem3d.mlem import Mlem3dResult
from gamma_loc.physics.isotopes import UCI_TO_BQ


@dataclass(frozen=True)
class MapPeak:
    position: np.ndarray  # (3,) m
    activity_uci: float  # activity of the whole cluster
    spread_m: float
    isotope: str = ""

    def as_dict(self) -> dict:
        return {
            **position_fields(self.position, self.isotope),
            "activity_uCi": self.activity_uci,
            "spread_m": self.spread_m,
        }


def _local_mass(
    tree: cKDTree, pts: np.ndarray, lam: np.ndarray, radius: float, candidates: np.ndarray
) -> np.ndarray:
    """Activity within ``radius`` of each candidate voxel (others: 0)."""
    out = np.zeros(len(pts))
    if candidates.size:
        for j, near in zip(
            candidates, tree.query_ball_point(pts[candidates], radius), strict=True
        ):
            out[j] = lam[near].sum()
    return out


def map_peaks(
    result: Mlem3dResult,
    max_sources: int = 10,
    min_fraction: float = 0.05,
    suppress_m: float = 0.5,
    centroid_m: float | None = None,
    peak_m: float = 0.25,
) -> list[MapPeak]:
    """Clusters of ``result`` (see the module docstring)."""
    lam = np.asarray(result.activity_bq, dtype=np.float64)
    pts = result.voxels.centres
    size = result.voxels.size
    if lam.size == 0 or lam.max() <= 0:
        return []
    fine = float(size.min())
    core_r = centroid_m if centroid_m is not None else max(2.5 * fine, 0.1)
    free = lam > 0
    out: list[MapPeak] = []
    first = None
    tree = cKDTree(pts)
    while len(out) < max_sources and free.any():
        # seeds worth considering: voxels holding at least 1e-3 of the largest free activity
        live = np.where(free, lam, 0.0)
        cand = np.flatnonzero(live >= 1e-3 * live.max())
        mass = _local_mass(tree, pts, live, peak_m, cand)
        j = int(np.argmax(np.where(free, mass, -1.0)))
        x = pts[j].copy()
        core = np.zeros(len(lam), dtype=bool)
        for _ in range(4):
            d = np.linalg.norm(pts - x, axis=1)
            core = free & (d <= max(core_r, 0.75 * size[j]))
            if not core.any():
                break
            x = (lam[core][:, None] * pts[core]).sum(axis=0) / lam[core].sum()
        d = np.linalg.norm(pts - x, axis=1)
        member = free & (d <= suppress_m)
        total = float(lam[member].sum())
        if first is None:
            first = total
        elif total < min_fraction * first:
            break
        if not core.any():
            core = member
        w = lam[core]
        dd = pts[core] - x
        cov = (w[:, None, None] * dd[:, :, None] * dd[:, None, :]).sum(axis=0) / w.sum()
        cov += np.eye(3) * float((w * size[core] ** 2).sum() / w.sum()) / 12.0
        out.append(MapPeak(x, total / UCI_TO_BQ, spread_of(cov), result.isotope))
        free &= ~member
    return out
