"""Adaptive steps (eq. 14-15) in the default units: approach fast, then smaller steps near.

Units (``gamma_loc.planning.steps``): the step's FIM_R uses Q0 = imaged events/s at 1 m and
dt = 1 s, so a single dwell's d_R = g_t r^2 / (2 sqrt(Q0)) whatever the dwell lasted.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from gamma_loc.physics.isotopes import UCI_TO_BQ
from gamma_loc.planning.environment import Environment
from gamma_loc.planning.metrics import oracle_trajectory
from gamma_loc.planning.mission import DwellObservation, Mission, MissionConfig, SourceEstimate
from gamma_loc.planning.steps import RANGE_RATE_PLANNER, AdaptiveStep
from gamma_loc.sim.camera import CameraSimulator
from gamma_loc.sim.world import PointSource, World

ENV = Environment.from_bounds([[0, 0, 0], [15, 15, 15]])
CENTRE = np.array([7.5, 7.5, 7.5])
STARTS = np.random.default_rng(2024).uniform(0.5, 14.5, (8, 3))
# 2+-interaction full-energy events/s at 1 m for 500 uCi Cs-137: 5 x the 8.3 /s of 100 uCi
# (docs/simulation.md); test_imaged_event_rate_of_the_camera measures it through the imager.
IMAGED_RATE_500UCI = 41.5
MIN_CONES = 50  # the Table II dwell policy (gamma_loc.eval.sensor.DwellPolicy)
NO_CLAMP = AdaptiveStep(min_step_m=1e-3, max_step_m=100.0)


def camera_q0(activity_uci: float) -> float:
    """Photons/s striking the crystal at 1 m (orientation average) from the camera model."""
    world = World(sources=[PointSource("Cs-137", activity_uci * UCI_TO_BQ, CENTRE)])
    return CameraSimulator(world, seed_or_rng=0).q0(0)


def one_dwell_step(policy, distance_m, dwell_s, imaged_rate=IMAGED_RATE_500UCI, q0=626.4):
    """The step chosen after a single dwell ``distance_m`` from the (known) source."""
    p = CENTRE + np.array([distance_m, 0.0, 0.0])
    mission = Mission(MissionConfig(ENV, step=policy, q0=q0), start_time=0.0)
    imaged = int(round(imaged_rate * dwell_s / distance_m**2))
    mission.add_dwell(DwellObservation(p, 0.0, dwell_s, 0, CENTRE - p, imaged))
    mission.set_estimates([SourceEstimate(CENTRE, float("inf"))])
    return mission.decide(dwell_s, p).step


def oracle_steps(activity_uci: float = 500.0, waypoints: int = 20):
    """(distance to the source, step) of every decision on oracle trajectories from 8 starts,
    the dwell lasting until MIN_CONES imaged events (as the camera's dwell policy does)."""
    rate = IMAGED_RATE_500UCI * activity_uci / 500.0
    q0 = camera_q0(activity_uci)
    runs = []
    for start in STARTS:
        cfg = MissionConfig(ENV, step=NO_CLAMP, q0=q0, time_limit_s=1e9)
        _, mission = oracle_trajectory(
            cfg, start, CENTRE, q0, dwell_s=5.0, max_path_m=1e9, max_waypoints=waypoints,
            imaged_rate=rate, min_cones=MIN_CONES,
        )  # fmt: skip
        decisions = [d for d in mission.decisions if not d.stop]
        r = [float(np.linalg.norm(d.position - CENTRE)) for d in mission.dwells]
        runs.append((np.array(r[: len(decisions)]), np.array([d.step.step_m for d in decisions])))
    return runs


def test_q0_of_500_uci_cs137_is_the_incident_photon_rate():
    # 500 uCi * 3.7e4 Bq * 0.851 photons/decay * 5 cm^2 / (4 pi (100 cm)^2)
    assert camera_q0(500.0) == pytest.approx(
        500 * 3.7e4 * 0.851 * 5.0 / (4 * np.pi * 1e4), rel=1e-3
    )


def test_imaged_event_rate_of_the_camera():
    # The rate the step's units rest on, measured through the Monte Carlo camera and the imager
    # (the cones of one dwell 2.5 m from 500 uCi Cs-137), as the mission estimates it online.
    from gamma_loc.eval.sensor import ActiveSensor, DwellPolicy, MappingSensor

    world = World(sources=[PointSource("Cs-137", 500.0 * UCI_TO_BQ, CENTRE)])
    mapping = MappingSensor(
        world, np.array([ENV.lo, ENV.hi]), ["Cs-137"], np.random.default_rng(7)
    )
    sensor = ActiveSensor(mapping, "Cs-137", DwellPolicy(min_cones=400, max_dwell_s=300.0))
    pose = np.eye(4)
    pose[:3, 3] = CENTRE + np.array([0.0, 2.5, 0.0])
    obs, _ = sensor.dwell(pose, 0.0)
    mission = Mission(MissionConfig(ENV))
    mission.add_dwell(obs)
    rate = mission.imaged_rate_estimate(CENTRE)
    assert obs.imaged_events >= 400
    assert rate == pytest.approx(IMAGED_RATE_500UCI, rel=0.2), rate
    # ... and far below the incident rate (the former Q0): 7 % of the photons become cones.
    assert rate < 0.1 * camera_q0(500.0)


def test_single_dwell_range_step_is_large_far_and_small_near():
    far = one_dwell_step(NO_CLAMP, 7.0, 60.0)
    near = one_dwell_step(NO_CLAMP, 2.0, 5.0)
    assert far.d_range_m > 3.0 and near.d_range_m < 0.5, (far, near)
    # d_R = g_t r^2 / (2 sqrt(Q0 x 1 s)) at t = 0 (g_0 = 1), Q0 the imaged rate from the dwell.
    assert far.d_range_m == pytest.approx(49.0 / (2 * np.sqrt(IMAGED_RATE_500UCI)), rel=0.02)
    assert far.d_range_m / near.d_range_m == pytest.approx((7.0 / 2.0) ** 2, rel=0.03)
    # Independent of how long the dwell lasted (information per second of dwell).
    assert one_dwell_step(NO_CLAMP, 7.0, 240.0).d_range_m == pytest.approx(far.d_range_m, rel=0.01)


def test_former_units_make_the_far_range_step_tiny():
    # Incident photons/s x the dwell's seconds (the convention this replaced): d_R = 0.13 m at
    # 7 m for a 60 s dwell, and it shrinks with longer dwells: the slow approach of the old runs.
    legacy = AdaptiveStep(
        min_step_m=1e-3, max_step_m=100.0, range_rate=RANGE_RATE_PLANNER, info_time_s=0.0
    )
    far = one_dwell_step(legacy, 7.0, 60.0)
    assert far.d_range_m < 0.3
    assert one_dwell_step(legacy, 7.0, 240.0).d_range_m < 0.6 * far.d_range_m


def test_without_imaged_events_the_planner_q0_stands_in():
    step = one_dwell_step(NO_CLAMP, 7.0, 60.0, imaged_rate=0.0, q0=100.0)
    assert step.d_range_m == pytest.approx(49.0 / (2 * np.sqrt(100.0)), rel=1e-6)


def test_table2_steps_in_the_papers_range_and_shrink_on_approach():
    # Table II: 500 uCi Cs-137 at the centre of 15 x 15 x 15 m, random starts; no clamp in play.
    runs = oracle_steps()
    steps = np.concatenate([s for _, s in runs])
    assert steps.min() >= 0.3 and steps.max() <= 4.0, (steps.min(), steps.max())
    far_steps, near_steps = [], []
    for r, s in runs:
        if r[0] > 7.0:
            assert s[0] > 2.0, (r[0], s[0])  # a far start approaches quickly
        # The approach phase: until the robot first comes within 4 m (nearer, d_B ~ 1 m takes
        # over: the circle; the whole-path stand-off can send it out past 4 m again later).
        approach = np.cumsum(r <= 4.0) == 0
        assert np.all(np.diff(s[approach]) < 0), (r, s)  # steps shrink as the robot closes in
        far_steps += list(s[r > 5.0])
        near_steps += list(s[r < 3.0])
    assert np.mean(far_steps) > 1.5 * np.mean(near_steps), (far_steps, near_steps)
    assert max(near_steps) < 1.6


def test_fig5_weaker_sources_take_larger_steps():
    # Fig. 5: "step sizes are adjusted to favor range information for lower strength sources".
    means = [np.concatenate([s for _, s in oracle_steps(a, 10)]).mean() for a in (1, 10, 100, 500)]
    assert all(a > b for a, b in itertools.pairwise(means)), means


def test_unit_settings_are_validated():
    with pytest.raises(ValueError, match="range_rate"):
        AdaptiveStep(range_rate="photons")
    with pytest.raises(ValueError, match="info_time_s"):
        AdaptiveStep(info_time_s=-1.0)


def test_the_approach_leg_needs_a_spread_small_against_the_gap():
    policy = AdaptiveStep(approach_ratio=0.25, approach_margin=2.0, max_step_m=6.0)
    # gap 4 m, spread 0.5 m <= 0.25 x 4: straight, ending 2 spreads outside the stand-off
    assert policy.approach_step(1.0, 4.0, 0.5) == pytest.approx(3.0)
    assert policy.approach_step(1.0, 4.0, 1.01) is None  # too unsure
    assert policy.approach_step(1.0, 9.0, 0.1) == pytest.approx(6.0)  # the clamp
    assert policy.approach_step(1.0, 1.0, 0.01) is None  # the rule's step reaches as far
    assert policy.approach_step(1.0, 4.0, math.inf) is None
    no_margin = AdaptiveStep(approach_ratio=0.25, approach_margin=0.0)
    assert no_margin.approach_step(1.0, 4.0, 0.5) == pytest.approx(4.0)
    short = AdaptiveStep(approach_ratio=0.25, approach_extend=False)
    assert short.approach_step(1.0, 4.0, 0.1) == pytest.approx(1.0)
    off = AdaptiveStep(approach_ratio=0.0)
    assert off.approach_step(1.0, 4.0, 0.01) is None
    for bad in ({"approach_ratio": -0.1}, {"approach_margin": -1.0}):
        with pytest.raises(ValueError):
            AdaptiveStep(**bad)


def test_the_near_cap_shortens_only_the_steps_close_to_the_estimate():
    policy = AdaptiveStep(near_ratio=0.5, min_step_m=0.1)
    assert policy.near_cap(3.9, 7.4) == pytest.approx(3.7)  # far: a hair
    assert policy.near_cap(0.9, 0.8) == pytest.approx(0.4)  # on the stand-off sphere: half
    assert policy.near_cap(0.9, 0.1) == pytest.approx(0.1)  # never below the rule's floor
    assert policy.near_cap(0.9, math.inf) == pytest.approx(0.9)
    assert AdaptiveStep(near_ratio=0.0).near_cap(0.9, 0.8) == pytest.approx(0.9)
    with pytest.raises(ValueError):
        AdaptiveStep(near_ratio=-1.0)
