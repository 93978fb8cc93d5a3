"""Mission state machine: bootstrap targets, stopping rules, Q0, planar mode, in-process loop."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gamma_loc.estimation.table import spread_of
from gamma_loc.planning.environment import Environment
from gamma_loc.planning.fisher import fim_bearing
from gamma_loc.planning.loop import run_mission
from gamma_loc.planning.mission import (
    TARGET_CENTRE,
    TARGET_MAP,
    TARGET_RAY,
    TARGET_TRIANGULATED,
    DwellObservation,
    Mission,
    MissionConfig,
    SourceEstimate,
    triangulate,
)
from gamma_loc.planning.steps import AdaptiveStep, FixedStep
from gamma_loc.planning.stop import StopReason, stop_figure
from gamma_loc.sim.robot import StraightLineRobot

ENV = Environment.from_bounds([[0, 0, 0], [15, 15, 15]])
SOURCE = np.array([7.5, 7.5, 7.5])


def _dwell(p, t0=0.0, dt=30.0, counts=100, peak=None):
    return DwellObservation(np.asarray(p, float), t0, t0 + dt, counts, peak)


def test_bootstrap_from_the_first_peak_ray():
    m = Mission(MissionConfig(ENV))
    p = np.array([1.0, 1.0, 1.0])
    u = (SOURCE - p) / np.linalg.norm(SOURCE - p)
    m.add_dwell(_dwell(p, peak=u))
    d = m.decide(30.0, p)
    assert not d.stop and d.reason == TARGET_RAY
    # Half-way from the camera to where the ray leaves the bounds (15, 15, 15).
    assert np.allclose(d.target, [8.0, 8.0, 8.0], atol=1e-9)
    assert np.isclose(np.linalg.norm(d.goal - p), d.step.step_m)


def test_two_peak_rays_triangulate_and_a_map_estimate_takes_over():
    m = Mission(MissionConfig(ENV))
    for i, p in enumerate(([1.0, 1.0, 1.0], [3.0, 1.0, 2.0])):
        p = np.array(p)
        m.add_dwell(_dwell(p, t0=40.0 * i, peak=SOURCE - p))
    assert m.decide(80.0, [3.0, 1.0, 2.0]).reason == TARGET_TRIANGULATED
    assert np.allclose(m.target()[0], SOURCE, atol=1e-9)
    m.set_estimates([SourceEstimate(np.array([7.0, 8.0, 7.0]), 0.5)])
    assert m.target()[1] == TARGET_MAP


def test_parallel_or_backward_rays_do_not_triangulate():
    u = np.array([1.0, 0.0, 0.0])
    assert triangulate([(np.zeros(3), u), (np.array([0, 0.01, 0]), u)]) is None
    assert (
        triangulate([(np.zeros(3), u), (np.array([5.0, 1.0, 0.0]), np.array([1.0, 1, 0]))]) is None
    )


def test_nothing_seen_yet_aims_at_the_centre():
    m = Mission(MissionConfig(ENV))
    m.add_dwell(_dwell([1, 1, 1], counts=0))
    d = m.decide(30.0, np.array([1.0, 1.0, 1.0]))
    assert d.reason == TARGET_CENTRE and np.allclose(d.target, ENV.centre)


def _ring(n, radius=2.5):
    """Dwell positions around SOURCE: a geometry that can place it to a few cm."""
    a = np.linspace(0, 2 * np.pi, n, endpoint=False)
    return SOURCE + radius * np.stack([np.cos(a), np.sin(a), 0.3 * np.sin(2 * a)], axis=1)


def test_stops_when_converged_and_says_why():
    m = Mission(MissionConfig(ENV, stop_rule="spread", stop_spread_m=0.15))
    ring = _ring(4)
    for i, p in enumerate(ring[:3]):
        m.add_dwell(_dwell(p, t0=40.0 * i, peak=SOURCE - p))
    m.set_estimates([SourceEstimate(SOURCE, 0.16)])
    assert not m.decide(110.0, ring[2]).stop
    m.add_dwell(_dwell(ring[3], t0=120.0))
    m.set_estimates([SourceEstimate(SOURCE, 0.149)])
    d = m.decide(150.0, ring[3])
    assert d.stop and d.reason == StopReason.CONVERGED
    assert m.state.stopped and m.state.stop_reason == StopReason.CONVERGED
    assert m.state.waypoints == 4 and m.state.dwell_s == pytest.approx(120.0)
    assert m.state.geometry_sd_m < 0.15
    assert m.decide(160.0, [0, 0, 0]) is d  # a stopped mission stays stopped


def test_a_tight_estimate_seen_from_one_side_does_not_stop_the_mission():
    # Two dwells 0.5 m apart, 9 m away: the map may show a tight blob, but the bearings cannot
    # place a source along the line of sight to better than metres (a ghost, or luck).
    m = Mission(MissionConfig(ENV, stop_rule="spread", stop_spread_m=0.15))
    for i, p in enumerate(([1.0, 1.0, 1.0], [1.5, 1.0, 1.0])):
        m.add_dwell(_dwell(p, t0=40.0 * i, peak=SOURCE - np.array(p)))
    m.set_estimates([SourceEstimate(SOURCE, 0.03)])
    d = m.decide(80.0, [1.5, 1.0, 1.0])
    assert not d.stop and m.state.geometry_sd_m > 1.0
    # Without the guard the paper's rule alone stops.
    m = Mission(MissionConfig(ENV, stop_rule="spread", stop_spread_m=0.15, stop_geometry_m=0.0))
    m.add_dwell(_dwell([1.0, 1.0, 1.0], peak=SOURCE - 1.0))
    m.set_estimates([SourceEstimate(SOURCE, 0.03)])
    assert m.decide(30.0, [1.0, 1.0, 1.0]).reason == StopReason.CONVERGED


def test_the_sigma_rule_stops_only_on_a_fit_whose_covariance_is_tight_enough():
    """stop_rule sigma (the default): the fit's position sigma (sqrt of the largest eigenvalue
    of its covariance) below stop_sigma; a map component (no activity sigma) never stops it,
    however small its spread."""
    m = Mission(MissionConfig(ENV, stop_sigma_m=0.02))
    for i, p in enumerate(_ring(4)):
        m.add_dwell(_dwell(p, t0=40.0 * i, peak=SOURCE - p))
    m.set_estimates([SourceEstimate(SOURCE, 0.005)])  # an occupancy component: no fit
    assert not m.decide(160.0, _ring(4)[3]).stop
    loose = np.diag([0.01**2, 0.01**2, 0.025**2])  # sigma 2.5 cm along z
    fit = dict(activity_uci=500.0, activity_sigma_uci=5.0)
    m.set_estimates([SourceEstimate.from_covariance(SOURCE, loose, **fit)])
    assert not m.decide(170.0, _ring(4)[3]).stop
    m.set_estimates([SourceEstimate.from_covariance(SOURCE, loose * 0.5, **fit)])  # 1.8 cm
    d = m.decide(180.0, _ring(4)[3])
    assert d.stop and d.reason == StopReason.CONVERGED
    assert stop_figure(m.estimate, "sigma") == pytest.approx(0.025 * math.sqrt(0.5))


def test_a_bad_stop_rule_is_refused():
    with pytest.raises(ValueError, match="stop_rule"):
        MissionConfig(ENV, stop_rule="variance")
    with pytest.raises(ValueError, match="stop rule"):
        stop_figure(None, "variance")


def test_time_limit_counts_dwells_and_travel():
    m = Mission(MissionConfig(ENV, time_limit_s=1800.0))
    m.add_dwell(_dwell([1, 1, 1], t0=100.0, dt=60.0, peak=SOURCE - 1))
    assert not m.decide(1899.0, [1, 1, 1]).stop  # 1799 s since the mission began
    m.add_dwell(_dwell(m.decisions[-1].goal, t0=1899.0, dt=1.0))
    d = m.decide(1900.0, m.dwells[-1].position)
    assert d.stop and d.reason == StopReason.TIME_LIMIT
    assert m.state.elapsed_s == pytest.approx(1800.0)


def test_max_waypoints_and_no_feasible_waypoint():
    m = Mission(MissionConfig(ENV, max_waypoints=1))
    m.add_dwell(_dwell([1, 1, 1]))
    assert m.decide(30.0, [1, 1, 1]).reason == StopReason.MAX_WAYPOINTS
    tiny = Environment.from_bounds([[0, 0, 0], [1, 1, 1]], margin=0.45)
    m = Mission(MissionConfig(tiny, step=FixedStep(1.0), min_step_m=0.2))
    m.add_dwell(_dwell([0.5, 0.5, 0.5], peak=np.array([1.0, 0, 0])))
    assert m.decide(30.0, [0.5, 0.5, 0.5]).reason == StopReason.NO_WAYPOINT


def test_step_shrinks_when_the_full_step_is_infeasible():
    # 1 m of room in x and y, a 4 m step: the planner halves until a heading fits.
    box = Environment.from_bounds([[0, 0, 0], [1.5, 1.5, 1.5]], margin=0.25)
    m = Mission(MissionConfig(box, step=FixedStep(4.0), standoff_m=0.0))
    m.add_dwell(_dwell([0.5, 0.5, 0.5], peak=np.array([1.0, 1.0, 1.0])))
    d = m.decide(30.0, [0.5, 0.5, 0.5])
    assert not d.stop and d.candidate.step_m == pytest.approx(1.0)
    assert box.inside(d.goal[None, :])[0]


def test_planar_goals_keep_the_height_of_the_first_dwell():
    m = Mission(MissionConfig(ENV, planar=True, step=FixedStep(1.0)))
    p = np.array([2.0, 3.0, 0.4])
    for i in range(4):
        m.add_dwell(_dwell(p, t0=40.0 * i, peak=SOURCE - p))
        m.set_estimates([SourceEstimate(SOURCE, 1.0)])
        d = m.decide(40.0 * i + 30, p)
        assert d.goal[2] == pytest.approx(0.4)
        p = d.goal


def test_online_q0_recovers_the_rate_from_counts():
    q0 = 500.0
    m = Mission(MissionConfig(ENV))  # q0 = 0: estimate
    for i, p in enumerate(([1, 1, 1], [2, 1, 1], [3, 2, 1])):
        p = np.array(p, float)
        m.add_dwell(_dwell(p, t0=40 * i, counts=round(q0 * 30 / np.sum((p - SOURCE) ** 2))))
    assert m.q0_estimate(SOURCE) == pytest.approx(q0, rel=0.02)
    assert Mission(MissionConfig(ENV, q0=626.0)).q0_estimate(SOURCE) == 626.0


def test_adaptive_step_is_eq14_15_averaged():
    policy = AdaptiveStep()
    fr = np.diag([0.2, 0.3, 0.5])  # tr = 1.0 -> d_R = gain
    fb = np.diag([4.0, 4.0, 2.0])  # tr inv = 1.0 -> d_B = gain
    for t in (0, 5):
        gain = (51.0 / (t + 51.0)) ** 0.602
        ch = policy.choose(t, 4 * fr, fb / 4)
        assert ch.d_range_m == pytest.approx(gain * 4.0**-0.5)
        assert ch.d_bearing_m == pytest.approx(gain * 4.0**-0.15)
        assert ch.step_m == pytest.approx((ch.d_range_m + ch.d_bearing_m) / 2)
    assert policy.choose(10, fr, fb).step_m < policy.choose(0, fr, fb).step_m
    with pytest.raises(ValueError):
        AdaptiveStep(min_step_m=0.0)


class GaussianBearingSensor:
    """A test sensor: noisy bearings to a known source, least-squares triangulation as the 'map'.

    Its spread is the mapping module's figure of the triangulation's covariance (the inverse of
    the accumulated bearing information at the estimate).
    """

    def __init__(self, source, sigma_rad, q0, dwell_s, seed):
        self.source = np.asarray(source, float)
        self.sigma = sigma_rad
        self.q0 = q0
        self.dwell_s = dwell_s
        self.rng = np.random.default_rng(seed)
        self.rays: list[tuple[np.ndarray, np.ndarray]] = []

    def dwell(self, camera_pose, start):
        p = camera_pose[:3, 3].copy()
        u = self.source - p
        az = math.atan2(u[1], u[0]) + self.rng.normal(0, self.sigma)
        el = math.atan2(u[2], math.hypot(u[0], u[1])) + self.rng.normal(0, self.sigma)
        peak = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
        self.rays.append((p, peak))
        counts = int(self.rng.poisson(self.q0 * self.dwell_s / np.sum(u**2)))
        obs = DwellObservation(p, start, start + self.dwell_s, counts, peak)
        est = triangulate(self.rays) if len(self.rays) >= 2 else None
        if est is None:
            return obs, []
        info = sum(fim_bearing(o - est, self.sigma) for o, _ in self.rays)
        return obs, [SourceEstimate(est, spread_of(np.linalg.inv(info)))]


@pytest.mark.parametrize("policy", [AdaptiveStep(), FixedStep(2.0)], ids=["adaptive", "2m"])
def test_in_process_loop_localizes(policy):
    errors = []
    for seed in range(3):
        rng = np.random.default_rng(100 + seed)
        start = rng.uniform(0.5, 14.5, 3)
        sensor = GaussianBearingSensor(SOURCE, math.radians(2.0), 626.0, 30.0, seed)
        cfg = MissionConfig(
            ENV, step=policy, q0=626.0, sigma_b=math.radians(2.0), stop_rule="spread"
        )
        result = run_mission(Mission(cfg), StraightLineRobot(start, speed=0.5), sensor)
        assert result.stop_reason == StopReason.CONVERGED, result.state
        assert 3 <= len(result.waypoints) < 60
        assert result.state["dwell_s"] == pytest.approx(30.0 * len(result.waypoints))
        path = np.linalg.norm(np.diff(result.waypoints, axis=0), axis=1).sum()
        assert result.state["distance_m"] == pytest.approx(path)
        errors.append(result.error_m(SOURCE))
    assert max(errors) < 0.3  # spread < 0.15 m is about one sigma


def _approach_mission(spread_m, planar=False, **step):
    """One far dwell at (1, 1, 1) and an estimate at SOURCE with the given spread."""
    policy = AdaptiveStep(approach_ratio=0.25, approach_margin=2.0, **step)
    m = Mission(MissionConfig(ENV, step=policy, standoff_m=0.75, planar=planar))
    p = np.array([1.0, 1.0, 1.0])
    m.add_dwell(_dwell(p, peak=SOURCE - p))
    m.set_estimates([SourceEstimate(SOURCE, spread_m)])
    return m, p


def test_a_sure_far_estimate_is_approached_in_one_straight_leg_to_the_standoff():
    m, p = _approach_mission(0.5)  # 0.5 m <= 0.25 x (11.3 - 0.75) m
    d = m.decide(30.0, p)
    u = (SOURCE - p) / np.linalg.norm(SOURCE - p)
    gap = np.linalg.norm(SOURCE - p) - 0.75
    along = d.goal - p
    assert np.linalg.norm(np.cross(along, u)) < 1e-9 and along @ u > 0  # straight at it
    # to 2 spreads outside the stand-off sphere, capped by the rule's largest step
    assert np.linalg.norm(along) == pytest.approx(min(gap - 2 * 0.5, 6.0), abs=2e-3)
    assert d.step_m == pytest.approx(np.linalg.norm(along))
    near, _ = _approach_mission(0.5, max_step_m=20.0)
    goal = near.decide(30.0, p).goal
    assert np.linalg.norm(goal - SOURCE) == pytest.approx(0.75 + 2 * 0.5, abs=2e-3)  # the margin


def test_an_unsure_estimate_or_an_approach_off_leaves_the_heading_to_the_search():
    unsure, p = _approach_mission(4.0)  # 4 m > 0.25 x the gap
    sure, _ = _approach_mission(0.5)
    d_unsure = unsure.decide(30.0, p)
    d_sure = sure.decide(30.0, p)
    off = Mission(MissionConfig(ENV, step=AdaptiveStep(approach_ratio=0.0), standoff_m=0.75))
    off.add_dwell(_dwell(p, peak=SOURCE - p))
    off.set_estimates([SourceEstimate(SOURCE, 0.5)])
    d_off = off.decide(30.0, p)
    # the search's leg has the rule's length and is not the straight one
    u = (SOURCE - p) / np.linalg.norm(SOURCE - p)
    for d in (d_unsure, d_off):
        along = d.goal - p
        assert np.linalg.norm(along) == pytest.approx(d.step.step_m)
        assert np.linalg.norm(np.cross(along / np.linalg.norm(along), u)) > 1e-3
    assert np.linalg.norm(d_sure.goal - p) > np.linalg.norm(d_off.goal - p)
    # approach_extend off: straight, but only the rule's step
    short, _ = _approach_mission(0.5, approach_extend=False)
    d_short = short.decide(30.0, p)
    assert np.linalg.norm(d_short.goal - p) == pytest.approx(d_off.step.step_m, rel=1e-6)


def test_the_planar_approach_stays_level_and_stops_at_the_standoff():
    m, p = _approach_mission(0.5, planar=True, max_step_m=20.0)
    d = m.decide(30.0, p)
    assert d.goal[2] == pytest.approx(1.0)
    # the estimate is 6.5 m above, beyond the stand-off: the level leg ends the margin (2 x
    # 0.5 m) short of the point under it
    assert np.linalg.norm(d.goal[:2] - SOURCE[:2]) == pytest.approx(1.0, abs=2e-3)
