"""The extended list-mode Poisson likelihood of K point sources plus a flat background.

With t_ik = t_i(x_k) (events / s / Bq density, :mod:`gamma_loc.system_model.near_field`), S_k the
trajectory-integrated sensitivity at x_k, beta_i the background density of event i and T the
live time, activities A_k (Bq) and background rate b (imaged events / s):

    ln L = sum_i ln(lambda_i) - sum_k A_k S_k - b T,    lambda_i = sum_k A_k t_ik + b beta_i

Fisher information (Campbell's theorem for a Poisson process): I = E[sum_i g_i g_i^T] with
g_i = grad(lambda_i) / lambda_i; its sample form is used for the covariance.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from gamma_loc.physics.isotopes import UCI_TO_BQ
from gamma_loc.system_model.data import ListModeData

_TINY = 1e-300


@njit(cache=True)
def gram(g: np.ndarray) -> np.ndarray:
    """g^T g, serial: a multi-threaded BLAS on a loaded 2-core machine took 0.5 s for the
    10k x 17 product that this does in milliseconds."""
    n, p = g.shape
    out = np.zeros((p, p))
    for i in range(n):
        for j in range(p):
            gj = g[i, j]
            for k in range(j, p):
                out[j, k] += gj * g[i, k]
    for j in range(p):
        for k in range(j):
            out[j, k] = out[k, j]
    return out


def log_likelihood(data: ListModeData, positions, activities_bq, background_cps: float) -> float:
    pos = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    a = np.asarray(activities_bq, dtype=np.float64).reshape(-1)
    lam = data.beta * background_cps
    if len(pos):
        lam = lam + data.values(pos) @ a
    s = data.sensitivity(pos) if len(pos) else np.zeros(0)
    return float(np.log(np.maximum(lam, _TINY)).sum() - s @ a - background_cps * data.live_s)


def fit_activities(
    data: ListModeData, positions, iterations: int = 300, tolerance: float = 1e-7
) -> tuple[np.ndarray, float, float]:
    """Activities (Bq) and background (events/s) at fixed positions by EM (MLEM with K + 1
    elements); returns (activities, background, log-likelihood)."""
    pos = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    n = data.n
    live = max(data.live_s, 1e-9)
    if n == 0:
        return np.zeros(len(pos)), 0.0, 0.0
    t = data.values(pos) if len(pos) else np.zeros((n, 0))
    s = data.sensitivity(pos) if len(pos) else np.zeros(0)
    k = len(pos)
    # start: half of the events to the sources (split by sensitivity), half to the background
    a = np.where(s > 0, 0.5 * n / max(k, 1) / np.maximum(s, _TINY), 0.0)
    b = 0.5 * n / live
    prev = -np.inf
    for _ in range(int(iterations)):
        lam = t @ a + data.beta * b
        lam = np.maximum(lam, _TINY)
        r = 1.0 / lam
        a = np.where(s > 0, a * (t.T @ r) / np.maximum(s, _TINY), 0.0)
        b = b * float(data.beta @ r) / live
        ll = float(np.log(lam).sum() - s @ a - b * live)
        if abs(ll - prev) < tolerance * max(1.0, abs(ll)):
            break
        prev = ll
    lam = np.maximum(t @ a + data.beta * b, _TINY)
    ll = float(np.log(lam).sum() - s @ a - b * live)
    return a, float(b), ll


def objective(x: np.ndarray, data: ListModeData, k: int) -> tuple[float, np.ndarray]:
    """-ln L / n and its gradient for x = [x_1..x_K (m), A_1..A_K (uCi), b (events/s)]."""
    pos = x[: 3 * k].reshape(k, 3)
    a_uci = x[3 * k : 4 * k]
    b = x[4 * k]
    a = a_uci * UCI_TO_BQ
    n = max(data.n, 1)
    lam = data.beta * b
    grad = np.zeros_like(x)
    if k:
        t, dt = data.values(pos, want_grad=True)
        s, ds = data.sensitivity(pos, want_grad=True)
        lam = lam + t @ a
    lam = np.maximum(lam, _TINY)
    r = 1.0 / lam
    ll = float(np.log(lam).sum() - b * data.live_s)
    grad[4 * k] = float(data.beta @ r) - data.live_s
    if k:
        ll -= float(s @ a)
        # d lnL / d x_k = A_k (sum_i dt_ik / lambda_i - dS_k)
        gpos = np.einsum("i,ikd->kd", r, dt) - ds
        grad[: 3 * k] = (gpos * a[:, None]).ravel()
        grad[3 * k : 4 * k] = (t.T @ r - s) * UCI_TO_BQ
    return -ll / n, -grad / n


def fisher_information(data: ListModeData, positions, activities_bq, background_cps: float):
    """Sample Fisher information over [x_k (m) .. , A_k (uCi) .., b (events/s)]."""
    pos = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    a = np.asarray(activities_bq, dtype=np.float64).reshape(-1)
    k = len(pos)
    n = data.n
    p = 4 * k + 1
    if n == 0:
        return np.zeros((p, p))
    lam = data.beta * background_cps
    g = np.zeros((n, p))
    if k:
        t, dt = data.values(pos, want_grad=True)
        lam = lam + t @ a
        g[:, : 3 * k] = (dt * a[None, :, None]).reshape(n, 3 * k)
        g[:, 3 * k : 4 * k] = t * UCI_TO_BQ
    g[:, 4 * k] = data.beta
    g /= np.maximum(lam, _TINY)[:, None]
    return gram(g)
