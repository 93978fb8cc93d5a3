"""The multi-source mission behind the mission-core protocol (strategy ``multi``).

Dwells come in (:class:`~gamma_loc.planning.dwells.DwellObservation`, with the camera's
orientation: the coverage depends on it), the source table is handed over with
``set_estimates``, and :meth:`MultiMission.decide` updates the coverage of the space from the
dwells (sensitivity of the camera along them, :class:`CoverageMap`) and asks the planner to serve
the least certain source, explore, or stop. A free-moving imager's slices are dwells too: the
robot then never stops, and every slice is data (``every_dwell_is_data``). ``fim_planner`` with
``strategy: multi`` and the campaign :mod:`gamma_loc.eval.beyond_active` drive this same class.

Sources pinned to a face of the bounds, and table rows without a fitted activity (an occupancy
mapper's), are left out (:meth:`MultiMission.servable`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from gamma_loc.estimation.table import SourceEstimate
from gamma_loc.geometry.trajectory import Trajectory
from gamma_loc.planning.environment import Environment
from gamma_loc.planning.multi.coverage import CoverageMap
from gamma_loc.planning.multi.planner import SERVE, MultiSourceConfig, MultiSourcePlanner
from gamma_loc.planning.protocol import Decision, MissionBase, MissionProgress
from gamma_loc.system_model.response import ResponseModel


@dataclass(frozen=True)
class CoverageSettings:
    cell_m: float = 1.5
    activity_uci: float = 100.0  # a cell is observed when a source this strong there ...
    min_cones: float = 30.0  # ... would have given this many imaged events


@dataclass(frozen=True)
class MultiMissionConfig:
    planner: MultiSourceConfig
    environment: Environment  # where goals may go (bounds, obstacles, margin)
    bounds: np.ndarray  # (2, 3): the space to observe
    coverage: CoverageSettings = field(default_factory=CoverageSettings)
    edge_m: float = 0.05  # a source closer than this to a face of the bounds is not served
    isotope: str = "Cs-137"  # the response model's window: the sources' isotope

    def __post_init__(self) -> None:
        object.__setattr__(self, "bounds", np.asarray(self.bounds, dtype=float).reshape(2, 3))


@dataclass
class MultiState(MissionProgress):
    observed_fraction: float = 0.0
    max_sigma_m: float = math.inf
    sources: int = 0  # served (inside the bounds)
    on_bounds: int = 0  # fitted on a face of the bounds: left out


class MultiMission(MissionBase):
    """Serve every source, explore the unobserved; see the module docstring."""

    strategy = "multi"
    every_dwell_is_data = True

    def __init__(self, config: MultiMissionConfig, response: ResponseModel | None = None) -> None:
        super().__init__(MultiState())
        self.config = config
        self.state: MultiState
        self.response = response  # the camera's response in the sources' window
        self.planner = MultiSourcePlanner(config.planner, config.environment)
        cs = config.coverage
        self.coverage = CoverageMap(config.bounds, cs.cell_m, cs.activity_uci, cs.min_cones)

    @property
    def ready(self) -> bool:
        return self.response is not None

    def set_response(self, response: ResponseModel) -> None:
        self.response = response

    def mission_time(self, clock_now: float) -> float:
        """Mission time on the dwells' own clock (their stamps): the latest dwell's end."""
        return max((d.end for d in self.dwells), default=float(clock_now))

    @property
    def durations(self) -> np.ndarray:
        return np.maximum(np.array([d.end - d.start for d in self.dwells]), 1e-3)

    @property
    def positions(self) -> np.ndarray:
        return np.array([d.position for d in self.dwells]).reshape(-1, 3)

    def trajectory(self) -> Trajectory:
        """The camera's path so far: each dwell's pose, or its recorded path when it moved."""
        if all(d.path is None for d in self.dwells):
            return Trajectory.from_poses([d.pose for d in self.dwells], self.durations)
        parts = [
            Trajectory.from_poses([d.pose], [dt]) if d.path is None else d.path
            for d, dt in zip(self.dwells, self.durations, strict=True)
        ]
        return Trajectory.concatenate(parts)

    def servable(self, sources: list[SourceEstimate]) -> list[SourceEstimate]:
        """The sources not pinned to the faces of the bounds. The fit keeps positions inside
        the bounds; a "source" on a face is what the model cannot explain elsewhere (found in
        the node-graph mission: weak sources on the walls that no waypoint could make precise,
        chased until the time limit), not one the robot can localize."""
        bounds = self.config.bounds
        lo, hi = bounds[0] + self.config.edge_m, bounds[1] - self.config.edge_m
        return [s for s in sources if np.all(s.position > lo) and np.all(s.position < hi)]

    def decide(self, now: float, camera_position: np.ndarray) -> Decision:
        """The next goal (camera position in map), or a stop; ``now`` on the dwells' clock."""
        if self.state.stopped:
            return self.decisions[-1]
        if not self.dwells:
            raise ValueError("no dwell yet: nothing to decide on")
        if self.response is None:
            raise ValueError("no response model yet: nothing to decide with")
        self._advance_clock(now)
        self.coverage.update(self.trajectory(), self.response)
        fitted = [s for s in self.estimates if math.isfinite(s.activity_uci)]
        sources = self.servable(fitted)
        st = self.state
        d = self.planner.decide(
            np.asarray(camera_position, dtype=float),
            sources,
            self.positions,
            self.durations,
            self.coverage,
            st.elapsed_s,
        )
        st.decisions += 1
        st.sources = len(sources)
        st.on_bounds = len(fitted) - len(sources)
        st.observed_fraction = self.coverage.observed_fraction
        st.max_sigma_m = max((s.spread_m for s in sources), default=math.inf)
        if d.stop:
            return self._stop(d.reason)
        return self._goal(d)

    # --- reporting ---

    def state_values(self) -> dict[str, str]:
        st = self.state
        values = super().state_values()
        values.update(
            spread_m=repr(float(st.max_sigma_m)),
            sources=str(st.sources),
            sources_on_bounds=str(st.on_bounds),
            observed_fraction=repr(float(st.observed_fraction)),
        )
        return values

    def _sources_text(self) -> str:
        st = self.state
        bounds = f" + {st.on_bounds} on the bounds, left out" if st.on_bounds else ""
        return f"{st.sources} source(s){bounds}, observed {st.observed_fraction:.2f}"

    def _stop_detail(self) -> str:
        return f"{self._sources_text()}, largest sigma {self.state.max_sigma_m:.3f} m"

    def _goal_detail(self, decision: Decision) -> str:
        where = np.round(decision.target, 2).tolist()
        what = (
            f"serving source {decision.target_index} at {where}"
            if decision.reason == SERVE
            else f"exploring toward {where}"
        )
        return f"{what}, step {decision.step_m:.2f} m, {self._sources_text()}"

    def summary(self) -> str:
        cfg = self.config
        return (
            f"strategy multi ({cfg.isotope}), stop when every source is below "
            f"{cfg.planner.stop_sigma_m} m and the space is observed, or at "
            f"{cfg.planner.time_limit_s:.0f} s"
        )
