"""The occupancy mapper core (the paper's mapper): dwell images in, Algorithm 1 maps, sources.

Behind :class:`gamma_loc.mapping.protocol.MapperCore`: :meth:`OccupancyMapper.add_dwell` queues
a dwell (bounded), :meth:`OccupancyMapper.update` applies the queued ones to their isotope's map
(a dwell already in the map, e.g. replayed from the imager's latched history, is skipped), and
the sources are read off the maps per :class:`SourceSelection`. Snapshots are
:mod:`gamma_loc.mapping.occupancy.persistence` files.

The estimate (``estimator = "fit"``; :mod:`gamma_loc.mapping.estimate`): the core also takes
the camera's list-mode events (and poses, for ``fit_events = "all"``: there
:class:`gamma_loc.mapping.mlem3d.online.OnlineMapper3D` poses them and serves as the store), and
after the dwells of an update it fits the sources to the events, seeded by the map's
components; the table is the fit's rows (an isotope with no fitted source yet: its
components). The fit takes the events inside the mapped dwells (``fit_events = "dwells"``, the
default: the data the map itself rests on, each dwell's events posed by its record's camera pose,
one trajectory sample per dwell, :mod:`gamma_loc.mapping.dwell_events`; a dwell whose events
have not all come in is left out, said once, and taken as soon as they have). ``"all"`` adds the
events recorded while driving, posed from odometry. The events are not in the snapshot: after a
restart the fit goes on with the dwells recorded since, seeded by the restored map.
``estimator = "map"``: the paper's components only (events are refused).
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
from gamma_loc.estimation.apsl import FitConfig
from gamma_loc.estimation.table import SourceEstimate
from gamma_loc.estimation.update import UpdateConfig
from gamma_loc.imaging.dwell import DwellImage
from gamma_loc.mapping.dwell_events import COVER_WAIT_S, DwellEvents, DwellSpan
from gamma_loc.mapping.estimate import EstimatorSettings, SourceFitter
from gamma_loc.mapping.mlem3d.online import OnlineMapper3D, OnlineSettings
from gamma_loc.mapping.occupancy.algorithm1 import DEFAULT_ALPHA_MODE
from gamma_loc.mapping.occupancy.grid import dwell_key
from gamma_loc.mapping.occupancy.persistence import load_snapshot, save_snapshot
from gamma_loc.mapping.occupancy.radiation_map import RadiationMap
from gamma_loc.mapping.protocol import (
    SnapshotMismatchError,
    SourceSelection,
    UnsupportedInputError,
    UpdateReport,
    voxel_array,
)
from gamma_loc.system_model.data import ListModeData

MAX_QUEUED_DWELLS = 256  # dwells wait milliseconds; more than this means updates have stalled


@dataclass(frozen=True)
class _Box:
    min: np.ndarray
    max: np.ndarray
    material: str = "concrete"


def _boxes(values) -> tuple:
    """Known obstacles for the fit from a flat [xmin, ymin, zmin, xmax, ymax, zmax, ...] list
    (concrete); () for none."""
    v = np.asarray(values if values is not None else [], dtype=np.float64).reshape(-1, 6)
    return tuple(_Box(r[:3].copy(), r[3:].copy()) for r in v)


@dataclass(frozen=True)
class OccupancySettings:
    bounds: tuple[float, ...] = (0.0, 0.0, 0.0, 15.0, 15.0, 15.0)  # xmin ymin zmin xmax ...
    voxel: float = 0.10
    occupancy_threshold: float = 0.5
    alpha_mode: str = DEFAULT_ALPHA_MODE
    sources: SourceSelection = field(default_factory=SourceSelection)
    estimator: EstimatorSettings = field(default_factory=EstimatorSettings)
    fit_isotopes: tuple[str, ...] = ("Cs-137",)  # windows whose events are kept for the fit
    fit_events: str = "dwells"  # 'dwells': events inside the mapped dwells only; 'all'

    camera_mount: tuple[float, ...] = (0.0,) * 6  # base_link -> gamma_camera (odometry poses)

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
            estimator=EstimatorSettings(
                estimator=str(p.get("estimator", "fit")),
                update=UpdateConfig(
                    fit=FitConfig(min_camera_time_s=float(p.get("fit_min_camera_time_s", 0.0)))
                ),
                obstacles=_boxes(p.get("fit_obstacles")),
            ),
            fit_isotopes=tuple(str(v) for v in p.get("mlem3d_isotopes", ("Cs-137",))),
            camera_mount=tuple(float(v) for v in p.get("mlem3d_camera_mount", (0.0,) * 6)),
        )

    def event_store(self) -> OnlineMapper3D | DwellEvents:
        if self.fit_events == "dwells":
            return DwellEvents(self.fit_isotopes)
        b = np.asarray(self.bounds, dtype=np.float64).reshape(2, 3)
        return OnlineMapper3D(
            OnlineSettings(
                isotopes=self.fit_isotopes,
                bounds=(tuple(b[0]), tuple(b[1])),
                camera_mount=self.camera_mount,
            )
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
        # Two locks: the queue's is held for an append or a pop only, so that a dwell coming in
        # never waits for an update; the map's is never held during a fit (seconds).
        self._queue_lock = threading.Lock()
        self._lock = threading.RLock()
        self._generation = 0  # reset() bumps it: a fit begun before a reset is discarded
        self.left_out: dict[tuple, tuple[int, int]] = {}  # (isotope, dwell key) -> cones in/due
        self._unsaved = False
        fits = self.settings.estimator.fits
        self.takes_events = fits  # the node subscribes to events and odometry too
        self.events = self.settings.event_store() if fits else None
        self.fitter = SourceFitter(self.rmap.bounds, self.settings.estimator)
        self._spans: dict[tuple, DwellSpan] = {}  # (isotope, dwell key) -> its record's span

    # --- inputs ---

    def add_dwell(self, dwell: DwellImage) -> None:
        with self._queue_lock:
            if len(self._queue) == self._queue.maxlen:
                self._dropped += 1
            self._queue.append(dwell)

    def add_events(self, hits: np.ndarray) -> None:
        if self.events is None:
            raise UnsupportedInputError("estimator 'map' takes dwell images, not events")
        self.events.add_events(hits)

    def add_pose(self, t: float, t_map_base: np.ndarray) -> None:
        if self.events is None:
            raise UnsupportedInputError("estimator 'map' takes dwell images, not poses")
        self.events.add_pose(t, t_map_base)

    @property
    def dirty(self) -> bool:
        return bool(self._queue)

    @property
    def unsaved(self) -> bool:
        return self._unsaved

    # --- work ---

    def update(self) -> UpdateReport:
        """Apply every queued dwell (one Algorithm 1 update per dwell and isotope), then fit.
        The fit runs outside the map's lock: the outputs stay readable meanwhile."""
        report = UpdateReport()
        with self._queue_lock:
            dwells, dropped = list(self._queue), self._dropped
            self._queue.clear()
            self._dropped = 0
        if dropped:
            report.errors.append(f"{dropped} dwell(s) dropped: the queue was full")
        self._await_events(dwells, report)
        with self._lock:
            generation = self._generation
            for dwell in dwells:
                self._apply(dwell, report)
            self._unsaved |= report.changed
            jobs = self._fit_jobs(report) if report.changed and self.events is not None else []
        counts = ", ".join(f"{k} {v}" for k, v in self.events.counters.items()) if jobs else ""
        for label, data, seeds, used in jobs:
            t0 = time.perf_counter()
            res = self.fitter.fit(data, seeds, label)
            report.notes.append(
                f"fit {label}: {data.n} cones ({used}), {res.k} source(s), "
                f"{(time.perf_counter() - t0):.2f} s; events so far: {counts}"
            )
        with self._lock:
            if generation != self._generation:  # reset while fitting: the fit is stale
                self.fitter.reset()
            report.summary = self.summary()
        return report

    def _await_events(self, dwells: list[DwellImage], report: UpdateReport) -> None:
        """A record may overtake its dwell's last events (another topic): wait for them here,
        outside the map's lock, so that the intake and the outputs go on meanwhile."""
        if not isinstance(self.events, DwellEvents):
            return
        for dwell in dwells:
            span = DwellSpan.of(dwell, dwell_key(dwell))
            waited = self.events.await_dwell(dwell.isotope, span, COVER_WAIT_S)
            if waited > 0:
                report.notes.append(
                    f"dwell {dwell.dwell_id} {dwell.isotope}: waited {waited:.1f} s for its "
                    "last events"
                )

    def _fit_jobs(self, report: UpdateReport) -> list[tuple[str, ListModeData, np.ndarray, str]]:
        """(window, data, seeds, what was used) of every window with events to fit, seeded by
        its map's components; a dwell whose events are not all here is left out and said."""
        assert self.events is not None
        s = self.settings.sources
        jobs = []
        if isinstance(self.events, DwellEvents):
            windows = {label: None for label in self.events.labels}
        else:
            windows = self.events.snapshot_data()
        for label, everything in windows.items():
            data: ListModeData | None = everything
            used = "all events"
            if isinstance(self.events, DwellEvents):
                data, used = self._dwell_data(label, report)
            if data is None or data.live_s <= 0:
                continue
            comps = [
                c
                for c in self.rmap.sources(s.threshold, s.relative, s.min_voxels, None)
                if c.isotope == label
            ]
            seeds = np.array([c.position for c in comps]).reshape(-1, 3)
            if not len(seeds) and label not in self.fitter.results:
                continue
            jobs.append((label, data, seeds, used))
        return jobs

    def _dwell_data(self, label: str, report: UpdateReport) -> tuple[ListModeData | None, str]:
        """The events inside the mapped dwells of ``label``; the dwells left out (their events
        incomplete) are kept in :attr:`left_out` and each newly short one is a warning."""
        assert isinstance(self.events, DwellEvents)
        keys = self.rmap[label].dwell_keys if label in self.rmap else []
        # a dwell restored from a snapshot has no record here (and its events are gone)
        spans = [self._spans[(label, k)] for k in keys if (label, k) in self._spans]
        missing: list[tuple[int, int, int]] = []
        data, n_used = self.events.data(label, spans, missing=missing)
        short = {(label, spans[k].key): (here, due) for k, here, due in missing}
        for (iso, key), (here, due) in short.items():
            if (iso, key) not in self.left_out:
                report.warnings.append(
                    f"fit {iso}: dwell {key[1]:.1f}-{key[2]:.1f} s left out, {here} of its "
                    f"{due} imaged events arrived"
                )
        self.left_out = {k: v for k, v in self.left_out.items() if k[0] != label} | short
        return data, f"{n_used} of {len(keys)} dwells"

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
        key = dwell_key(dwell)
        self._spans[(dwell.isotope, key)] = DwellSpan.of(dwell, key)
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
        """The fit's rows of every isotope where it found a source, the map's components of
        the others (no events, or one dwell so far: range and activity are one unknown)."""
        s = selection or self.settings.sources
        with self._lock:
            comps = self.rmap.sources(s.threshold, s.relative, s.min_voxels, s.max_sources)
            fitted = {iso for iso, r in self.fitter.results.items() if r.sources}
            rows = [c for c in comps if c.isotope not in fitted]
            for iso in fitted:
                rows += self.fitter.estimates(iso)[: s.max_sources]
        return rows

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
            with self._queue_lock:
                self._queue.clear()
            self._generation += 1
            self.left_out.clear()
            self.fitter.reset()
            self._spans.clear()
            if self.events is not None:
                self.events.reset()
            self._unsaved = True

    def summary(self) -> str:
        return f"{self.rmap.dwell_count} dwells"

    def describe(self) -> str:
        m = self.rmap
        return f"grid {m.shape} at {m.voxel:g} m, {m.dwell_count} dwell(s) restored"

    def close(self) -> None:
        """Nothing to release: the map is saved after every update."""
