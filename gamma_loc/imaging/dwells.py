"""Dwell detection: cut a stream of odometry and list-mode events into stationary dwells.

Pure core (no ROS): the ``mlem_imager`` node, ``gamma-loc map BAG`` and the evaluation feed it
odometry samples ``(t, 4x4 T_map_base)`` and event batches (``HIT_DTYPE``, times on the same
clock) in any interleaving; it returns completed :class:`Dwell` objects.

States: *moving* -> (pose within ``position_tolerance`` / ``angle_tolerance_deg`` of an anchor
pose for ``settle_time``) -> *dwelling*, which starts at anchor time + settle_time. A dwell ends

- ``min_cones``: when that many imageable events (valid, >= 2 interactions, total energy in one
  of the windows) have arrived; it ends at that event's time;
- ``max_dwell``: ``max_dwell`` seconds after its start;
- ``moved``: when an odometry sample leaves the tolerance; it ends at the last still sample and
  events after that are discarded;
- ``flush``: when :meth:`DwellTracker.flush` is called (end of a recording).

With ``dwell_floor`` > 0 a dwell lasts at least that long (or ``max_dwell``): one that reached
``min_cones`` sooner takes every event up to the floor and ends there ("min_cones"). Near a hot
source ``min_cones`` fills in a fraction of a second, and an imager that needs ~1 s of wall
time per image (10 s of sim time at 10x) would fall ever further behind a stream of such dwells.
After ``min_cones`` / ``max_dwell`` a new dwell starts at once if the robot is still still.
Dwells cut short (``moved``, ``flush``) before ``min_duration`` are discarded (counted in
``discarded``); a ``min_cones`` dwell is complete however quickly it filled.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from gamma_loc.geometry import matrix_to_quaternion
from gamma_loc.imaging.config import ImagingConfig
from gamma_loc.imaging.neighbours import merge_side_neighbours
from gamma_loc.imaging.selection import EnergyWindow, valid_events
from gamma_loc.listmode import concat, empty_hits, event_slices

if TYPE_CHECKING:
    from gamma_loc.geometry.poses import PoseBuffer


@dataclass(frozen=True)
class DwellConfig:
    settle_time: float = 1.0  # s the robot must be still before a dwell starts
    max_dwell: float = 120.0  # s
    min_cones: int = 400  # imageable events that complete a dwell
    position_tolerance: float = 0.02  # m
    angle_tolerance_deg: float = 2.0
    min_duration: float = 1.0  # s; shorter dwells (robot moved off early) are discarded
    # s; a dwell that reached min_cones sooner goes on to this (0: ends at min_cones, the paper)
    dwell_floor: float = 0.0

    def validate(self) -> DwellConfig:
        for name, (lo, hi) in DWELL_RANGES.items():
            v = getattr(self, name)
            if not (lo <= v <= hi):
                raise ValueError(f"{name}: {v!r} is outside the allowed range [{lo:g}, {hi:g}]")
        return self


DWELL_RANGES: dict[str, tuple[float, float]] = {
    "settle_time": (0.0, 600.0),
    "max_dwell": (0.1, 86400.0),
    "min_cones": (1, 10_000_000),
    "position_tolerance": (1e-4, 10.0),
    "angle_tolerance_deg": (0.01, 180.0),
    "min_duration": (0.0, 3600.0),
    "dwell_floor": (0.0, 3600.0),
}


@dataclass
class Dwell:
    dwell_id: int
    start: float
    end: float
    pose: np.ndarray  # 4x4 T_map_base of the anchor sample
    camera_pose: np.ndarray  # 4x4 T_map_camera = pose @ camera_mount
    hits: np.ndarray  # HIT_DTYPE, the dwell's events
    imageable: int  # events that count towards min_cones
    reason: str  # 'min_cones' | 'max_dwell' | 'moved' | 'flush' | 'slice' (free-moving)
    # free-moving slices (gamma_loc.imaging.slicer): the camera poses over the dwell's span,
    # to pose each event at its own time; None for a stationary dwell
    motion: PoseBuffer | None = None

    @property
    def duration(self) -> float:
        return max(0.0, self.end - self.start)


def _n_events(hits: np.ndarray) -> int:
    return int(event_slices(hits)[0].size)


def imageable_flags(
    hits: np.ndarray, windows: list[EnergyWindow] | None, imaging: ImagingConfig
) -> tuple[np.ndarray, np.ndarray]:
    """(event start index, counts towards min_cones) per event: valid, >= 2 interactions (after
    the side-neighbour merge that cone building applies) and the total energy in one of
    ``windows`` (any window if None)."""
    starts, counts = event_slices(hits)
    if hits.size == 0:
        return starts, np.zeros(0, dtype=bool)
    ok, _ = valid_events(hits, imaging)
    if imaging.neighbour_merge_dz_m > 0:  # count interactions as the cones will see them
        pitch, dz = imaging.pixel_pitch_m, imaging.neighbour_merge_dz_m
        counts = event_slices(merge_side_neighbours(hits, pitch, dz)[0])[1]
    ok &= counts >= 2
    if windows is not None:
        e = np.add.reduceat(hits["energy"], starts)
        in_any = np.zeros(starts.size, dtype=bool)
        for w in windows:
            in_any |= w.contains(e)
        ok &= in_any
    return starts, ok


def renumber_events(hits: np.ndarray, first_id: int) -> np.ndarray:
    """A copy with event ids ``first_id, first_id + 1, ...``, in time order (each event's hits
    kept together and in their order). The wire's ids wrap and restart: two batches whose
    boundary ids happen to match would otherwise merge into one event."""
    starts, counts = event_slices(hits)
    hits = hits.copy()
    hits["event"] = first_id + np.repeat(np.arange(starts.size), counts)
    if np.any(np.diff(hits["t"]) < 0):
        hits = hits[np.lexsort((np.arange(hits.size), hits["event"], hits["t"]))]
    return hits


def _rotation_angle_deg(r0: np.ndarray, r1: np.ndarray) -> float:
    c = (np.trace(r0.T @ r1) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))


class DwellTracker:
    """See the module doc. ``windows`` None: every valid multi-interaction event counts."""

    def __init__(
        self,
        config: DwellConfig | None = None,
        windows: list[EnergyWindow] | None = None,
        imaging: ImagingConfig | None = None,
        camera_mount: np.ndarray | None = None,
    ) -> None:
        self.config = (config or DwellConfig()).validate()
        self.windows = list(windows) if windows else None
        self.imaging = imaging or ImagingConfig()
        self.camera_mount = np.eye(4) if camera_mount is None else np.asarray(camera_mount, float)
        self.discarded = 0  # dwells shorter than min_duration
        self.unused_events = 0  # events that fell outside every dwell (moving, settling, late)
        self._next_id = 0
        self._next_event = 0
        self._anchor_t: float | None = None
        self._anchor_pose: np.ndarray | None = None
        self._last_t: float | None = None  # last odometry sample time
        self._last_still_t: float | None = None
        self._dwell_start: float | None = None
        self._parts: list[np.ndarray] = []  # hits of the current dwell
        self._imageable = 0
        self._pending: list[np.ndarray] = []  # hits not yet inside a dwell
        self._horizon = -np.inf  # events before this time can never join a dwell

    # --- state -------------------------------------------------------------------------------

    @property
    def state(self) -> str:
        if self._dwell_start is not None:
            return "dwelling"
        return "settling" if self._anchor_t is not None else "moving"

    @property
    def dwell_start(self) -> float | None:
        return self._dwell_start

    @property
    def pending_events(self) -> int:
        """Events held back until the odometry says whether they fall in a dwell."""
        return sum(_n_events(p) for p in self._pending)

    @property
    def imageable_so_far(self) -> int:
        return self._imageable

    def anchor_pose(self) -> np.ndarray | None:
        return None if self._anchor_pose is None else self._anchor_pose.copy()

    def describe(self) -> str:
        c = self.config
        return f"dwell: settle {c.settle_time} s, {c.min_cones} cones or {c.max_dwell} s"

    # --- inputs ------------------------------------------------------------------------------

    def add_odometry(self, t: float, pose: np.ndarray) -> list[Dwell]:
        """One odometry sample. Samples older than the last one are ignored."""
        t = float(t)
        pose = np.asarray(pose, dtype=float)
        if pose.shape != (4, 4) or not np.all(np.isfinite(pose)) or not np.isfinite(t):
            return []
        if self._last_t is not None and t < self._last_t:
            return []
        out: list[Dwell] = []
        still = self._anchor_pose is not None and self._is_close(pose)
        if not still:
            if self._dwell_start is not None:
                end = self._last_still_t if self._last_still_t is not None else t
                out += self._finish(max(end, self._dwell_start), "moved")
            self._anchor_t, self._anchor_pose = t, pose.copy()
            self._horizon = max(self._horizon, t)
            self._drop_pending_before(t)
        self._last_t = t
        self._last_still_t = t
        if self._dwell_start is None and t - self._anchor_t >= self.config.settle_time:
            self._begin(self._anchor_t + self.config.settle_time)
        out += self._advance(t)
        return out

    def add_events(self, hits: np.ndarray) -> list[Dwell]:
        """A batch of hits (events contiguous). Returns dwells completed by it."""
        if hits.size == 0:
            return []
        n_events = int(event_slices(hits)[0].size)
        hits = renumber_events(hits, self._next_event)
        self._next_event += n_events
        t_hit = hits["t"]
        late = ~(t_hit >= self._horizon)  # also catches nan times
        if late.any():
            self.unused_events += _n_events(hits[late])
            hits = hits[~late]
        if hits.size:
            self._pending.append(hits)
        return self._advance(self._last_t)

    def flush(self, t: float | None = None) -> list[Dwell]:
        """End the current dwell now (end of data); returns it if long enough."""
        out = self._advance(self._last_t)
        if self._dwell_start is not None:
            end_t = t if t is not None else self._latest_time()
            out += self._finish(max(end_t, self._dwell_start), "flush", restart=False)
        return out

    # --- internals ---------------------------------------------------------------------------

    def _is_close(self, pose: np.ndarray) -> bool:
        a = self._anchor_pose
        if float(np.linalg.norm(pose[:3, 3] - a[:3, 3])) > self.config.position_tolerance:
            return False
        return _rotation_angle_deg(a[:3, :3], pose[:3, :3]) <= self.config.angle_tolerance_deg

    def _latest_time(self) -> float:
        t = self._last_t if self._last_t is not None else -np.inf
        for p in self._parts + self._pending:
            if p.size:
                t = max(t, float(p["t"].max()))
        return t

    def _begin(self, start: float) -> None:
        self._dwell_start = start
        self._parts = []
        self._imageable = 0

    def _drop_pending_before(self, t: float) -> None:
        kept = []
        for p in self._pending:
            old = p["t"] < t
            if old.any():
                self.unused_events += _n_events(p[old])
                p = p[~old]
            if p.size:
                kept.append(p)
        self._pending = kept

    def _imageable_flags(self, hits: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(event start index, counts towards min_cones) per event of ``hits``."""
        return imageable_flags(hits, self.windows, self.imaging)

    def _advance(self, t_now: float | None) -> list[Dwell]:
        """Move pending events into the dwell, ending it by min_cones / max_dwell as needed."""
        out: list[Dwell] = []
        while True:
            if self._dwell_start is None:
                # not dwelling: events before a future dwell's earliest start are useless
                if self._anchor_t is not None:
                    self._drop_pending_before(self._anchor_t)
                return out
            start = self._dwell_start
            limit = start + self.config.max_dwell
            floor = start + min(self.config.dwell_floor, self.config.max_dwell)
            pending = concat(self._pending)
            self._pending = []
            if pending.size:
                early = pending["t"] < start
                if early.any():
                    self.unused_events += _n_events(pending[early])
                    pending = pending[~early]
            inside = pending[pending["t"] < limit] if pending.size else pending
            after = pending[pending["t"] >= limit] if pending.size else pending
            if inside.size and floor > start:
                # the dwell cannot end before its floor: every event before it joins
                head = inside["t"] < floor
                if head.any():
                    self._parts.append(inside[head])
                    self._imageable += int(self._imageable_flags(inside[head])[1].sum())
                    inside = inside[~head]
            past_floor = inside.size or after.size or (t_now is not None and t_now >= floor)
            if floor > start and self._imageable >= self.config.min_cones and past_floor:
                self._pending = [inside, after]
                out += self._finish(floor, "min_cones")
                continue
            ended = False
            if inside.size:
                starts, flags = self._imageable_flags(inside)
                need = self.config.min_cones - self._imageable
                cum = np.cumsum(flags)
                if cum.size and cum[-1] >= need:
                    k = int(np.searchsorted(cum, need))  # event completing the dwell
                    t_end = float(inside["t"][starts[k]])
                    cut = starts[k + 1] if k + 1 < starts.size else inside.size
                    self._parts.append(inside[:cut])
                    self._imageable += need
                    self._pending = [inside[cut:], after]
                    out += self._finish(t_end, "min_cones")
                    ended = True
                else:
                    self._parts.append(inside)
                    self._imageable += int(cum[-1]) if cum.size else 0
            if ended:
                continue
            if after.size or (t_now is not None and t_now >= limit):
                self._pending = [after] if after.size else []
                out += self._finish(limit, "max_dwell")
                continue
            return out

    def _finish(self, end: float, reason: str, restart: bool = True) -> list[Dwell]:
        start = self._dwell_start
        hits = concat(self._parts) if self._parts else empty_hits()
        if hits.size and reason in ("moved", "flush"):
            beyond = hits["t"] > end
            if beyond.any():
                self.unused_events += _n_events(hits[beyond])
                hits = hits[~beyond]
        imageable = int(self._imageable_flags(hits)[1].sum()) if hits.size else 0
        self._dwell_start = None
        self._parts = []
        self._imageable = 0
        out: list[Dwell] = []
        # Only a dwell cut short (moved, flush) can be too short to keep: one that reached
        # min_cones quickly (close to a strong source) is complete, and dropping it would drop
        # every dwell there, one after the other, and stall the mission.
        if end - start >= self.config.min_duration or reason in ("min_cones", "max_dwell"):
            pose = self._anchor_pose.copy()
            out.append(
                Dwell(
                    self._next_id,
                    start,
                    end,
                    pose,
                    pose @ self.camera_mount,
                    hits,
                    imageable,
                    reason,
                )
            )
            self._next_id += 1
        else:
            self.discarded += 1
            self.unused_events += _n_events(hits)
        self._horizon = max(self._horizon, end)
        if restart and reason in ("min_cones", "max_dwell") and self._anchor_t is not None:
            self._begin(end)
        return out


def pose_summary(pose: np.ndarray) -> dict[str, float]:
    """Position and quaternion of a 4x4 pose as a flat dict (for records and JSON)."""
    q = matrix_to_quaternion(pose[:3, :3])
    p = pose[:3, 3]
    return {
        "x": float(p[0]), "y": float(p[1]), "z": float(p[2]),
        "qx": float(q[0]), "qy": float(q[1]), "qz": float(q[2]), "qw": float(q[3]),
    }  # fmt: skip
