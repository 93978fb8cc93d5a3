"""Compton cones in the world (``map``) frame, one per event, each with its own camera pose.

A cone built in the camera frame (:func:`gamma_loc.imaging.cones.build_cones`) is moved to the
world with the camera pose at the event's time: apex ``p + R a``, axis ``R n``. The rotation is
kept per event because the detection efficiency of the system model depends on the direction
in the camera frame (the crystal is not a sphere).
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from gamma_loc.imaging.cones import ConeSet


@dataclass
class WorldCones:
    apex: np.ndarray  # (n, 3) m, map frame: the first interaction
    axis: np.ndarray  # (n, 3) unit, map frame, points back toward the source
    cos_theta: np.ndarray  # (n,)
    sigma: np.ndarray  # (n,) rad
    energy: np.ndarray  # (n,) keV, total deposited
    time: np.ndarray  # (n,) s
    rotation: np.ndarray  # (n, 3, 3) camera -> map at the event's time
    camera: np.ndarray  # (n, 3) camera (crystal centre) position, map frame

    def __len__(self) -> int:
        return int(self.cos_theta.size)

    @property
    def theta(self) -> np.ndarray:
        return np.arccos(np.clip(self.cos_theta, -1.0, 1.0))

    @classmethod
    def empty(cls) -> WorldCones:
        z3 = np.zeros((0, 3))
        z = np.zeros(0)
        return cls(z3, z3, z, z, z, z, np.zeros((0, 3, 3)), z3)

    def subset(self, keep) -> WorldCones:
        return WorldCones(*(getattr(self, f.name)[keep] for f in fields(self)))

    @staticmethod
    def concatenate(parts: list[WorldCones]) -> WorldCones:
        parts = [p for p in parts if len(p)]
        if not parts:
            return WorldCones.empty()
        return WorldCones(
            *(np.concatenate([getattr(p, f.name) for p in parts]) for f in fields(WorldCones))
        )

    def in_camera_frame(self) -> np.ndarray:
        """Axes back in each event's camera frame (n, 3) (tests, sky images)."""
        return np.einsum("nji,nj->ni", self.rotation, self.axis)


def world_cones(cones: ConeSet, positions: np.ndarray, rotations: np.ndarray) -> WorldCones:
    """Cones (camera frame) moved to the map with per-cone camera positions (n, 3) and
    rotations (n, 3, 3) (``T_map_camera`` at each event's time)."""
    n = len(cones)
    pos = np.asarray(positions, dtype=np.float64).reshape(n, 3)
    rot = np.asarray(rotations, dtype=np.float64).reshape(n, 3, 3)
    apex = pos + np.einsum("nij,nj->ni", rot, cones.apex)
    axis = np.einsum("nij,nj->ni", rot, cones.axis)
    axis /= np.maximum(np.linalg.norm(axis, axis=1, keepdims=True), 1e-300)
    return WorldCones(
        apex=apex,
        axis=axis,
        cos_theta=np.asarray(cones.cos_theta, dtype=np.float64).copy(),
        sigma=np.asarray(cones.sigma, dtype=np.float64).copy(),
        energy=np.asarray(cones.energy, dtype=np.float64).copy(),
        time=np.asarray(cones.time, dtype=np.float64).copy(),
        rotation=rot.copy(),
        camera=pos.copy(),
    )


def cones_with_pose(cones: ConeSet, pose: np.ndarray) -> WorldCones:
    """Cones of a stationary camera at one 4x4 pose."""
    n = len(cones)
    pose = np.asarray(pose, dtype=np.float64)
    return world_cones(cones, np.tile(pose[:3, 3], (n, 1)), np.tile(pose[:3, :3], (n, 1, 1)))


def cones_from_buffer(cones: ConeSet, buffer) -> tuple[WorldCones, int]:
    """Cones posed from a :class:`~gamma_loc.geometry.poses.PoseBuffer` at their event times;
    returns (posed cones, number dropped because the pose was unknown at their time)."""
    pos, rot, posed = buffer.at(cones.time)
    wc = world_cones(cones, pos, rot)
    dropped = int(np.count_nonzero(~posed))
    return (wc.subset(posed) if dropped else wc), dropped
