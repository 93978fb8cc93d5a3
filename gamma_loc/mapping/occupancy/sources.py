"""Source estimates from an occupancy map: threshold, 26-connected components, weighted moments.

The *spread* of an estimate is :func:`gamma_loc.estimation.table.spread_of` of its covariance
(the planner's stopping rule, "variance of the source estimate below 0.15 m", paper s. III-C).
The covariance of a component is the m_p-weighted second central moment of its voxel centres
plus voxel^2 / 12 on the diagonal (a voxel's own uniform extent), so that even a one-voxel
component reports the resolution it really has (0.029 m at 10 cm voxels) instead of 0.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from gamma_loc.estimation.table import SourceEstimate, spread_of
from gamma_loc.mapping.occupancy.grid import VoxelGrid

_CONNECTIVITY_26 = np.ones((3, 3, 3), dtype=bool)


def extract_sources(
    grid: VoxelGrid,
    threshold: float = 0.5,
    relative: float = 0.7,
    min_voxels: int = 1,
    max_sources: int | None = None,
) -> list[SourceEstimate]:
    """Source estimates of one isotope's map, most confident first.

    Two levels, so that a weaker source is not hidden by a stronger one of the same isotope:

    1. components (26-neighbourhood) of {m_p >= threshold}: the regions where most dwells agree;
    2. inside each, the *core* {m_p >= relative x the component's peak}; every connected piece of
       a core with at least ``min_voxels`` voxels is one source, its position the m_p-weighted
       centroid of its voxels, its covariance their weighted second moment (+ voxel^2 / 12).

    ``relative`` = 0 uses whole components. Confidence is the piece's peak m_p; ties go to the
    larger piece.
    """
    if not 0.0 < threshold <= 1.0:
        raise ValueError(f"source threshold must be in (0, 1], got {threshold}")
    if not 0.0 <= relative <= 1.0:
        raise ValueError(f"relative source threshold must be in [0, 1], got {relative}")
    if min_voxels < 1:
        raise ValueError(f"min_voxels must be >= 1, got {min_voxels}")
    mask = grid.prob >= np.float32(threshold)
    # Label only the bounding box of the voxels above threshold: the same components, without
    # labelling millions of empty voxels (3.4 M voxels, one source: ~25 ms instead of ~300 ms).
    spans = [np.flatnonzero(mask.any(axis=tuple(b for b in range(3) if b != a))) for a in range(3)]
    if any(s.size == 0 for s in spans):
        return []
    lo = np.array([int(s[0]) for s in spans])
    box = tuple(slice(int(s[0]), int(s[-1]) + 1) for s in spans)
    mask = mask[box]
    prob = grid.prob[box]
    labels, n = ndimage.label(mask, structure=_CONNECTIVITY_26)
    idx = np.argwhere(mask)  # only the (few) voxels above threshold, box coordinates
    lab = labels[tuple(idx.T)] - 1
    w = prob[tuple(idx.T)].astype(np.float64)
    component_peak = np.zeros(n)
    np.maximum.at(component_peak, lab, w)
    in_core = w >= relative * component_peak[lab] - 1e-7
    core = np.zeros_like(mask)
    core[tuple(idx[in_core].T)] = True
    core_labels, n = ndimage.label(core, structure=_CONNECTIVITY_26)
    idx = idx[in_core]
    w = w[in_core]
    lab = core_labels[tuple(idx.T)] - 1
    idx = idx + lo  # back to grid indices
    pts = grid.centres(idx)
    count = np.bincount(lab, minlength=n)
    wsum = np.bincount(lab, weights=w, minlength=n)
    peak = np.zeros(n)
    np.maximum.at(peak, lab, w)
    mean = np.stack([np.bincount(lab, weights=w * pts[:, a], minlength=n) for a in range(3)], 1)
    mean /= wsum[:, None]
    d = pts - mean[lab]
    second = np.zeros((n, 3, 3))
    for a in range(3):
        for b in range(a, 3):
            s = np.bincount(lab, weights=w * d[:, a] * d[:, b], minlength=n) / wsum
            second[:, a, b] = second[:, b, a] = s
    second += np.eye(3) * grid.voxel**2 / 12.0
    order = sorted(
        (c for c in range(n) if count[c] >= min_voxels),
        key=lambda c: (-peak[c], -count[c]),
    )
    if max_sources is not None:
        order = order[:max_sources]
    return [
        SourceEstimate(
            position=mean[c].copy(),
            covariance=second[c].copy(),
            spread_m=spread_of(second[c]),
            confidence=float(peak[c]),
            isotope=grid.isotope,
            n_voxels=int(count[c]),
        )
        for c in order
    ]
