"""Trajectory shape figures (the paper's Fig. 4 behaviour, measured) and oracle trajectories.

``approach_metrics`` measures how directly a waypoint sequence approaches a source:

- ``radial_efficiency``: (d_0 - d_k) / path length until the path first comes within
  ``near_m`` of the source; 1 is a straight line at the source, 0 is a circle around it;
- ``swept_deg_per_m``: angle swept around the source per metre of radial approach (circling);
- ``mean_turn_deg``: mean heading change between consecutive steps.

``oracle_trajectory`` runs the real :class:`Mission` with the true source as its estimate and
noise-free dwells of a fixed duration: the FIM-optimal trajectory of Fig. 4 / Fig. 5.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gamma_loc.planning.mission import DwellObservation, Mission, MissionConfig, SourceEstimate


@dataclass(frozen=True)
class ApproachMetrics:
    steps: int
    path_m: float
    radial_efficiency: float
    swept_deg_per_m: float
    mean_turn_deg: float
    final_distance_m: float
    closest_m: float


def approach_metrics(waypoints: np.ndarray, source: np.ndarray, near_m: float = 3.0):
    p = np.asarray(waypoints, dtype=float)
    r = p - np.asarray(source, dtype=float)
    d = np.linalg.norm(r, axis=1)
    near = np.flatnonzero(d < near_m)
    k = int(near[0]) if len(near) else len(p) - 1
    seg = np.diff(p[: k + 1], axis=0)
    length = np.linalg.norm(seg, axis=1)
    path = float(length.sum())
    u = r / d[:, None]
    swept = np.degrees(np.arccos(np.clip(np.sum(u[1 : k + 1] * u[:k], axis=1), -1, 1))).sum()
    approach = float(d[0] - d[k])
    moving = length > 1e-12
    h = seg[moving] / length[moving, None]
    turn = np.degrees(np.arccos(np.clip(np.sum(h[1:] * h[:-1], axis=1), -1, 1)))
    return ApproachMetrics(
        steps=k,
        path_m=path,
        radial_efficiency=approach / path if path > 0 else 0.0,
        swept_deg_per_m=float(swept / approach) if approach > 0 else float("inf"),
        mean_turn_deg=float(turn.mean()) if len(turn) else 0.0,
        final_distance_m=float(d[-1]),
        closest_m=float(d.min()),
    )


def oracle_trajectory(
    config: MissionConfig,
    start: np.ndarray,
    source: np.ndarray,
    q0: float,
    dwell_s: float = 30.0,
    max_path_m: float = 40.0,
    max_waypoints: int = 400,
    imaged_rate: float = 0.0,
    min_cones: int = 0,
) -> tuple[np.ndarray, Mission]:
    """Waypoints (K, 3) of the mission run with a perfectly known source, and the mission.

    ``imaged_rate`` (imaged events/s at 1 m, 0 = none reported) sets each dwell's
    ``imaged_events``; with ``min_cones`` > 0 a dwell lasts until that many imaged events are
    expected (at least ``dwell_s``), as the camera's dwell policy does.
    """
    mission = Mission(config, start_time=0.0)
    s = np.asarray(source, dtype=float)
    p = np.asarray(start, dtype=float)
    t = 0.0
    truth = SourceEstimate(s, float("inf"))  # never "converged": the shape is what we look at
    for _ in range(max_waypoints):
        r2 = max(float(np.sum((p - s) ** 2)), 1e-9)
        dt = dwell_s
        if min_cones > 0 and imaged_rate > 0:
            dt = max(dwell_s, min_cones * r2 / imaged_rate)
        counts = int(round(q0 * dt / r2))
        imaged = int(round(imaged_rate * dt / r2))
        mission.add_dwell(DwellObservation(p.copy(), t, t + dt, counts, s - p, imaged))
        mission.set_estimates([truth])
        t += dt
        decision = mission.decide(t, p)
        if decision.stop or mission.state.distance_m >= max_path_m:
            break
        assert decision.goal is not None
        p = decision.goal
    return np.array([d.position for d in mission.dwells]), mission
