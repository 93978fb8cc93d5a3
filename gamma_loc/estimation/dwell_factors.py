"""Per-dwell transmission factors: a fit that does not read a dwell's missing counts as distance.

Without a model of the scene, the plain likelihood explains a dwell whose line of sight to a
source is blocked (few counts although the source is near) by moving the source away from it:
the cones of that dwell still point at the source, but the counts pull it off. Here every
source k has a free factor f_gk in [0, 1] in every dwell g (its unknown transmission):

    lambda_i = sum_k f_{g(i)k} A_k t_ik + b beta_i,    expected = sum_k A_k sum_g f_gk S_gk + b T

so a dwell's counts can only *lower* a source's flux there, never raise it above the free
source's, and the position rests on the cones' directions (and the dwells that see the source
unblocked: A_k is the largest per-dwell activity, f = 1 there). The factors are profiled out
(:func:`profile_factors`, EM with the cap at 1) at the current sources; the fit of positions,
activities and background then runs on :class:`FactorData`, which holds them fixed (by the
envelope theorem the profile likelihood's gradient is the fixed-factor one). Dwells are the
trajectory's samples (a stationary dwell is one sample); each event belongs to the sample
nearest its apex. This needs stationary dwells: with a moving camera (many samples) the
factors would be as many as the events and it is not offered (``max_groups``).
"""

from __future__ import annotations

import numpy as np

from gamma_loc.geometry.trajectory import Trajectory
from gamma_loc.system_model.data import ListModeData

_TINY = 1e-300


def event_groups(data: ListModeData) -> np.ndarray:
    """Per event: the index of the trajectory sample (dwell) nearest its apex."""
    path = data.trajectory.positions
    if data.n == 0 or len(path) == 0:
        return np.zeros(data.n, dtype=np.int64)
    d = np.linalg.norm(data.apex[:, None, :] - path[None, :, :], axis=2)
    return np.argmin(d, axis=1).astype(np.int64)


class FactorData:
    """``data`` with fixed per-dwell factors ``factors`` (G, K) on its K sources.

    Has what the fit reads of a :class:`ListModeData` (``values``, ``sensitivity``, ``beta``,
    ``n``, ``live_s``, ``events``, ``model``, ``trajectory``, ``subset``); ``values`` and
    ``sensitivity`` must be asked for the K sources the factors belong to."""

    def __init__(self, data: ListModeData, groups: np.ndarray, factors: np.ndarray) -> None:
        self.base = data
        self.groups = np.asarray(groups, dtype=np.int64)
        self.factors = np.asarray(factors, dtype=np.float64)

    def __getattr__(self, name: str):
        return getattr(self.base, name)

    @property
    def n(self) -> int:
        return self.base.n

    @property
    def trajectory(self) -> Trajectory:
        return self.base.trajectory

    @trajectory.setter
    def trajectory(self, value: Trajectory) -> None:  # stratified_subset scales the weights
        self.base.trajectory = value

    @property
    def live_s(self) -> float:
        return self.base.live_s

    def values(self, points: np.ndarray, want_grad: bool = False):
        out = self.base.values(points, want_grad)
        f = self.factors[self.groups]  # (n, K)
        if want_grad:
            t, dt = out
            return t * f, dt * f[:, :, None]
        return out * f

    def sensitivity(self, points: np.ndarray, want_grad: bool = False):
        s_g, ds_g = per_dwell_sensitivity(self.base.trajectory, points, self.base, True)
        s = (self.factors * s_g).sum(axis=0)
        if want_grad:
            return s, np.einsum("gk,gkd->kd", self.factors, ds_g)
        return s

    def subset(self, index: np.ndarray) -> FactorData:
        return FactorData(self.base.subset(index), self.groups[index], self.factors)

    def drop(self, j: int) -> FactorData:
        """The same data without source ``j``'s factors (for a drop-one test)."""
        return FactorData(self.base, self.groups, np.delete(self.factors, j, axis=1))


def per_dwell_sensitivity(trajectory: Trajectory, points, data: ListModeData, want_grad: bool):
    """S_gk (G, K) and dS_gk/dx (G, K, 3): the sensitivity of each trajectory sample alone."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    m = len(trajectory)
    s = np.zeros((m, len(pts)))
    ds = np.zeros((m, len(pts), 3))
    for g in range(m):
        one = Trajectory(
            trajectory.positions[g : g + 1],
            trajectory.rotations[g : g + 1],
            trajectory.weights[g : g + 1],
        )
        probe = ListModeData.__new__(ListModeData)
        probe.__dict__.update(data.__dict__)
        probe.trajectory = one
        s[g], ds[g] = ListModeData.sensitivity(probe, pts, want_grad=True)
    return (s, ds) if want_grad else s


def profile_factors(
    data: ListModeData,
    groups: np.ndarray,
    pos: np.ndarray,
    a_bq: np.ndarray,
    b: float,
    iterations: int = 100,
) -> np.ndarray:
    """The factors f_gk in [0, 1] that maximise ln L at fixed sources and background (EM: the
    per-dwell activity c_gk = f_gk A_k is updated as MLEM does, then capped at A_k)."""
    pos = np.asarray(pos, dtype=np.float64).reshape(-1, 3)
    a = np.asarray(a_bq, dtype=np.float64).reshape(-1)
    m = len(data.trajectory)
    k = len(pos)
    if k == 0 or data.n == 0:
        return np.ones((m, k))
    t = data.values(pos)
    s_g = per_dwell_sensitivity(data.trajectory, pos, data, False)
    c = np.ones((m, k)) * a[None, :]
    bkg = data.beta * b
    for _ in range(int(iterations)):
        lam = np.maximum((c[groups] * t).sum(axis=1) + bkg, _TINY)
        r = t / lam[:, None]  # (n, K)
        num = np.stack([np.bincount(groups, weights=r[:, j], minlength=m) for j in range(k)], 1)
        new = np.where(s_g > 0, c * num / np.maximum(s_g, _TINY), 0.0)
        new = np.minimum(new, a[None, :])
        done = np.abs(new - c).max() <= 1e-6 * max(a.max(), 1.0)
        c = new
        if done:
            break
    return np.where(a[None, :] > 0, c / np.maximum(a[None, :], _TINY), 1.0)
