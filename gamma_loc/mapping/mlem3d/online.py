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
subset; the sensitivity is scaled by the same fraction), the fit uses all of them.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from gamma_loc.estimation.apsl import FitConfig, FitResult, fit_sources
from gamma_loc.geometry.poses import PoseBuffer
from gamma_loc.geometry.trajectory import Trajectory
from gamma_loc.imaging.cones import build_cones
from gamma_loc.imaging.config import ImagingConfig
from gamma_loc.imaging.pipeline import resolve_window
from gamma_loc.imaging.world_cones import WorldCones, cones_from_buffer
from gamma_loc.listmode import HIT_DTYPE, concat, event_slices
from gamma_loc.mapping.mlem3d.mlem import Mlem3dConfig, Mlem3dResult, reconstruct
from gamma_loc.mapping.mlem3d.peaks import MapPeak, map_peaks
from gamma_loc.system_model.data import ListModeData
from gamma_loc.system_model.response import load_response
from gamma_loc.system_model.settings import ModelSettings

SNAPSHOT_VERSION = 1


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


@dataclass
class Online3DResult:
    isotope: str
    mlem: Mlem3dResult | None
    peaks: list[MapPeak]
    fit: FitResult | None
    events: int
    seconds: float


class OnlineMapper3D:
    def __init__(self, settings: OnlineSettings) -> None:
        from gamma_loc.geometry import pose_from_xyz_rpy

        self.settings = settings
        self.bounds = np.asarray(settings.bounds, dtype=np.float64).reshape(2, 3)
        self.mount = pose_from_xyz_rpy(list(settings.camera_mount))
        self.windows = {iso: resolve_window(iso, settings.imaging) for iso in settings.isotopes}
        self.poses = PoseBuffer(max_gap_s=settings.pose_gap_s)
        self.cones: dict[str, list[WorldCones]] = {w.label: [] for w in self.windows.values()}
        self.intervals: list[list[float]] = []
        self.pending = np.zeros(0, dtype=HIT_DTYPE)
        self.counters = {"events": 0, "posed_events": 0, "unposed_events": 0, "bad_odometry": 0}
        self.results: dict[str, Online3DResult] = {}
        self.dirty = False

    # --- inputs ---

    def add_odometry(self, t: float, t_map_base: np.ndarray) -> None:
        if not self.poses.add(float(t), np.asarray(t_map_base, dtype=np.float64) @ self.mount):
            self.counters["bad_odometry"] += 1
            return
        self._drain()

    def add_events(self, hits: np.ndarray) -> None:
        if hits.size == 0:
            return
        self.counters["events"] += int(event_slices(hits)[0].size)
        self.pending = concat([self.pending, hits])
        self._drain()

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
        self.dirty = True

    def _extend_intervals(self, times: np.ndarray) -> None:
        gap = self.settings.max_gap_s
        for t in np.sort(times):
            if self.intervals and t - self.intervals[-1][1] <= gap:
                self.intervals[-1][1] = max(self.intervals[-1][1], float(t))
            elif self.intervals and t < self.intervals[-1][0]:
                continue  # late and older than the current interval: already counted
            else:
                self.intervals.append([float(t), float(t)])

    # --- outputs ---

    def trajectory(self) -> Trajectory:
        return Trajectory.from_buffer(
            self.poses, [tuple(i) for i in self.intervals], self.settings.trajectory_step_s
        )

    def data(self, label: str) -> ListModeData:
        cones = WorldCones.concatenate(self.cones[label])
        self.cones[label] = [cones] if len(cones) else []
        resp = load_response(label, self.settings.imaging, self.settings.model)
        return ListModeData(cones, self.trajectory(), resp, self.settings.model)

    @property
    def event_count(self) -> dict[str, int]:
        return {k: sum(len(c) for c in v) for k, v in self.cones.items()}

    def snapshot_data(self) -> dict[str, ListModeData]:
        """The data of every window with events (cheap; the node takes it under its lock)."""
        out = {}
        for label in self.cones:
            data = self.data(label)
            if data.n and data.live_s > 0:
                out[label] = data
        self.dirty = False
        return out

    def compute(self, datas: dict[str, ListModeData]) -> dict[str, Online3DResult]:
        """3D MLEM + peaks + fit per window (seconds of CPU; needs no lock)."""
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
            fit = fit_sources(data, self.bounds, s.fit, seeds, label, initial=initial)
            out[label] = Online3DResult(label, mres, peaks, fit, data.n, time.perf_counter() - t0)
        self.results.update(out)
        return out

    def update(self) -> dict[str, Online3DResult]:
        return self.compute(self.snapshot_data())

    def fitted_sources(self):
        """Every window's fitted sources, most expected counts first."""
        found = [x for r in self.results.values() if r.fit is not None for x in r.fit.sources]
        return sorted(found, key=lambda x: -x.expected_counts)

    def reset(self) -> None:
        self.__init__(self.settings)

    # --- persistence (atomic npz: cones, intervals, poses) ---

    def save(self, path: str | Path) -> None:
        path = Path(path).expanduser()
        path.parent.mkdir(parents=True, exist_ok=True)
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
            wc = WorldCones.concatenate(self.cones[label])
            for name in (
                "apex",
                "axis",
                "cos_theta",
                "sigma",
                "energy",
                "time",
                "rotation",
                "camera",
            ):
                arrays[f"c{k}_{name}"] = getattr(wc, name)
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        with open(tmp, "wb") as f:
            np.savez(f, **arrays)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)

    def load(self, path: str | Path) -> bool:
        """Restore a snapshot made with the same windows and bounds; False if it does not fit."""
        with np.load(Path(path).expanduser(), allow_pickle=False) as z:
            if int(z["version"]) != SNAPSHOT_VERSION:
                return False
            labels = [str(x) for x in z["labels"]]
            if labels != list(self.cones) or not np.allclose(z["bounds"], self.bounds):
                return False
            self.intervals = [list(map(float, r)) for r in z["intervals"]]
            buf = PoseBuffer(max_gap_s=self.settings.pose_gap_s)
            buf._t = [float(t) for t in z["pose_t"]]
            buf._p = list(z["pose_p"])
            buf._q = list(z["pose_q"])
            self.poses = buf
            for k, label in enumerate(labels):
                wc = WorldCones(
                    *(
                        z[f"c{k}_{n}"]
                        for n in (
                            "apex",
                            "axis",
                            "cos_theta",
                            "sigma",
                            "energy",
                            "time",
                            "rotation",
                            "camera",
                        )
                    )
                )
                self.cones[label] = [wc] if len(wc) else []
        self.dirty = True
        return True
