"""The imager's logic without ROS: events + odometry in, one DwellImage per dwell and window out.

The ``mlem_imager`` node is a thin shell around :class:`ImagerCore`; offline tools (bags, the
evaluation) can drive the same object. Stop-and-dwell (the paper) cuts dwells where the robot
stands still (:class:`DwellTracker`); free-moving (``slices`` given) cuts the stream into time
slices whatever the robot does and poses every event at its own time
(:class:`gamma_loc.imaging.slicer.SliceTracker`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from gamma_loc.imaging.config import ImagingConfig
from gamma_loc.imaging.dwells import Dwell, DwellConfig, DwellTracker
from gamma_loc.imaging.moving import image_moving
from gamma_loc.imaging.pipeline import ImagingResult, image_dwell, resolve_window, to_dwell_image
from gamma_loc.imaging.selection import REASON_NAMES, EnergyWindow, valid_events
from gamma_loc.imaging.sky_grid import SkyGrid
from gamma_loc.imaging.slicer import SliceConfig, SliceTracker
from gamma_loc.listmode import HIT_DTYPE, event_slices


@dataclass
class ImagerCounters:
    messages: int = 0
    malformed_messages: int = 0  # clouds that could not be read at all
    events: int = 0
    hits: int = 0
    garbage: dict[str, int] = field(default_factory=dict)  # invalid events by reason
    odometry: int = 0
    bad_odometry: int = 0
    dwells: int = 0
    images: int = 0

    def as_dict(self) -> dict[str, int]:
        out = {k: v for k, v in self.__dict__.items() if isinstance(v, int)}
        out.update({f"garbage.{k}": v for k, v in sorted(self.garbage.items())})
        out["garbage_events"] = sum(self.garbage.values())
        return out


class ImagerCore:
    """Dwell detection + imaging for a list of windows (isotope names or 'LO:HI')."""

    def __init__(
        self,
        windows: list[str | EnergyWindow],
        imaging: ImagingConfig | None = None,
        dwell: DwellConfig | None = None,
        camera_mount: np.ndarray | None = None,
        slices: SliceConfig | None = None,
    ) -> None:
        self.imaging = (imaging or ImagingConfig()).validate()
        if not windows:
            raise ValueError("at least one isotope or energy window is needed")
        self.windows = [resolve_window(w, self.imaging) for w in windows]
        self.grid = SkyGrid.from_resolution(self.imaging.resolution_deg)
        self.tracker: DwellTracker | SliceTracker = (
            DwellTracker(dwell, self.windows, self.imaging, camera_mount)
            if slices is None
            else SliceTracker(slices, self.windows, self.imaging, camera_mount)
        )
        self.counters = ImagerCounters()

    def add_events(self, hits: np.ndarray) -> list[Dwell]:
        """A batch of hits as received (the tracker gives events ids of its own). Invalid events
        are counted here and kept, so that each dwell's own record counts them too."""
        if hits.dtype != HIT_DTYPE:
            raise TypeError(f"expected HIT_DTYPE hits, got {hits.dtype}")
        self.counters.messages += 1
        if hits.size == 0:
            return []
        starts, _ = event_slices(hits)
        self.counters.events += int(starts.size)
        self.counters.hits += int(hits.size)
        _, reason = valid_events(hits, self.imaging)
        for code, name in REASON_NAMES.items():
            n = int(np.count_nonzero(reason == code))
            if n:
                self.counters.garbage[name] = self.counters.garbage.get(name, 0) + n
        return self.tracker.add_events(hits)

    def add_odometry(self, t: float, pose: np.ndarray) -> list[Dwell]:
        pose = np.asarray(pose, dtype=float)
        if pose.shape != (4, 4) or not np.all(np.isfinite(pose)) or not np.isfinite(t):
            self.counters.bad_odometry += 1
            return []
        self.counters.odometry += 1
        return self.tracker.add_odometry(t, pose)

    def flush(self) -> list[Dwell]:
        return self.tracker.flush()

    def image(self, dwell: Dwell) -> list[tuple[object, ImagingResult]]:
        """(DwellImage, ImagingResult) per window for a completed dwell."""
        self.counters.dwells += 1
        out = []
        for w in self.windows:
            if dwell.motion is None:
                res = image_dwell(dwell.hits, w, self.grid, self.imaging)
            else:  # a free-moving slice: every event posed at its own time
                res = image_moving(
                    dwell.hits, w, dwell.motion, dwell.camera_pose, self.grid, self.imaging
                )
                res.start, res.end = dwell.start, dwell.end
            di = to_dwell_image(res, dwell.dwell_id, dwell.start, dwell.end, dwell.camera_pose)
            out.append((di, res))
            self.counters.images += 1
        return out
