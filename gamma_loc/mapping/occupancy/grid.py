"""The voxel occupancy map of one isotope, updated per dwell with the paper's Algorithm 1."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from gamma_loc.imaging.dwell import DwellImage
from gamma_loc.mapping.occupancy import kernels
from gamma_loc.mapping.occupancy.algorithm1 import (
    ALPHA_MODES,
    DEFAULT_ALPHA_MODE,
    algorithm1_weights,
    occupancy_image,
)

MAX_VOXELS = 200_000_000  # 800 MB of float32: beyond this a configuration is surely a mistake


@dataclass(frozen=True)
class UpdateReport:
    """What one dwell did to one isotope's map."""

    isotope: str
    dwell_id: int
    applied: bool  # False: this dwell had been applied already (replayed / latched message)
    first: bool  # this dwell initialised the map
    alpha_c: float
    alpha_t: float
    counts: int
    duration: float
    positive_voxels: int


def dwell_key(dwell: DwellImage) -> tuple[int, float, float]:
    """Identity of a dwell: its id plus its time span (ids restart when the imager restarts)."""
    return int(dwell.dwell_id), round(float(dwell.start), 6), round(float(dwell.end), 6)


def grid_geometry(bounds: np.ndarray, voxel: float) -> tuple[np.ndarray, tuple[int, int, int]]:
    """Validated bounds (2, 3) float64 and the grid shape: ceil(extent / voxel) per axis."""
    try:
        b = np.asarray(bounds, dtype=np.float64)
    except (TypeError, ValueError):
        b = np.zeros(0)
    if b.shape != (2, 3) or not np.all(np.isfinite(b)):
        raise ValueError(
            f"bounds must be [[xmin, ymin, zmin], [xmax, ymax, zmax]], got {bounds!r}"
        )
    if not np.all(b[1] > b[0]):
        raise ValueError(f"bounds max must exceed min on every axis, got {b.tolist()}")
    if not (np.isfinite(voxel) and 0.005 <= voxel <= 5.0):
        raise ValueError(f"voxel size must be in [0.005, 5] m, got {voxel}")
    shape = np.maximum(1, np.ceil((b[1] - b[0]) / voxel - 1e-6)).astype(np.int64)
    if int(np.prod(shape)) > MAX_VOXELS:
        raise ValueError(
            f"grid of {shape.tolist()} voxels exceeds {MAX_VOXELS}; use larger voxels"
        )
    return b, (int(shape[0]), int(shape[1]), int(shape[2]))


@dataclass
class VoxelGrid:
    """Occupancy probability m_p over an axis-aligned box, one float32 per voxel.

    The grid has ceil(extent / voxel) voxels per axis starting at ``bounds[0]``, so the covered
    box may end up to one voxel beyond ``bounds[1]``. ``prob[i, j, k]`` belongs to the voxel
    centred at (xs[i], ys[j], zs[k]).
    """

    bounds: np.ndarray
    voxel: float = 0.10
    occupancy_threshold: float = 0.5
    alpha_mode: str = DEFAULT_ALPHA_MODE
    isotope: str = ""
    prob: np.ndarray = field(init=False, repr=False)
    dwells: int = field(init=False, default=0)
    total_counts: int = field(init=False, default=0)  # sum of counts of the applied dwells
    total_time: float = field(init=False, default=0.0)  # T_t: sum of their durations, s
    first_duration: float = field(init=False, default=0.0)  # T_1, s
    dwell_keys: list[tuple[int, float, float]] = field(init=False, default_factory=list)
    camera_positions: list[tuple[float, float, float]] = field(init=False, default_factory=list)

    def __post_init__(self) -> None:
        self.voxel = float(self.voxel)
        self.bounds, self.shape = grid_geometry(self.bounds, self.voxel)
        if not 0.0 < self.occupancy_threshold <= 1.0:
            raise ValueError(
                f"occupancy_threshold must be in (0, 1], got {self.occupancy_threshold}"
            )
        if self.alpha_mode not in ALPHA_MODES:
            raise ValueError(f"alpha_mode must be one of {ALPHA_MODES}, got {self.alpha_mode!r}")
        self.axes: tuple[np.ndarray, np.ndarray, np.ndarray] = tuple(
            (self.bounds[0, a] + (np.arange(self.shape[a]) + 0.5) * self.voxel).astype(np.float32)
            for a in range(3)
        )
        self.prob = np.zeros(self.shape, dtype=np.float32)

    # ---- geometry ---------------------------------------------------------------------------
    @property
    def size(self) -> int:
        return self.prob.size

    @property
    def origin(self) -> np.ndarray:
        return self.bounds[0]

    def centres(self, indices: np.ndarray) -> np.ndarray:
        """Map-frame centres (n, 3) float64 of voxel indices (n, 3)."""
        idx = np.asarray(indices, dtype=np.float64).reshape(-1, 3)
        return self.bounds[0] + (idx + 0.5) * self.voxel

    def index_of(self, points: np.ndarray) -> np.ndarray:
        """Voxel indices (n, 3) int64 of map-frame points (n, 3); -1 rows where outside."""
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        idx = np.floor((pts - self.bounds[0]) / self.voxel).astype(np.int64)
        outside = np.any((idx < 0) | (idx >= np.asarray(self.shape)), axis=1)
        idx[outside] = -1
        return idx

    def probability_at(self, points: np.ndarray) -> np.ndarray:
        """m_p of the voxels containing the points (0 outside the grid)."""
        idx = self.index_of(points)
        out = np.zeros(len(idx), dtype=np.float32)
        inside = idx[:, 0] >= 0
        out[inside] = self.prob[tuple(idx[inside].T)]
        return out

    def voxels_above(self, threshold: float) -> tuple[np.ndarray, np.ndarray]:
        """Centres (n, 3) float32 and probabilities (n,) of the voxels with m_p >= threshold."""
        idx = np.argwhere(self.prob >= threshold)
        values = self.prob[tuple(idx.T)] if len(idx) else np.zeros(0, np.float32)
        return self.centres(idx).astype(np.float32), values.astype(np.float32)

    # ---- Algorithm 1 ------------------------------------------------------------------------
    def project(self, image: np.ndarray, camera_pose: np.ndarray) -> np.ndarray:
        """The sky-image value each voxel sees from this camera pose (no update), float32."""
        out = np.empty(self.shape, dtype=np.float32)
        rot_t, cam = _camera_args(camera_pose)
        kernels.project_image(out, *self.axes, rot_t, cam, _as_image(image))
        return out

    def update(self, dwell: DwellImage) -> UpdateReport:
        """Apply one dwell with Algorithm 1; a dwell already applied is ignored."""
        key = dwell_key(dwell)
        counts = int(dwell.counts)
        duration = float(dwell.duration)
        if counts < 0:
            raise ValueError(f"dwell {dwell.dwell_id}: negative counts {counts}")
        if key in self.dwell_keys:
            return UpdateReport(self.isotope, key[0], False, False, 0.0, 0.0, counts, duration, 0)
        p_image = occupancy_image(dwell.image, counts)
        rot_t, cam = _camera_args(dwell.camera_pose)
        first = self.dwells == 0
        if first:
            # t = 1: both weights are 0/0 (DESIGN.md section 7); m = p^(1) everywhere.
            alpha_c = alpha_t = 1.0
        else:
            w = algorithm1_weights(
                counts,
                duration,
                self.total_counts,
                self.total_time,
                self.first_duration,
                self.alpha_mode,
            )
            alpha_c, alpha_t = w.alpha_c, w.alpha_t
        if not p_image.any():
            # p = 0 everywhere: every voxel is a negative measurement (threshold > 0).
            self.prob *= np.float32(1.0 - alpha_t)
            positives = 0
        else:
            positives = int(
                kernels.update_in_chunks(
                    self.prob,
                    *self.axes,
                    rot_t,
                    cam,
                    p_image,
                    np.float32(self.occupancy_threshold),
                    np.float32(alpha_c),
                    np.float32(alpha_t),
                )
            )
        if first:
            self.first_duration = duration
        self.dwells += 1
        self.total_counts += counts
        self.total_time += duration
        self.dwell_keys.append(key)
        self.camera_positions.append(tuple(float(v) for v in dwell.camera_position))
        return UpdateReport(
            self.isotope, key[0], True, first, alpha_c, alpha_t, counts, duration, positives
        )

    def reset(self) -> None:
        self.prob.fill(0.0)
        self.dwells = 0
        self.total_counts = 0
        self.total_time = 0.0
        self.first_duration = 0.0
        self.dwell_keys.clear()
        self.camera_positions.clear()

    # ---- state for persistence --------------------------------------------------------------
    def state(self) -> dict:
        """Everything except ``prob`` as JSON-compatible values."""
        return {
            "isotope": self.isotope,
            "bounds": self.bounds.tolist(),
            "voxel": self.voxel,
            "occupancy_threshold": self.occupancy_threshold,
            "alpha_mode": self.alpha_mode,
            "dwells": self.dwells,
            "total_counts": self.total_counts,
            "total_time": self.total_time,
            "first_duration": self.first_duration,
            "dwell_keys": [list(k) for k in self.dwell_keys],
            "camera_positions": [list(p) for p in self.camera_positions],
        }

    @classmethod
    def from_state(cls, state: dict, prob: np.ndarray) -> VoxelGrid:
        grid = cls(
            np.asarray(state["bounds"], dtype=np.float64),
            float(state["voxel"]),
            occupancy_threshold=float(state["occupancy_threshold"]),
            alpha_mode=str(state["alpha_mode"]),
            isotope=str(state["isotope"]),
        )
        if prob.shape != grid.shape:
            raise ValueError(f"probability array {prob.shape} does not match grid {grid.shape}")
        grid.prob[...] = prob
        grid.dwells = int(state["dwells"])
        grid.total_counts = int(state["total_counts"])
        grid.total_time = float(state["total_time"])
        grid.first_duration = float(state["first_duration"])
        grid.dwell_keys = [(int(k[0]), float(k[1]), float(k[2])) for k in state["dwell_keys"]]
        grid.camera_positions = [tuple(float(v) for v in p) for p in state["camera_positions"]]
        return grid


def _camera_args(camera_pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    pose = np.asarray(camera_pose, dtype=np.float64)
    if pose.shape != (4, 4) or not np.all(np.isfinite(pose)):
        raise ValueError("camera pose must be a finite 4x4 matrix")
    rot = pose[:3, :3]
    if not np.allclose(rot @ rot.T, np.eye(3), atol=1e-5):
        raise ValueError("camera pose rotation is not orthonormal")
    return np.ascontiguousarray(rot.T, dtype=np.float32), pose[:3, 3].astype(np.float32)


def _as_image(image: np.ndarray) -> np.ndarray:
    img = np.ascontiguousarray(image, dtype=np.float32)
    if img.ndim != 2:
        raise ValueError(f"sky image must be 2-D, got shape {img.shape}")
    return img
