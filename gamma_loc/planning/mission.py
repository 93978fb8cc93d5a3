"""The single-source mission (the paper's planner) behind the mission-core protocol.

The caller feeds it what the rest of the system produced and asks for the next move
(:mod:`gamma_loc.planning.protocol`)::

    mission = Mission(config)
    mission.add_dwell(DwellObservation(...))      # after each dwell (imager output)
    mission.set_estimates([SourceEstimate(...)])  # the source table; the first row is aimed at
    decision = mission.decide(now, position)      # -> a goal, or a stop with its reason

The ``fim_planner`` node drives it from DDS messages; an in-process loop (``planning.loop``) drives
it from the Monte Carlo camera, the imager and the mapper directly. Both use exactly this code.

Targets. With a 3D estimate from the map the planner aims at it. Before one exists (DESIGN.md s.7)
it bootstraps from the image peaks: with two or more peak rays that intersect well it aims at
their least-squares intersection, otherwise at a point along the latest peak ray (half-way to the
bounds, by default). With no peak at all yet it aims at the environment's centre.

Stopping (:class:`~gamma_loc.planning.stop.StopReason`): the stop rule's figure
(:func:`gamma_loc.planning.stop.stop_figure`: ``stop_rule = "sigma"``, the fit's position sigma
below ``stop_sigma_m``; ``"spread"``, the paper's, the table's spread below ``stop_spread_m``;
docs/planning.md) -> ``CONVERGED``, provided the dwells' bearing geometry can support such an
estimate (``Mission.converged``: a guard against a tight ghost seen from one side); mission
time (dwells and travel) past ``time_limit_s`` -> ``TIME_LIMIT``; ``max_waypoints`` dwells ->
``MAX_WAYPOINTS``; no feasible waypoint at any step size down to ``min_step_m`` ->
``NO_WAYPOINT``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from gamma_loc.estimation.table import SourceEstimate
from gamma_loc.planning.dwells import DwellObservation
from gamma_loc.planning.environment import Environment
from gamma_loc.planning.fisher import accumulated_fims, fim_range
from gamma_loc.planning.protocol import Decision, MissionBase, MissionProgress
from gamma_loc.planning.search import (
    Candidate,
    SearchProblem,
    SearchSettings,
    score,
    search_heading,
)
from gamma_loc.planning.steps import AdaptiveStep, FixedStep
from gamma_loc.planning.stop import STOP_RULES, StopReason, stop_figure

__all__ = [
    "Decision",
    "DwellObservation",
    "Mission",
    "MissionConfig",
    "MissionState",
    "SourceEstimate",
    "triangulate",
]

TARGET_MAP = "map"  # the mapper's 3D estimate
TARGET_TRIANGULATED = "triangulated"  # least-squares intersection of image peak rays
TARGET_RAY = "peak_ray"  # a point along the latest image peak ray
TARGET_CENTRE = "centre"  # nothing seen yet

_MIN_RAY_ANGLE_RAD = math.radians(5.0)  # peak rays closer than this do not triangulate

# Stand-off by estimator (docs/planning.md "Stand-off"). The occupancy map's estimate breaks up
# within ~1.5 m (a 10 cm voxel spans ~6 deg at 1 m, the width of a 100-cone peak), so a mission
# whose estimate is the map keeps 2 m (MissionConfig's default, the fim_planner node's). The
# list-mode fit reads the cones themselves, and a cone's position information per second of dwell
# grows as r^-4 (r^-2 more cones, each r^-2 more precise): with the fit as the estimate the
# campaigns keep 0.75 m (paired Table II studies in docs/planning.md: 2 m -> 1 m saves 1.7 min of
# dwell and 5.1 m of path, 1 m -> 0.75 m another 0.8 m of path).
STANDOFF_MAP_M = 2.0
STANDOFF_FIT_M = 0.75
# The "sigma" stop's threshold: at 0.018 m the fit's mean error is below 2 cm (Table II) for
# ~2 s more dwell than at 0.02 m (near dwells are short); docs/planning.md "Stop rule".
STOP_SIGMA_M = 0.018


@dataclass(frozen=True)
class MissionConfig:
    environment: Environment
    step: FixedStep | AdaptiveStep = field(default_factory=AdaptiveStep)
    planar: bool = False  # ground robot: waypoints stay at the height of the first dwell
    standoff_m: float = STANDOFF_MAP_M  # no path closer than this to the estimate (see above)
    q0: float = 0.0  # photons/s incident at 1 m; 0 -> estimated online from the dwell counts
    nominal_dwell_s: float = 0.0  # dt of the next dwell; 0 -> median of past dwells (30 s first)
    sigma_b: float = 0.05  # bearing sigma of a dwell, rad
    stop_rule: str = "sigma"  # "sigma" (the fit's covariance) | "spread" (the paper's rule)
    stop_sigma_m: float = STOP_SIGMA_M  # the "sigma" rule's threshold
    stop_spread_m: float = 0.15  # the "spread" rule's threshold (the paper)
    stop_geometry_m: float = 0.15  # bearing-CRLB guard on "converged" (see Mission.converged)
    time_limit_s: float = 1800.0
    max_waypoints: int = 200
    min_step_m: float = 0.05  # shrink the step (halving) down to this when no heading is feasible
    bootstrap_range_m: float = 0.0  # along the peak ray; 0 -> half-way to the bounds
    search: SearchSettings = field(default_factory=SearchSettings)

    def __post_init__(self) -> None:
        checks = {
            "standoff_m": self.standoff_m >= 0,
            "q0": self.q0 >= 0,
            "nominal_dwell_s": self.nominal_dwell_s >= 0,
            "sigma_b": 0 < self.sigma_b < math.pi,
            "stop_spread_m": self.stop_spread_m > 0,
            "stop_sigma_m": self.stop_sigma_m > 0,
            "stop_rule": self.stop_rule in STOP_RULES,
            "stop_geometry_m": self.stop_geometry_m >= 0,
            "time_limit_s": self.time_limit_s > 0,
            "max_waypoints": self.max_waypoints >= 1,
            "min_step_m": self.min_step_m > 0,
            "bootstrap_range_m": self.bootstrap_range_m >= 0,
        }
        bad = [k for k, ok in checks.items() if not ok]
        if bad:
            raise ValueError(f"invalid mission setting(s): {', '.join(bad)}")

    @property
    def bearing_prior(self) -> float:
        """1/m^2: the information of a source uniform over the bounds (variance extent^2 / 12)."""
        return float(12.0 / np.mean(self.environment.extent**2))


@dataclass
class MissionState(MissionProgress):
    spread_m: float = math.inf  # spread of the targeted estimate
    geometry_sd_m: float = math.inf  # bearing CRLB of the dwells about the target (m)


class Mission(MissionBase):
    """One single-source localization mission; see the module docstring."""

    strategy = "single"
    every_dwell_is_data = False

    def __init__(self, config: MissionConfig, start_time: float | None = None) -> None:
        super().__init__(MissionState(), start_time)
        self.config = config
        self.state: MissionState
        self.estimate: SourceEstimate | None = None  # the row aimed at
        self._height: float | None = None
        self._decision_offset = 0  # decisions made before a restore (eq. 14-15's t goes on)

    def _restored_decisions(self, count: int) -> None:
        self._decision_offset = count

    @property
    def decision_index(self) -> int:
        """t of eq. 14-15: decisions made so far (goals, not stops)."""
        return self._decision_offset + sum(1 for d in self.decisions if not d.stop)

    # --- inputs ---

    def add_dwell(self, obs: DwellObservation) -> None:
        super().add_dwell(obs)
        if self._height is None:
            self._height = float(obs.position[2])

    def set_estimates(self, estimates: Sequence[SourceEstimate]) -> None:
        """The source table (most confident first): the first row is the estimate aimed at."""
        super().set_estimates(estimates)
        self.estimate = self.estimates[0] if self.estimates else None
        est = self.estimate
        self.state.spread_m = math.inf if est is None else float(est.spread_m)

    # --- the decision ---

    def decide(self, now: float, camera_position: np.ndarray) -> Decision:
        """Stop (with a reason) or the next waypoint from ``camera_position`` at ``now``."""
        if self.state.stopped:
            return self.decisions[-1]
        self._advance_clock(now)
        cfg = self.config
        target, kind = self.target()
        self.state.geometry_sd_m = self.geometry_sd(target)
        if self.converged():
            return self._stop(StopReason.CONVERGED)
        if self.state.elapsed_s >= cfg.time_limit_s:
            return self._stop(StopReason.TIME_LIMIT)
        if self.state.waypoints >= cfg.max_waypoints:
            return self._stop(StopReason.MAX_WAYPOINTS)

        p = np.asarray(camera_position, dtype=float)
        if cfg.planar and self._height is not None:
            p = np.array([p[0], p[1], self._height])
        positions = np.array([d.position for d in self.dwells]).reshape(-1, 3)
        q0 = self.q0_estimate(target)
        q0_dt = q0 * np.array([d.duration for d in self.dwells])
        info_r, info_b = accumulated_fims(
            positions, target, q0_dt, cfg.sigma_b, bearing_prior=cfg.bearing_prior
        )
        step = cfg.step.choose(
            self.decision_index, self.step_range_information(target, q0, info_r), info_b
        )
        problem = SearchProblem(
            position=p,
            source=target,
            info_range=info_r,
            info_bearing=info_b,
            q0_dt=q0 * self.next_dwell_s(),
            sigma_b=cfg.sigma_b,
            environment=cfg.environment,
            standoff_m=cfg.standoff_m,
            planar=cfg.planar,
        )
        candidate = self.approach_candidate(problem, step.step_m)
        if candidate is not None:
            step = replace(step, step_m=candidate.step_m)
        elif isinstance(cfg.step, AdaptiveStep) and self.estimate is not None:
            near = cfg.step.near_cap(step.step_m, float(np.linalg.norm(p - target)))
            step = replace(step, step_m=near)
        size = step.step_m
        while size >= cfg.min_step_m and candidate is None:
            candidate = search_heading(problem, size, cfg.search)
            size /= 2
        if candidate is None:
            return self._stop(StopReason.NO_WAYPOINT)
        decision = Decision(
            False, kind, candidate.goal, target, step, candidate, q0, step_m=step.step_m
        )
        self._goal(decision)
        self.state.decisions = self.decision_index
        return decision

    # --- reporting ---

    def state_values(self) -> dict[str, str]:
        values = super().state_values()
        last = self.last_goal_decision
        step = None if last is None else last.step
        values.update(
            spread_m=repr(float(self.state.spread_m)),
            geometry_sd_m=repr(float(self.state.geometry_sd_m)),
            d_range_m=repr(float(step.d_range_m) if step else math.nan),
            d_bearing_m=repr(float(step.d_bearing_m) if step else math.nan),
            q0=repr(float(last.q0) if last is not None else math.nan),
        )
        return values

    def _stop_detail(self) -> str:
        st = self.state
        return f"{st.dwell_s:.0f} s dwelling, {st.distance_m:.2f} m, spread {st.spread_m:.3f} m"

    def _goal_detail(self, decision: Decision) -> str:
        spread = f"spread {self.state.spread_m:.3f} m"
        return f"step {decision.step_m:.2f} m, target {decision.reason}, {spread}"

    def summary(self) -> str:
        cfg = self.config
        mode = "fixed" if isinstance(cfg.step, FixedStep) else "adaptive"
        rule = f"{cfg.stop_rule} < {self.stop_threshold_m} m"
        return f"{mode} steps, stop at {rule} or {cfg.time_limit_s:.0f} s"

    # --- pieces, public so that nodes and tests can show them ---

    def geometry_sd(self, target: np.ndarray) -> float:
        """sqrt of the largest eigenvalue of the bearing CRLB about ``target``: how precisely the
        dwells made so far *can* place a source there, whatever the map says (m)."""
        positions = np.array([d.position for d in self.dwells]).reshape(-1, 3)
        _, info_b = accumulated_fims(
            positions,
            target,
            0.0,
            self.config.sigma_b,
            bearing_prior=self.config.bearing_prior,
        )
        eig = np.linalg.eigvalsh(info_b)
        return float(1.0 / np.sqrt(eig[0])) if eig[0] > 0 else math.inf

    @property
    def stop_threshold_m(self) -> float:
        cfg = self.config
        return cfg.stop_sigma_m if cfg.stop_rule == "sigma" else cfg.stop_spread_m

    def converged(self) -> bool:
        """The stopping rule: the rule's figure (``stop_figure``) below its threshold and, as a
        guard against a tight ghost seen from one side only, the dwells' geometry able to
        support it (``geometry_sd`` below ``stop_geometry_m``; 0 disables the guard)."""
        cfg = self.config
        if not stop_figure(self.estimate, cfg.stop_rule) < self.stop_threshold_m:
            return False
        if cfg.stop_geometry_m <= 0:
            return True
        return self.geometry_sd(np.asarray(self.estimate.position)) < cfg.stop_geometry_m

    def approach_candidate(self, problem: SearchProblem, rule_step_m: float) -> Candidate | None:
        """The adaptive step's straight approach leg (``AdaptiveStep.approach_step``): towards
        the estimate, ending on the stand-off sphere (or after the rule's step); None when it
        does not apply or its path is infeasible (then the heading search decides)."""
        policy = self.config.step
        if not isinstance(policy, AdaptiveStep) or policy.approach_ratio <= 0:
            return None
        if self.estimate is None:
            return None
        offset = np.asarray(problem.source, dtype=float) - problem.position
        dz = float(offset[2]) if problem.planar else 0.0
        if problem.planar:
            offset = np.array([offset[0], offset[1], 0.0])
        h = float(np.linalg.norm(offset))
        # Along the (planar: horizontal) line the sphere is reached this far before the estimate;
        # 1 mm short so that the endpoint passes the search's own stand-off check.
        remain = math.sqrt(max(problem.standoff_m**2 - dz * dz, 0.0))
        gap = h - remain - 1e-3
        length = policy.approach_step(rule_step_m, gap, float(self.state.spread_m))
        if length is None or h <= 0:
            return None
        u = offset / h
        goal = problem.position + length * u
        j = float(score(problem, goal[None, :])[0])
        if not math.isfinite(j):
            return None
        psi = math.atan2(u[1], u[0])
        phi = math.asin(max(-1.0, min(1.0, float(u[2]))))
        return Candidate(goal, psi, phi, float(length), j, 1)

    def step_range_information(
        self, target: np.ndarray, q0: float, info_range: np.ndarray
    ) -> np.ndarray:
        """The accumulated FIM_R that the step policy sees, in its units (``steps`` docstring).

        A fixed step ignores it; for the adaptive step it is the objective's ``info_range``
        rescaled per dwell to ``AdaptiveStep.range_q0_dt`` (imaged events/s at 1 m x 1 s).
        """
        step = self.config.step
        if not isinstance(step, AdaptiveStep) or not self.dwells:
            return info_range
        positions = np.array([d.position for d in self.dwells]).reshape(-1, 3)
        durations = np.array([d.duration for d in self.dwells])
        q0_dt = step.range_q0_dt(self.imaged_rate_estimate(target), q0, durations)
        return fim_range(positions - np.asarray(target, dtype=float), q0_dt).sum(axis=0)

    def imaged_rate_estimate(self, target: np.ndarray) -> float:
        """Imaged events (cones) per second at 1 m: the median over dwells of
        ``imaged_events |r|^2 / dt``; 0 when no dwell reported imaged events."""
        rates = [
            d.imaged_events * float(np.sum((np.asarray(d.position) - target) ** 2)) / d.duration
            for d in self.dwells
            if d.duration > 0 and d.imaged_events > 0
        ]
        return float(np.median(rates)) if rates else 0.0

    def next_dwell_s(self) -> float:
        if self.config.nominal_dwell_s > 0:
            return self.config.nominal_dwell_s
        durations = [d.duration for d in self.dwells if d.duration > 0]
        return float(np.median(durations)) if durations else 30.0

    def q0_estimate(self, target: np.ndarray) -> float:
        """Q0: the configured value, else the median over dwells of counts |r|^2 / dt (1/s at 1 m).

        The online figure counts detected photons, not incident ones, so it is lower than the
        camera model's incident rate by the detection efficiency; with no counts yet it is 1.
        """
        if self.config.q0 > 0:
            return self.config.q0
        rates = [
            d.counts * float(np.sum((np.asarray(d.position) - target) ** 2)) / d.duration
            for d in self.dwells
            if d.duration > 0 and d.counts > 0
        ]
        return float(np.median(rates)) if rates else 1.0

    def target(self) -> tuple[np.ndarray, str]:
        """The point the FIMs are computed about, and where it came from."""
        env = self.config.environment
        if self.estimate is not None:
            return np.asarray(self.estimate.position, dtype=float), TARGET_MAP
        rays = [
            (d.position, d.peak_direction) for d in self.dwells if d.peak_direction is not None
        ]
        if len(rays) >= 2:
            point = triangulate(rays)
            if point is not None and env.inside(point[None, :])[0]:
                return point, TARGET_TRIANGULATED
        if rays:
            origin, direction = rays[-1]
            u = np.asarray(direction, dtype=float) / np.linalg.norm(direction)
            rng = self.config.bootstrap_range_m or 0.5 * env.ray_exit_distance(origin, u)
            rng = max(rng, self.config.standoff_m + 0.5)
            return env.clamp(np.asarray(origin) + rng * u), TARGET_RAY
        return env.centre, TARGET_CENTRE


def triangulate(rays: list[tuple[np.ndarray, np.ndarray]]) -> np.ndarray | None:
    """Least-squares point closest to rays (origin, direction); None if they are near-parallel."""
    a = np.zeros((3, 3))
    b = np.zeros(3)
    dirs = []
    for origin, direction in rays:
        u = np.asarray(direction, dtype=float)
        u = u / np.linalg.norm(u)
        proj = np.eye(3) - np.outer(u, u)
        a += proj
        b += proj @ np.asarray(origin, dtype=float)
        dirs.append(u)
    d = np.array(dirs)
    max_angle = np.arccos(np.clip(np.min(d @ d.T), -1.0, 1.0))
    if max_angle < _MIN_RAY_ANGLE_RAD:
        return None
    point = np.linalg.solve(a, b)
    # The point must lie in front of the rays (a source behind the camera is no intersection).
    if any(np.dot(point - np.asarray(o), u) <= 0 for (o, _), u in zip(rays, d, strict=True)):
        return None
    return point
