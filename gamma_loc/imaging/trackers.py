"""The imager's dwell-tracking stage: one protocol, two variants, chosen by the ``motion`` setting.

A tracker cuts interleaved odometry samples ``(t, 4x4 T_map_base)`` and event batches
(``HIT_DTYPE``) into completed :class:`~gamma_loc.imaging.dwells.Dwell` objects:

- ``motion: dwell`` (the paper): :class:`~gamma_loc.imaging.dwells.DwellTracker` images where
  the robot stands still;
- ``motion: free``: :class:`~gamma_loc.imaging.slicer.SliceTracker` cuts the stream into time
  slices whatever the robot does, each carrying the camera poses over its span.

:func:`make_tracker` is the factory; the ``mlem_imager`` node, ``gamma-loc map`` and the
evaluation drive whichever it returns through :class:`DwellTracking` alone.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from gamma_loc.imaging.config import ImagingConfig
from gamma_loc.imaging.dwells import Dwell, DwellConfig, DwellTracker
from gamma_loc.imaging.selection import EnergyWindow
from gamma_loc.imaging.slicer import SliceConfig, SliceTracker

MOTION_CHOICES = ("dwell", "free")


class DwellTracking(Protocol):
    """What the imager needs of a tracker (both variants' interface)."""

    discarded: int  # dwells (slices) dropped: too short, or their pose unknown
    unused_events: int  # events that fell outside every dwell

    @property
    def state(self) -> str: ...

    @property
    def dwell_start(self) -> float | None: ...

    @property
    def pending_events(self) -> int: ...

    @property
    def imageable_so_far(self) -> int: ...

    def add_odometry(self, t: float, pose: np.ndarray) -> list[Dwell]: ...

    def add_events(self, hits: np.ndarray) -> list[Dwell]: ...

    def flush(self, t: float | None = None) -> list[Dwell]: ...

    def describe(self) -> str: ...


def make_tracker(
    motion: str,
    windows: list[EnergyWindow] | None = None,
    imaging: ImagingConfig | None = None,
    camera_mount: np.ndarray | None = None,
    dwell: DwellConfig | None = None,
    slices: SliceConfig | None = None,
) -> DwellTracking:
    """The tracker for ``motion`` (one of :data:`MOTION_CHOICES`); the other's config is unused."""
    if motion == "dwell":
        return DwellTracker(dwell, windows, imaging, camera_mount)
    if motion == "free":
        return SliceTracker(slices, windows, imaging, camera_mount)
    raise ValueError(f"motion: {motion!r} is not one of {', '.join(MOTION_CHOICES)}")


def tracker_values(tracker: DwellTracking) -> dict[str, str]:
    """The tracker's state as diagnostic key/values."""
    return {
        "state": tracker.state,
        "unused_events": str(tracker.unused_events),
        "discarded_dwells": str(tracker.discarded),
        "imageable_in_current_dwell": str(tracker.imageable_so_far),
    }
