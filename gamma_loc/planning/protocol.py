"""The mission-core protocol: what every planning strategy offers its drivers.

A *mission core* is a pure state machine (no ROS, no clock of its own). Its drivers are the
``fim_planner`` node, the in-process loop (:func:`gamma_loc.planning.loop.run_mission`) and the
campaigns; all of them call exactly this::

    core = make_mission(strategy, settings)        # gamma_loc.planning.factory
    core.add_dwell(DwellObservation(...))          # after each dwell (imager output)
    core.set_estimates([SourceEstimate, ...])      # the source table (mapper output)
    decision = core.decide(now, camera_position)   # -> a goal, or a stop with its StopReason
    core.state_values()                            # the /mission/state key/values
    core.history() / core.restore(history)         # crash-safe restarts (planning.history)

Strategies: ``single`` (:class:`gamma_loc.planning.mission.Mission`, the paper's planner) and
``multi`` (:class:`gamma_loc.planning.multi.mission.MultiMission`, every source + exploration).
:class:`MissionBase` holds what they share: the dwell log, the progress figures, stopping and
the history.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from gamma_loc.estimation.table import SourceEstimate
from gamma_loc.planning.dwells import DwellObservation
from gamma_loc.planning.history import MissionHistory
from gamma_loc.planning.search import Candidate
from gamma_loc.planning.steps import StepChoice
from gamma_loc.planning.stop import StopReason
from gamma_loc.system_model.response import ResponseModel

# The /mission/state keys of every strategy (``phase`` and ``odom_distance_m`` come from the
# node; the rest from ``MissionCore.state_values``). single adds ``geometry_sd_m`` (the stop
# guard), ``d_range_m``, ``d_bearing_m``, ``q0``; multi adds ``sources``, ``sources_on_bounds``
# and ``observed_fraction`` (its ``spread_m`` is the largest position sigma served).
STATE_KEYS = (
    "phase",  # waiting | planning | moving | stopped
    "strategy",  # single | multi
    "waypoints",  # dwells made
    "dwell_s",  # total dwell time
    "distance_m",  # straight lines between dwell positions
    "odom_distance_m",  # path length integrated from /odom
    "elapsed_s",  # mission time (dwells + travel)
    "spread_m",  # spread of the targeted estimate (inf: none yet)
    "stop_reason",  # '' while running, else a StopReason
    "target_kind",  # single: map | triangulated | peak_ray | centre; multi: serve | explore
    *(f"{a}_{x}" for a in ("target", "goal") for x in "xyz"),
    "step_m",
    "decisions",
)


@dataclass(frozen=True)
class Decision:
    """The outcome of one ``decide``: a goal (camera position in map) or a stop."""

    stop: bool
    reason: str  # the StopReason, or what the goal aims at (a target kind, serve, explore)
    goal: np.ndarray | None = None
    target: np.ndarray | None = None  # the point the goal was chosen about
    step: StepChoice | None = None  # single: the step policy's choice (eq. 14-15)
    candidate: Candidate | None = None  # single: the heading search's result
    q0: float = math.nan  # photons/s at 1 m in use
    target_index: int = -1  # multi: the served source (index into the estimates given)
    step_m: float = math.nan  # the step taken towards the goal, m


@dataclass
class MissionProgress:
    """The figures every strategy reports (each adds its own)."""

    waypoints: int = 0  # dwells made
    dwell_s: float = 0.0
    distance_m: float = 0.0  # straight lines between dwell positions
    elapsed_s: float = 0.0  # mission time: dwells and travel
    decisions: int = 0
    target_kind: str = ""  # what the last goal aimed at
    stop_reason: str = ""  # '' while running, else a StopReason

    @property
    def stopped(self) -> bool:
        return bool(self.stop_reason)

    def as_dict(self) -> dict[str, float | int | str | bool]:
        return {**self.__dict__, "stopped": self.stopped}


class MissionCore(Protocol):
    """See the module docstring."""

    strategy: str
    # True: a dwell that began before the last goal went out is data about the old waypoint
    # and is kept (multi: free-moving slices); False: it is dropped (single).
    every_dwell_is_data: bool
    dwells: list[DwellObservation]
    estimates: list[SourceEstimate]
    decisions: list[Decision]
    state: MissionProgress

    @property
    def ready(self) -> bool:
        """False while a model the decision needs is missing (multi: the response model)."""
        ...

    def set_response(self, response: ResponseModel) -> None: ...

    def add_dwell(self, obs: DwellObservation) -> None: ...
    def set_estimates(self, estimates: Sequence[SourceEstimate]) -> None: ...
    def decide(self, now: float, camera_position: np.ndarray) -> Decision: ...
    def mission_time(self, clock_now: float) -> float: ...
    def state_values(self) -> dict[str, str]: ...
    def describe(self, decision: Decision) -> str: ...
    def summary(self) -> str: ...
    def history(self) -> MissionHistory: ...
    def restore(self, history: MissionHistory) -> None: ...


def select_isotope(estimates: Sequence[SourceEstimate], isotope: str) -> list[SourceEstimate]:
    """The table rows a mission of ``isotope`` works on ('' = any; a row of an unnamed window
    is kept), in table order (most confident first)."""
    return [e for e in estimates if not isotope or e.isotope in ("", isotope)]


def mission_phase(progress: MissionProgress, planning: bool) -> str:
    """``/mission/state`` phase: waiting | planning | moving | stopped."""
    if progress.stopped:
        return "stopped"
    if planning:
        return "planning"
    if progress.decisions and progress.decisions >= progress.waypoints:
        return "moving"
    return "waiting"


def _num(value: float) -> str:
    return repr(float(value))


class MissionBase:
    """Dwell log, progress, stopping and history shared by the strategies."""

    strategy = ""
    every_dwell_is_data = False

    def __init__(self, state: MissionProgress, start_time: float | None = None) -> None:
        self.dwells: list[DwellObservation] = []
        self.estimates: list[SourceEstimate] = []
        self.decisions: list[Decision] = []
        self.state = state
        self._start_time = start_time

    @property
    def start_time(self) -> float | None:
        return self._start_time

    @property
    def ready(self) -> bool:
        return True

    def set_response(self, response: ResponseModel) -> None:
        """The camera's response model, for the strategies that need one (others ignore it)."""

    @property
    def last_goal_decision(self) -> Decision | None:
        return next((d for d in reversed(self.decisions) if not d.stop), None)

    def add_dwell(self, obs: DwellObservation) -> None:
        pos = np.asarray(obs.position, dtype=float)
        if pos.shape != (3,) or not np.isfinite(pos).all():
            raise ValueError(f"dwell position must be 3 finite numbers, got {obs.position}")
        if self._start_time is None:
            self._start_time = obs.start
        st = self.state
        if self.dwells:
            st.distance_m += float(np.linalg.norm(pos - self.dwells[-1].position))
        self.dwells.append(obs)
        st.waypoints = len(self.dwells)
        st.dwell_s += obs.duration
        st.elapsed_s = max(st.elapsed_s, obs.end - self._start_time)

    def set_estimates(self, estimates: Sequence[SourceEstimate]) -> None:
        self.estimates = list(estimates)

    def mission_time(self, clock_now: float) -> float:
        """The ``now`` to decide at, from the driver's clock (single: that clock)."""
        return float(clock_now)

    def _advance_clock(self, now: float) -> None:
        if self._start_time is None:
            self._start_time = now
        self.state.elapsed_s = max(self.state.elapsed_s, now - self._start_time)

    def _stop(self, reason: StopReason) -> Decision:
        decision = Decision(True, reason)
        self.decisions.append(decision)
        self.state.stop_reason = reason
        return decision

    def _goal(self, decision: Decision) -> Decision:
        self.decisions.append(decision)
        self.state.target_kind = decision.reason
        return decision

    # --- /mission/state ---

    def state_values(self) -> dict[str, str]:
        """The key/values of ``/mission/state`` that the core knows (the node adds ``phase``
        and ``odom_distance_m``)."""
        st = self.state
        last = self.last_goal_decision
        nan3 = [math.nan] * 3
        target = nan3 if last is None or last.target is None else list(last.target)
        goal = nan3 if last is None or last.goal is None else list(last.goal)
        values = {
            "strategy": self.strategy,
            "waypoints": str(st.waypoints),
            "dwell_s": _num(st.dwell_s),
            "distance_m": _num(st.distance_m),
            "elapsed_s": _num(st.elapsed_s),
            "stop_reason": str(st.stop_reason),
            "target_kind": st.target_kind,
            "decisions": str(st.decisions),
            "step_m": _num(math.nan if last is None else last.step_m),
        }
        for axis, t, g in zip("xyz", target, goal, strict=True):
            values[f"target_{axis}"] = _num(t)
            values[f"goal_{axis}"] = _num(g)
        return values

    def describe(self, decision: Decision) -> str:
        """A decision in words, for the log."""
        if decision.stop:
            return (
                f"{decision.reason} after {self.state.waypoints} waypoints, {self._stop_detail()}"
            )
        return self._goal_detail(decision)

    def _stop_detail(self) -> str:
        return f"{self.state.dwell_s:.0f} s dwelling"

    def _goal_detail(self, decision: Decision) -> str:
        return f"{decision.reason}, step {decision.step_m:.2f} m"

    # --- history ---

    def history(self) -> MissionHistory:
        st = self.state
        return MissionHistory(
            strategy=self.strategy,
            dwells=list(self.dwells),
            decisions=st.decisions,
            stop_reason=StopReason.parse(st.stop_reason),
            start_time=self._start_time,
        )

    def restore(self, history: MissionHistory) -> None:
        """Replay a saved history into this fresh mission (ValueError: another strategy's)."""
        if history.strategy != self.strategy:
            raise ValueError(f"written by the {history.strategy!r} strategy")
        if self.dwells or self.decisions:
            raise ValueError("restore into a fresh mission only")
        if history.start_time is not None:
            self._start_time = float(history.start_time)
        for d in history.dwells:
            self.add_dwell(d)
        self.state.decisions = int(history.decisions)
        self._restored_decisions(int(history.decisions))
        if history.stop_reason:
            self._stop(history.stop_reason)

    def _restored_decisions(self, count: int) -> None:
        """Hook: decisions made before a restore (single: eq. 14-15's t goes on)."""
