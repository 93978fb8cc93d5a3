"""One interaction from the side-neighbouring pixels of an event (charge sharing and tracks).

An electron track that crosses a pixel boundary (the photo- or Compton electron of a single
photon interaction: ~0.3-0.5 mm from its start at 0.6-1 MeV against the 1.72 mm pitch), or a
charge cloud shared by two anode pixels, fires two side-neighbouring pixels at the same depth.
Sequenced as a Compton pair, such an event gives a "cone" around the pixel row with an
arbitrary opening angle: garbage that no source or flat-background model describes. 3D CdZnTe
processing therefore treats side-neighbour pixels as one interaction (energies summed); a true
Compton scatter into the next pixel lies at another depth in most events (the photon's mean
free path is centimetres), so only pairs within ``max_dz_m`` in depth are merged (1 mm: about
3 sigma of the depth difference of two 0.5 mm FWHM depths plus a track's extent). On the
Monte Carlo camera at 662 keV this drops a quarter of the imaged events, 86 % of them more
than 10 deg off the source, and keeps 94 % of the cones within 10 deg (docs/simulation.md).
"""

from __future__ import annotations

import numpy as np

from gamma_loc.listmode import event_slices


def side_neighbour_groups(hits: np.ndarray, pitch_m: float, max_dz_m: float) -> np.ndarray:
    """For each hit, the index of the first hit of its group: the hits of an event in
    side-neighbouring pixels (one pitch apart along a pixel row, the other lateral offset under
    half a pitch) whose depths differ by at most ``max_dz_m``, joined transitively."""
    starts, counts = event_slices(hits)
    rep = np.arange(hits.size)
    for m in np.unique(counts[counts > 1]):
        idx = starts[counts == m][:, None] + np.arange(m)[None, :]
        d = [np.abs(hits[c][idx][:, :, None] - hits[c][idx][:, None, :]) for c in "xyz"]
        dx, dy = d[0] / pitch_m, d[1] / pitch_m
        side = ((np.abs(dx - 1) < 0.5) & (dy < 0.5)) | ((np.abs(dy - 1) < 0.5) & (dx < 0.5))
        near = side & (d[2] <= max_dz_m)
        if not near.any():
            continue
        adj = near | np.eye(m, dtype=bool)[None]
        for _ in range(int(np.ceil(np.log2(m)))):  # transitive closure by squaring
            a = adj.astype(np.int32)
            adj = np.einsum("nij,njk->nik", a, a) > 0
        rep[idx] = idx[:, :1] + np.argmax(adj, axis=2)
    return rep


def merge_side_neighbours(
    hits: np.ndarray, pitch_m: float, max_dz_m: float
) -> tuple[np.ndarray, np.ndarray]:
    """Merge each :func:`side_neighbour_groups` group into one hit: energy summed, position
    energy-weighted, the rest of the row from the group's first hit. Returns (hits, index into
    ``hits`` of the largest member of each output hit). Events stay contiguous and in order;
    without merges ``hits`` itself."""
    rep = side_neighbour_groups(hits, pitch_m, max_dz_m)
    identity = np.arange(hits.size)
    if np.array_equal(rep, identity):
        return hits, identity
    groups, inverse = np.unique(rep, return_inverse=True)
    energy = hits["energy"]
    out = hits[groups].copy()
    total = np.bincount(inverse, weights=energy, minlength=groups.size)
    out["energy"] = total
    weight = np.where(total > 0, total, 1.0)
    with np.errstate(invalid="ignore", over="ignore"):  # garbage rows: already invalid events
        for c in "xyz":
            out[c] = np.bincount(inverse, weights=energy * hits[c], minlength=groups.size)
            out[c] /= weight
    by_group = np.lexsort((-energy, inverse))  # each group's largest member first
    lead = np.r_[True, inverse[by_group][1:] != inverse[by_group][:-1]]
    largest = np.empty(groups.size, dtype=np.int64)
    largest[inverse[by_group][lead]] = by_group[lead]
    return out, largest
