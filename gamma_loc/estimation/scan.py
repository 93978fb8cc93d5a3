"""The additive step of APSL: how much would one more source at each candidate point gain?

For the current model intensities lambda_i and a candidate x with t_i = t_i(x), S = S(x):

    gain(x) = max over A >= 0 of  sum_i ln(1 + A t_i / lambda_i) - A S

(concave in A; Newton from A = 0 climbs monotonically to the maximum). Numba, parallel over
candidates; every candidate costs one pass over the events.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from gamma_loc.system_model.data import ListModeData
from gamma_loc.system_model.near_field import ring_term, seen_geometry


@njit(cache=True, fastmath=True)
def _best_activity(q, s):
    """The A >= 0 that maximises sum_i ln(1 + A q_i) - A s (Newton from 0), and that maximum."""
    sq = q.sum()
    a = 0.0
    if sq > s and s > 0:
        for _ in range(40):
            d1 = -s
            d2 = 0.0
            for i in range(q.size):
                z = 1.0 / (1.0 + a * q[i])
                d1 += q[i] * z
                d2 -= (q[i] * z) ** 2
            if d2 >= 0:
                break
            step = -d1 / d2
            a += step
            if abs(step) <= 1e-9 * max(a, 1e-30):
                break
        a = max(a, 0.0)
    h = -a * s
    for i in range(q.size):
        h += np.log1p(a * q[i])
    return h, a


@njit(cache=True, parallel=True, fastmath=True)
def _scan(events, model, cands, lam, sens, gain, act):
    n = events.theta.size
    axis = events.axis
    for m in prange(cands.shape[0]):
        q = np.empty(n)
        g3 = np.zeros(3)
        for i in range(n):
            g, _, ux, uy, uz = seen_geometry(
                events.apex[i], cands[m], events.rot[i], model, False, g3
            )
            c = ux * axis[i, 0] + uy * axis[i, 1] + uz * axis[i, 2]
            kv, _ = ring_term(c, events.theta[i], events.kern[i], events.energy[i], model.use_kn)
            q[i] = g * kv / lam[i]
        gain[m], act[m] = _best_activity(q, sens[m])


def scan_gain(
    data: ListModeData, candidates: np.ndarray, lam: np.ndarray, sensitivity_scale: float = 1.0
):
    """(gain (M,), activity Bq (M,)) of one added source at each candidate (M, 3).

    ``sensitivity_scale`` < 1 when ``data`` is a subset of the events (the same fraction)."""
    c = np.ascontiguousarray(np.asarray(candidates, dtype=np.float64).reshape(-1, 3))
    gain = np.zeros(len(c))
    act = np.zeros(len(c))
    if data.n == 0 or len(c) == 0:
        return gain, act
    sens = data.sensitivity(c) * float(sensitivity_scale)
    lam = np.ascontiguousarray(np.maximum(lam, 1e-300))
    _scan(data.events, data.model, c, lam, sens, gain, act)
    return gain, act


def grid_points(bounds: np.ndarray, spacing: float) -> np.ndarray:
    """Centres of a regular grid of cells of about ``spacing`` filling ``bounds`` (2, 3)."""
    b = np.asarray(bounds, dtype=np.float64)
    axes = []
    for a in range(3):
        n = max(1, int(np.ceil((b[1, a] - b[0, a]) / spacing - 1e-9)))
        step = (b[1, a] - b[0, a]) / n
        axes.append(b[0, a] + step * (np.arange(n) + 0.5))
    g = np.meshgrid(*axes, indexing="ij")
    return np.stack([x.ravel() for x in g], axis=1)
