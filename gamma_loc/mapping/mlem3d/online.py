"""The ``mlem3d`` mode of the radiation mapper as a pure core: events + odometry in, a 3D map and
fitted point sources out, crash-safe.

Events may arrive before the odometry that covers their time: they wait in a queue until the pose
buffer reaches past them (or are dropped, counted, once they are older than ``pose_wait_s``
behind the newest pose). Each posed event is sequenced and turned into a world cone per isotope
window as it comes (cheap); :meth:`OnlineMapper3D.update` then runs the 3D MLEM (coarse to fine)
and the APSL fit over everything so far (seconds: the node runs it on a worker thread). The
recording intervals come from the event times (a gap of more than ``max_gap_s`` means the camera
was not recording), the trajectory from the pose buffer over them.

For long missions the 3D MLEM uses at most ``max_mlem_events`` events (a deterministic random
subset; the sensitivity is scaled by the same fraction). The estimate is the list-mode fit
seeded by the map's peaks and the previous fit (:func:`gamma_loc.estimation.update.fit_update`:
its search on at most ``max_fit_events`` events, its polish and covariance on all of them).

The core implements :class:`gamma_loc.mapping.protocol.MapperCore`: thread-safe (an internal
lock), with :meth:`update` taking the lock only to copy its inputs and to store its results, so
that events keep coming in during the seconds of a reconstruction. The snapshot holds the inputs
(cones, recording intervals, poses); a restart recomputes the map from them.
"""

from __future__ import annotations

import contextlib
import os
import threading
import time
import zipfile
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from gamma_loc.atomic_write import atomic_file, temporaries_of
from gamma_loc.estimation.apsl import FitConfig, FitResult
from gamma_loc.estimation.table import SourceEstimate
from gamma_loc.estimation.update import UpdateConfig, fit_update
from gamma_loc.geometry.poses import PoseBuffer
from gamma_loc.geometry.trajectory import Trajectory
from gamma_loc.imaging.cones import build_cones
from gamma_loc.imaging.config import ImagingConfig
from gamma_loc.imaging.pipeline import resolve_window
from gamma_loc.imaging.world_cones import WorldCones, cones_from_buffer
from gamma_loc.listmode import HIT_DTYPE, concat, event_slices
from gamma_loc.mapping.mlem3d.mlem import Mlem3dConfig, Mlem3dResult, reconstruct
from gamma_loc.mapping.mlem3d.peaks import MapPeak, map_peaks
from gamma_loc.mapping.protocol import (
    SnapshotError,
    SnapshotMismatchError,
    SourceSelection,
    UnsupportedInputError,
    UpdateReport,
    strongest,
    voxel_array,
)
from gamma_loc.system_model.data import ListModeData
from gamma_loc.system_model.response import load_response
from gamma_loc.system_model.settings import ModelSettings

SNAPSHOT_VERSION = 1
SNAPSHOT_SUFFIX = ".mlem3d.npz"  # beside the occupancy snapshot of the same snapshot_path
_CONE_FIELDS = tuple(f.name for f in fields(WorldCones))


@dataclass(frozen=True)
class OnlineSettings:
    isotopes: tuple[str, ...] = ("Cs-137",)
    bounds: tuple[tuple[float, float, float], tuple[float, float, float]] = (
        (0.0, 0.0, 0.0),
        (15.0, 15.0, 15.0),
    )
    camera_mount: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    mlem: Mlem3dConfig = field(default_factory=Mlem3dConfig)
    fit: FitConfig = field(default_factory=FitConfig)
    imaging: ImagingConfig = field(default_factory=ImagingConfig)
    model: ModelSettings = field(default_factory=ModelSettings)
    max_gap_s: float = 5.0
    pose_gap_s: float = 0.5
    pose_wait_s: float = 5.0
    trajectory_step_s: float = 0.25
    max_mlem_events: int = 20000
    max_fit_events: int = 8000  # the fit's search subset (its polish and covariance: all events)
    update_period_s: float = 10.0  # how often the node runs update() while events come in

    @classmethod
    def from_params(cls, p: Mapping[str, Any]) -> OnlineSettings:
        """From the ``radiation_mapper`` parameter values (names as declared by the node)."""
        b = [float(v) for v in p["bounds"]]
        return cls(
            isotopes=tuple(str(v) for v in p["mlem3d_isotopes"]),
            bounds=(tuple(b[:3]), tuple(b[3:])),
            camera_mount=tuple(float(v) for v in p["mlem3d_camera_mount"]),
            mlem=Mlem3dConfig(
                coarse_voxel_m=float(p["mlem3d_coarse_voxel"]),
                levels=int(p["mlem3d_levels"]),
                coarse_iterations=int(p["mlem3d_iterations"]),
                fine_iterations=int(p["mlem3d_fine_iterations"]),
            ),
            fit=FitConfig(
                max_sources=int(p["fit_max_sources"]),
                criterion=str(p["fit_criterion"]),
                min_camera_time_s=float(p.get("fit_min_camera_time_s", 0.0)),
            ),
            max_mlem_events=int(p["mlem3d_max_events"]),
            update_period_s=float(p.get("mlem3d_update_period", 10.0)),
        )


@dataclass
class Online3DResult:
    isotope: str
    mlem: Mlem3dResult | None
    peaks: list[MapPeak]
    fit: FitResult | None
    events: int
    seconds: float


class OnlineMapper3D:
    """The ``mlem3d`` core (:class:`gamma_loc.mapping.protocol.MapperCore`): thread-safe; one
    :meth:`update` at a time, inputs go on meanwhile."""

    inputs = "events"

    def __init__(self, settings: OnlineSettings | None = None) -> None:
        from gamma_loc.geometry import pose_from_xyz_rpy

        settings = settings or OnlineSettings()
        self.settings = settings
        self.update_period_s = settings.update_period_s
        self.bounds = np.asarray(settings.bounds, dtype=np.float64).reshape(2, 3)
        self.mount = pose_from_xyz_rpy(list(settings.camera_mount))
        self.windows = {iso: resolve_window(iso, settings.imaging) for iso in settings.isotopes}
        self._lock = threading.RLock()
        self._save_lock = threading.Lock()  # saves in order: the last one written is the newest
        self._generation = 0  # reset() bumps it: an update begun before a reset is discarded
        self._clear()

    def _clear(self) -> None:
        self.poses = PoseBuffer(max_gap_s=self.settings.pose_gap_s)
        self.cones: dict[str, list[WorldCones]] = {w.label: [] for w in self.windows.values()}
        self.intervals: list[list[float]] = []
        self.pending = np.zeros(0, dtype=HIT_DTYPE)
        self.counters = {"events": 0, "posed_events": 0, "unposed_events": 0, "bad_odometry": 0}
        self.results: dict[str, Online3DResult] = {}
        self._snapshot_time: float | None = None  # newest event in the data being reconstructed
        self._data_time: float | None = None  # ... and in the results
        self._dirty = False
        self._unsaved = False

    # --- inputs ---

    def add_pose(self, t: float, t_map_base: np.ndarray) -> None:
        with self._lock:
            pose = np.asarray(t_map_base, dtype=np.float64)
            if pose.shape != (4, 4) or not self.poses.add(float(t), pose @ self.mount):
                self.counters["bad_odometry"] += 1
                return
            self._drain()  # (poses alone change nothing a snapshot needs: no unsaved flag)

    add_odometry = add_pose

    def add_events(self, hits: np.ndarray) -> None:
        if hits.size == 0:
            return
        with self._lock:
            self.counters["events"] += int(event_slices(hits)[0].size)
            self.pending = concat([self.pending, hits])
            self._drain()

    def add_dwell(self, dwell) -> None:
        raise UnsupportedInputError("the mlem3d mapper takes events and poses, not dwell images")

    @property
    def dirty(self) -> bool:
        return self._dirty

    @property
    def unsaved(self) -> bool:
        return self._unsaved

    def _drain(self) -> None:
        """Image the queued events the pose buffer now covers; drop the hopeless ones."""
        if self.pending.size == 0 or len(self.poses) == 0:
            return
        t_last = self.poses.span[1]
        t = self.pending["t"]
        ready = t <= t_last
        stale = ~ready & (t < t_last - self.settings.pose_wait_s)
        take = ready | stale
        if not take.any():
            return
        part = self.pending[ready]
        if stale.any():
            self.counters["unposed_events"] += int(event_slices(self.pending[stale])[0].size)
        self.pending = self.pending[~take]
        if part.size == 0:
            return
        # an event's hits share its time, so an event is never split between the two sets
        for label, w in zip(self.cones, self.windows.values(), strict=True):
            cones, _ = build_cones(part, w, self.settings.imaging)
            wc, _ = cones_from_buffer(cones, self.poses)
            self.cones[label].append(wc)
        starts, _ = event_slices(part)
        _, _, posed = self.poses.at(part["t"][starts])
        self.counters["posed_events"] += int(posed.sum())
        self.counters["unposed_events"] += int((~posed).sum())
        self._extend_intervals(part["t"][starts][posed])
        self._dirty = self._unsaved = True

    def _extend_intervals(self, times: np.ndarray) -> None:
        gap = self.settings.max_gap_s
        for t in np.sort(times):
            if self.intervals and t - self.intervals[-1][1] <= gap:
                self.intervals[-1][1] = max(self.intervals[-1][1], float(t))
            elif self.intervals and t < self.intervals[-1][0]:
                continue  # late and older than the current interval: already counted
            else:
                self.intervals.append([float(t), float(t)])

    # --- data for the reconstruction ---

    def trajectory(self) -> Trajectory:
        with self._lock:
            return Trajectory.from_buffer(
                self.poses, [tuple(i) for i in self.intervals], self.settings.trajectory_step_s
            )

    def _window_cones(self, label: str) -> WorldCones:
        cones = WorldCones.concatenate(self.cones[label])
        self.cones[label] = [cones] if len(cones) else []  # concatenate once, not every time
        return cones

    def _list_mode(self, label: str, cones: WorldCones, trajectory: Trajectory) -> ListModeData:
        resp = load_response(label, self.settings.imaging, self.settings.model)
        return ListModeData(cones, trajectory, resp, self.settings.model)

    def data(self, label: str) -> ListModeData:
        with self._lock:
            cones, trajectory = self._window_cones(label), self.trajectory()
        return self._list_mode(label, cones, trajectory)

    @property
    def event_count(self) -> dict[str, int]:
        with self._lock:
            return {k: sum(len(c) for c in v) for k, v in self.cones.items()}

    def snapshot_data(self) -> dict[str, ListModeData]:
        """The data of every window with events (the inputs are taken under the lock, the
        response model and per-event constants are made outside it)."""
        with self._lock:
            trajectory = self.trajectory()
            taken = {label: self._window_cones(label) for label in self.cones}
            self._snapshot_time = max((i[1] for i in self.intervals), default=None)
            self._dirty = False
        out = {}
        for label, cones in taken.items():
            if len(cones) and trajectory.live_s > 0:
                out[label] = self._list_mode(label, cones, trajectory)
        return out

    def compute(self, datas: dict[str, ListModeData]) -> dict[str, Online3DResult]:
        """3D MLEM + peaks + fit per window (seconds of CPU, outside the lock)."""
        s = self.settings
        out = {}
        for label, data in datas.items():
            t0 = time.perf_counter()
            mdata = data
            if data.n > s.max_mlem_events > 0:
                idx = np.sort(np.random.default_rng(0).choice(data.n, s.max_mlem_events, False))
                mdata = data.subset(idx)
                mdata.trajectory = Trajectory(
                    data.trajectory.positions,
                    data.trajectory.rotations,
                    data.trajectory.weights * (s.max_mlem_events / data.n),
                )
            mres = reconstruct(mdata, self.bounds, s.mlem, label)
            peaks = map_peaks(mres)
            prev = self.results.get(label)
            initial = None
            if prev is not None and prev.fit is not None and prev.fit.sources:
                initial = np.array([x.position for x in prev.fit.sources])
            seeds = np.array([p.position for p in peaks]).reshape(-1, 3)
            ucfg = UpdateConfig(fit=s.fit, max_fit_events=s.max_fit_events)
            fit = fit_update(data, self.bounds, seeds, initial, ucfg, label)
            out[label] = Online3DResult(label, mres, peaks, fit, data.n, time.perf_counter() - t0)
        return out

    # --- the protocol's update and outputs ---

    def update(self) -> UpdateReport:
        """Reconstruct and fit every window over all events so far (seconds; nothing when no
        event came in since the last update)."""
        t0 = time.perf_counter()
        with self._lock:
            if not self._dirty:  # nothing new: the results stand
                return UpdateReport(summary=self.summary())
            generation = self._generation
        results = self.compute(self.snapshot_data())
        with self._lock:
            if generation != self._generation:  # reset while computing: the results are stale
                return UpdateReport(changed=True, summary="reset during the update")
            self.results.update(results)
            self._data_time = self._snapshot_time
        parts = [
            f"{k}: {r.events} cones, {len(r.fit.sources) if r.fit else 0} source(s)"
            for k, r in results.items()
        ]
        summary = "; ".join(parts) or "no window has events yet"
        note = f"mlem3d update [{time.perf_counter() - t0:.1f} s]: {summary}"
        return UpdateReport(changed=True, notes=[note], summary=summary)

    @property
    def data_time(self) -> float | None:
        """The latest event time the results include (None before the first update)."""
        with self._lock:
            return self._data_time

    def fitted_sources(self):
        """Every window's fitted sources, most expected counts first."""
        with self._lock:
            found = [x for r in self.results.values() if r.fit is not None for x in r.fit.sources]
        return sorted(found, key=lambda x: -x.expected_counts)

    def estimates(self, selection: SourceSelection | None = None) -> list[SourceEstimate]:
        """The fitted sources as table rows, most expected counts first (at most
        ``selection.max_sources`` in all)."""
        cap = selection.max_sources if selection is not None else None
        return [s.as_estimate() for s in self.fitted_sources()[:cap]]

    def voxel_points(self, threshold: float, cap: int) -> np.ndarray:
        """Leaf voxels whose activity density is >= threshold x the largest of its window;
        intensity = that ratio."""
        with self._lock:
            mlems = [r.mlem for r in self.results.values() if r.mlem is not None]
        centres, values = [], []
        for m in mlems:
            dens = m.density_bq_per_m3()
            if dens.size == 0 or dens.max() <= 0:
                continue
            rel = dens / dens.max()
            keep = strongest(rel, threshold, cap)
            centres.append(m.voxels.centres[keep])
            values.append(rel[keep])
        if not values:
            return voxel_array(np.zeros((0, 3)), np.zeros(0))
        return voxel_array(np.concatenate(centres), np.concatenate(values))

    def reset(self) -> None:
        with self._lock:
            self._clear()
            self._generation += 1
            self._unsaved = True

    def summary(self) -> str:
        return ", ".join(f"{k}: {n} cones" for k, n in self.event_count.items())

    def describe(self) -> str:
        m = self.settings.mlem
        return (
            f"mode mlem3d: {', '.join(self.cones)}; coarse {m.coarse_voxel_m} m, "
            f"{m.levels} refinements, update every {self.update_period_s} s; "
            f"{sum(self.event_count.values())} cones restored"
        )

    def close(self) -> None:
        """Nothing to release (the node stops its worker and writes the final snapshot)."""

    # --- persistence (atomic npz: cones, intervals, poses) ---

    def snapshot_file(self, base: str | os.PathLike) -> Path:
        return Path(base).expanduser().with_suffix(SNAPSHOT_SUFFIX)

    def save(self, path: str | os.PathLike, extra: dict | None = None) -> Path:
        """Write the inputs so far (not the results: a restart recomputes them)."""
        with self._save_lock:
            return self._save(Path(path).expanduser())

    def _save(self, target: Path) -> Path:
        with self._lock:
            arrays: dict[str, np.ndarray] = {
                "version": np.array(SNAPSHOT_VERSION),
                "labels": np.array(list(self.cones)),
                "intervals": np.array(self.intervals, dtype=np.float64).reshape(-1, 2),
                "pose_t": self.poses.times,
                "pose_p": np.asarray(self.poses._p).reshape(-1, 3),
                "pose_q": np.asarray(self.poses._q).reshape(-1, 4),
                "bounds": self.bounds,
            }
            for k, label in enumerate(self.cones):
                wc = self._window_cones(label)
                arrays.update({f"c{k}_{name}": getattr(wc, name) for name in _CONE_FIELDS})
            self._unsaved = False
        with atomic_file(target) as f:
            np.savez(f, **arrays)
        return target

    def load(self, path: str | os.PathLike) -> bool:
        """Restore a snapshot made with the same windows and bounds (False: no file)."""
        for tmp in temporaries_of(path):  # a killed writer's; the snapshot itself is whole
            with contextlib.suppress(OSError):
                tmp.unlink()
        p = Path(path).expanduser()
        try:
            with np.load(p, allow_pickle=False) as z:
                self._restore(p, z)
        except FileNotFoundError:
            return False
        except (OSError, ValueError, KeyError, zipfile.BadZipFile) as err:
            raise SnapshotError(f"{p}: not a readable mlem3d snapshot ({err})") from err
        return True

    def _restore(self, path: Path, z) -> None:
        labels = [str(x) for x in z["labels"]]
        if int(z["version"]) != SNAPSHOT_VERSION:
            raise SnapshotMismatchError(f"{path}: snapshot version {int(z['version'])}; ignored")
        if labels != list(self.cones) or not np.allclose(z["bounds"], self.bounds):
            raise SnapshotMismatchError(f"{path}: other windows or bounds; ignored")
        buf = PoseBuffer(max_gap_s=self.settings.pose_gap_s)
        buf._t = [float(t) for t in z["pose_t"]]
        buf._p = list(z["pose_p"])
        buf._q = list(z["pose_q"])
        cones = {}
        for k, label in enumerate(labels):
            wc = WorldCones(*(z[f"c{k}_{name}"] for name in _CONE_FIELDS))
            cones[label] = [wc] if len(wc) else []
        with self._lock:
            self.intervals = [list(map(float, r)) for r in z["intervals"]]
            self.poses = buf
            self.cones = cones
            self._dirty = True
            self._unsaved = False
