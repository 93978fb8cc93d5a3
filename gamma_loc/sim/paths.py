"""Continuous robot motion for free-moving missions: a polyline driven at constant speed,
turning in place at the vertices, optionally back and forth (a patrol) for a time budget.

The robot faces its direction of travel (REP-103 yaw, roll = pitch = 0, as the simulated
robot of :mod:`gamma_loc.sim.robot`). :meth:`MotionPlan.camera_pose` is ``T_map_camera(t)`` for
the Monte Carlo camera; :meth:`MotionPlan.odometry` samples ``T_map_base_link`` as a robot's
odometry would (the imager then interpolates per event, as it does on a real robot).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from gamma_loc.geometry import make_pose, rpy_to_matrix


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


@dataclass(frozen=True)
class _Move:
    t0: float
    t1: float
    p0: np.ndarray
    p1: np.ndarray
    yaw0: float
    yaw1: float  # yaw0 + signed turn (unwrapped)


class MotionPlan:
    """A timeline of straight drives and in-place turns; see the module docstring."""

    def __init__(
        self,
        waypoints,
        speed: float,
        mount: np.ndarray | None = None,
        turn_rate: float = 1.0,
        t0: float = 0.0,
        back_and_forth: bool = False,
        duration: float | None = None,
        initial_yaw: float | None = None,
    ) -> None:
        wps = np.asarray(waypoints, dtype=np.float64).reshape(-1, 3)
        if len(wps) < 2:
            raise ValueError("a motion plan needs at least two waypoints")
        if not 0 < speed <= 100 or not turn_rate > 0:
            raise ValueError("speed must be in (0, 100] m/s and turn_rate > 0 rad/s")
        self.speed = float(speed)
        self.turn_rate = float(turn_rate)
        self.mount = np.eye(4) if mount is None else np.asarray(mount, dtype=np.float64)
        self.t0 = float(t0)
        route = [wps]
        if back_and_forth:
            if duration is None:
                raise ValueError("a back-and-forth patrol needs a duration")
            one_way = wps
            back = wps[::-1]
            # enough passes to fill the duration (each pass at least its driving time)
            length = float(np.linalg.norm(np.diff(wps, axis=0), axis=1).sum())
            passes = max(1, int(math.ceil(duration * speed / max(length, 1e-9))) + 1)
            route = [one_way] + [back if k % 2 == 0 else one_way for k in range(passes)]
            route = [route[0]] + [r[1:] for r in route[1:]]
        pts = np.concatenate(route)
        self.moves: list[_Move] = []
        t = self.t0
        d0 = pts[1] - pts[0]
        yaw = initial_yaw if initial_yaw is not None else math.atan2(d0[1], d0[0])
        for a, b in itertools.pairwise(pts):
            d = b - a
            if math.hypot(d[0], d[1]) > 1e-9:
                target = math.atan2(d[1], d[0])
                turn = _wrap(target - yaw)
                if abs(turn) > 1e-9:
                    dt = abs(turn) / self.turn_rate
                    self.moves.append(_Move(t, t + dt, a, a, yaw, yaw + turn))
                    t += dt
                    yaw = yaw + turn
            length = float(np.linalg.norm(d))
            if length > 0:
                dt = length / self.speed
                self.moves.append(_Move(t, t + dt, a, b, yaw, yaw))
                t += dt
        self.t_end = t if duration is None else min(t, self.t0 + float(duration))
        self._starts = np.array([m.t0 for m in self.moves])

    @property
    def duration(self) -> float:
        return self.t_end - self.t0

    def base_pose(self, t: float) -> np.ndarray:
        """4x4 T_map_base_link at time t (clamped to the plan)."""
        t = min(max(float(t), self.t0), self.t_end)
        k = int(
            np.clip(np.searchsorted(self._starts, t, side="right") - 1, 0, len(self.moves) - 1)
        )
        m = self.moves[k]
        u = 0.0 if m.t1 <= m.t0 else min(max((t - m.t0) / (m.t1 - m.t0), 0.0), 1.0)
        p = (1 - u) * m.p0 + u * m.p1
        yaw = (1 - u) * m.yaw0 + u * m.yaw1
        return make_pose(p, rpy_to_matrix(0.0, 0.0, yaw))

    def camera_pose(self, t: float) -> np.ndarray:
        return self.base_pose(t) @ self.mount

    def distance_m(self) -> float:
        total = 0.0
        for m in self.moves:
            if m.t0 >= self.t_end:
                break
            frac = 1.0 if m.t1 <= self.t_end else (self.t_end - m.t0) / (m.t1 - m.t0)
            total += frac * float(np.linalg.norm(m.p1 - m.p0))
        return total

    def odometry(self, rate_hz: float = 20.0) -> tuple[np.ndarray, np.ndarray]:
        """(times (n,), T_map_base_link poses (n, 4, 4)) sampled at ``rate_hz``."""
        n = max(2, int(math.ceil(self.duration * rate_hz)) + 1)
        times = np.linspace(self.t0, self.t_end, n)
        return times, np.array([self.base_pose(t) for t in times])
