"""The fit's events in the node graph: the camera's hits, posed by the dwell that covers them.

The occupancy mapper's fit (``fit_events = "dwells"``) uses the events recorded inside the
mapped dwells, as the in-process campaigns do (``gamma_loc.eval.sensor``, :class:`DwellCones`).
In the node graph the events come in on their own topic; :class:`DwellEvents` keeps them raw
(time-ordered batches) and turns a dwell's events into cones once its record is in the map,
posed by the record's camera pose: the robot stood still and the imager saw that pose. No
odometry is involved, so an event can never be lost to a pose that came late, and a dwell whose
events come in after its record is rebuilt at the next fit (the cones of each dwell are cached
with the number of hits they were built from). Hits older than ``horizon_s`` before the newest
data are dropped: a dwell's record comes seconds after its end, not minutes.

A record can also overtake its own last events (two topics, one executor: on a loaded machine
the record's callback may run while the dwell's last batches still wait in their subscription).
So before a new dwell is mapped, :meth:`DwellEvents.await_dwell` waits for a short dwell's last
events while none at or after its end has come in (:data:`COVER_WAIT_S`, once per dwell);
after that a dwell still short is left out (and said) as before.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass

import numpy as np

from gamma_loc.imaging.cones import build_cones
from gamma_loc.imaging.config import ImagingConfig
from gamma_loc.imaging.dwell import DwellImage
from gamma_loc.imaging.pipeline import resolve_window
from gamma_loc.imaging.world_cones import WorldCones, cones_with_pose
from gamma_loc.listmode import HIT_DTYPE, concat, event_slices
from gamma_loc.mapping.estimate import DwellCones
from gamma_loc.system_model.data import ListModeData
from gamma_loc.system_model.settings import ModelSettings

# How long (wall s) an update waits, once per dwell, for a short dwell's last events when none at
# or after its end has arrived yet.
COVER_WAIT_S = 20.0


@dataclass(frozen=True)
class DwellSpan:
    """What the fit needs of one mapped dwell (from its record)."""

    key: tuple  # the map's dwell key
    start: float
    end: float
    camera_pose: np.ndarray
    imaged_events: int  # the imager's cones of the dwell (0: unknown)

    @classmethod
    def of(cls, dwell: DwellImage, key: tuple) -> DwellSpan:
        """The span of a dwell record, under the map's key for it."""
        return cls(key, float(dwell.start), float(dwell.end), dwell.camera_pose,
                   dwell.imaged_events)  # fmt: skip


class DwellEvents:
    def __init__(
        self,
        isotopes: tuple[str, ...],
        imaging: ImagingConfig | None = None,
        model: ModelSettings | None = None,
        horizon_s: float = 900.0,
    ) -> None:
        self.imaging = (imaging or ImagingConfig()).validate()
        self.model = model or ModelSettings()
        self.windows = {iso: resolve_window(iso, self.imaging) for iso in isotopes}
        self.horizon_s = float(horizon_s)
        self._lock = threading.Lock()
        self._arrived = threading.Condition(self._lock)  # notified by add_events
        self._newest_t = -np.inf  # the latest hit time that came in
        self._waited: set[tuple] = set()  # (label, key) of the dwells waited for once
        self._parts: list[np.ndarray] = []
        self._hits = np.zeros(0, dtype=HIT_DTYPE)
        self._cones: dict[tuple, tuple[int, WorldCones]] = {}  # (label, key) -> (hits, cones)
        self.counters = {"events": 0, "expired_events": 0}

    @property
    def labels(self) -> list[str]:
        return [w.label for w in self.windows.values()]

    def add_events(self, hits: np.ndarray) -> None:
        if hits.size == 0:
            return
        with self._lock:
            self.counters["events"] += int(event_slices(hits)[0].size)
            self._parts.append(hits)
            self._newest_t = max(self._newest_t, float(hits["t"].max()))
            self._arrived.notify_all()

    def add_pose(self, t: float, t_map_base: np.ndarray) -> None:
        """Not needed: a dwell's record carries its camera pose."""

    def _all_hits(self) -> np.ndarray:
        with self._lock:
            if self._parts:
                self._hits = concat([self._hits, *self._parts])
                self._parts = []
            hits = self._hits
            if hits.size:
                old = hits["t"] < hits["t"].max() - self.horizon_s
                if old.any():
                    self.counters["expired_events"] += int(event_slices(hits[old])[0].size)
                    self._hits = hits = hits[~old]
        return hits

    def cones(self, label: str, span: DwellSpan, hits: np.ndarray) -> WorldCones:
        """The dwell's cones in the map frame (cached while no new hit falls in its span)."""
        inside = (hits["t"] >= span.start) & (hits["t"] <= span.end)
        n = int(inside.sum())
        cached = self._cones.get((label, span.key))
        if cached is not None and cached[0] == n:
            return cached[1]
        window = next(w for w in self.windows.values() if w.label == label)
        cones, _ = build_cones(hits[inside], window, self.imaging)
        world = cones_with_pose(cones, span.camera_pose)
        self._cones[(label, span.key)] = (n, world)
        return world

    def data(
        self,
        label: str,
        spans: list[DwellSpan],
        min_fraction: float = 0.8,
        missing: list[tuple[int, int, int]] | None = None,
    ) -> tuple[ListModeData | None, int]:
        """The cones of ``spans`` and one trajectory sample per dwell (its pose, its duration).
        A dwell with fewer than ``min_fraction`` of its ``imaged_events`` here is left out,
        events and live time both, and appended to ``missing`` as (index, here, expected).
        Returns (data or None, dwells used)."""
        hits = self._all_hits()
        store = DwellCones(label, self.imaging, self.model)
        for k, span in enumerate(spans):
            cones = self.cones(label, span, hits)
            if len(cones) < max(min_fraction * span.imaged_events, 1):
                if missing is not None and span.imaged_events > 0:
                    missing.append((k, len(cones), span.imaged_events))
                continue
            store.parts.append(cones)
            store.poses.append(np.asarray(span.camera_pose, dtype=np.float64))
            store.durations.append(max(span.end - span.start, 0.0))
        used = len(store.parts)
        if not used:
            return None, 0
        return store.data(), used

    def await_dwell(
        self, label: str, span: DwellSpan, timeout_s: float, min_fraction: float = 0.8
    ) -> float:
        """Before a new dwell is mapped: if events come in, its own are short and none at or
        after its end has come in yet, wait for that (at most ``timeout_s``, once per dwell).
        Call it outside any lock the event intake or the outputs need. Returns the seconds
        waited."""
        if label not in self.labels or span.imaged_events <= 0 or self._newest_t == -np.inf:
            return 0.0  # (no event at all yet: the events do not come this way, nothing to wait)
        here = len(self.cones(label, span, self._all_hits()))
        if here >= max(min_fraction * span.imaged_events, 1):
            return 0.0
        t0 = time.monotonic()
        with self._lock:
            if (label, span.key) in self._waited or self._newest_t >= span.end:
                return 0.0
            self._waited.add((label, span.key))
            self._arrived.wait_for(lambda: self._newest_t >= span.end, timeout_s)
        return time.monotonic() - t0

    @property
    def held_events(self) -> int:
        """Events held (raw, not yet expired)."""
        hits = self._all_hits()
        return int(event_slices(hits)[0].size) if hits.size else 0

    def reset(self) -> None:
        with self._lock:
            self._parts, self._hits = [], np.zeros(0, dtype=HIT_DTYPE)
            self._cones.clear()
            self._waited.clear()
            self._newest_t = -np.inf
