"""A multi-source mission without ROS: the dwells so far, what they observed, the next decision.

``fim_planner`` with ``strategy: multi`` is a thin shell around :class:`MultiMission`, as the
campaign (:mod:`gamma_loc.eval.beyond_active`) is around :class:`MultiSourcePlanner`: dwells
(camera pose, start, end) come in, the mapper's fitted sources are handed to :meth:`decide`,
which updates the coverage of the space from the dwells (sensitivity of the camera along them,
:class:`CoverageMap`) and asks the planner to serve the least certain source, explore, or stop.
A free-moving imager's slices are dwells too: the robot then never stops, and every slice is a
new decision. The history round-trips through JSON for crash-safe restarts.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from gamma_loc.estimation.apsl import FittedSource
from gamma_loc.geometry.trajectory import Trajectory
from gamma_loc.planning.environment import Environment
from gamma_loc.planning.multi.coverage import CoverageMap
from gamma_loc.planning.multi.planner import MultiDecision, MultiSourceConfig, MultiSourcePlanner
from gamma_loc.system_model.response import ResponseModel


@dataclass(frozen=True)
class CoverageSettings:
    cell_m: float = 1.5
    activity_uci: float = 100.0  # a cell is observed when a source this strong there ...
    min_cones: float = 30.0  # ... would have given this many imaged events


@dataclass
class MultiState:
    waypoints: int = 0
    dwell_s: float = 0.0
    distance_m: float = 0.0
    elapsed_s: float = 0.0
    decisions: int = 0
    stop_reason: str = ""
    observed_fraction: float = 0.0
    max_sigma_m: float = math.inf
    sources: int = 0  # served (inside the bounds)
    on_bounds: int = 0  # fitted on a face of the bounds: left out
    last: MultiDecision | None = None

    @property
    def stopped(self) -> bool:
        return bool(self.stop_reason)


@dataclass
class MultiMission:
    config: MultiSourceConfig
    environment: Environment  # where goals may go (bounds, obstacles, margin)
    bounds: np.ndarray  # (2, 3): the space to observe
    response: ResponseModel  # the camera's response in the window of the sources' isotope
    coverage_settings: CoverageSettings = field(default_factory=CoverageSettings)
    edge_m: float = 0.05  # a source closer than this to a face of the bounds is not served

    def __post_init__(self) -> None:
        self.bounds = np.asarray(self.bounds, dtype=float).reshape(2, 3)
        self.planner = MultiSourcePlanner(self.config, self.environment)
        cs = self.coverage_settings
        self.coverage = CoverageMap(self.bounds, cs.cell_m, cs.activity_uci, cs.min_cones)
        self.poses: list[np.ndarray] = []  # camera 4x4 per dwell
        self.starts: list[float] = []
        self.ends: list[float] = []
        self.state = MultiState()

    # --- inputs ----------------------------------------------------------------------------

    def add_dwell(self, camera_pose: np.ndarray, start: float, end: float) -> None:
        pose = np.asarray(camera_pose, dtype=float).reshape(4, 4)
        if self.poses:
            self.state.distance_m += float(np.linalg.norm(pose[:3, 3] - self.poses[-1][:3, 3]))
        self.poses.append(pose.copy())
        self.starts.append(float(start))
        self.ends.append(float(end))
        self.state.waypoints = len(self.poses)
        self.state.dwell_s += max(0.0, float(end) - float(start))

    @property
    def durations(self) -> np.ndarray:
        return np.maximum(np.asarray(self.ends) - np.asarray(self.starts), 1e-3)

    @property
    def positions(self) -> np.ndarray:
        return np.array([p[:3, 3] for p in self.poses]).reshape(-1, 3)

    # --- deciding --------------------------------------------------------------------------

    def servable(self, sources: list[FittedSource]) -> list[FittedSource]:
        """The sources not pinned to the faces of the bounds. The fit keeps positions inside
        the bounds; a "source" on a face is what the model cannot explain elsewhere (found in
        the node-graph mission: weak sources on the walls that no waypoint could make precise,
        chased until the time limit), not one the robot can localize."""
        lo, hi = self.bounds[0] + self.edge_m, self.bounds[1] - self.edge_m
        return [s for s in sources if np.all(s.position > lo) and np.all(s.position < hi)]

    def decide(self, now: float, camera_position, sources: list[FittedSource]) -> MultiDecision:
        """The next goal (camera position in map), or a stop; ``now`` on the dwells' clock.
        Sources on the faces of the bounds are left out (:meth:`servable`)."""
        if self.state.stopped:
            return self.state.last or MultiDecision(True, self.state.stop_reason)
        if not self.poses:
            raise ValueError("no dwell yet: nothing to decide on")
        self.state.elapsed_s = max(0.0, float(now) - self.starts[0])
        traj = Trajectory.from_poses(self.poses, self.durations)
        self.coverage.update(traj, self.response)
        given = len(sources)
        sources = self.servable(sources)
        d = self.planner.decide(
            np.asarray(camera_position, dtype=float),
            sources,
            self.positions,
            self.durations,
            self.coverage,
            self.state.elapsed_s,
        )
        st = self.state
        st.decisions += 1
        st.last = d
        st.sources = len(sources)
        st.on_bounds = given - len(sources)
        st.observed_fraction = self.coverage.observed_fraction
        st.max_sigma_m = max((s.position_sigma_m for s in sources), default=math.inf)
        if d.stop:
            st.stop_reason = d.reason
        return d

    # --- persistence -----------------------------------------------------------------------

    def to_json(self) -> dict:
        st = self.state
        return {
            "strategy": "multi",
            "poses": [p.tolist() for p in self.poses],
            "starts": self.starts,
            "ends": self.ends,
            "decisions": st.decisions,
            "stop_reason": st.stop_reason,
        }

    def restore(self, data: dict) -> None:
        """Dwells and stop reason of :meth:`to_json` (the planner's hysteresis starts afresh)."""
        if data.get("strategy") != "multi":
            raise ValueError("not a multi-source mission history")
        poses, starts, ends = data["poses"], data["starts"], data["ends"]
        if not (len(poses) == len(starts) == len(ends)):
            raise ValueError("poses, starts and ends differ in length")
        for p, a, b in zip(poses, starts, ends, strict=True):
            self.add_dwell(np.asarray(p, dtype=float), float(a), float(b))
        self.state.decisions = int(data.get("decisions", 0))
        self.state.stop_reason = str(data.get("stop_reason", ""))


def fitted_sources(
    positions: np.ndarray,
    covariances: np.ndarray,
    activities: np.ndarray,
    isotopes: list[str],
) -> list[FittedSource]:
    """FittedSources from the mapper's published arrays: (k, 3) positions, (k, 4, 4) covariances
    over x, y, z and activity, (k, 2) activity and its sigma (uCi), k isotope names."""
    pos = np.asarray(positions, dtype=float).reshape(-1, 3)
    k = len(pos)
    cov = np.asarray(covariances, dtype=float).reshape(k, 4, 4)
    act = np.asarray(activities, dtype=float).reshape(k, 2)
    if len(isotopes) != k:
        raise ValueError(f"{len(isotopes)} isotope names for {k} sources")
    return [
        FittedSource(pos[j].copy(), float(act[j, 0]), cov[j].copy(), isotopes[j]) for j in range(k)
    ]
