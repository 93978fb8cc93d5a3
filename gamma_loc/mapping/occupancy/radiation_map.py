"""One occupancy map per isotope (or energy window), created on the isotope's first dwell."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from gamma_loc.imaging.dwell import DwellImage
from gamma_loc.mapping.occupancy.algorithm1 import ALPHA_MODES, DEFAULT_ALPHA_MODE
from gamma_loc.mapping.occupancy.grid import UpdateReport, VoxelGrid, grid_geometry
from gamma_loc.mapping.occupancy.sources import SourceEstimate, extract_sources
from gamma_loc.mapping.protocol import strongest


class RadiationMap:
    """A container of :class:`VoxelGrid` keyed by isotope, all over the same bounds and voxel."""

    def __init__(
        self,
        bounds: np.ndarray,
        voxel: float = 0.10,
        occupancy_threshold: float = 0.5,
        alpha_mode: str = DEFAULT_ALPHA_MODE,
    ) -> None:
        self.voxel = float(voxel)
        self.bounds, self.shape = grid_geometry(bounds, self.voxel)
        if not 0.0 < occupancy_threshold <= 1.0:
            raise ValueError(f"occupancy_threshold must be in (0, 1], got {occupancy_threshold}")
        if alpha_mode not in ALPHA_MODES:
            raise ValueError(f"alpha_mode must be one of {ALPHA_MODES}, got {alpha_mode!r}")
        self.occupancy_threshold = float(occupancy_threshold)
        self.alpha_mode = alpha_mode
        self.maps: dict[str, VoxelGrid] = {}

    def _new_grid(self, isotope: str) -> VoxelGrid:
        return VoxelGrid(
            self.bounds,
            self.voxel,
            occupancy_threshold=self.occupancy_threshold,
            alpha_mode=self.alpha_mode,
            isotope=isotope,
        )

    def grid(self, isotope: str) -> VoxelGrid:
        """The isotope's map, created (all zeros, no dwells) if it does not exist yet."""
        if isotope not in self.maps:
            self.maps[isotope] = self._new_grid(isotope)
        return self.maps[isotope]

    def update(self, dwell: DwellImage) -> UpdateReport:
        if not dwell.isotope:
            raise ValueError(f"dwell {dwell.dwell_id} has no isotope label")
        return self.grid(dwell.isotope).update(dwell)

    def add(self, grid: VoxelGrid) -> None:
        """Insert a restored map (persistence); its geometry must match this container."""
        if grid.shape != self.shape or not np.allclose(grid.bounds, self.bounds):
            raise ValueError(f"map {grid.isotope!r} does not match the container's grid")
        self.maps[grid.isotope] = grid

    def __getitem__(self, isotope: str) -> VoxelGrid:
        return self.maps[isotope]

    def __contains__(self, isotope: object) -> bool:
        return isotope in self.maps

    def __iter__(self) -> Iterator[VoxelGrid]:
        return iter(self.maps.values())

    def __len__(self) -> int:
        return len(self.maps)

    @property
    def isotopes(self) -> list[str]:
        return list(self.maps)

    @property
    def dwell_count(self) -> int:
        """Distinct dwells seen over all isotopes (a dwell imaged for 3 isotopes counts once)."""
        return len({k for g in self.maps.values() for k in g.dwell_keys})

    def merged_probability(self) -> np.ndarray | None:
        """m_p of every voxel, max over isotopes (None while no isotope has a map)."""
        grids = list(self.maps.values())
        if not grids:
            return None
        return grids[0].prob if len(grids) == 1 else np.maximum.reduce([g.prob for g in grids])

    def voxels(self, threshold: float, cap: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Centres (n, 3) and merged m_p (n,) of voxels with m_p >= threshold (the ``cap`` most
        probable if more)."""
        merged = self.merged_probability()
        if merged is None:
            return np.zeros((0, 3)), np.zeros(0, np.float32)
        flat = strongest(merged, threshold, merged.size if cap is None else cap)
        idx = np.stack(np.unravel_index(flat, merged.shape), axis=1)
        return next(iter(self)).centres(idx), merged.ravel()[flat]

    def camera_positions(self) -> np.ndarray:
        """Camera positions (n, 3) of the distinct dwells, in the order first seen."""
        seen: dict[tuple, tuple] = {}
        for g in self.maps.values():
            for key, pos in zip(g.dwell_keys, g.camera_positions, strict=True):
                seen.setdefault(tuple(key), pos)
        ordered = sorted(seen.items(), key=lambda kv: (kv[0][1], kv[0][0]))
        return np.array([p for _, p in ordered], dtype=np.float64).reshape(-1, 3)

    def sources(
        self,
        threshold: float = 0.5,
        relative: float = 0.7,
        min_voxels: int = 1,
        max_per_isotope: int | None = None,
    ) -> list[SourceEstimate]:
        """Source estimates of every isotope's map (``extract_sources``), most confident first."""
        found = [
            s
            for g in self.maps.values()
            for s in extract_sources(g, threshold, relative, min_voxels, max_per_isotope)
        ]
        return sorted(found, key=lambda s: (-s.confidence, -s.n_voxels))

    def reset(self) -> None:
        """Forget every dwell (maps are dropped; isotopes reappear with their next dwell)."""
        self.maps.clear()
