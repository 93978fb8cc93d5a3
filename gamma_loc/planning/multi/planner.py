"""The multi-source decision: serve the least certain source, else explore, else stop.

Serving a source uses the paper's machinery about that source alone: the range and bearing FIMs
accumulated over the dwells so far (eq. 10, corrected eq. 11), the adaptive step (eq. 14-15,
with that source's own decision count, floored at ``min_serve_step_m`` and at half the way to
``approach_m`` from the source) and the greedy heading search (eq. 12-13) with the stand-off
sphere. Every leg, serving or exploring, keeps the stand-off along its whole path from every
known source, not only the served one (a free-moving camera records on every leg). Q0 of a
source comes from its fitted activity: photons/s striking the crystal at 1 m
= A * (gamma photons per decay) * 5 cm^2 / (4 pi), the camera's orientation average.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from gamma_loc.estimation.table import SourceEstimate
from gamma_loc.physics.isotopes import UCI_TO_BQ, get_isotope
from gamma_loc.planning.environment import Environment
from gamma_loc.planning.fisher import accumulated_fims
from gamma_loc.planning.multi.coverage import CoverageMap
from gamma_loc.planning.protocol import Decision
from gamma_loc.planning.search import (
    SearchProblem,
    SearchSettings,
    clear_of,
    heading_grid,
    headings_to_offsets,
    search_heading,
)
from gamma_loc.planning.steps import AdaptiveStep
from gamma_loc.planning.stop import StopReason

MEAN_AREA_M2 = 5.0e-4  # the crystal's orientation-averaged projected area (surface / 4)
SERVE = "serve"  # Decision.reason of a goal about a known source
EXPLORE = "explore"  # ... and of one toward unobserved space


@dataclass(frozen=True)
class MultiSourceConfig:
    stop_sigma_m: float = 0.06  # a source is served until its position sigma is below this
    switch_ratio: float = 2.0  # keep serving the current source unless another's sigma is larger
    # by this factor (serving the largest sigma each time makes the robot shuttle between two)
    explore_step_m: float = 4.0  # longest exploration leg
    standoff_m: float = 1.0
    sigma_b: float = 0.05  # bearing sigma of a dwell (rad), as the single-source planner
    step: AdaptiveStep = field(default_factory=AdaptiveStep)
    search: SearchSettings = field(default_factory=SearchSettings)
    time_limit_s: float = 3600.0
    max_waypoints: int = 200
    min_step_m: float = 0.1
    planar: bool = False
    # serving a far source: step at least half-way to ``approach_m`` from it (the adaptive step
    # shrinks with the information of *all* the data, which a strong source elsewhere inflates)
    approach_m: float = 2.0
    min_serve_step_m: float = 1.0
    max_serve_step_m: float = 4.0

    def __post_init__(self) -> None:
        if not (self.stop_sigma_m > 0 and self.explore_step_m > 0 and self.standoff_m >= 0):
            raise ValueError("stop_sigma_m, explore_step_m must be > 0, standoff_m >= 0")
        if not (0 < self.sigma_b < math.pi and self.time_limit_s > 0 and self.max_waypoints >= 1):
            raise ValueError("invalid sigma_b, time_limit_s or max_waypoints")


def q0_of(source: SourceEstimate) -> float:
    """Photons/s striking the crystal at 1 m from a fitted source (orientation average)."""
    try:
        iso = get_isotope(source.isotope)
        yields = float(sum(i for _, i in iso.lines))
    except (KeyError, ValueError):
        yields = 1.0
    return source.activity_uci * UCI_TO_BQ * yields * MEAN_AREA_M2 / (4 * math.pi)


class MultiSourcePlanner:
    def __init__(self, config: MultiSourceConfig, environment: Environment) -> None:
        self.config = config
        self.environment = environment
        self.served: dict[int, int] = {}  # served-source key -> decisions made for it
        self.decisions: list[Decision] = []
        self.current: np.ndarray | None = None  # position of the source being served

    def _key(self, source: SourceEstimate) -> int:
        # sources are re-fitted every dwell; identify one by its rounded position (1 m cells)
        return hash(tuple(np.round(source.position).astype(int).tolist()))

    def decide(
        self,
        position: np.ndarray,
        sources: list[SourceEstimate],
        dwell_positions: np.ndarray,
        dwell_durations: np.ndarray,
        coverage: CoverageMap,
        elapsed_s: float,
    ) -> Decision:
        cfg = self.config
        p = np.asarray(position, dtype=float)
        pending = [k for k, s in enumerate(sources) if not s.spread_m < cfg.stop_sigma_m]
        unexplored = bool(coverage.unobserved.any())
        if not pending and not unexplored and sources:
            return self._record(Decision(True, StopReason.CONVERGED))
        if elapsed_s >= cfg.time_limit_s:
            return self._record(Decision(True, StopReason.TIME_LIMIT))
        if len(dwell_positions) >= cfg.max_waypoints:
            return self._record(Decision(True, StopReason.MAX_WAYPOINTS))
        if pending:
            k = self._pick(sources, pending)
            d = self._serve(p, sources, k, dwell_positions, dwell_durations)
            if d is not None:
                self.current = np.asarray(sources[k].position, dtype=float).copy()
                return self._record(d)
        self.current = None
        target = coverage.exploration_target(p)
        if target is None:
            # nothing left to explore but a source is still imprecise and unreachable: stop
            return self._record(Decision(True, StopReason.NO_WAYPOINT))
        return self._record(self._explore(p, target, sources))

    def _pick(self, sources: list[SourceEstimate], pending: list[int]) -> int:
        """Largest sigma first, with hysteresis on the source served last (same within 1 m)."""
        k = max(pending, key=lambda j: sources[j].spread_m)
        if self.current is None:
            return k
        near = [j for j in pending if np.linalg.norm(sources[j].position - self.current) < 1.0]
        if not near:
            return k
        j = min(near, key=lambda j: np.linalg.norm(sources[j].position - self.current))
        ratio = self.config.switch_ratio
        return k if sources[k].spread_m > ratio * sources[j].spread_m else j

    def _record(self, d: Decision) -> Decision:
        self.decisions.append(d)
        return d

    def _serve(self, p, sources, k, dwell_positions, dwell_durations) -> Decision | None:
        cfg = self.config
        src = sources[k]
        target = np.asarray(src.position, dtype=float)
        q0 = q0_of(src)
        q0_dt = q0 * np.asarray(dwell_durations, dtype=float)
        prior = float(12.0 / np.mean(self.environment.extent**2))
        info_r, info_b = accumulated_fims(
            dwell_positions, target, q0_dt, cfg.sigma_b, bearing_prior=prior
        )
        key = self._key(src)
        t = self.served.get(key, 0)
        step = cfg.step.choose(t, info_r, info_b).step_m
        dist = float(np.linalg.norm(p - target))
        step = max(step, cfg.min_serve_step_m, 0.5 * (dist - cfg.approach_m))
        step = min(step, cfg.max_serve_step_m)
        nominal = float(np.median(dwell_durations)) if len(dwell_durations) else 30.0
        others = np.array([s.position for j, s in enumerate(sources) if j != k]).reshape(-1, 3)
        problem = SearchProblem(
            position=p,
            source=target,
            info_range=info_r,
            info_bearing=info_b,
            q0_dt=q0 * nominal,
            sigma_b=cfg.sigma_b,
            environment=self.environment,
            standoff_m=cfg.standoff_m,
            planar=cfg.planar,
            keep_clear=others,
        )
        size = step
        while size >= cfg.min_step_m:
            cand = search_heading(problem, size, cfg.search)
            if cand is not None:
                self.served[key] = t + 1
                return Decision(
                    False, SERVE, cand.goal, target, q0=q0, target_index=k, step_m=float(size)
                )
            size /= 2
        return None

    def _explore(self, p, target, sources) -> Decision:
        """The leg toward ``target``: the longest feasible step (at most ``explore_step_m``)
        whose end gets closest to it, on the heading search's grid plus the straight line.
        Feasible: inside the bounds, clear of obstacles, and neither the end nor the path enters
        the stand-off sphere of any known source (a robot that records on the move must not
        crawl past a source it is not serving)."""
        cfg = self.config
        env = self.environment
        d = target - p
        dist = float(np.linalg.norm(d))
        size = min(dist, cfg.explore_step_m) if dist > 1e-9 else cfg.min_step_m
        ahead = d / dist if dist > 1e-9 else np.array([1.0, 0.0, 0.0])
        az, el = heading_grid(cfg.search, cfg.planar)
        known = np.array([s.position for s in sources]).reshape(-1, 3)
        while size >= cfg.min_step_m:
            goals = np.vstack([p + ahead * size, p + headings_to_offsets(az, el, size)])
            if cfg.planar:
                goals[:, 2] = p[2]
            ok = env.inside(goals, planar=cfg.planar)
            for point in known:
                if ok.any():
                    ok[ok] = clear_of(p, goals[ok], point, cfg.standoff_m)
            if env.obstacles and ok.any():
                ok[ok] = env.path_clear(p, goals[ok])
            if ok.any():
                gap = np.linalg.norm(goals - target, axis=1)
                goal = goals[int(np.argmin(np.where(ok, gap, np.inf)))]
                return Decision(
                    False, EXPLORE, goal, target, step_m=float(np.linalg.norm(goal - p))
                )
            size /= 2
        # boxed in (every heading blocked): the old rule, the goal slid out of the spheres
        goal = env.clamp(p + ahead * min(max(dist, cfg.min_step_m), cfg.explore_step_m))
        for s in sources:
            v = goal - s.position
            r = float(np.linalg.norm(v))
            if r < cfg.standoff_m:
                goal = env.clamp(
                    s.position + (v / r if r > 1e-9 else np.array([1.0, 0, 0])) * cfg.standoff_m
                )
        return Decision(False, EXPLORE, goal, target, step_m=float(np.linalg.norm(goal - p)))
