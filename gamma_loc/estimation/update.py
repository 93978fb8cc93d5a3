"""The estimate of every mapper mode: a seeded list-mode ML fit of a growing mission, at a
bounded cost per update.

Each update (:func:`fit_update`) starts from what is already known: the previous fit's sources
and the map's components (occupancy) or peaks (mlem3d) as *seeds*, most confident first. It
never scans the whole volume (that is :func:`gamma_loc.estimation.apsl.fit_sources`, used only
when a caller has no seed). Three stages:

1. **Search, on a capped subset** of at most ``max_fit_events`` events (stratified: every
   (n / M)-th event in arrival order, so every dwell and every part of the path keeps its
   share; the trajectory's live time is scaled by the same fraction, so activities and the
   background keep their units). The model starts as the previous sources; it is refined
   jointly (Fisher scoring, :func:`scoring`) and sources are dropped, the weakest first, until
   every one is significant (activity / Fisher sigma >= ``min_significance``), no satellite
   of a much stronger neighbour (:func:`satellites`), off the camera's path, separated by
   ``min_separation_m``, *and* (``criterion``, BIC by default) worth its four parameters;
   significance and criterion are judged as all n events would give them (information x
   n / M), so that a weak source is not lost to the subset. Then every seed farther than
   ``seed_merge_m`` from the model's sources is tested by one pass over the subset (the
   additive step's gain, :mod:`gamma_loc.estimation.scan`); those that could pay for their
   parameters join, at most ``max_sources`` in all, and the model is refined and pruned again.
   Last, discovery: one additive scan of a coarse grid (``discover_spacing_m``, on at most
   ``discover_events`` events) for a source no seed showed (the occupancy map merges a weak
   source into a strong one of the same isotope); its best point joins if it could pay for
   its parameters, and the model is refined and pruned once more. This is where K is chosen.
2. **Polish, on all events**: at most ``polish_steps`` damped Fisher-scoring steps (one pass
   over the events each: score, sample Fisher information, log-likelihood), so the estimate
   has the precision of all the data, not of the subset. Limit: a source at the height of a
   dwell sits on a kink of the model's sensitivity (the crystal's projected area, |w_z|);
   there scoring may make no progress and the estimate stays the subset's (its error within
   the subset's sigma, sqrt(n / M) x the reported one).
3. **Covariance**: the inverse sample Fisher information of all events at the result.

Option ``dwell_factors`` (stationary dwells; Table I without scene knowledge): every source has
a free transmission factor in [0, 1] per dwell (:mod:`gamma_loc.estimation.dwell_factors`),
profiled out before each scoring run of stages 1 and 2 (``factor_rounds`` times), so that a dwell
blocked by unknown clutter lowers that source's flux there instead of pulling it away; each
source must then also be localised (Fisher position sigma <= ``factor_max_sigma_m``), since
free factors let a far "source" seen by a few dwells soak up residuals with an unconstrained
range. Candidate points (seed tests, discovery) are scored unblocked. Off by default: the other
users' fits are unchanged.

Cost per update: stage 1 is bounded by ``max_fit_events`` x (L-BFGS-B evaluations) x K, stage
2 and 3 by (``polish_steps`` + 2) passes over n events x K, linear in n with a small constant
(docs/beyond.md, ``gamma-loc bench``: ``fit_update_10k_events``, ``fit_update_100k_events``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from gamma_loc.estimation.apsl import (
    FitConfig,
    FitResult,
    _min_distance,
    _result,
    _significant,
    path_guard,
)
from gamma_loc.estimation.dwell_factors import FactorData, event_groups, profile_factors
from gamma_loc.estimation.likelihood import fisher_information, fit_activities, gram
from gamma_loc.estimation.scan import grid_points, scan_gain
from gamma_loc.geometry.trajectory import Trajectory
from gamma_loc.physics.isotopes import UCI_TO_BQ
from gamma_loc.system_model.data import ListModeData

_TINY = 1e-300


@dataclass(frozen=True)
class UpdateConfig:
    fit: FitConfig = field(default_factory=FitConfig)
    max_fit_events: int = 8000  # stage 1's subset (0: all events)
    search_steps: int = 12  # stage 1's Fisher-scoring passes over the subset, per model
    polish_steps: int = 2  # stage 2's Fisher-scoring passes over all events
    seed_merge_m: float = 0.3  # a seed this close to a source of the model is that source
    # discovery: one additive scan of a coarse grid over the bounds per update (a source the
    # map merged into another, or never showed); 0 (the default: a mission's updates rest on
    # the map's seeds and stay cheap) disables; Table I's final fit uses 1.0
    discover_spacing_m: float = 0.0
    discover_events: int = 3000  # ... on at most this many events
    discover_rounds: int = 2  # ... sources added this way per update, at most
    # per-dwell transmission factors (gamma_loc.estimation.dwell_factors): a blocked dwell's
    # low counts are not read as distance; stationary dwells only (at most max_dwell_groups
    # trajectory samples, else off). Off by default; Table I's fit without scene knowledge uses it
    dwell_factors: bool = False
    factor_rounds: int = 4  # profile the factors, then score, this many times per model
    # ... and a source must be localised to this (Fisher position sigma, all events): with
    # free factors a "source" seen by one or two dwells soaks up residuals far off, its range
    # unconstrained (0 disables)
    factor_max_sigma_m: float = 0.5
    max_dwell_groups: int = 200

    def __post_init__(self) -> None:
        if self.max_fit_events < 0 or min(self.polish_steps, self.search_steps) < 0:
            raise ValueError("max_fit_events, polish_steps and seed_merge_m must be >= 0")
        if self.factor_rounds < 1:
            raise ValueError("factor_rounds must be >= 1")


def stratified_subset(data: ListModeData, max_events: int) -> ListModeData:
    """At most ``max_events`` events, every (n / M)-th in arrival order, with the trajectory's
    weights scaled by M / n (so that expected counts refer to the subset)."""
    n = data.n
    if max_events <= 0 or n <= max_events:
        return data
    idx = (np.arange(max_events, dtype=np.int64) * n) // max_events
    sub = data.subset(idx)
    t = data.trajectory
    sub.trajectory = Trajectory(t.positions, t.rotations, t.weights * (max_events / n))
    return sub


def _groups_of(sub: ListModeData, data: ListModeData, groups: np.ndarray | None):
    """The dwell groups of ``sub`` (``data`` itself or a subset of it)."""
    if groups is None or sub is data:
        return groups
    return groups[sub.subset_index]


def _plain(data) -> ListModeData:
    """The data without per-dwell factors (for candidate points: a new source is unblocked)."""
    return data.base if isinstance(data, FactorData) else data


def refine(data: ListModeData, groups, pos, a_bq, b, lo, hi, steps: int, rounds: int):
    """Fisher scoring of the model; with dwell ``groups``, alternated ``rounds`` times with
    the profile of the per-dwell factors. Returns (pos, a, b, ln L, info, the data view the
    figures refer to: ``data`` or a :class:`FactorData` with the last factors)."""
    if groups is None or not len(np.asarray(pos).reshape(-1, 3)):
        return (*scoring(data, pos, a_bq, b, lo, hi, steps), data)
    view = data
    info = None
    ll = math.nan
    for _ in range(rounds):
        view = FactorData(data, groups, profile_factors(data, groups, pos, a_bq, b))
        pos, a_bq, b, ll, info = scoring(view, pos, a_bq, b, lo, hi, steps)
    return pos, a_bq, b, ll, info, view


def _localised(view, pos: np.ndarray, a, b, scale: float, max_sigma_m: float) -> np.ndarray:
    """Per source: its position sigma (inverse Fisher information of all events, i.e. the
    subset's x ``scale``) at most ``max_sigma_m``."""
    if max_sigma_m <= 0 or not len(pos):
        return np.ones(len(pos), dtype=bool)
    cov = np.linalg.pinv(fisher_information(view, pos, a, b) * scale, hermitian=True)
    out = np.zeros(len(pos), dtype=bool)
    for k in range(len(pos)):
        block = cov[3 * k : 3 * k + 3, 3 * k : 3 * k + 3]
        eig = np.linalg.eigvalsh(0.5 * (block + block.T))
        out[k] = bool(np.isfinite(eig).all() and eig[-1] <= max_sigma_m**2)
    return out


def _drop_one_ll(view, groups, pos: np.ndarray, j: int) -> float:
    """ln L without source ``j`` (activities and background refitted by EM; with factors,
    the others' factors profiled again once)."""
    rest = np.delete(pos, j, axis=0)
    if not isinstance(view, FactorData):
        return fit_activities(view, rest)[2]
    a, b, _ = fit_activities(view.drop(j), rest)
    f = profile_factors(view.base, groups, rest, a, b)
    return fit_activities(FactorData(view.base, groups, f), rest)[2]


def _pass(data: ListModeData, pos: np.ndarray, a_bq: np.ndarray, b: float):
    """ln L, its gradient and the sample Fisher information over [x_k, A_k (uCi), b]."""
    k = len(pos)
    n = data.n
    p = 4 * k + 1
    t, dt = data.values(pos, want_grad=True)
    s, ds = data.sensitivity(pos, want_grad=True)
    lam = np.maximum(t @ a_bq + data.beta * b, _TINY)
    g = np.empty((n, p))
    g[:, : 3 * k] = (dt * a_bq[None, :, None]).reshape(n, 3 * k)
    g[:, 3 * k : 4 * k] = t * UCI_TO_BQ
    g[:, 4 * k] = data.beta
    g /= lam[:, None]
    grad = g.sum(axis=0)
    grad[: 3 * k] -= (ds * a_bq[:, None]).ravel()
    grad[3 * k : 4 * k] -= s * UCI_TO_BQ
    grad[4 * k] -= data.live_s
    ll = float(np.log(lam).sum() - s @ a_bq - b * data.live_s)
    return ll, grad, gram(g)


def scoring(data: ListModeData, pos, a_bq, b, lo, hi, steps: int, max_move_m: float = 0.5):
    """Fisher scoring (Newton's method with the sample Fisher information for the Hessian):
    at most ``steps`` passes over ``data``. The step is damped: a step that lowers ln L is
    halved, and the damping is kept for the next steps (the sample information can
    underestimate the curvature of a sharp kernel, and the plain step then overshoots back and
    forth); no source moves more than ``max_move_m`` per step. It ends when the step's
    predicted gain is below 0.01 in ln L (nothing a figure could show). Returns (pos, a, b,
    ln L, Fisher information at them; None when there is no source)."""
    pos = np.asarray(pos, float).reshape(-1, 3).copy()
    a = np.asarray(a_bq, float).copy()
    k = len(pos)
    if k == 0 or data.n == 0:
        return pos, a, float(b), fit_activities(data, pos)[2] if k else math.nan, None
    ll, grad, info = _pass(data, pos, a, b)
    damping = 1.0
    passes = 1
    while passes <= steps:
        full = np.linalg.lstsq(info + 1e-12 * np.eye(len(grad)), grad, rcond=1e-12)[0]
        move = np.linalg.norm(full[: 3 * k].reshape(k, 3), axis=1).max()
        if move > max_move_m:
            full *= max_move_m / move
        step = damping * full
        if 0.5 * float(grad @ step) < 0.01:
            break
        p_new = np.clip(pos + step[: 3 * k].reshape(k, 3), lo, hi)
        a_new = np.maximum(a + step[3 * k : 4 * k] * UCI_TO_BQ, 1.0)
        b_new = max(b + step[4 * k], 0.0)
        ll_new, g_new, i_new = _pass(data, p_new, a_new, b_new)
        passes += 1
        if ll_new < ll:
            damping /= 2
            if damping < 1e-3:
                break
            continue
        pos, a, b, ll, grad, info = p_new, a_new, b_new, ll_new, g_new, i_new
    return pos, a, float(b), ll, info


def satellites(pos: np.ndarray, counts: np.ndarray, cfg: FitConfig) -> np.ndarray:
    """Per source: within ``satellite_radius_m`` of one with ``satellite_ratio`` x its expected
    counts. Next to a very strong source the model's small errors (ring profile, response)
    leave residuals that a weak extra "source" nearby soaks up; criterion and significance,
    which assume an exact model, would accept it."""
    if cfg.satellite_radius_m <= 0 or len(pos) < 2:
        return np.zeros(len(pos), dtype=bool)
    d = np.linalg.norm(pos[:, None] - pos[None, :], axis=2) + np.eye(len(pos)) * 1e9
    stronger = counts[None, :] >= cfg.satellite_ratio * counts[:, None]
    return np.any((d < cfg.satellite_radius_m) & stronger, axis=1)


def _distinct_seeds(seeds: np.ndarray, model: np.ndarray, merge_m: float) -> np.ndarray:
    out: list[np.ndarray] = []
    for s in seeds:
        taken = [*model, *out]
        if all(np.linalg.norm(s - q) >= merge_m for q in taken):
            out.append(s)
    return np.asarray(out, float).reshape(-1, 3)


def _search(
    sub: ListModeData,
    init,
    lo,
    hi,
    cfg: FitConfig,
    off_path,
    steps: int,
    n_all: int,
    groups: np.ndarray | None = None,
    rounds: int = 1,
    max_sigma_m: float = 0.0,
):
    """Stage 1: refine the joint model, drop sources until all pass every guard. The guards
    judge the subset's figures as all ``n_all`` events would give them: the information grows
    by n_all / M, a significance by its square root, and the criterion's penalty is ln(n_all).
    With dwell ``groups`` the model has per-dwell factors (:func:`refine`), and every source
    must be localised to ``max_sigma_m`` (:func:`_localised`)."""
    scale = max(n_all, 1) / max(sub.n, 1)
    pen = cfg.penalty(n_all)
    sig_cfg = replace(cfg, min_significance=cfg.min_significance / math.sqrt(scale))
    pos = init[off_path(init) & np.all((init >= lo) & (init <= hi), axis=1)]
    b0 = sub.n / max(sub.live_s, 1e-9)
    ll0 = float(np.log(np.maximum(sub.beta * b0, _TINY)).sum() - b0 * sub.live_s)
    crit = [-2.0 * ll0 + pen]
    while len(pos):
        a, b, _ = fit_activities(sub, pos)
        pos, a, b, ll, _, view = refine(
            sub, groups, pos, np.maximum(a, 1.0), b, lo, hi, steps, rounds
        )
        ok = (a > 0) & off_path(pos) & _significant(view, pos, a, b, sig_cfg)
        ok &= ~satellites(pos, a * view.sensitivity(pos), cfg)
        if groups is not None:
            ok &= _localised(view, pos, a, b, scale, max_sigma_m)
        d = np.linalg.norm(pos[:, None] - pos[None, :], axis=2) + np.eye(len(pos)) * 1e9
        close = d.min() < cfg.min_separation_m
        worth = np.ones(len(pos), bool)
        if ok.all() and not close and len(pos):
            # the criterion: each source must pay for its 4 parameters (drop-one test at the
            # other sources' fitted positions; activities and background refitted by EM)
            for j in range(len(pos)):
                ll_j = _drop_one_ll(view, groups, pos, j)
                worth[j] = 2.0 * (ll - ll_j) * scale > 4.0 * pen + 2.0 * cfg.min_gain
        if ok.all() and not close and worth.all():
            crit.append(-2.0 * ll + pen * (4 * len(pos) + 1))
            return pos, a, b, crit, view
        if not ok.all():
            drop = int(np.argmin(np.where(ok, np.inf, a)))
        elif close:
            i, j = np.unravel_index(int(np.argmin(d)), d.shape)
            drop = int(i if a[i] < a[j] else j)
        else:
            drop = int(np.argmin(np.where(worth, np.inf, a * view.sensitivity(pos))))
        pos = np.delete(pos, drop, axis=0)
    return np.zeros((0, 3)), np.zeros(0), b0, crit, sub


def _discover(sub, pos, a, b, lo, hi, cfg: FitConfig, ucfg: UpdateConfig, off_path, n_all):
    """The grid point (on ``discover_spacing_m``, off the path, away from the model's sources)
    where one more source would gain the most, if that could pay for its parameters; then the
    best of a finer local grid around it (4 x 4 x 4 points at a quarter of the spacing, none
    on the coarse grid's planes, where a known box's wall may lie: scoring cannot leave the
    kink of a transmission there)."""
    grid = grid_points(np.stack([lo, hi]), ucfg.discover_spacing_m)
    grid = grid[off_path(grid)]
    if len(pos):
        grid = grid[_min_distance(grid, pos) >= cfg.pick_separation_m]
    if not len(grid):
        return None
    scan = stratified_subset(sub, ucfg.discover_events)
    lam = scan.beta * b + (scan.values(pos) @ a if len(pos) else 0.0)
    gain, _ = scan_gain(_plain(scan), grid, lam)
    j = int(np.argmax(gain))
    need = 2.0 * cfg.penalty(n_all) * scan.n / n_all
    if gain[j] <= need:
        return None
    step = (np.arange(4) - 1.5) * ucfg.discover_spacing_m / 4
    local = grid[j] + np.stack(np.meshgrid(step, step, step, indexing="ij"), -1).reshape(-1, 3)
    local = local[np.all((local >= lo) & (local <= hi), axis=1) & off_path(local)]
    if len(pos) and len(local):
        local = local[_min_distance(local, pos) >= cfg.pick_separation_m]
    if not len(local):
        return grid[j]
    fine, _ = scan_gain(_plain(scan), local, lam)
    k = int(np.argmax(fine))
    return local[k] if fine[k] > gain[j] else grid[j]


def fit_update(
    data: ListModeData,
    bounds: np.ndarray,
    seeds: np.ndarray | None = None,
    initial: np.ndarray | None = None,
    config: UpdateConfig | None = None,
    isotope: str = "",
) -> FitResult:
    """The fit of all of ``data`` seeded by ``initial`` (the previous fit's positions) and
    ``seeds`` (the map's components, most confident first); see the module docstring."""
    ucfg = config or UpdateConfig()
    cfg = ucfg.fit
    bnd = np.asarray(bounds, dtype=np.float64).reshape(2, 3)
    lo, hi = bnd[0] - cfg.margin_m, bnd[1] + cfg.margin_m
    off_path = path_guard(cfg, data.trajectory)
    prev = np.zeros((0, 3)) if initial is None else np.asarray(initial, float).reshape(-1, 3)
    new = np.zeros((0, 3)) if seeds is None else np.asarray(seeds, float).reshape(-1, 3)
    if data.n == 0:
        return _result(data, np.zeros((0, 3)), np.zeros(0), 0.0, 0.0, cfg, [0.0], isotope)
    sub = stratified_subset(data, ucfg.max_fit_events)
    n_all = data.n
    groups = None
    if ucfg.dwell_factors and len(data.trajectory) <= ucfg.max_dwell_groups:
        groups = event_groups(data)
    g_sub = _groups_of(sub, data, groups)

    def search(init: np.ndarray):
        return _search(
            sub,
            init,
            lo,
            hi,
            cfg,
            off_path,
            ucfg.search_steps,
            n_all,
            g_sub,
            ucfg.factor_rounds,
            ucfg.factor_max_sigma_m,
        )

    pos, a, b, crit, view = search(prev[: cfg.max_sources])
    cands = _distinct_seeds(new, pos, ucfg.seed_merge_m)
    cands = cands[off_path(cands) & np.all((cands >= lo) & (cands <= hi), axis=1)]
    room = cfg.max_sources - len(pos)
    if len(cands) and room > 0:
        # the additive test of every new seed against the current model (one pass over the
        # subset each, no refit): only a seed that could pay for its 4 parameters joins
        lam = sub.beta * b + (view.values(pos) @ a if len(pos) else 0.0)
        gain, _ = scan_gain(sub, cands, lam)
        need = 2.0 * cfg.penalty(n_all) * sub.n / n_all  # 4 parameters' worth, in subset units
        order = [int(j) for j in np.argsort(-gain) if gain[j] > need]
        picked = _distinct_seeds(cands[order], np.zeros((0, 3)), cfg.pick_separation_m)
        if len(picked):
            init = np.concatenate([pos, picked[:room]])
            pos, a, b, crit, view = search(init)
    for _ in range(ucfg.discover_rounds if ucfg.discover_spacing_m > 0 else 0):
        if len(pos) >= cfg.max_sources:
            break
        found = _discover(view, pos, a, b, lo, hi, cfg, ucfg, off_path, n_all)
        if found is None:
            break
        k_before = len(pos)
        pos, a, b, crit, view = search(np.vstack([pos, found]))
        if len(pos) <= k_before:
            break
    info = None
    full = data
    if len(pos):  # the subset's activities and background are in the same units (Bq, 1/s)
        pos, a, b, ll, info, full = refine(
            data, groups, pos, a, b, lo, hi, ucfg.polish_steps, ucfg.factor_rounds
        )
    b0 = data.n / max(data.live_s, 1e-9)
    ll0 = float(np.log(np.maximum(data.beta * b0, _TINY)).sum() - b0 * data.live_s)
    if not len(pos):
        b, ll = b0, ll0
    pen = cfg.penalty(data.n)  # criterion_by_k: background only, and the model reported
    crit = [-2.0 * ll0 + pen, -2.0 * ll + pen * (4 * len(pos) + 1)]
    return _result(full, pos, a, b, ll, cfg, crit, isotope, info)
