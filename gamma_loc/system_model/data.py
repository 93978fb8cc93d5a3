"""The list-mode data of one isotope window over a whole mission, ready for the numba kernels."""

from __future__ import annotations

import numpy as np

from gamma_loc.geometry.trajectory import Trajectory
from gamma_loc.imaging.world_cones import WorldCones
from gamma_loc.system_model.near_field import (
    NO_BOXES,
    EventArrays,
    ModelConstants,
    background_density,
    event_values,
    kernel_table,
    scene_boxes,
    trajectory_sensitivity,
)
from gamma_loc.system_model.response import ResponseModel
from gamma_loc.system_model.settings import ModelSettings


class ListModeData:
    """World cones + trajectory + response of one window, with the per-event constants."""

    boxes = NO_BOXES  # known attenuating scene (scene_boxes); none by default

    def __init__(
        self,
        cones: WorldCones,
        trajectory: Trajectory,
        response: ResponseModel,
        settings: ModelSettings | None = None,
    ) -> None:
        self.cones = cones
        self.trajectory = trajectory
        self.response = response
        self.settings = settings or ModelSettings()
        s = self.settings
        self.apex = np.ascontiguousarray(cones.apex, dtype=np.float64)
        self.axis = np.ascontiguousarray(cones.axis, dtype=np.float64)
        self.theta = np.ascontiguousarray(cones.theta, dtype=np.float64)
        sigma = np.maximum(cones.sigma, np.deg2rad(s.sigma_floor_deg))
        self.sigma = np.ascontiguousarray(sigma, dtype=np.float64)
        self.kern = kernel_table(self.sigma, s.sigma_scale, s.tail_scale, s.tail_weight)
        self.energy = np.ascontiguousarray(cones.energy, dtype=np.float64)
        self.rot = np.ascontiguousarray(cones.rotation, dtype=np.float64)
        self.beta = np.ascontiguousarray(
            background_density(self.theta, self.kern, self.energy, s.klein_nishina)
        )

    def with_scene(self, obstacles) -> ListModeData:
        """The same data with attenuation by known boxes (``gamma_loc.sim.world.Box``-like) in
        the system model, at the window's mean line (the fit; the 3D MLEM stays without)."""
        out = ListModeData.__new__(ListModeData)
        out.__dict__.update(self.__dict__)
        out.boxes = scene_boxes(obstacles, self.response.line_kev)
        return out

    def subset(self, index: np.ndarray) -> ListModeData:
        """The same trajectory and model with only the events ``index`` (``subset_index``)."""
        out = ListModeData.__new__(ListModeData)
        out.__dict__.update(self.__dict__)
        for name in ("apex", "axis", "theta", "sigma", "kern", "energy", "rot", "beta"):
            setattr(out, name, np.ascontiguousarray(getattr(self, name)[index]))
        out.cones = self.cones.subset(index)
        out.subset_index = np.asarray(index)
        return out

    @property
    def n(self) -> int:
        return int(self.theta.size)

    @property
    def live_s(self) -> float:
        return self.trajectory.live_s

    @property
    def events(self) -> EventArrays:
        """The per-event arrays, grouped for the numba kernels."""
        return EventArrays(self.apex, self.axis, self.theta, self.kern, self.energy, self.rot)

    @property
    def model(self) -> ModelConstants:
        """The response, the settings and the known boxes, grouped for the numba kernels."""
        return ModelConstants.of(self.response, self.settings, self.boxes)

    def values(self, points: np.ndarray, want_grad: bool = False):
        """t (n, K) of every event at points (K, 3), and dt/dx (n, K, 3) if ``want_grad``."""
        return event_values(self.events, points, self.model, want_grad)

    def sensitivity(self, points: np.ndarray, want_grad: bool = False):
        """S (K,) expected imaged events per Bq at points (K, 3); dS/dx (K, 3) if asked."""
        return trajectory_sensitivity(self.trajectory, points, self.model, want_grad)
