"""The list-mode data of one isotope window over a whole mission, ready for the numba kernels."""

from __future__ import annotations

import numpy as np

from gamma_loc.geometry.trajectory import Trajectory
from gamma_loc.imaging.world_cones import WorldCones
from gamma_loc.system_model.near_field import (
    NO_BOXES,
    background_density,
    event_point_values,
    kernel_table,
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
        self.f = np.ascontiguousarray(response.f, dtype=np.float64)
        self.mu = float(response.mu_air_per_m)

    def with_scene(self, obstacles) -> ListModeData:
        """The same data with attenuation by known boxes (``gamma_loc.sim.world.Box``-like) in
        the system model, at the window's mean line (the fit; the 3D MLEM stays without)."""
        from gamma_loc.system_model.near_field import scene_boxes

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

    def values(self, points: np.ndarray, want_grad: bool = False):
        """t (n, K) of every event at points (K, 3), and dt/dx (n, K, 3) if ``want_grad``."""
        pts = np.ascontiguousarray(np.asarray(points, dtype=np.float64).reshape(-1, 3))
        t = np.zeros((self.n, len(pts)))
        grad = np.zeros((self.n, len(pts), 3) if want_grad else (1, 1, 3))
        if self.n and len(pts):
            event_point_values(
                self.apex,
                self.axis,
                self.theta,
                self.kern,
                self.energy,
                self.rot,
                pts,
                self.f,
                self.mu,
                self.settings.r_min_m,
                self.settings.klein_nishina,
                bool(want_grad),
                t,
                grad,
                self.boxes,
            )
        return (t, grad) if want_grad else t

    def sensitivity(self, points: np.ndarray, want_grad: bool = False):
        """S (K,) expected imaged events per Bq at points (K, 3); dS/dx (K, 3) if asked."""
        pts = np.ascontiguousarray(np.asarray(points, dtype=np.float64).reshape(-1, 3))
        out = np.zeros(len(pts))
        grad = np.zeros((len(pts), 3) if want_grad else (1, 3))
        tr = self.trajectory
        if len(pts) and len(tr):
            trajectory_sensitivity(
                tr.positions,
                tr.rotations,
                tr.weights,
                pts,
                self.f,
                self.mu,
                self.settings.r_min_m,
                bool(want_grad),
                out,
                grad,
                self.boxes,
            )
        return (out, grad) if want_grad else out
