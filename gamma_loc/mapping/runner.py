"""A mapper core at work: its snapshot file, its input queue and one thread that runs its updates.

:class:`MapperRunner` is what the ``radiation_mapper`` node drives (and what a test drives without
ROS, no ROS here): dwells go straight to the core (an append); events and poses go through
:attr:`MapperRunner.intake` (:class:`gamma_loc.mapping.intake.InputQueue`: cones are built on its
thread, never on the caller's), and an update first waits for what has come in.
:meth:`MapperRunner.wake` asks for an update, and requests
made while one runs lead to one more run after it, not one each, so nothing queues without bound.
After an update that changed the map the runner writes the snapshot and calls ``publish``.
:meth:`MapperRunner.close` lets the running update finish, ends the thread and writes what no
snapshot holds yet.
"""

from __future__ import annotations

import statistics
import threading
import time
from collections import deque
from collections.abc import Callable
from pathlib import Path
from typing import Protocol

from gamma_loc.mapping.intake import DRAIN_WAIT_S, InputQueue
from gamma_loc.mapping.protocol import MapperCore, SnapshotError, SnapshotMismatchError


class Log(Protocol):  # rclpy's node logger and logging.Logger both fit
    def info(self, msg: str) -> object: ...

    def warning(self, msg: str) -> object: ...

    def error(self, msg: str) -> object: ...


class UpdateTimes:
    """How long updates took and how far apart they started (the last ``keep`` of each): the
    figures that say whether the mapper keeps to its update period."""

    def __init__(self, keep: int = 10_000) -> None:
        self.count = 0
        self.durations: deque[float] = deque(maxlen=keep)
        self.intervals: deque[float] = deque(maxlen=keep)  # start to start
        self._last_start: float | None = None

    def add(self, start: float, duration: float) -> float | None:
        """Record one update; returns the time since the previous one started (None: first)."""
        gap = None if self._last_start is None else start - self._last_start
        self._last_start = start
        self.count += 1
        self.durations.append(duration)
        if gap is not None:
            self.intervals.append(gap)
        return gap

    def line(self) -> str:
        if not self.count:
            return "no updates"
        d = self.durations
        out = f"{self.count} updates, {statistics.median(d):.2f} s median / {max(d):.2f} s max"
        if self.intervals:
            i = self.intervals
            out += f", {statistics.median(i):.1f} s median / {max(i):.1f} s max apart"
        return out


class MapperRunner:
    def __init__(
        self,
        core: MapperCore,
        snapshot: str | Path | None,
        log: Log,
        publish: Callable[[], None] = lambda: None,
        extra: dict | None = None,
    ) -> None:
        self.core = core
        self.snapshot = core.snapshot_file(snapshot) if snapshot else None
        self.log = log
        self.publish = publish
        self.extra = extra or {}
        self._wake = threading.Event()
        self._stopping = False
        self.busy = False
        self.skipped_periods = 0  # periodic triggers that found an update still running
        self.times = UpdateTimes()
        self._busy_since = 0.0
        self._thread = threading.Thread(target=self._run, name="mapper-update", daemon=True)
        self.intake = InputQueue(
            lambda hits: core.add_events(hits), lambda t, pose: core.add_pose(t, pose), log.error
        )
        self.drain_wait_s = DRAIN_WAIT_S

    def start(self) -> None:
        self.intake.start()
        self._thread.start()

    def alive(self) -> bool:
        return self._thread.is_alive()

    # --- snapshots ---

    def restore(self) -> bool:
        """Reload the snapshot; a missing, unreadable or mismatched one is logged, not raised."""
        if self.snapshot is None:
            return False
        try:
            return self.core.load(self.snapshot)
        except SnapshotMismatchError as err:
            self.log.warning(str(err))
        except SnapshotError as err:
            self.log.error(f"ignoring snapshot: {err}")
        return False

    def save(self) -> float:
        """Write the snapshot now; the seconds it took (0 when disabled). Raises OSError."""
        if self.snapshot is None:
            return 0.0
        t0 = time.perf_counter()
        self.core.save(self.snapshot, extra=self.extra)
        return time.perf_counter() - t0

    def reset(self) -> str | None:
        """Forget everything and save the empty map; the error, if the save failed."""
        self.intake.clear()
        self.core.reset()
        try:
            self.save()
        except OSError as err:
            return f"snapshot {self.snapshot} not written: {err}"
        finally:
            self.publish()
        return None

    # --- updates (worker thread) ---

    def wake(self) -> None:
        self._wake.set()

    def tick(self) -> None:
        """The periodic trigger (cores with ``update_period_s``): update if there is new input
        and no update is running. A period that finds an update still running is skipped, with
        the reason logged once per update: the next update takes all input so far, so a slow
        update delays the map but never builds a queue."""
        if not self.core.dirty:
            return
        if self.busy:
            self.skipped_periods += 1
            if self.skipped_periods == 1:
                running = time.monotonic() - self._busy_since
                self.log.info(
                    f"update period skipped: the update started {running:.1f} s ago is still "
                    "running; the next one takes all input so far"
                )
            return
        self._wake.set()

    def _run(self) -> None:
        while True:
            self._wake.wait()
            self._wake.clear()
            if self._stopping:
                return
            self._busy_since = time.monotonic()
            self.busy = True
            try:
                self.update_once()
            finally:
                self.busy = False
                if self.skipped_periods:
                    took = time.monotonic() - self._busy_since
                    self.log.info(
                        f"update took {took:.1f} s: {self.skipped_periods} update period(s) "
                        "skipped while it ran"
                    )
                    self.skipped_periods = 0

    def update_once(self) -> None:
        start = time.monotonic()
        if not self.intake.wait_drained(self.drain_wait_s):
            self.log.warning(
                f"inputs still queued after {self.drain_wait_s:g} s ({self.intake.backlog} "
                "waiting): this update goes on without them"
            )
        try:
            report = self.core.update()
        except Exception as err:  # a bad update must not end the mapper
            self.log.error(f"update failed: {type(err).__name__}: {err}")
            return
        took = time.monotonic() - start
        gap = self.times.add(start, took)
        timing = f"update {self.times.count} took {took:.2f} s" + (
            f", started {gap:.1f} s after the previous one" if gap is not None else ""
        )
        for line in report.notes:
            self.log.info(line)
        for line in report.warnings:
            self.log.warning(line)
        for line in report.errors:
            self.log.error(line)
        if not report.changed:
            self.log.info(f"{timing}, map unchanged")
            return
        try:
            dt = self.save()
        except OSError as err:
            self.log.error(f"snapshot {self.snapshot} not written: {err}")
            dt = float("nan")
        try:
            self.publish()
        except Exception as err:  # e.g. shutting down: the publishers' context is gone
            self.log.error(f"{timing}; map saved ({dt * 1e3:.1f} ms), not published: {err}")
            return
        self.log.info(f"{timing}; map saved ({dt * 1e3:.1f} ms) and published: {report.summary}")

    # --- shutdown ---

    def close(self, timeout: float = 60.0) -> str:
        """End the worker after its update in progress, save what is not saved yet, close the
        core; returns what happened, in one line."""
        self.intake.close(min(timeout, 10.0))
        self._stopping = True
        self._wake.set()
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join(timeout)
        stopped = not self._thread.is_alive()
        saved = "none needed"
        if self.snapshot is not None and self.core.unsaved:
            try:
                saved = f"{self.snapshot} ({self.save() * 1e3:.0f} ms)"
            except OSError as err:
                saved = f"{self.snapshot} not written: {err}"
        self.core.close()
        return (
            f"worker {'stopped' if stopped else 'still running'}, final snapshot {saved}, "
            f"inputs: {self.intake.counts.line()}, updates: {self.times.line()}"
        )
