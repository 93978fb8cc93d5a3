"""Step size between waypoints: fixed, or adaptive to the observed information (eq. 14-15).

Adaptive (SPSA-style gains, Spall 1998), t = 0, 1, 2, ... the decision index:

    d_R = (1 + xi)^alpha exp(-eta_R ln tr FIM_R)    / (t + 1 + xi)^alpha
    d_B = (1 + xi)^alpha exp(-eta_B ln tr FIM_B^-1) / (t + 1 + xi)^alpha
    d   = (d_R + d_B) / 2                                   (the paper averages them)

with the FIMs accumulated over the dwells so far, about the current estimate.

Units (DESIGN.md s.7; derivation and measurements in docs/planning.md). Only the step needs them:
the heading objective (eq. 12) takes logs, so a common scale of FIM_R shifts it by a constant.

- FIM_B: sigma_B in radians, so FIM_B is in 1/m^2 and tr FIM_B^-1 is a position variance, m^2.
- FIM_R for the step (``range_rate`` "imaged", ``info_time_s`` 1 s, the default): Q0 = the rate
  of *imaged* events at 1 m (the 2+-interaction full-energy events the camera turns into cones,
  estimated online from the dwells' ``imaged_events |r|^2 / dt``; ~41 /s for 500 uCi Cs-137)
  and dt = 1 s: the range information *per second of dwell*, so that d_R = g_t r^2 / (2 sqrt(Q0))
  (one dwell) is the range CRLB of one second of imaged events. Why a unit time and not the
  dwell: the camera dwells until it has N cones (the paper: "until the number of photons
  necessary for sufficient resolution of source direction had been observed"), so Q0 dt / r^2
  = N and the whole-dwell FIM_R = 4 N / r^2 no longer depends on the source strength, against
  Fig. 5 (weaker sources take larger steps); and with the incident photon rate (626 /s) times
  the dwell d_R is ~0.1 m at 7 m and the steps shrink as the robot *leaves* the far field, the
  reverse of "approach quickly, then circle with smaller steps". With the rate of imaged events
  per second the Table II scenario's steps span 0.3-4 m over its 1.5-8 m distances.
- ``range_rate`` "planner" with ``info_time_s`` 0 is the former convention (the planner's Q0,
  photons/s, times each dwell's duration in s), kept for comparison (planning.step_study).

A clamp to [min_step, max_step] only guards the degenerate cases (no information: d_R -> inf).

The approach (``approach_ratio``; docs/planning.md "Table II: the approach"). The rule's step
shrinks with the *range* information (d_R ~ r^2), so from ~4 m in it is ~1 m and the mission walks
in with a dwell every metre, as a 1 m step would. The estimate says when that is needless: once
its spread is at most ``approach_ratio`` x the gap (distance to the estimate less the stand-off),
the leg heads straight for the estimate and ends ``approach_margin`` spreads outside the stand-off
sphere (capped by ``max_step_m``), where the next dwell's cones carry r^-4 more position
information per second than the far ones. The margin is there because a fit from two far views
can be off by more than its spread: a leg onto a wrong estimate's sphere can end next to the
source itself (measured: docs/planning.md). Until the spread is that small (a one-dwell
estimate's range is not), and once the leg would be no longer than the rule's step, the heading
search and the rule's step decide, as in the paper's planner.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gamma_loc.planning.fisher import trace_of_inverse

RANGE_RATE_IMAGED = "imaged"  # Q0 = imaged events/s at 1 m, from the dwells
RANGE_RATE_PLANNER = "planner"  # Q0 = the planner's (MissionConfig.q0 or its counts estimate)
RANGE_RATES = (RANGE_RATE_IMAGED, RANGE_RATE_PLANNER)


@dataclass(frozen=True)
class StepChoice:
    step_m: float  # what the planner uses
    d_range_m: float  # d_R (nan for a fixed step)
    d_bearing_m: float  # d_B (nan for a fixed step)


@dataclass(frozen=True)
class FixedStep:
    step_m: float = 2.0

    def __post_init__(self) -> None:
        if not 0.01 <= self.step_m <= 100.0:
            raise ValueError(f"fixed step must be in [0.01, 100] m, got {self.step_m}")

    def choose(self, t: int, info_range: np.ndarray, info_bearing: np.ndarray) -> StepChoice:
        return StepChoice(self.step_m, math.nan, math.nan)


@dataclass(frozen=True)
class AdaptiveStep:
    eta_r: float = 0.50
    eta_b: float = 0.15
    xi: float = 50.0
    alpha: float = 0.602
    min_step_m: float = 0.1
    max_step_m: float = 6.0
    # The units of the step's FIM_R (module docstring): Q0 from "imaged" events (online, from
    # the dwells) or the "planner"'s Q0; dt = info_time_s seconds, or 0 -> each dwell's duration.
    range_rate: str = RANGE_RATE_IMAGED
    info_time_s: float = 1.0
    # The approach (module docstring): once the estimate's spread is at most approach_ratio x
    # its gap (distance to the estimate less the stand-off), the leg heads straight for the
    # estimate and ends approach_margin spreads outside the stand-off (capped by max_step_m;
    # approach_extend False: the rule's step), if that is farther than the rule's step.
    # 0 = off (the paper's planner). 0.25 and 2 spreads: paired Table II studies, docs/planning.md.
    approach_ratio: float = 0.25
    approach_margin: float = 2.0
    approach_extend: bool = True
    # Near the estimate: no step longer than near_ratio x the distance to it (0 = off), so that
    # the views around the stand-off sphere are ~2 asin(near_ratio / 2) apart, not a fixed ~1 m.
    near_ratio: float = 0.0

    def __post_init__(self) -> None:
        if not (self.eta_r >= 0 and self.eta_b >= 0 and self.xi >= 0 and self.alpha >= 0):
            raise ValueError("eta_r, eta_b, xi and alpha must be >= 0")
        if not 0 < self.min_step_m <= self.max_step_m:
            raise ValueError("need 0 < min_step_m <= max_step_m")
        if self.range_rate not in RANGE_RATES:
            raise ValueError(f"range_rate must be one of {RANGE_RATES}, got {self.range_rate!r}")
        if not 0 <= self.info_time_s <= 3600:
            raise ValueError(f"info_time_s must be in [0, 3600] s, got {self.info_time_s}")
        if not all(
            0 <= v <= 100 for v in (self.approach_ratio, self.approach_margin, self.near_ratio)
        ):
            raise ValueError("approach_ratio, approach_margin and near_ratio must be in [0, 100]")

    def near_cap(self, step_m: float, distance_m: float) -> float:
        """The rule's step capped by ``near_ratio`` x the distance to the estimate."""
        if self.near_ratio <= 0 or not math.isfinite(distance_m):
            return step_m
        return max(self.min_step_m, min(step_m, self.near_ratio * distance_m))

    def approach_step(self, rule_step_m: float, gap_m: float, spread_m: float) -> float | None:
        """The straight approach leg's length, or None when the search should choose the heading:
        ``gap_m`` = distance to the estimate less the stand-off, ``spread_m`` its spread."""
        if not (self.approach_ratio > 0 and math.isfinite(spread_m)):
            return None
        leg = gap_m - self.approach_margin * spread_m
        if leg <= rule_step_m or spread_m > self.approach_ratio * gap_m:
            return None
        return min(leg, self.max_step_m) if self.approach_extend else rule_step_m

    def range_q0_dt(
        self, imaged_rate: float, planner_q0: float, durations: np.ndarray
    ) -> np.ndarray:
        """Q0 dt of each past dwell for the step's FIM_R, in this policy's units.

        ``imaged_rate``: imaged events/s at 1 m (<= 0 when no dwell reported imaged events: then
        the planner's Q0 stands in); ``planner_q0``: the planner's Q0 (photons/s at 1 m);
        ``durations``: the dwells' durations, s.
        """
        use_imaged = self.range_rate == RANGE_RATE_IMAGED and imaged_rate > 0
        q0 = imaged_rate if use_imaged else planner_q0
        dt = np.asarray(durations, dtype=np.float64)
        if self.info_time_s > 0:
            dt = np.full_like(dt, self.info_time_s)
        return q0 * dt

    def gain(self, t: int) -> float:
        """(1 + xi)^alpha / (t + 1 + xi)^alpha: 1 at t = 0, slowly decreasing."""
        return ((1.0 + self.xi) / (t + 1.0 + self.xi)) ** self.alpha

    def components(
        self, t: int, info_range: np.ndarray, info_bearing: np.ndarray
    ) -> tuple[float, float]:
        """(d_R, d_B) before averaging and clamping; inf where there is no information."""
        g = self.gain(t)
        tr_r = float(np.trace(info_range))
        tr_b_inv = float(trace_of_inverse(np.asarray(info_bearing)))
        d_r = g * tr_r ** (-self.eta_r) if tr_r > 0 else math.inf
        d_b = g * tr_b_inv ** (-self.eta_b) if math.isfinite(tr_b_inv) and tr_b_inv > 0 else 0.0
        return d_r, d_b

    def choose(self, t: int, info_range: np.ndarray, info_bearing: np.ndarray) -> StepChoice:
        d_r, d_b = self.components(t, info_range, info_bearing)
        step = min(max(0.5 * (d_r + d_b), self.min_step_m), self.max_step_m)
        return StepChoice(step, d_r, d_b)


StepPolicy = FixedStep | AdaptiveStep
