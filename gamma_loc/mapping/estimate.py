"""The estimate of every mapper mode: the list-mode ML fit seeded by the map.

A map (occupancy components, mlem3d peaks) says *where to look*; the source table says where the
sources *are*: :class:`SourceFitter` fits positions, activities and a background to all imaged
events of the mission (:func:`gamma_loc.estimation.update.fit_update`), starting from the previous
fit and the map's components, and reports the rows with their Fisher covariances (the table's
``spread`` is the fit's position sigma, ``gamma_loc.estimation.table.spread_of``).
``estimator = "map"`` keeps the paper's estimate (the component's weighted centroid and second
moment) instead.

Known obstacles may enter the model (``obstacles``: boxes with ``lo``, ``hi``, ``material``, as
a scenario's or a user's box list), attenuating the lines of sight that cross them.

:class:`DwellCones` collects what the fit needs from stationary dwells (in-process campaigns):
the cones in the map frame and one trajectory sample per dwell.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from gamma_loc.estimation.apsl import FitResult
from gamma_loc.estimation.table import SourceEstimate
from gamma_loc.estimation.update import UpdateConfig, fit_update
from gamma_loc.geometry.trajectory import Trajectory
from gamma_loc.imaging.cones import ConeSet
from gamma_loc.imaging.config import ImagingConfig
from gamma_loc.imaging.world_cones import WorldCones, cones_with_pose
from gamma_loc.system_model.data import ListModeData
from gamma_loc.system_model.response import load_response
from gamma_loc.system_model.settings import ModelSettings

ESTIMATORS = ("fit", "map")


@dataclass(frozen=True)
class EstimatorSettings:
    estimator: str = "fit"  # 'fit': list-mode ML fit seeded by the map; 'map': the paper's
    update: UpdateConfig = field(default_factory=UpdateConfig)
    obstacles: tuple = ()  # known boxes (lo, hi, material) in the fit's model; () = none

    def __post_init__(self) -> None:
        if self.estimator not in ESTIMATORS:
            raise ValueError(f"estimator must be one of {ESTIMATORS}, got {self.estimator!r}")

    @property
    def fits(self) -> bool:
        return self.estimator == "fit"


class SourceFitter:
    """One fit per isotope window, each warm-started from its previous result."""

    def __init__(self, bounds: np.ndarray, settings: EstimatorSettings | None = None) -> None:
        self.bounds = np.asarray(bounds, dtype=np.float64).reshape(2, 3)
        self.settings = settings or EstimatorSettings()
        self.results: dict[str, FitResult] = {}

    def fit(self, data: ListModeData, seeds: np.ndarray, isotope: str) -> FitResult:
        """Fit all of ``data`` from the previous result and ``seeds`` (most confident first)."""
        s = self.settings
        if s.obstacles:
            data = data.with_scene(list(s.obstacles))
        prev = self.results.get(isotope)
        initial = np.array([x.position for x in prev.sources]) if prev else None
        res = fit_update(data, self.bounds, seeds, initial, s.update, isotope)
        self.results[isotope] = res
        return res

    def estimates(self, isotope: str | None = None) -> list[SourceEstimate]:
        """The fitted rows (of one isotope, or all), most expected counts first."""
        found = [
            x
            for iso, r in self.results.items()
            if isotope is None or iso == isotope
            for x in r.sources
        ]
        found.sort(key=lambda x: -x.expected_counts)
        return [x.as_estimate() for x in found]

    def reset(self) -> None:
        self.results.clear()


@dataclass
class DwellCones:
    """Cones (map frame) and trajectory samples of stationary dwells, for one energy window."""

    label: str
    imaging: ImagingConfig = field(default_factory=ImagingConfig)
    model: ModelSettings = field(default_factory=ModelSettings)
    parts: list[WorldCones] = field(default_factory=list)
    poses: list[np.ndarray] = field(default_factory=list)
    durations: list[float] = field(default_factory=list)

    def add(self, cones: ConeSet, camera_pose: np.ndarray, duration_s: float) -> None:
        self.parts.append(cones_with_pose(cones, np.asarray(camera_pose, dtype=np.float64)))
        self.poses.append(np.asarray(camera_pose, dtype=np.float64))
        self.durations.append(float(duration_s))

    @property
    def n(self) -> int:
        return sum(len(p) for p in self.parts)

    def data(self) -> ListModeData:
        cones = WorldCones.concatenate(self.parts)
        self.parts = [cones] if len(cones) else []
        traj = Trajectory.from_poses(self.poses, self.durations)
        resp = load_response(self.label, self.imaging, self.model)
        return ListModeData(cones, traj, resp, self.model)
