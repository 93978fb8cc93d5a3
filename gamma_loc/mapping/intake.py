"""Inputs on their way to a mapper core: a FIFO and one thread that applies them (no ROS).

A node's subscription callbacks must return at once: a ROS 2 subscription keeps the last
``depth`` messages and overwrites older ones its executor has not taken yet, so a callback that
builds cones, or waits for a core's lock while a fit runs, loses events (the node graph at 10x
simulated time sends 100 event batches a wall second). :class:`InputQueue` takes events and poses
as they come (an append) and applies them to the core in arrival order on its own thread, where
the cone building happens. :meth:`InputQueue.wait_drained` lets an update first take everything
that has come in. The queue is bounded (``max_items``); what does not fit is counted and said.
"""

from __future__ import annotations

import threading
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

MAX_ITEMS = 200_000  # event batches + poses; ~30 min of a 10x graph, far beyond a stall
# An update waits this long (wall s) for what came in before it: the queue normally holds
# milliseconds of work; a longer backlog is logged and the update goes on with what is applied.
DRAIN_WAIT_S = 30.0


@dataclass
class IntakeCounts:
    received: int = 0  # items put
    applied: int = 0  # items the core took
    failed: int = 0  # items the core refused (an exception), each logged
    dropped: int = 0  # items refused because the queue was full
    discarded: int = 0  # items waiting when the map was reset

    def line(self) -> str:
        return (
            f"{self.received} received, {self.applied} applied, {self.failed} failed, "
            f"{self.dropped} dropped (queue full), {self.received - self.settled} waiting"
        )

    @property
    def settled(self) -> int:
        return self.applied + self.failed + self.dropped + self.discarded


class InputQueue:
    """Events and poses for ``apply_events(hits)`` / ``apply_pose(t, T)``, applied in order."""

    def __init__(
        self,
        apply_events: Callable[[np.ndarray], None],
        apply_pose: Callable[[float, np.ndarray], None],
        on_error: Callable[[str], object] = print,
        max_items: int = MAX_ITEMS,
    ) -> None:
        self._apply = {"events": apply_events, "pose": apply_pose}
        self._on_error = on_error
        self._items: deque[tuple] = deque()
        self._max = int(max_items)
        self._cond = threading.Condition()
        self._stopping = False
        self.counts = IntakeCounts()
        self._thread = threading.Thread(target=self._run, name="mapper-intake", daemon=True)

    def start(self) -> None:
        self._thread.start()

    # --- producers (callbacks: never block beyond the append) ---

    def put_events(self, hits: np.ndarray) -> bool:
        return self._put(("events", hits))

    def put_pose(self, t: float, t_map_base: np.ndarray) -> bool:
        return self._put(("pose", float(t), t_map_base))

    def _put(self, item: tuple) -> bool:
        with self._cond:
            self.counts.received += 1
            if len(self._items) >= self._max:
                self.counts.dropped += 1
                return False
            self._items.append(item)
            self._cond.notify_all()
        return True

    # --- the consumer ---

    def _run(self) -> None:
        while True:
            with self._cond:
                while not self._items and not self._stopping:
                    self._cond.wait()
                if not self._items:  # stopping, and all applied
                    return
                item = self._items.popleft()
            self._apply_one(item)

    def _apply_one(self, item: tuple) -> None:
        kind, *args = item
        try:
            self._apply[kind](*args)
            ok = True
        except Exception as err:  # a bad batch must not end the intake
            ok = False
            self._on_error(f"{kind} input refused: {type(err).__name__}: {err}")
        with self._cond:
            if ok:
                self.counts.applied += 1
            else:
                self.counts.failed += 1
            self._cond.notify_all()

    def wait_drained(self, timeout: float = DRAIN_WAIT_S) -> bool:
        """Wait until every item received before this call is applied (or failed); False when
        ``timeout`` ran out first (or the thread is not running)."""
        with self._cond:
            target = self.counts.received
            if not self._thread.is_alive():
                return self.counts.settled >= target
            return self._cond.wait_for(lambda: self.counts.settled >= target, timeout)

    @property
    def backlog(self) -> int:
        with self._cond:
            return len(self._items)

    def clear(self) -> None:
        """Forget what waits (a map reset); the counts stay."""
        with self._cond:
            self.counts.discarded += len(self._items)
            self._items.clear()
            self._cond.notify_all()

    def close(self, timeout: float = 10.0) -> None:
        """Apply what waits (up to ``timeout``), then end the thread."""
        with self._cond:
            self._stopping = True
            self._cond.notify_all()
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join(timeout)
