"""Free-moving dwells for the imager: the event stream cut into time slices while the camera moves.

The stop-and-dwell tracker (:mod:`gamma_loc.imaging.dwells`) images only while the robot stands
still. With ``motion: free`` the imager uses :class:`SliceTracker` instead: the stream is cut
into slices of ``slice_s`` seconds whatever the robot does, and each slice goes out as a dwell
whose pose is the camera pose at the slice's middle. Each slice carries the camera poses over its
span (a :class:`PoseBuffer`), so that the imager can place every cone with the pose at its own
event time and turn its axis into the middle pose's frame (:func:`gamma_loc.imaging.moving.
image_moving`): the image stays sharp while the robot turns. Translation within a slice is not
compensated (a sky image has no range; see :mod:`gamma_loc.imaging.moving`).

A slice is cut once the odometry has passed its end (an event can only be posed inside the
odometry) and an event or ``lateness_s`` more odometry says that no event of it is still on its
way. Events before the first odometry sample, or older than a slice already cut, are counted in
``unused_events``; a slice whose middle falls in a gap of the odometry (its pose unknown) is
skipped and counted in ``discarded``, its events in ``unused_events``; events of a kept slice
that fall in a gap are dropped when imaged (reason ``unposed``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gamma_loc.geometry.poses import PoseBuffer
from gamma_loc.imaging.config import ImagingConfig
from gamma_loc.imaging.dwells import Dwell, imageable_flags, renumber_events
from gamma_loc.imaging.selection import EnergyWindow
from gamma_loc.listmode import concat, empty_hits, event_slices


@dataclass(frozen=True)
class SliceConfig:
    slice_s: float = 10.0  # length of one free-moving dwell
    max_gap_s: float = 0.5  # events farther than this from any odometry sample are not posed
    lateness_s: float = 0.5  # odometry past a slice's end before it is cut without a later event

    def validate(self) -> SliceConfig:
        for name, (lo, hi) in SLICE_RANGES.items():
            v = getattr(self, name)
            if not (lo <= v <= hi):
                raise ValueError(f"{name}: {v!r} is outside the allowed range [{lo:g}, {hi:g}]")
        return self


SLICE_RANGES: dict[str, tuple[float, float]] = {
    "slice_s": (0.1, 3600.0),
    "max_gap_s": (0.01, 10.0),
    "lateness_s": (0.0, 60.0),
}


class SliceTracker:
    """Same interface as :class:`gamma_loc.imaging.dwells.DwellTracker` (see the module doc)."""

    def __init__(
        self,
        config: SliceConfig | None = None,
        windows: list[EnergyWindow] | None = None,
        imaging: ImagingConfig | None = None,
        camera_mount: np.ndarray | None = None,
    ) -> None:
        self.config = (config or SliceConfig()).validate()
        self.windows = list(windows) if windows else None
        self.imaging = imaging or ImagingConfig()
        self.camera_mount = np.eye(4) if camera_mount is None else np.asarray(camera_mount, float)
        self.discarded = 0  # slices with no odometry over them
        self.unused_events = 0  # events before the odometry started, or too late for their slice
        self._base = PoseBuffer(self.config.max_gap_s)  # T_map_base, for the record's pose
        self._camera = PoseBuffer(self.config.max_gap_s)  # T_map_camera, for the cones
        self._edge: float | None = None  # start of the slice being filled
        self._pending: list[np.ndarray] = []
        self._last_event_t = -np.inf
        self._next_id = 0
        self._next_event = 0

    # --- state (the node's diagnostics) ------------------------------------------------------

    @property
    def state(self) -> str:
        return "waiting for odometry" if self._edge is None else "slicing"

    @property
    def dwell_start(self) -> float | None:
        return self._edge

    @property
    def pending_events(self) -> int:
        return sum(int(event_slices(p)[0].size) for p in self._pending)

    @property
    def imageable_so_far(self) -> int:
        if not self._pending:
            return 0
        return int(imageable_flags(concat(self._pending), self.windows, self.imaging)[1].sum())

    def describe(self) -> str:
        return f"free-moving: slices of {self.config.slice_s} s, events posed per event"

    # --- inputs ------------------------------------------------------------------------------

    def add_odometry(self, t: float, pose: np.ndarray) -> list[Dwell]:
        pose = np.asarray(pose, dtype=float)
        if not self._base.add(float(t), pose):
            return []  # non-finite or out of order
        self._camera.add(float(t), pose @ self.camera_mount)
        if self._edge is None:
            self._edge = float(t)
            self._drop_before(self._edge)
        return self._cut(final=False)

    def add_events(self, hits: np.ndarray) -> list[Dwell]:
        if hits.size == 0:
            return []
        hits = renumber_events(hits, self._next_event)
        self._next_event += int(event_slices(hits)[0].size)
        finite = hits["t"][np.isfinite(hits["t"])]
        if finite.size:
            self._last_event_t = max(self._last_event_t, float(finite.max()))
        self._pending.append(hits)
        if self._edge is not None:
            self._drop_before(self._edge)
        return self._cut(final=False)

    def flush(self, t: float | None = None) -> list[Dwell]:
        """Cut every slice the odometry covers (end of data); a last partial slice too."""
        return self._cut(final=True)

    # --- slicing -----------------------------------------------------------------------------

    def _drop_before(self, t: float) -> None:
        kept = []
        for p in self._pending:
            old = ~(p["t"] >= t)  # also nan times
            if old.any():
                self.unused_events += int(event_slices(p[old])[0].size)
                p = p[~old]
            if p.size:
                kept.append(p)
        self._pending = kept

    def _cut(self, final: bool) -> list[Dwell]:
        out: list[Dwell] = []
        if self._edge is None or len(self._base) == 0:
            return out
        cfg = self.config
        t_odom = float(self._base.span[1])
        while True:
            end = self._edge + cfg.slice_s
            complete = t_odom >= end and (
                self._last_event_t >= end or t_odom >= end + cfg.lateness_s
            )
            if not complete:
                if final and t_odom > self._edge:
                    # end of data: the last, partial slice takes every event left (those past
                    # the odometry's end are dropped as unposed when imaged)
                    out += self._emit(self._edge, t_odom, "flush", take_all=True)
                    self._edge = t_odom
                return out
            out += self._emit(self._edge, end, "slice")
            self._edge = end

    def _emit(self, start: float, end: float, reason: str, take_all: bool = False) -> list[Dwell]:
        pending = concat(self._pending) if self._pending else empty_hits()
        inside = (pending["t"] >= start) & ((pending["t"] < end) | take_all)
        hits = pending[inside]
        self._pending = [pending[~inside]] if (~inside).any() else []
        mid = 0.5 * (start + end)
        if not self._base.at(np.array([mid]))[2][0]:
            # the record's pose (the middle of the slice) is unknown: an odometry gap
            self.discarded += 1
            self.unused_events += int(event_slices(hits)[0].size) if hits.size else 0
            return []
        # the camera poses over the slice (and a margin), for posing its events one by one
        motion = PoseBuffer(self.config.max_gap_s)
        margin = 2 * self.config.max_gap_s
        cam_t = self._camera.times
        for t in cam_t[(cam_t >= start - margin) & (cam_t <= end + margin)]:
            motion.add(float(t), self._camera.pose(float(t)))
        imageable = int(imageable_flags(hits, self.windows, self.imaging)[1].sum())
        dwell = Dwell(
            self._next_id,
            float(start),
            float(end),
            self._base.pose(mid),
            self._camera.pose(mid),
            hits,
            imageable,
            reason,
            motion=motion,
        )
        self._next_id += 1
        # odometry older than the next slice (less one sample for interpolation) is not needed
        self._base.trim_before(end - self.config.max_gap_s)
        self._camera.trim_before(end - self.config.max_gap_s)
        return [dwell]
