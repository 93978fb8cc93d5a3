"""The planning stage's factory: a strategy name -> its mission core.

``make_mission("single" | "multi", settings)`` is how the ``fim_planner`` node (its
``strategy`` parameter) and the campaigns make a mission; ``settings_from_parameters`` turns the
node's parameter values (the names of ``fim_planner``'s parameter table) into the settings.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gamma_loc.planning.environment import Environment
from gamma_loc.planning.mission import Mission, MissionConfig
from gamma_loc.planning.multi.mission import CoverageSettings, MultiMission, MultiMissionConfig
from gamma_loc.planning.multi.planner import MultiSourceConfig
from gamma_loc.planning.protocol import MissionCore
from gamma_loc.planning.search import SearchSettings
from gamma_loc.planning.steps import AdaptiveStep, FixedStep
from gamma_loc.planning.stop import STOP_RULES
from gamma_loc.system_model.response import ResponseModel

STRATEGIES = ("single", "multi")
__all__ = [
    "STOP_RULES",
    "STRATEGIES",
    "PlannerSettings",
    "make_mission",
    "settings_from_parameters",
]
DEFAULT_MULTI_ISOTOPE = "Cs-137"  # the multi strategy's window when no isotope is named


@dataclass(frozen=True)
class PlannerSettings:
    """The configuration of each strategy (only the one a mission uses must be given)."""

    single: MissionConfig | None = None
    multi: MultiMissionConfig | None = None


def make_mission(
    strategy: str, settings: PlannerSettings, response: ResponseModel | None = None
) -> MissionCore:
    """A fresh mission core of ``strategy``. The multi strategy needs the camera's response in
    the sources' window (``system_model.response.load_response``) to decide; without one it
    takes dwells and estimates but is not ``ready`` until ``set_response``."""
    if strategy == "single":
        if settings.single is None:
            raise ValueError("strategy single needs PlannerSettings.single")
        return Mission(settings.single)
    if strategy == "multi":
        if settings.multi is None:
            raise ValueError("strategy multi needs PlannerSettings.multi")
        return MultiMission(settings.multi, response)
    raise ValueError(f"unknown strategy {strategy!r}: expected one of {', '.join(STRATEGIES)}")


def _adaptive_step(p: dict) -> AdaptiveStep:
    return AdaptiveStep(
        eta_r=float(p["eta_r"]),
        eta_b=float(p["eta_b"]),
        xi=float(p["xi"]),
        alpha=float(p["alpha"]),
        min_step_m=float(p["min_step"]),
        max_step_m=max(float(p["max_step"]), float(p["min_step"])),
        approach_ratio=float(p["approach_ratio"]),
        approach_margin=float(p["approach_margin"]),
    )


def settings_from_parameters(p: dict) -> PlannerSettings:
    """Both strategies' settings from ``fim_planner`` parameter values (ValueError if bad)."""
    bounds = np.asarray(p["bounds"], dtype=float).reshape(2, 3)
    boxes = np.asarray(p["obstacles"], dtype=float).reshape(-1, 2, 3)
    env = Environment.from_bounds(
        bounds, obstacles=[(b[0], b[1]) for b in boxes], margin=p["margin"]
    )
    step = FixedStep(float(p["fixed_step"])) if p["step_mode"] == "fixed" else _adaptive_step(p)
    search = SearchSettings(
        n_azimuth=int(p["azimuth_steps"]), n_elevation=int(p["elevation_steps"])
    )
    single = MissionConfig(
        environment=env,
        step=step,
        planar=bool(p["planar"]),
        standoff_m=float(p["standoff"]),
        q0=float(p["q0"]),
        nominal_dwell_s=float(p["nominal_dwell"]),
        sigma_b=float(p["bearing_sigma"]),
        stop_rule=str(p.get("stop_rule", "sigma")),
        stop_sigma_m=float(p.get("stop_sigma", 0.02)),
        stop_spread_m=float(p["stop_spread"]),
        stop_geometry_m=float(p["stop_geometry"]),
        time_limit_s=float(p["time_limit"]),
        max_waypoints=int(p["max_waypoints"]),
        search=search,
    )
    planner = MultiSourceConfig(
        stop_sigma_m=float(p["multi_stop_sigma"]),
        switch_ratio=float(p["multi_switch_ratio"]),
        explore_step_m=float(p["multi_explore_step"]),
        standoff_m=float(p["standoff"]),
        sigma_b=float(p["bearing_sigma"]),
        step=_adaptive_step(p),
        search=search,
        time_limit_s=float(p["time_limit"]),
        max_waypoints=int(p["max_waypoints"]),
        planar=bool(p["planar"]),
    )
    coverage = CoverageSettings(
        float(p["multi_coverage_cell"]),
        float(p["multi_explore_activity"]),
        float(p["multi_explore_cones"]),
    )
    isotope = str(p["isotope"]) or DEFAULT_MULTI_ISOTOPE
    multi = MultiMissionConfig(planner, env, bounds, coverage, isotope=isotope)
    return PlannerSettings(single=single, multi=multi)
