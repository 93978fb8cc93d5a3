"""Time-stamped poses with vectorised interpolation (the camera pose at every event's time).

Odometry arrives at 10-50 Hz, events at hundreds per second: each event gets the pose
interpolated between the two odometry samples around its time (linear in position, slerp in
rotation, as :func:`gamma_loc.geometry.interpolate_pose`, but for whole arrays at once). Times
outside the buffer are clamped to its ends and reported, so that a caller can drop events that
arrived while the pose was unknown.
"""

from __future__ import annotations

import numpy as np

from gamma_loc.geometry import matrix_to_quaternion


def quaternions_to_matrices(q: np.ndarray) -> np.ndarray:
    """(n, 4) quaternions (x, y, z, w), any norm -> (n, 3, 3) rotations."""
    q = np.asarray(q, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    x, y, z, w = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    out = np.empty((len(q), 3, 3))
    out[:, 0, 0] = 1 - 2 * (y * y + z * z)
    out[:, 0, 1] = 2 * (x * y - z * w)
    out[:, 0, 2] = 2 * (x * z + y * w)
    out[:, 1, 0] = 2 * (x * y + z * w)
    out[:, 1, 1] = 1 - 2 * (x * x + z * z)
    out[:, 1, 2] = 2 * (y * z - x * w)
    out[:, 2, 0] = 2 * (x * z - y * w)
    out[:, 2, 1] = 2 * (y * z + x * w)
    out[:, 2, 2] = 1 - 2 * (x * x + y * y)
    return out


def slerp_batch(q0: np.ndarray, q1: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Spherical interpolation of unit quaternion pairs (n, 4) at fractions u (n,)."""
    d = np.einsum("ni,ni->n", q0, q1)
    q1 = np.where(d[:, None] < 0, -q1, q1)
    d = np.abs(d)
    out = np.empty_like(q0)
    near = d > 0.9995  # nearly equal: normalised lerp (slerp's sin ratio loses precision)
    uu = u[:, None]
    lerp = q0 + uu * (q1 - q0)
    out[near] = lerp[near]
    far = ~near
    if far.any():
        theta = np.arccos(np.clip(d[far], -1.0, 1.0))[:, None]
        s = np.sin(theta)
        out[far] = (
            np.sin((1 - uu[far]) * theta) * q0[far] + np.sin(uu[far] * theta) * q1[far]
        ) / s
    return out / np.linalg.norm(out, axis=1, keepdims=True)


class PoseBuffer:
    """Camera poses (4x4 ``T_map_camera``) at increasing times; see the module docstring.

    ``max_gap_s``: an event farther than this from the nearest pose sample (beyond the ends, or
    inside a gap of the odometry) counts as *unposed* in :meth:`at`.
    """

    def __init__(self, max_gap_s: float = 0.5) -> None:
        if not max_gap_s > 0:
            raise ValueError(f"max_gap_s must be > 0, got {max_gap_s}")
        self.max_gap_s = float(max_gap_s)
        self._t: list[float] = []
        self._p: list[np.ndarray] = []
        self._q: list[np.ndarray] = []
        self._cache: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None

    def __len__(self) -> int:
        return len(self._t)

    def add(self, t: float, pose: np.ndarray) -> bool:
        """Append a pose; out-of-order or non-finite samples are refused (returns False)."""
        pose = np.asarray(pose, dtype=np.float64)
        if pose.shape != (4, 4) or not np.isfinite(pose).all() or not np.isfinite(t):
            return False
        if self._t and t <= self._t[-1]:
            return False
        self._t.append(float(t))
        self._p.append(pose[:3, 3].copy())
        self._q.append(matrix_to_quaternion(pose[:3, :3]))
        self._cache = None
        return True

    def extend(self, times, poses) -> int:
        return sum(self.add(float(t), p) for t, p in zip(times, poses, strict=True))

    @classmethod
    def from_function(cls, pose_of_t, t0: float, t1: float, rate_hz: float = 20.0, **kw):
        """Sample a pose function t -> 4x4 at ``rate_hz`` over [t0, t1] (simulated odometry)."""
        buf = cls(**kw)
        n = max(2, int(np.ceil((t1 - t0) * rate_hz)) + 1)
        for t in np.linspace(t0, t1, n):
            buf.add(float(t), pose_of_t(float(t)))
        return buf

    def _arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if self._cache is None:
            self._cache = (np.asarray(self._t), np.asarray(self._p), np.asarray(self._q))
        return self._cache

    @property
    def times(self) -> np.ndarray:
        return self._arrays()[0]

    @property
    def span(self) -> tuple[float, float]:
        t = self.times
        return (float(t[0]), float(t[-1])) if t.size else (np.nan, np.nan)

    def trim_before(self, t: float) -> None:
        """Forget samples older than ``t`` (keeping one before it for interpolation)."""
        k = int(np.searchsorted(np.asarray(self._t), t)) - 1
        if k > 0:
            del self._t[:k], self._p[:k], self._q[:k]
            self._cache = None

    def at(self, times) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(positions (n, 3), rotations (n, 3, 3), posed (n,) bool) at ``times`` (n,)."""
        tq = np.atleast_1d(np.asarray(times, dtype=np.float64))
        t, p, q = self._arrays()
        n = tq.size
        if t.size == 0:
            return np.zeros((n, 3)), np.tile(np.eye(3), (n, 1, 1)), np.zeros(n, dtype=bool)
        if t.size == 1:
            posed = np.abs(tq - t[0]) <= self.max_gap_s
            rot = quaternions_to_matrices(np.repeat(q, n, axis=0))
            return np.repeat(p, n, axis=0), rot, posed
        k = np.clip(np.searchsorted(t, tq, side="right") - 1, 0, t.size - 2)
        t0, t1 = t[k], t[k + 1]
        u = np.clip((tq - t0) / (t1 - t0), 0.0, 1.0)
        pos = (1 - u)[:, None] * p[k] + u[:, None] * p[k + 1]
        rot = quaternions_to_matrices(slerp_batch(q[k], q[k + 1], u))
        nearest = np.minimum(np.abs(tq - t0), np.abs(tq - t1))
        inside = (tq >= t[0]) & (tq <= t[-1])
        gap_ok = (t1 - t0) <= 2 * self.max_gap_s
        posed = np.where(inside, gap_ok | (nearest <= self.max_gap_s), nearest <= self.max_gap_s)
        return pos, rot, posed

    def pose(self, t: float) -> np.ndarray:
        """4x4 pose at one time (clamped to the buffer's span)."""
        pos, rot, _ = self.at(np.array([t]))
        out = np.eye(4)
        out[:3, :3] = rot[0]
        out[:3, 3] = pos[0]
        return out
