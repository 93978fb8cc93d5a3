"""The occupancy mapper core (the paper's mapper): dwell images in, Algorithm 1 maps, sources.

Behind :class:`gamma_loc.mapping.protocol.MapperCore`: :meth:`OccupancyMapper.add_dwell` queues
a dwell (bounded), :meth:`OccupancyMapper.update` applies the queued ones to their isotope's map
(a dwell already in the map, e.g. replayed from the imager's latched history, is skipped), and
the sources are read off the maps per :class:`SourceSelection`. Snapshots are
:mod:`gamma_loc.mapping.occupancy.persistence` files.
"""

from __future__ import annotations

import contextlib
import os
import threading
import time
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from gamma_loc.atomic_write import temporaries_of
from gamma_loc.estimation.table import SourceEstimate
from gamma_loc.imaging.dwell import DwellImage
from gamma_loc.mapping.occupancy.algorithm1 import DEFAULT_ALPHA_MODE
from gamma_loc.mapping.occupancy.persistence import load_snapshot, save_snapshot
from gamma_loc.mapping.occupancy.radiation_map import RadiationMap
from gamma_loc.mapping.protocol import (
    SnapshotMismatchError,
    SourceSelection,
    UnsupportedInputError,
    UpdateReport,
    voxel_array,
)

MAX_QUEUED_DWELLS = 256  # dwells wait milliseconds; more than this means updates have stalled


@dataclass(frozen=True)
class OccupancySettings:
    bounds: tuple[float, ...] = (0.0, 0.0, 0.0, 15.0, 15.0, 15.0)  # xmin ymin zmin xmax ...
    voxel: float = 0.10
    occupancy_threshold: float = 0.5
    alpha_mode: str = DEFAULT_ALPHA_MODE
    sources: SourceSelection = field(default_factory=SourceSelection)

    @classmethod
    def from_params(cls, p: Mapping[str, Any]) -> OccupancySettings:
        """From the ``radiation_mapper`` parameter values (names as declared by the node)."""
        return cls(
            bounds=tuple(float(v) for v in p["bounds"]),
            voxel=float(p["voxel_size"]),
            occupancy_threshold=float(p["occupancy_threshold"]),
            alpha_mode=str(p["alpha_mode"]),
            sources=SourceSelection(
                threshold=float(p["source_threshold"]),
                relative=float(p["source_relative_threshold"]),
                min_voxels=int(p["min_source_voxels"]),
                max_sources=int(p["max_sources"]),
            ),
        )

    def new_map(self) -> RadiationMap:
        return RadiationMap(
            np.asarray(self.bounds, dtype=np.float64).reshape(2, 3),
            self.voxel,
            occupancy_threshold=self.occupancy_threshold,
            alpha_mode=self.alpha_mode,
        )


class OccupancyMapper:
    inputs = "dwells"
    update_period_s = None

    def __init__(self, settings: OccupancySettings | None = None) -> None:
        self.settings = settings or OccupancySettings()
        self.rmap = self.settings.new_map()
        self._queue: deque[DwellImage] = deque(maxlen=MAX_QUEUED_DWELLS)
        self._dropped = 0
        self._lock = threading.RLock()
        self._unsaved = False

    # --- inputs ---

    def add_dwell(self, dwell: DwellImage) -> None:
        with self._lock:
            if len(self._queue) == self._queue.maxlen:
                self._dropped += 1
            self._queue.append(dwell)

    def add_events(self, hits: np.ndarray) -> None:
        raise UnsupportedInputError("the occupancy mapper takes dwell images, not events")

    def add_pose(self, t: float, t_map_base: np.ndarray) -> None:
        raise UnsupportedInputError("the occupancy mapper takes dwell images, not poses")

    @property
    def dirty(self) -> bool:
        return bool(self._queue)

    @property
    def unsaved(self) -> bool:
        return self._unsaved

    # --- work ---

    def update(self) -> UpdateReport:
        """Apply every queued dwell (one Algorithm 1 update per dwell and isotope)."""
        report = UpdateReport()
        with self._lock:
            if self._dropped:
                report.errors.append(f"{self._dropped} dwell(s) dropped: the queue was full")
                self._dropped = 0
            while self._queue:
                self._apply(self._queue.popleft(), report)
            self._unsaved |= report.changed
            report.summary = self.summary()
        return report

    def _apply(self, dwell: DwellImage, report: UpdateReport) -> None:
        t0 = time.perf_counter()
        try:
            rep = self.rmap.update(dwell)
        except ValueError as err:
            report.errors.append(f"dwell {dwell.dwell_id} {dwell.isotope}: {err}")
            return
        if not rep.applied:
            report.notes.append(f"dwell {rep.dwell_id} {rep.isotope} already in the map; ignored")
            return
        report.changed = True
        report.notes.append(
            f"dwell {rep.dwell_id} {rep.isotope} applied: counts {rep.counts}, "
            f"{rep.duration:.1f} s, alpha_c {rep.alpha_c:.3f}, alpha_t {rep.alpha_t:.3f}, "
            f"{rep.positive_voxels} positive voxels, {(time.perf_counter() - t0) * 1e3:.1f} ms"
        )

    # --- outputs ---

    @property
    def data_time(self) -> float | None:
        """The end of the latest dwell in the map (None while it has none)."""
        with self._lock:
            ends = [key[2] for grid in self.rmap for key in grid.dwell_keys]
        return max(ends) if ends else None

    def estimates(self, selection: SourceSelection | None = None) -> list[SourceEstimate]:
        s = selection or self.settings.sources
        with self._lock:
            return self.rmap.sources(s.threshold, s.relative, s.min_voxels, s.max_sources)

    def voxel_points(self, threshold: float, cap: int) -> np.ndarray:
        """Voxels whose max-over-isotopes m_p >= threshold; intensity = that m_p."""
        with self._lock:
            return voxel_array(*self.rmap.voxels(threshold, cap))

    # --- snapshots ---

    def snapshot_file(self, base: str | os.PathLike) -> Path:
        return Path(base).expanduser()

    def save(self, path: str | os.PathLike, extra: dict | None = None) -> Path:
        with self._lock:
            out = save_snapshot(self.rmap, path, extra=extra)
            self._unsaved = False
        return out

    def load(self, path: str | os.PathLike) -> bool:
        """Restore the map of a snapshot made with this grid and Algorithm 1 setting."""
        for tmp in temporaries_of(path):  # a killed writer's; the snapshot itself is whole
            with contextlib.suppress(OSError):
                tmp.unlink()
        try:
            restored, _ = load_snapshot(path)
        except FileNotFoundError:
            return False
        mine = self.rmap
        same = (
            restored.shape == mine.shape
            and np.allclose(restored.bounds, mine.bounds)
            and restored.occupancy_threshold == mine.occupancy_threshold
            and restored.alpha_mode == mine.alpha_mode
        )
        if not same:
            raise SnapshotMismatchError(
                f"snapshot {path} was made with another grid or Algorithm 1 setting; starting "
                "an empty map (the file is replaced at the next dwell)"
            )
        with self._lock:
            self.rmap = restored
            self._unsaved = False
        return True

    def reset(self) -> None:
        with self._lock:
            self.rmap = self.settings.new_map()
            self._queue.clear()
            self._unsaved = True

    def summary(self) -> str:
        return f"{self.rmap.dwell_count} dwells"

    def describe(self) -> str:
        m = self.rmap
        return f"grid {m.shape} at {m.voxel:g} m, {m.dwell_count} dwell(s) restored"

    def close(self) -> None:
        """Nothing to release: the map is saved after every update."""
