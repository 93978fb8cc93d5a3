"""Fit K point sources (position + activity) and a background to list-mode data.

Additive Point Source Localization (after Vavrek et al., IEEE TNS 2020; our own implementation):

1. K = 0: background only.
2. Add one source: score every candidate point by the likelihood gain of one more source there
   (:mod:`gamma_loc.estimation.scan`): a grid over the bounds plus any seeds (peaks of a map, the
   previous fit), take the best few well-separated candidates, refine each jointly with all
   sources already in the model (L-BFGS-B on -ln L with analytic gradients) and keep the best.
3. Accept the K-source model if it lowers the information criterion (BIC = -2 ln L + p ln n,
   or AIC = -2 ln L + 2 p; p = 4 K + 1) *and* every source in it is significant (activity over
   its Fisher sigma >= ``min_significance``) and stands off the camera's path; otherwise stop
   with K - 1. "On the path" is within ``min_camera_distance_m`` of a pose sample; with
   ``min_camera_time_s`` > 0, only where the camera spent at least that long within that
   distance: a free-moving camera that drove past a source is not a camera that stood there.
   The two guards matter because the model is never exact: a weak "source" right
   next to the camera, or a satellite beside a strong source, can soak up the part of the data
   the kernel describes worst, and the criterion alone would accept it.

The covariance of the result is the inverse Fisher information (sample form, see
:mod:`gamma_loc.estimation.likelihood`) over positions, activities (uCi) and the background.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import minimize

from gamma_loc.estimation.likelihood import fisher_information, fit_activities, objective
from gamma_loc.estimation.scan import grid_points, scan_gain
from gamma_loc.estimation.table import SourceEstimate, position_fields
from gamma_loc.physics.isotopes import UCI_TO_BQ
from gamma_loc.system_model.data import ListModeData

CRITERIA = ("bic", "aic")


@dataclass(frozen=True)
class FitConfig:
    max_sources: int = 6
    criterion: str = "bic"
    grid_spacing_m: float = 0.5  # candidate grid for the additive step
    candidates_refined: int = 3  # best scan candidates refined jointly per added source
    pick_separation_m: float = 1.0  # ... at least this far apart
    max_seeds_refined: int = 4  # seeds (map peaks) refined as well, whatever their scan rank
    min_separation_m: float = 0.15  # two sources closer than this are one (refused)
    max_activity_uci: float = 1e5
    margin_m: float = 0.0  # sources may sit this far outside the bounds
    max_iterations: int = 200  # L-BFGS-B per refinement
    min_gain: float = 0.0  # extra ln L an added source must bring on top of the criterion
    min_significance: float = 3.0  # activity / its Fisher sigma, for every accepted source
    min_camera_distance_m: float = 0.5  # no source closer than this to the camera's path ...
    # ... where it spent at least this long (live s summed over the pose samples within that
    # distance); 0: wherever it passed. A free-moving camera passes close by sources it then
    # could never fit (the 0.5 m tube along a driven path); a dwell stands for >= 10 s.
    min_camera_time_s: float = 0.0
    max_scan_events: int = 5000  # the additive step's scan uses at most this many events
    # a source within satellite_radius_m of one with satellite_ratio x its expected counts is a
    # satellite (the strong source's model error, not a source): refused (0 disables)
    satellite_radius_m: float = 5.0
    satellite_ratio: float = 8.0

    def __post_init__(self) -> None:
        if self.criterion not in CRITERIA:
            raise ValueError(f"criterion must be one of {CRITERIA}, got {self.criterion!r}")
        if not (1 <= self.max_sources <= 50 and self.grid_spacing_m > 0):
            raise ValueError("max_sources must be in [1, 50] and grid_spacing_m > 0")
        if self.candidates_refined < 1 or self.min_separation_m < 0:
            raise ValueError("candidates_refined must be >= 1 and min_separation_m >= 0")

    def penalty(self, n_events: int) -> float:
        """Criterion cost per parameter (in -2 ln L units)."""
        return math.log(max(n_events, 2)) if self.criterion == "bic" else 2.0


@dataclass(frozen=True)
class FittedSource:
    position: np.ndarray  # (3,) map, m
    activity_uci: float
    covariance: np.ndarray  # (4, 4) over x, y, z (m) and activity (uCi)
    isotope: str = ""
    expected_counts: float = 0.0  # imaged events this source explains over the mission

    @property
    def position_covariance(self) -> np.ndarray:
        return self.covariance[:3, :3]

    @property
    def position_sigma_m(self) -> float:
        """sqrt of the largest eigenvalue of the position covariance (the spread figure)."""
        eig = np.linalg.eigvalsh(0.5 * (self.position_covariance + self.position_covariance.T))
        return float(math.sqrt(max(float(eig[-1]), 0.0))) if np.isfinite(eig).all() else math.inf

    @property
    def activity_sigma_uci(self) -> float:
        v = float(self.covariance[3, 3])
        return math.sqrt(v) if v >= 0 and math.isfinite(v) else math.inf

    def as_estimate(self) -> SourceEstimate:
        """This source as a row of the source table."""
        return SourceEstimate.from_covariance(
            self.position,
            self.position_covariance,
            isotope=self.isotope,
            confidence=1.0,
            activity_uci=float(self.activity_uci),
            activity_sigma_uci=self.activity_sigma_uci,
            n_events=int(round(self.expected_counts)),
        )

    def as_dict(self) -> dict:
        return {
            **position_fields(self.position, self.isotope),
            "activity_uCi": float(self.activity_uci),
            "activity_sigma_uCi": self.activity_sigma_uci,
            "position_sigma_m": self.position_sigma_m,
            "covariance": [[float(v) for v in row] for row in self.covariance],
            "expected_counts": float(self.expected_counts),
        }


@dataclass
class FitResult:
    sources: list[FittedSource]  # strongest (most expected counts) first
    background_cps: float
    background_sigma_cps: float
    log_likelihood: float
    criterion: str
    criterion_by_k: list[float]  # the criterion of the best model with 0, 1, 2, ... sources
    n_events: int
    live_s: float
    isotope: str = ""
    covariance: np.ndarray = field(default_factory=lambda: np.zeros((1, 1)))

    @property
    def k(self) -> int:
        return len(self.sources)

    def as_dict(self) -> dict:
        return {
            "isotope": self.isotope,
            "sources": [s.as_dict() for s in self.sources],
            "background_cps": self.background_cps,
            "background_sigma_cps": self.background_sigma_cps,
            "log_likelihood": self.log_likelihood,
            "criterion": self.criterion,
            "criterion_by_k": self.criterion_by_k,
            "n_events": self.n_events,
            "live_s": self.live_s,
        }


def _pack(pos: np.ndarray, a_bq: np.ndarray, b: float) -> np.ndarray:
    return np.concatenate([pos.ravel(), a_bq / UCI_TO_BQ, [b]])


def _unpack(x: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray, float]:
    return x[: 3 * k].reshape(k, 3).copy(), x[3 * k : 4 * k] * UCI_TO_BQ, float(x[4 * k])


def _refine(data: ListModeData, pos, a_bq, b, lo, hi, cfg: FitConfig):
    """Joint L-BFGS-B refinement; returns (pos, a_bq, b, ln L)."""
    k = len(pos)
    x0 = _pack(np.asarray(pos, float).reshape(k, 3), np.asarray(a_bq, float), float(b))
    b_max = 10.0 * max(data.n, 1) / max(data.live_s, 1e-9)
    bounds = [(float(lo[d]), float(hi[d])) for _ in range(k) for d in range(3)]
    bounds += [(0.0, cfg.max_activity_uci)] * k + [(0.0, b_max)]
    x0 = np.clip(x0, [b_[0] for b_ in bounds], [b_[1] for b_ in bounds])
    res = minimize(
        objective,
        x0,
        args=(data, k),
        jac=True,
        method="L-BFGS-B",
        bounds=bounds,
        options={"maxiter": cfg.max_iterations, "ftol": 1e-10, "gtol": 1e-8},
    )
    p, a, bb = _unpack(res.x, k)
    return p, a, bb, -float(res.fun) * max(data.n, 1)


def _min_distance(points: np.ndarray, path: np.ndarray) -> np.ndarray:
    """Distance from each point (m, 3) to the nearest path sample (p, 3)."""
    best = np.full(len(points), np.inf)
    for lo in range(0, len(path), 2048):
        d = np.linalg.norm(points[:, None, :] - path[None, lo : lo + 2048, :], axis=2)
        best = np.minimum(best, d.min(axis=1))
    return best


def _time_within(points: np.ndarray, path: np.ndarray, weights: np.ndarray, r: float):
    """Live seconds the camera spent within ``r`` of each point (m, 3): the weights (p,) of the
    path samples (p, 3) that close, summed."""
    total = np.zeros(len(points))
    for lo in range(0, len(path), 2048):
        d = np.linalg.norm(points[:, None, :] - path[None, lo : lo + 2048, :], axis=2)
        total += (d < r) @ weights[lo : lo + 2048]
    return total


def path_guard(cfg: FitConfig, trajectory) -> Callable[[np.ndarray], np.ndarray]:
    """Per point (m, 3): True where a source may sit, i.e. off the camera's path. "On the path"
    is within ``min_camera_distance_m`` of a pose sample; with ``min_camera_time_s`` > 0 only
    where the camera spent at least that long (live s of the samples) within that distance."""
    path = trajectory.positions
    weights = trajectory.weights
    r = cfg.min_camera_distance_m

    def off_path(points: np.ndarray) -> np.ndarray:
        if r <= 0 or len(path) == 0 or len(points) == 0:
            return np.ones(len(points), dtype=bool)
        if cfg.min_camera_time_s > 0:
            return _time_within(points, path, weights, r) < cfg.min_camera_time_s
        return _min_distance(points, path) >= r

    return off_path


def _scan_subset(data: ListModeData, max_events: int):
    """The additive step's scan on at most ``max_events`` events (deterministic subset); the
    sensitivity is scaled by the same fraction so the gains stay comparable."""
    if max_events <= 0 or data.n <= max_events:
        return data, 1.0
    idx = np.sort(np.random.default_rng(data.n).choice(data.n, max_events, replace=False))
    return data.subset(idx), max_events / data.n


def _significant(data, pos, a, b, cfg: FitConfig) -> np.ndarray:
    """Per source: activity >= min_significance x its Fisher sigma."""
    k = len(pos)
    cov = np.linalg.pinv(fisher_information(data, pos, a, b), hermitian=True)
    sd = np.sqrt(np.maximum(np.diag(cov)[3 * k : 4 * k], 0.0)) * UCI_TO_BQ
    return a >= cfg.min_significance * sd


def _warm_start(data, init, lo, hi, cfg: FitConfig, off_path, bkg0, ll0):
    """Refit ``init`` jointly; drop the weakest failing source until all pass the guards."""
    pos = init[off_path(init) & np.all((init >= lo) & (init <= hi), axis=1)]
    while len(pos):
        a, b, _ = fit_activities(data, pos)
        pos, a, b, ll = _refine(data, pos, np.maximum(a, 1.0), b, lo, hi, cfg)
        ok = _significant(data, pos, a, b, cfg) & off_path(pos) & (a > 0)
        d = np.linalg.norm(pos[:, None] - pos[None, :], axis=2) + np.eye(len(pos)) * 1e9
        if ok.all() and d.min() >= cfg.min_separation_m:
            return pos, a, b, ll
        # drop the least significant (or, for a close pair, the weaker of the two)
        if not ok.all():
            drop = int(np.argmin(np.where(ok, np.inf, a)))
        else:
            i, j = np.unravel_index(int(np.argmin(d)), d.shape)
            drop = int(i if a[i] < a[j] else j)
        pos = np.delete(pos, drop, axis=0)
    return np.zeros((0, 3)), np.zeros(0), bkg0, ll0


def _distinct(points: np.ndarray, order: np.ndarray, count: int, min_dist: float) -> list[int]:
    chosen: list[int] = []
    for j in order:
        if len(chosen) >= count:
            break
        if all(np.linalg.norm(points[j] - points[c]) >= min_dist for c in chosen):
            chosen.append(int(j))
    return chosen


def fit_sources(
    data: ListModeData,
    bounds: np.ndarray,
    config: FitConfig | None = None,
    seeds: np.ndarray | None = None,
    isotope: str = "",
    max_k: int | None = None,
    initial: np.ndarray | None = None,
) -> FitResult:
    """APSL on one window's data over ``bounds`` (2, 3); ``seeds`` (m, 3) are extra candidate
    points (map peaks). ``initial`` (m, 3) warm-starts the model (a previous fit of a growing
    mission): those sources are refitted, the ones that no longer pass the guards are dropped,
    and the additive step goes on from there. See the module docstring."""
    cfg = config or FitConfig()
    b = np.asarray(bounds, dtype=np.float64).reshape(2, 3)
    lo = b[0] - cfg.margin_m
    hi = b[1] + cfg.margin_m
    n = data.n
    live = max(data.live_s, 1e-9)
    pen = cfg.penalty(n)
    grid = grid_points(np.stack([lo, hi]), cfg.grid_spacing_m)
    extra = np.zeros((0, 3)) if seeds is None else np.asarray(seeds, float).reshape(-1, 3)
    if len(extra):
        inside = np.all((extra >= lo) & (extra <= hi), axis=1)
        extra = extra[inside]
    candidates = np.concatenate([extra, grid])
    off_path = path_guard(cfg, data.trajectory)
    keep = off_path(candidates)
    extra_ok = extra[keep[: len(extra)]]
    candidates = np.concatenate([extra_ok, grid[keep[len(extra) :]]])

    pos = np.zeros((0, 3))
    a = np.zeros(0)
    bkg = n / live
    ll = float(np.log(np.maximum(data.beta * bkg, 1e-300)).sum() - bkg * live) if n else 0.0
    crit = [-2.0 * ll + pen * 1]
    k_cap = cfg.max_sources if max_k is None else min(cfg.max_sources, max_k)
    if initial is not None and n > 0 and len(np.asarray(initial).reshape(-1, 3)):
        pos, a, bkg, ll = _warm_start(
            data, np.asarray(initial, float).reshape(-1, 3)[:k_cap], lo, hi, cfg, off_path, bkg, ll
        )
        crit.append(-2.0 * ll + pen * (4 * len(pos) + 1))
    scan_data, scan_scale = _scan_subset(data, cfg.max_scan_events)
    while n > 0 and len(pos) < k_cap:
        lam = data.beta * bkg
        if len(pos):
            lam = lam + data.values(pos) @ a
        if len(candidates) == 0:
            break
        if scan_data is data:
            gain, act = scan_gain(data, candidates, lam)
        else:
            gain, act = scan_gain(scan_data, candidates, lam[scan_data.subset_index], scan_scale)
        order = np.argsort(-gain)
        picks = _distinct(candidates, order, cfg.candidates_refined, cfg.pick_separation_m)
        # the seeds (map peaks) are refined too, whatever their rank in the scan
        picks += [j for j in range(min(len(extra_ok), cfg.max_seeds_refined)) if j not in picks]
        tried = []
        for j in picks:
            if gain[j] <= 0:
                continue
            p0 = np.vstack([pos, candidates[j]])
            a0 = np.append(a, max(act[j], 1.0))
            tried.append(_refine(data, p0, a0, bkg, lo, hi, cfg))
        # the best refined model that passes every guard (a spurious winner must not hide a
        # real, slightly less likely source behind it)
        accepted = None
        c_best = None
        for p_new, a_new, b_new, ll_new in sorted(tried, key=lambda c: -c[3]):
            c_new = -2.0 * ll_new + pen * (4 * len(p_new) + 1)
            c_best = c_new if c_best is None else min(c_best, c_new)
            if c_new >= crit[-1] or ll_new - ll < cfg.min_gain or a_new.min() <= 0:
                continue
            d = np.linalg.norm(p_new[:, None] - p_new[None, :], axis=2)
            d = d + np.eye(len(p_new)) * 1e9
            if d.min() < cfg.min_separation_m or not off_path(p_new).all():
                continue
            if not _significant(data, p_new, a_new, b_new, cfg).all():
                continue
            accepted = (p_new, a_new, b_new, ll_new, c_new)
            break
        if accepted is None:
            if c_best is not None:
                crit.append(c_best)
            break
        pos, a, bkg, ll, c_new = accepted
        crit.append(c_new)

    return _result(data, pos, a, bkg, ll, cfg, crit, isotope)


def refit(
    data: ListModeData,
    bounds: np.ndarray,
    positions,
    config: FitConfig | None = None,
    isotope: str = "",
) -> FitResult:
    """Refine a given set of sources (no additive step): activities by EM, then jointly."""
    cfg = config or FitConfig()
    b = np.asarray(bounds, dtype=np.float64).reshape(2, 3)
    pos = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    a, bkg, ll = fit_activities(data, pos)
    if len(pos):
        pos, a, bkg, ll = _refine(
            data, pos, np.maximum(a, 1.0), bkg, b[0] - cfg.margin_m, b[1] + cfg.margin_m, cfg
        )
    pen = cfg.penalty(data.n)
    return _result(data, pos, a, bkg, ll, cfg, [-2.0 * ll + pen * (4 * len(pos) + 1)], isotope)


def _result(data, pos, a, bkg, ll, cfg, crit, isotope, info=None) -> FitResult:
    """The result at (pos, a, bkg); ``info``: its Fisher information if already computed."""
    k = len(pos)
    info = fisher_information(data, pos, a, bkg) if info is None else info
    try:
        cov = np.linalg.pinv(info, rcond=1e-12, hermitian=True)
    except np.linalg.LinAlgError:
        cov = np.full(info.shape, np.inf)
    sens = data.sensitivity(pos) if k else np.zeros(0)
    sources = []
    for j in range(k):
        idx = [3 * j, 3 * j + 1, 3 * j + 2, 3 * k + j]
        sources.append(
            FittedSource(
                position=pos[j].copy(),
                activity_uci=float(a[j] / UCI_TO_BQ),
                covariance=cov[np.ix_(idx, idx)].copy(),
                isotope=isotope,
                expected_counts=float(a[j] * sens[j]),
            )
        )
    order = sorted(range(k), key=lambda j: -sources[j].expected_counts)
    bvar = float(cov[4 * k, 4 * k]) if cov.size else math.inf
    return FitResult(
        sources=[sources[j] for j in order],
        background_cps=float(bkg),
        background_sigma_cps=math.sqrt(bvar) if bvar >= 0 else math.inf,
        log_likelihood=float(ll),
        criterion=cfg.criterion,
        criterion_by_k=[float(c) for c in crit],
        n_events=int(data.n),
        live_s=float(data.live_s),
        isotope=isotope,
        covariance=cov,
    )
