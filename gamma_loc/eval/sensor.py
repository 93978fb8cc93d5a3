"""The in-process sensor of the campaigns: Monte Carlo camera -> imaging -> radiation map.

It runs the same core code as the node graph (``camera_driver`` -> ``mlem_imager`` ->
``radiation_mapper`` -> ``fim_planner``), without DDS:

- the camera is :class:`gamma_loc.sim.camera.CameraSimulator`;
- a dwell is imaged with :mod:`gamma_loc.imaging.pipeline` (cones built chunk by chunk while the
  camera dwells, one MLEM at the end: ``image_cones``), for one energy window per isotope;
- the map is :class:`gamma_loc.mapping.RadiationMap` (Algorithm 1), its sources come from
  ``RadiationMap.sources`` with the mapper node's defaults;
- the planner's inputs are built as ``fim_planner`` builds them
  (:func:`gamma_loc.planning.dwells.observation_of`: the peak direction of a dwell is the
  imager's refined image peak turned into the map frame), and the source table is the map's
  estimates of the targeted isotope, most confident first.

Dwell length ("the robot dwelled at each waypoint until the number of photons necessary for
sufficient resolution of source direction had been observed", paper III-C): the camera records in
chunks of ``chunk_s`` until the isotope's window holds ``min_cones`` imageable events, at least
``min_dwell_s`` and at most ``max_dwell_s``.
"""

from __future__ import annotations

import inspect
import math
from dataclasses import dataclass, field

import numpy as np

from gamma_loc.estimation.table import SourceEstimate
from gamma_loc.imaging.cones import ConeSet, Selection, build_cones
from gamma_loc.imaging.config import ImagingConfig
from gamma_loc.imaging.dwell import DwellImage
from gamma_loc.imaging.pipeline import ImagingResult, image_cones, resolve_window, to_dwell_image
from gamma_loc.imaging.selection import EnergyWindow, valid_events
from gamma_loc.imaging.sky_grid import SkyGrid
from gamma_loc.listmode import concat, event_slices
from gamma_loc.mapping.estimate import DwellCones, EstimatorSettings, SourceFitter
from gamma_loc.mapping.occupancy.algorithm1 import DEFAULT_ALPHA_MODE
from gamma_loc.mapping.occupancy.grid import VoxelGrid
from gamma_loc.mapping.occupancy.radiation_map import RadiationMap
from gamma_loc.mapping.occupancy.sources import extract_sources
from gamma_loc.planning.dwells import DwellObservation, observation_of
from gamma_loc.sim.camera import CameraSimulator
from gamma_loc.sim.world import World


def window_counts(hits: np.ndarray, window: EnergyWindow, config: ImagingConfig) -> int:
    """Valid events whose total energy is in the window (all multiplicities): what the imager
    reports as a dwell's ``counts`` (``Selection.in_window``), without building cones."""
    starts, _ = event_slices(hits)
    if starts.size == 0:
        return 0
    ok, _ = valid_events(hits, config)
    e_tot = np.add.reduceat(hits["energy"], starts)
    return int(np.count_nonzero(ok & window.contains(e_tot)))


def cone_candidates(hits: np.ndarray, window: EnergyWindow, config: ImagingConfig) -> int:
    """Valid events in the window with 2+ hits: at least as many as the cones ``build_cones``
    makes of them (it only drops more; merging side-neighbour pixels can bring an event with
    more than max_imaged_hits hits down to an imaged one, so there is no upper limit)."""
    starts, counts = event_slices(hits)
    if starts.size == 0:
        return 0
    ok, _ = valid_events(hits, config)
    e_tot = np.add.reduceat(hits["energy"], starts)
    return int(np.count_nonzero(ok & (counts >= 2) & window.contains(e_tot)))


def _default_threshold() -> float:
    return float(inspect.signature(extract_sources).parameters["threshold"].default)


def cropped_sources(grid: VoxelGrid, **kwargs) -> list[SourceEstimate]:
    """``extract_sources(grid, **kwargs)`` computed on the bounding box of the voxels above the
    threshold (plus one voxel), which holds every component whole: the same estimates, without
    labelling millions of empty voxels twice per dwell (test_eval_sensor checks the equality)."""
    threshold = float(kwargs.get("threshold", _default_threshold()))
    mask = grid.prob >= np.float32(threshold)
    axes = [np.flatnonzero(mask.any(axis=tuple(b for b in range(3) if b != a))) for a in range(3)]
    if any(a.size == 0 for a in axes):
        return []
    lo = np.array([max(int(a[0]) - 1, 0) for a in axes])
    hi = np.array([min(int(a[-1]) + 2, n) for a, n in zip(axes, grid.shape, strict=True)])
    bounds = np.stack([grid.bounds[0] + lo * grid.voxel, grid.bounds[0] + hi * grid.voxel])
    crop = VoxelGrid(bounds, grid.voxel, grid.occupancy_threshold, grid.alpha_mode, grid.isotope)
    if crop.shape != tuple(int(v) for v in hi - lo):  # rounding of the bounds: fall back
        return extract_sources(grid, **kwargs)
    crop.prob[...] = grid.prob[lo[0] : hi[0], lo[1] : hi[1], lo[2] : hi[2]]
    return extract_sources(crop, **kwargs)


@dataclass(frozen=True)
class DwellPolicy:
    """How long the camera stands at a waypoint (see the module docstring)."""

    min_cones: int = 100  # RMS peak error <= sigma_B (0.05 rad) at 2.5-8 m (docs/evaluation.md)
    chunk_s: float = 5.0
    min_dwell_s: float = 5.0
    max_dwell_s: float = 300.0

    def __post_init__(self) -> None:
        if not (self.min_cones >= 0 and 0 < self.chunk_s <= self.max_dwell_s):
            raise ValueError("dwell policy needs min_cones >= 0 and 0 < chunk_s <= max_dwell_s")
        if not 0 <= self.min_dwell_s <= self.max_dwell_s:
            raise ValueError("dwell policy needs 0 <= min_dwell_s <= max_dwell_s")


@dataclass(frozen=True)
class ExtractionSettings:
    """Overrides of ``extract_sources`` arguments; None keeps the mapping package's default
    (which the ``radiation_mapper`` node's parameters mirror)."""

    threshold: float | None = None
    relative: float | None = None
    min_voxels: int | None = None
    max_sources: int | None = None
    # Table I option: threshold = this x the isotope map's maximum (overrides ``threshold``)
    threshold_of_max: float | None = None

    def __post_init__(self) -> None:
        if self.threshold_of_max is not None and not 0.0 < self.threshold_of_max <= 1.0:
            raise ValueError(f"threshold_of_max must be in (0, 1], got {self.threshold_of_max}")

    def kwargs(self, grid: VoxelGrid | None = None) -> dict:
        out = {k: v for k, v in self.__dict__.items() if v is not None and k != "threshold_of_max"}
        if self.threshold_of_max is not None and grid is not None:
            peak = float(grid.prob.max())
            out["threshold"] = min(1.0, max(self.threshold_of_max * peak, 1e-3))
        return out


@dataclass
class DwellRecord:
    """What one dwell produced, for the trial's log and figures."""

    position: np.ndarray
    start: float
    end: float
    counts: int
    cones: int
    peak: np.ndarray | None
    estimate: np.ndarray | None = None
    spread_m: float = math.inf


@dataclass
class MappingSensor:
    """Camera + imager + map for the isotopes of a scenario (one map per isotope)."""

    world: World
    bounds: np.ndarray
    isotopes: list[str]
    rng: np.random.Generator
    voxel_m: float = 0.10
    imaging: ImagingConfig = field(default_factory=ImagingConfig)
    extraction: ExtractionSettings = field(default_factory=ExtractionSettings)
    estimator: EstimatorSettings = field(default_factory=EstimatorSettings)
    alpha_mode: str = DEFAULT_ALPHA_MODE  # Algorithm 1 weights (docs/mapping.md)

    def __post_init__(self) -> None:
        self.imaging = self.imaging.validate()
        self.grid = SkyGrid.from_resolution(self.imaging.resolution_deg)
        self.windows = {iso: resolve_window(iso, self.imaging) for iso in self.isotopes}
        self.camera = CameraSimulator(self.world, self.rng)
        self.map = RadiationMap(self.bounds, self.voxel_m, alpha_mode=self.alpha_mode)
        self.dwells = 0
        # the estimate: the list-mode fit of every dwell's cones, seeded by the map
        self.fitter = SourceFitter(self.bounds, self.estimator)
        self.listmode = {iso: DwellCones(w.label, self.imaging) for iso, w in self.windows.items()}
        self._fitted_at: dict[str, int] = {}

    def record(self, pose: np.ndarray, duration: float, start: float) -> np.ndarray:
        hits, _ = self.camera.simulate(np.asarray(pose, dtype=float), duration, start)
        return hits

    def image(self, isotope: str, cones: ConeSet, sel: Selection) -> ImagingResult:
        return image_cones(cones, self.windows[isotope], self.grid, self.imaging, sel)

    def map_dwell(
        self, results: dict[str, ImagingResult], pose: np.ndarray, start: float, end: float
    ) -> dict[str, DwellImage]:
        """Feed one dwell's images (one per isotope) to the map; returns the DwellImages."""
        out = {}
        for iso, res in results.items():
            d = to_dwell_image(res, self.dwells, start, end, pose)
            self.map.update(d)
            out[iso] = d
            self.listmode[iso].add(res.cone_set, pose, end - start)
        self.dwells += 1
        return out

    def map_sources(self, isotope: str, extraction: ExtractionSettings | None = None):
        """The map's components for one isotope, most confident first (``RadiationMap.sources``
        order: confidence, then size)."""
        if isotope not in self.map:
            return []
        ex = extraction or self.extraction
        grid = self.map[isotope]
        found = cropped_sources(grid, **ex.kwargs(grid))
        found.sort(key=lambda s: (-s.confidence, -s.n_voxels))
        return found

    def sources(self, isotope: str, extraction: ExtractionSettings | None = None):
        """The source table of one isotope: the list-mode fit of all dwells so far seeded by
        the map's components (most expected counts first); the components while the fit has
        found no source (e.g. after one dwell: range and activity are one unknown) and with
        ``estimator = "map"``. The fit runs once per dwell (later calls reuse it)."""
        components = self.map_sources(isotope, extraction)
        if not self.estimator.fits or extraction is not None:
            return components
        if self._fitted_at.get(isotope) != self.dwells:
            store = self.listmode[isotope]
            seeds = np.array([c.position for c in components]).reshape(-1, 3)
            if store.n and (len(seeds) or isotope in self.fitter.results):
                self.fitter.fit(store.data(), seeds, isotope)
            self._fitted_at[isotope] = self.dwells
        return self.fitter.estimates(isotope) or components  # no fitted source yet: the map


@dataclass
class ActiveSensor:
    """:class:`~gamma_loc.planning.loop.DwellSensor` for one isotope: dwell, image, map."""

    mapping: MappingSensor
    isotope: str
    policy: DwellPolicy = field(default_factory=DwellPolicy)
    log: list[DwellRecord] = field(default_factory=list)

    def dwell(
        self, camera_pose: np.ndarray, start: float
    ) -> tuple[DwellObservation, list[SourceEstimate]]:
        m = self.mapping
        window = m.windows[self.isotope]
        pol = self.policy
        parts: list[ConeSet] = []
        pending: list[np.ndarray] = []  # hits not yet turned into cones
        candidates = 0  # imageable-looking events in ``pending``: an upper bound of their cones
        sel = Selection()
        n_cones = 0
        t = start
        while True:
            hits = m.record(camera_pose, pol.chunk_s, t)
            t += pol.chunk_s
            pending.append(hits)
            candidates += cone_candidates(hits, window, m.imaging)
            elapsed = t - start
            done = elapsed >= pol.max_dwell_s - 1e-9
            enough_time = elapsed >= pol.min_dwell_s - 1e-9
            # Cones are built only when the bound says the dwell may be long enough: the same
            # cones as chunk by chunk (events are sequenced one by one), far fewer calls.
            if done or (enough_time and n_cones + candidates >= pol.min_cones):
                cones, sel = build_cones(concat(pending), window, m.imaging, sel)
                parts.append(cones)
                n_cones += len(cones)
                pending, candidates = [], 0
                if done or n_cones >= pol.min_cones:
                    break
        cone_set = ConeSet.concatenate(parts)
        res = m.image(self.isotope, cone_set, sel)
        d = m.map_dwell({self.isotope: res}, camera_pose, start, t)[self.isotope]
        obs = observation_of(d)
        found = m.sources(self.isotope)
        best = found[0] if found else None
        self.log.append(
            DwellRecord(
                obs.position,
                start,
                t,
                obs.counts,
                obs.imaged_events,
                obs.peak_direction,
                None if best is None else best.position,
                math.inf if best is None else float(best.spread_m),
            )
        )
        return obs, found
