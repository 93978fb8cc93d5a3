"""Where the camera recorded, and for how long: the trajectory the sensitivity integrates over.

A :class:`Trajectory` is a list of pose samples with weights in *live seconds*: a dwell is one
sample weighted by its duration; a moving camera is sampled every ``step_s`` along its recording
intervals, each sample weighted by the time it stands for. The 3D reconstruction's sensitivity
of a point x is then sum_m w_m * eff(x | pose_m): expected imaged events per becquerel at x.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def live_intervals(times: np.ndarray, max_gap_s: float = 5.0) -> list[tuple[float, float]]:
    """Recording intervals inferred from event times: a gap longer than ``max_gap_s`` between
    consecutive events means the camera was not recording (or the stream was down). With the
    natural background (~5 events/s) a live camera never goes quiet for seconds."""
    t = np.sort(np.asarray(times, dtype=np.float64)[np.isfinite(times)])
    if t.size == 0:
        return []
    cut = np.flatnonzero(np.diff(t) > max_gap_s)
    starts = np.r_[t[0], t[cut + 1]]
    ends = np.r_[t[cut], t[-1]]
    return [(float(a), float(b)) for a, b in zip(starts, ends, strict=True) if b > a]


@dataclass
class Trajectory:
    positions: np.ndarray  # (m, 3) camera positions, map frame
    rotations: np.ndarray  # (m, 3, 3) camera -> map
    weights: np.ndarray  # (m,) live seconds each sample stands for

    def __post_init__(self) -> None:
        self.positions = np.ascontiguousarray(self.positions, dtype=np.float64).reshape(-1, 3)
        self.rotations = np.ascontiguousarray(self.rotations, dtype=np.float64).reshape(-1, 3, 3)
        self.weights = np.ascontiguousarray(self.weights, dtype=np.float64).reshape(-1)
        if not (len(self.positions) == len(self.rotations) == len(self.weights)):
            raise ValueError("trajectory arrays must have the same length")
        if np.any(self.weights < 0) or not np.isfinite(self.weights).all():
            raise ValueError("trajectory weights must be finite and >= 0")

    def __len__(self) -> int:
        return int(self.weights.size)

    @property
    def live_s(self) -> float:
        return float(self.weights.sum())

    @classmethod
    def empty(cls) -> Trajectory:
        return cls(np.zeros((0, 3)), np.zeros((0, 3, 3)), np.zeros(0))

    @classmethod
    def from_poses(cls, poses, durations) -> Trajectory:
        """Stationary dwells: one sample per 4x4 pose, weighted by its duration (s)."""
        p = np.asarray(poses, dtype=np.float64).reshape(-1, 4, 4)
        return cls(p[:, :3, 3], p[:, :3, :3], np.asarray(durations, dtype=np.float64))

    @classmethod
    def from_buffer(cls, buffer, intervals, step_s: float = 0.25) -> Trajectory:
        """Sample a :class:`~gamma_loc.geometry.poses.PoseBuffer` over recording intervals."""
        if not step_s > 0:
            raise ValueError(f"step_s must be > 0, got {step_s}")
        times, weights = [], []
        for a, b in intervals:
            if not b > a:
                continue
            n = max(1, int(np.ceil((b - a) / step_s)))
            edges = np.linspace(a, b, n + 1)
            times.append(0.5 * (edges[:-1] + edges[1:]))
            weights.append(np.diff(edges))
        if not times:
            return cls.empty()
        t = np.concatenate(times)
        pos, rot, _ = buffer.at(t)
        return cls(pos, rot, np.concatenate(weights))

    @classmethod
    def from_function(cls, pose_of_t, t0: float, t1: float, step_s: float = 0.25) -> Trajectory:
        """Sample a pose function t -> 4x4 over [t0, t1] (simulation truth)."""
        n = max(1, int(np.ceil((t1 - t0) / step_s)))
        edges = np.linspace(t0, t1, n + 1)
        mids = 0.5 * (edges[:-1] + edges[1:])
        poses = np.array([pose_of_t(float(t)) for t in mids])
        return cls(poses[:, :3, 3], poses[:, :3, :3], np.diff(edges))

    @staticmethod
    def concatenate(parts: list[Trajectory]) -> Trajectory:
        parts = [p for p in parts if len(p)]
        if not parts:
            return Trajectory.empty()
        return Trajectory(
            np.concatenate([p.positions for p in parts]),
            np.concatenate([p.rotations for p in parts]),
            np.concatenate([p.weights for p in parts]),
        )

    def path_length_m(self) -> float:
        if len(self) < 2:
            return 0.0
        return float(np.linalg.norm(np.diff(self.positions, axis=0), axis=1).sum())
