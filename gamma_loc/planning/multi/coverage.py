"""Which parts of the space have been observed well enough to rule a source out?

A cell is *observed* when a source of ``activity_uci`` at its centre would have produced at least
``min_cones`` imaged events along the trajectory so far: sensitivity (expected events per Bq,
:meth:`gamma_loc.system_model.data.ListModeData.sensitivity`) times activity. The Compton camera
sees all around, so the coverage grows with 1/r^2 around every pose, not along a sensor
footprint.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gamma_loc.estimation.scan import grid_points
from gamma_loc.geometry.trajectory import Trajectory
from gamma_loc.physics.isotopes import UCI_TO_BQ
from gamma_loc.system_model.near_field import ModelConstants, trajectory_sensitivity
from gamma_loc.system_model.response import ResponseModel
from gamma_loc.system_model.settings import ModelSettings


@dataclass
class CoverageMap:
    bounds: np.ndarray  # (2, 3)
    cell_m: float = 1.0
    activity_uci: float = 100.0
    min_cones: float = 30.0

    def __post_init__(self) -> None:
        self.bounds = np.asarray(self.bounds, dtype=np.float64).reshape(2, 3)
        if not (self.cell_m > 0 and self.activity_uci > 0 and self.min_cones > 0):
            raise ValueError("coverage needs cell_m, activity_uci and min_cones > 0")
        self.centres = grid_points(self.bounds, self.cell_m)
        self.expected = np.zeros(len(self.centres))

    def update(self, trajectory: Trajectory, response: ResponseModel, r_min: float = 0.05):
        """Recompute the expected events of the test source in every cell."""
        model = ModelConstants.of(response, ModelSettings(r_min_m=r_min))
        out = trajectory_sensitivity(trajectory, self.centres, model)
        self.expected = out * self.activity_uci * UCI_TO_BQ
        return self

    @property
    def unobserved(self) -> np.ndarray:
        return self.expected < self.min_cones

    @property
    def observed_fraction(self) -> float:
        return float(np.mean(~self.unobserved)) if len(self.centres) else 1.0

    def exploration_target(self, position: np.ndarray) -> np.ndarray | None:
        """The unobserved cell that is the best trade of deficit against distance, or None."""
        todo = self.unobserved
        if not todo.any():
            return None
        c = self.centres[todo]
        deficit = 1.0 - self.expected[todo] / self.min_cones
        dist = np.linalg.norm(c - np.asarray(position, dtype=float), axis=1)
        score = deficit / (1.0 + dist)
        return c[int(np.argmax(score))].copy()
