"""What the planner takes from one dwell (:class:`DwellObservation`), and how it is read off
the imager's :class:`~gamma_loc.imaging.dwell.DwellImage` (the node and the campaigns alike)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gamma_loc.geometry.trajectory import Trajectory
from gamma_loc.imaging.dwell import DwellImage
from gamma_loc.imaging.sky_grid import SkyGrid


@dataclass(frozen=True)
class DwellObservation:
    """What the planner needs from one dwell."""

    position: np.ndarray  # (3,) camera position in map, metres
    start: float  # s
    end: float  # s
    counts: int  # events in the isotope window (for the online Q0 estimate)
    peak_direction: np.ndarray | None = None  # (3,) unit vector in map: strongest image peak
    imaged_events: int = 0
    rotation: np.ndarray | None = None  # (3, 3) camera orientation in map; None: identity
    # the camera's path while it recorded (a free-moving leg); None: it stood at the pose.
    # Not saved in the mission history (only in-process campaigns set it).
    path: Trajectory | None = None

    @property
    def duration(self) -> float:
        return max(0.0, self.end - self.start)

    @property
    def pose(self) -> np.ndarray:
        """4x4 camera pose in map."""
        out = np.eye(4)
        if self.rotation is not None:
            out[:3, :3] = self.rotation
        out[:3, 3] = self.position
        return out


def peak_direction(dwell: DwellImage) -> np.ndarray | None:
    """Map-frame unit vector of a dwell's strongest image peak; None for an empty image.

    The imager's refined peak (``extra.peak_azimuth_deg`` / ``peak_elevation_deg``, camera frame)
    when the record carries it, else the image's largest pixel.
    """
    pose = np.asarray(dwell.camera_pose, dtype=float)
    extra = dwell.extra or {}
    if "peak_azimuth_deg" in extra and "peak_elevation_deg" in extra:
        az = math.radians(extra["peak_azimuth_deg"])
        el = math.radians(extra["peak_elevation_deg"])
        d = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
        return pose[:3, :3] @ d
    img = np.asarray(dwell.image, dtype=np.float64)
    if img.size == 0 or not np.isfinite(img).all() or img.max() <= 0:
        return None
    return pose[:3, :3] @ SkyGrid.for_image(img).directions[int(np.argmax(img))]


def observation_of(dwell: DwellImage) -> DwellObservation:
    """The planner's view of an imaged dwell."""
    pose = np.asarray(dwell.camera_pose, dtype=float)
    return DwellObservation(
        position=pose[:3, 3].copy(),
        start=float(dwell.start),
        end=float(dwell.end),
        counts=int(dwell.counts),
        peak_direction=peak_direction(dwell),
        imaged_events=int(dwell.imaged_events),
        rotation=pose[:3, :3].copy(),
    )
