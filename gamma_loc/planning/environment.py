"""Where the robot may go: environment bounds, box obstacles, a clearance margin (no ROS)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class Box:
    """Axis-aligned box obstacle, metres in ``map``."""

    lo: tuple[float, float, float]
    hi: tuple[float, float, float]

    def __post_init__(self) -> None:
        if any(h <= lo for lo, h in zip(self.lo, self.hi, strict=True)):
            raise ValueError(
                f"obstacle box needs min < max on every axis, got {self.lo} {self.hi}"
            )


@dataclass(frozen=True)
class Environment:
    """Bounds and obstacles; ``margin`` keeps waypoints and paths that far from walls and boxes."""

    lo: tuple[float, float, float]
    hi: tuple[float, float, float]
    obstacles: tuple[Box, ...] = field(default_factory=tuple)
    margin: float = 0.25

    def __post_init__(self) -> None:
        if any(h - lo <= 2 * self.margin for lo, h in zip(self.lo, self.hi, strict=True)):
            raise ValueError(
                f"bounds {self.lo} {self.hi} leave no room inside margin {self.margin}"
            )
        if self.margin < 0:
            raise ValueError(f"margin must be >= 0, got {self.margin}")

    @classmethod
    def from_bounds(cls, bounds, obstacles=(), margin: float = 0.25) -> Environment:
        """From ``[[x0, y0, z0], [x1, y1, z1]]`` and boxes given as (min, max) pairs or Box."""
        b = np.asarray(bounds, dtype=float)
        if b.shape != (2, 3):
            raise ValueError(f"bounds must be [[x0, y0, z0], [x1, y1, z1]], got shape {b.shape}")
        boxes = tuple(
            o if isinstance(o, Box) else Box(tuple(map(float, o[0])), tuple(map(float, o[1])))
            for o in obstacles
        )
        return cls(tuple(map(float, b[0])), tuple(map(float, b[1])), boxes, float(margin))

    @property
    def extent(self) -> np.ndarray:
        return np.asarray(self.hi) - np.asarray(self.lo)

    @property
    def centre(self) -> np.ndarray:
        return (np.asarray(self.hi) + np.asarray(self.lo)) / 2

    def inside(self, points: np.ndarray, planar: bool = False) -> np.ndarray:
        """Points (N, 3) inside the bounds less the margin (z ignored for a planar robot)."""
        p = np.asarray(points, dtype=float).reshape(-1, 3)
        lo = np.asarray(self.lo) + self.margin
        hi = np.asarray(self.hi) - self.margin
        ok = (p >= lo) & (p <= hi)
        if planar:
            ok[:, 2] = True
        return ok.all(axis=1)

    def clamp(self, point: np.ndarray) -> np.ndarray:
        lo = np.asarray(self.lo) + self.margin
        hi = np.asarray(self.hi) - self.margin
        return np.clip(np.asarray(point, dtype=float), lo, hi)

    def path_clear(self, start: np.ndarray, ends: np.ndarray) -> np.ndarray:
        """True where the straight segment start -> end (N, 3) misses every inflated obstacle."""
        e = np.asarray(ends, dtype=float).reshape(-1, 3)
        clear = np.ones(len(e), dtype=bool)
        p0 = np.asarray(start, dtype=float)
        d = e - p0
        for box in self.obstacles:
            lo = np.asarray(box.lo) - self.margin
            hi = np.asarray(box.hi) + self.margin
            clear &= ~_segment_hits_box(p0, d, lo, hi)
        return clear

    def ray_exit_distance(self, origin: np.ndarray, direction: np.ndarray) -> float:
        """Distance along a unit direction from an inside point to the bounds (margin ignored)."""
        o = np.asarray(origin, dtype=float)
        u = np.asarray(direction, dtype=float)
        with np.errstate(divide="ignore", invalid="ignore"):
            t_hi = np.where(u > 0, (np.asarray(self.hi) - o) / u, np.inf)
            t_lo = np.where(u < 0, (np.asarray(self.lo) - o) / u, np.inf)
        return float(max(0.0, np.min(np.minimum(t_hi, t_lo))))


def segment_distance_sq(start: np.ndarray, ends: np.ndarray, point: np.ndarray) -> np.ndarray:
    """Squared distance from ``point`` to each straight segment start -> end (N, 3): the closest
    approach of the whole path, not only of its end (a 4 m step can hop across a 2 m circle)."""
    p0 = np.asarray(start, dtype=float)
    d = np.asarray(ends, dtype=float).reshape(-1, 3) - p0
    w = np.asarray(point, dtype=float) - p0
    length2 = np.einsum("ni,ni->n", d, d)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(length2 > 0, np.clip((d @ w) / length2, 0.0, 1.0), 0.0)
    gap = t[:, None] * d - w  # closest point of each segment minus ``point``
    return np.einsum("ni,ni->n", gap, gap)


def _segment_hits_box(p0: np.ndarray, d: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Slab test for segments p0 + t d, t in [0, 1], against one box; d has shape (N, 3)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / d
        t1 = (lo - p0) * inv
        t2 = (hi - p0) * inv
    # Axis parallel to the slab: inside the slab -> no constraint, outside -> miss.
    parallel = d == 0
    inside_slab = (p0 >= lo) & (p0 <= hi)
    tmin_axis = np.where(parallel, np.where(inside_slab, -np.inf, np.inf), np.minimum(t1, t2))
    tmax_axis = np.where(parallel, np.where(inside_slab, np.inf, -np.inf), np.maximum(t1, t2))
    t_enter = np.max(tmin_axis, axis=1)
    t_exit = np.min(tmax_axis, axis=1)
    return (t_enter <= t_exit) & (t_exit >= 0.0) & (t_enter <= 1.0)
