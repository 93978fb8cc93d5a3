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
from gamma_loc.system_model.near_field import geometry_term, path_transmission, ring_term


@njit(cache=True, parallel=True, fastmath=True)
def _scan(
    apex, axis, theta, kern, energy, rot, cands, lam, sens, f, mu, r_min, use_kn, gain, act, boxes
):
    n = theta.size
    for m in prange(cands.shape[0]):
        q = np.empty(n)
        g3 = np.zeros(3)
        sq = 0.0
        for i in range(n):
            g, _, ux, uy, uz = geometry_term(
                cands[m, 0] - apex[i, 0],
                cands[m, 1] - apex[i, 1],
                cands[m, 2] - apex[i, 2],
                rot[i],
                f,
                mu,
                r_min,
                False,
                g3,
            )
            if boxes.shape[0]:
                g *= path_transmission(
                    apex[i, 0],
                    apex[i, 1],
                    apex[i, 2],
                    cands[m, 0],
                    cands[m, 1],
                    cands[m, 2],
                    boxes,
                )
            c = ux * axis[i, 0] + uy * axis[i, 1] + uz * axis[i, 2]
            kv, _ = ring_term(c, theta[i], kern[i], energy[i], use_kn)
            q[i] = g * kv / lam[i]
            sq += q[i]
        s = sens[m]
        a = 0.0
        if sq > s and s > 0:
            for _ in range(40):
                d1 = -s
                d2 = 0.0
                for i in range(n):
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
        for i in range(n):
            h += np.log1p(a * q[i])
        gain[m] = h
        act[m] = a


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
    _scan(
        data.apex,
        data.axis,
        data.theta,
        data.kern,
        data.energy,
        data.rot,
        c,
        np.ascontiguousarray(np.maximum(lam, 1e-300)),
        sens,
        data.f,
        data.mu,
        data.settings.r_min_m,
        data.settings.klein_nishina,
        gain,
        act,
        data.boxes,
    )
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
