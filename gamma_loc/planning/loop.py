"""The in-process mission loop: sensor (camera -> imaging -> map) -> mission core -> robot.

No DDS, and no simulator of its own: the robot is anything with ``pose()`` (4x4 T_map_base)
and ``drive_to(goal) -> seconds``; the sensor is anything with
``dwell(camera_pose, start) -> (DwellObservation, [SourceEstimate, ...])``: it stands the camera
at ``camera_pose`` from time ``start``, images, updates its map and returns the dwell and the
source table (most confident first). A sensor that records while the robot drives (a free-moving
camera) also has ``travel(robot, base_goal, start)`` with the same return: it drives the robot
there itself, and the leg is the next dwell. The campaigns plug the Monte Carlo camera, the
imager and the mapper (or the fit) in there; tests plug simpler sensors. Any mission core of
:mod:`gamma_loc.planning.protocol` runs in it, exactly as the ``fim_planner`` node drives it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from gamma_loc.estimation.table import SourceEstimate
from gamma_loc.planning.dwells import DwellObservation
from gamma_loc.planning.protocol import Decision, MissionCore


class Robot(Protocol):
    def pose(self) -> np.ndarray: ...
    def drive_to(self, goal: np.ndarray) -> float: ...


Sensed = tuple[DwellObservation, list[SourceEstimate]]


class DwellSensor(Protocol):
    def dwell(self, camera_pose: np.ndarray, start: float) -> Sensed: ...


class TravellingSensor(DwellSensor, Protocol):
    def travel(self, robot: Robot, base_goal: np.ndarray, start: float) -> Sensed: ...


@dataclass
class MissionResult:
    stop_reason: str
    waypoints: np.ndarray  # (K, 3) dwell positions, in order
    estimates: list[SourceEstimate]  # the last source table the mission saw
    state: dict
    decisions: list[Decision] = field(default_factory=list)
    end_time: float = 0.0

    @property
    def estimate(self) -> SourceEstimate | None:
        """The most confident source (what the single-source mission aimed at)."""
        return self.estimates[0] if self.estimates else None

    def error_m(self, truth: np.ndarray) -> float:
        if self.estimate is None:
            return float("inf")
        return float(np.linalg.norm(np.asarray(self.estimate.position) - np.asarray(truth)))


def run_mission(
    mission: MissionCore,
    robot: Robot,
    sensor: DwellSensor,
    camera_mount: np.ndarray | None = None,
    start_time: float = 0.0,
    on_dwell: Callable[[MissionCore, Decision], None] | None = None,
    record_while_driving: bool = False,
) -> MissionResult:
    """Dwell, update, decide, drive; until the mission stops. Returns what happened.

    With ``record_while_driving`` the sensor's ``travel`` makes each leg after the first look a
    dwell (the robot never stands still to record)."""
    mount = np.eye(4) if camera_mount is None else np.asarray(camera_mount, dtype=float)
    t = start_time
    obs, estimates = sensor.dwell(robot.pose() @ mount, t)
    while True:
        t = max(t, obs.end)
        mission.add_dwell(obs)
        mission.set_estimates(estimates)
        decision = mission.decide(t, (robot.pose() @ mount)[:3, 3])
        if on_dwell is not None:
            on_dwell(mission, decision)
        if decision.stop:
            break
        assert decision.goal is not None
        # The planner plans camera positions; the robot carries the camera at its mount offset
        # (taken at the current yaw: exact for a zero or vertical offset, cm-level otherwise).
        base_goal = decision.goal - mount[:3, 3]
        if record_while_driving:
            obs, estimates = sensor.travel(robot, base_goal, t)  # type: ignore[attr-defined]
        else:
            t += robot.drive_to(base_goal)
            obs, estimates = sensor.dwell(robot.pose() @ mount, t)
    return MissionResult(
        stop_reason=str(mission.state.stop_reason),
        waypoints=np.array([d.position for d in mission.dwells]),
        estimates=list(mission.estimates),
        state=mission.state.as_dict(),
        decisions=list(mission.decisions),
        end_time=t,
    )
