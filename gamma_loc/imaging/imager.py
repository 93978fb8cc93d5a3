"""The imager's logic without ROS: events + odometry in, one DwellImage per dwell and window out.

The ``mlem_imager`` node is a thin shell around :class:`ImagerCore` (built from its parameter
values by :func:`imager_from_parameters`); offline tools (bags, the evaluation) can drive the
same object. The dwell tracker is chosen by ``motion`` (:func:`gamma_loc.imaging.trackers.
make_tracker`): stop-and-dwell (the paper) cuts dwells where the robot stands still; free-moving
cuts the stream into time slices whatever the robot does and poses every event at its own time.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gamma_loc.imaging.config import ImagingConfig
from gamma_loc.imaging.dwell import DwellImage
from gamma_loc.imaging.dwells import Dwell, DwellConfig
from gamma_loc.imaging.moving import image_moving
from gamma_loc.imaging.pipeline import ImagingResult, image_dwell, resolve_window, to_dwell_image
from gamma_loc.imaging.selection import REASON_NAMES, EnergyWindow, valid_events
from gamma_loc.imaging.sky_grid import SkyGrid
from gamma_loc.imaging.slicer import SliceConfig
from gamma_loc.imaging.trackers import DwellTracking, make_tracker, tracker_values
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
    """Dwell detection + imaging for a list of windows (isotope names or 'LO:HI').

    ``motion`` picks the tracker ('dwell' or 'free'; default: 'free' when ``slices`` is given).
    ``assume_static``: there is no odometry, the camera stands at the map origin (each event
    batch brings its own identity pose sample)."""

    def __init__(
        self,
        windows: list[str | EnergyWindow],
        imaging: ImagingConfig | None = None,
        dwell: DwellConfig | None = None,
        camera_mount: np.ndarray | None = None,
        slices: SliceConfig | None = None,
        motion: str | None = None,
        assume_static: bool = False,
    ) -> None:
        self.imaging = (imaging or ImagingConfig()).validate()
        if not windows:
            raise ValueError("at least one isotope or energy window is needed")
        self.windows = [resolve_window(w, self.imaging) for w in windows]
        self.grid = SkyGrid.from_resolution(self.imaging.resolution_deg)
        motion = motion or ("dwell" if slices is None else "free")
        self.tracker: DwellTracking = make_tracker(
            motion, self.windows, self.imaging, camera_mount, dwell, slices
        )
        self.assume_static = assume_static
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
        out: list[Dwell] = []
        if self.assume_static and np.isfinite(hits["t"]).any():
            out += self.add_odometry(float(np.nanmax(hits["t"])), np.eye(4))
        return out + self.tracker.add_events(hits)

    def add_odometry(self, t: float, pose: np.ndarray) -> list[Dwell]:
        pose = np.asarray(pose, dtype=float)
        if pose.shape != (4, 4) or not np.all(np.isfinite(pose)) or not np.isfinite(t):
            self.counters.bad_odometry += 1
            return []
        self.counters.odometry += 1
        return self.tracker.add_odometry(t, pose)

    def flush(self) -> list[Dwell]:
        return self.tracker.flush()

    def image(self, dwell: Dwell) -> list[tuple[DwellImage, ImagingResult]]:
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

    def describe(self) -> str:
        """One line for the start-up log: windows, sky grid, how dwells are cut."""
        labels = ", ".join(w.label for w in self.windows)
        static = " (assume_static: no odometry)" if self.assume_static else ""
        return (
            f"imaging {labels} on a {self.grid.rows}x{self.grid.cols} sky; "
            f"{self.tracker.describe()}{static}"
        )

    def status(self) -> tuple[bool, str, dict[str, str]]:
        """(healthy, message, key/values) for diagnostics: counters and the tracker's state;
        not healthy once garbage events or malformed messages were seen."""
        counters = self.counters.as_dict()
        values = {k: str(v) for k, v in counters.items()}
        values.update(tracker_values(self.tracker))
        state = self.tracker.state
        garbage, malformed = counters.get("garbage_events", 0), counters["malformed_messages"]
        if not (garbage or malformed):
            return True, state, values
        return (
            False,
            f"{state}; rejected {garbage} garbage events, {malformed} malformed clouds",
            values,
        )


def dwell_report(
    dwell: Dwell, results: list[tuple[DwellImage, ImagingResult]], seconds: float
) -> tuple[dict[str, str], str]:
    """(diagnostic key/values, log line) of one imaged dwell."""
    parts = []
    for di, res in results:
        peak = res.peaks[0] if res.peaks else None
        where = (
            f"peak az {peak.azimuth_deg:.1f} el {peak.elevation_deg:.1f} deg"
            if peak
            else "no peak"
        )
        parts.append(f"{di.isotope}: {di.imaged_events} cones, {where}")
    values = {
        "id": str(dwell.dwell_id),
        "reason": dwell.reason,
        "duration_s": f"{dwell.duration:.2f}",
        "images": "; ".join(parts),
        "imaging_s": f"{seconds:.3f}",
    }
    line = (
        f"dwell {dwell.dwell_id} ({dwell.reason}, {dwell.duration:.1f} s): "
        + "; ".join(parts)
        + f" [{seconds:.2f} s]"
    )
    return values, line


def imager_from_parameters(p: Mapping[str, Any]) -> ImagerCore:
    """An ImagerCore from the ``mlem_imager`` node's parameter values (names as declared)."""
    from gamma_loc.geometry import pose_from_xyz_rpy

    floats = (
        "resolution_deg", "tolerance", "window_fwhm", "max_sigma_deg", "kernel_cutoff_sigma",
        "peak_min_separation_deg", "peak_min_relative",
    )  # fmt: skip
    imaging = ImagingConfig(
        **{k: float(p[k]) for k in floats},
        iterations=int(p["iterations"]),
        sequencing=str(p["sequencing"]),
        sensitivity=str(p["sensitivity"]),
    )
    dwell_floats = (
        "settle_time", "max_dwell", "position_tolerance", "angle_tolerance_deg", "min_duration",
        "dwell_floor",
    )  # fmt: skip
    dwell = DwellConfig(min_cones=int(p["min_cones"]), **{k: float(p[k]) for k in dwell_floats})
    slices = SliceConfig(slice_s=float(p["slice_s"]), max_gap_s=float(p["max_gap_s"]))
    return ImagerCore(
        [str(w) for w in p["isotopes"]],
        imaging,
        dwell,
        pose_from_xyz_rpy(list(p["camera_mount"])),
        slices,
        motion=str(p["motion"]),
        assume_static=bool(p["assume_static"]),
    )
