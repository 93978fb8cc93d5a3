"""When the mapper's voxel cloud goes on the wire: only when it changed, at most once per period.

A voxel cloud is the one gamma_loc topic that can outgrow a radio link (``max_published_voxels``
x 16 bytes per update; docs/ros.md, "Two hosts"). ``VoxelThrottle`` bounds it to
``16 x max_published_voxels / min_period_s`` bytes per second: the first cloud after a quiet
period goes out at once, later ones inside the period wait and only the newest of them is sent
when it ends (a trailing edge, so the last map always arrives), and a cloud equal to the last
one sent is not sent again. The source table is not throttled: it is small and the planner
needs it at once.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass
class VoxelThrottle:
    min_period_s: float = 0.0  # 0: every changed cloud at once
    change_only: bool = False  # the node's default; config/radiation_mapper.yaml turns it on
    last_sent_at: float | None = None
    sent: int = 0
    skipped_unchanged: int = 0
    superseded: int = 0  # deferred clouds replaced by a newer one before their turn
    _last: np.ndarray | None = None
    _pending: tuple[np.ndarray, Any] | None = None
    _lock: threading.Lock = field(default_factory=threading.Lock)

    def offer(self, points: np.ndarray, stamp: Any, now: float) -> tuple[np.ndarray, Any] | None:
        """The (points, stamp) to publish now, or None (unchanged, or deferred to ``due``)."""
        with self._lock:
            if self.change_only and self._same_as_last(points):
                self.skipped_unchanged += 1
                if self._pending is not None:  # back to what was sent: nothing left to send
                    self._pending = None
                    self.superseded += 1
                return None
            if self._in_period(now):
                if self._pending is not None:
                    self.superseded += 1
                self._pending = (points, stamp)
                return None
            self._pending = None
            return self._sent(points, stamp, now)

    def due(self, now: float) -> tuple[np.ndarray, Any] | None:
        """A deferred cloud whose period is over (call it from a timer), else None."""
        with self._lock:
            if self._pending is None or self._in_period(now):
                return None
            points, stamp = self._pending
            self._pending = None
            return self._sent(points, stamp, now)

    @property
    def pending(self) -> bool:
        return self._pending is not None

    def budget_bytes_per_s(self, max_voxels: int, bytes_per_voxel: int = 16) -> float:
        """The most voxel bytes per second this throttle lets through (inf without a period)."""
        if self.min_period_s <= 0:
            return float("inf")
        return max_voxels * bytes_per_voxel / self.min_period_s

    def _in_period(self, now: float) -> bool:
        return (
            self.min_period_s > 0
            and self.last_sent_at is not None
            and 0.0 <= now - self.last_sent_at < self.min_period_s
        )  # a clock that went back (a replay restarted) starts afresh

    def _same_as_last(self, points: np.ndarray) -> bool:
        last = self._last
        return last is not None and last.shape == points.shape and np.array_equal(last, points)

    def _sent(self, points: np.ndarray, stamp: Any, now: float) -> tuple[np.ndarray, Any]:
        self._last = points.copy()
        self.last_sent_at = now
        self.sent += 1
        return points, stamp


class ThrottledVoxelPublisher:
    """A voxel-cloud publisher behind a ``VoxelThrottle``: ``publish`` offers a cloud, ``flush``
    (a timer's callback) sends a deferred one when its period is over. ``now`` is the node's
    clock in seconds (simulated time on ``use_sim_time``)."""

    def __init__(self, publisher: Any, throttle: VoxelThrottle, now, frame_id: str) -> None:
        self.publisher, self.throttle, self.now, self.frame_id = publisher, throttle, now, frame_id

    def publish(self, points: np.ndarray, stamp: Any) -> bool:
        return self._send(self.throttle.offer(points, stamp, self.now()))

    def flush(self) -> bool:
        return self._send(self.throttle.due(self.now()))

    def _send(self, ready: tuple[np.ndarray, Any] | None) -> bool:
        from msg_adapters.pointcloud import array_to_pointcloud2

        if ready is None:
            return False
        points, stamp = ready
        self.publisher.publish(array_to_pointcloud2(points, frame_id=self.frame_id, stamp=stamp))
        return True
