"""Multi-source search: coverage of the unseen, serve the least certain source, stop when done."""

from __future__ import annotations

import numpy as np
import pytest

from gamma_loc.estimation.table import SourceEstimate
from gamma_loc.geometry import make_pose
from gamma_loc.geometry.trajectory import Trajectory
from gamma_loc.planning.environment import Environment, segment_distance_sq
from gamma_loc.planning.multi.coverage import CoverageMap
from gamma_loc.planning.multi.planner import MultiSourceConfig, MultiSourcePlanner
from gamma_loc.system_model.response import ResponseModel

BOUNDS = np.array([[0.0, 0.0, 0.0], [10.0, 10.0, 10.0]])
# a plain isotropic response: 2e-5 m^2 per decay, no air
RESPONSE = ResponseModel("Cs-137", (2e-5, 0.0, 0.0, 0.0), 0.0, 662.0)


def _source(pos, sigma, activity=300.0) -> SourceEstimate:
    """A fitted source's row of the source table (position sigma ``sigma``)."""
    cov = np.diag([sigma**2, (0.5 * sigma) ** 2, (0.5 * sigma) ** 2])
    return SourceEstimate.from_covariance(
        np.asarray(pos, float), cov, isotope="Cs-137", activity_uci=activity,
        activity_sigma_uci=5.0, n_events=1000,
    )  # fmt: skip


def _coverage(points, seconds, activity=100.0, min_cones=30.0) -> CoverageMap:
    traj = Trajectory.from_poses([make_pose(p) for p in points], [seconds] * len(points))
    return CoverageMap(BOUNDS, 2.0, activity, min_cones).update(traj, RESPONSE)


def test_coverage_grows_around_the_trajectory_with_one_over_r_squared():
    p = np.array([4.6, 5.3, 5.1])
    cov = _coverage([p], 60.0)
    r = np.linalg.norm(cov.centres - p, axis=1)
    # expected cones of a 100 uCi source: A * f / (4 pi r^2) * t
    expected = 100 * 3.7e4 * 2e-5 / (4 * np.pi * r**2) * 60.0
    np.testing.assert_allclose(cov.expected, expected, rtol=1e-9)
    assert 0 < cov.observed_fraction < 1
    assert not cov.unobserved[np.argmin(r)] and cov.unobserved[np.argmax(r)]
    target = cov.exploration_target(np.array([1.0, 1.0, 1.0]))
    assert (
        target is not None
        and cov.unobserved[np.argmin(np.linalg.norm(cov.centres - target, axis=1))]
    )
    # standing long enough everywhere leaves nothing to explore
    full = _coverage([[5.0, 5.0, 5.0]], 1e6)
    assert full.observed_fraction == 1.0 and full.exploration_target(np.zeros(3)) is None


def _planner(**kw) -> MultiSourcePlanner:
    return MultiSourcePlanner(MultiSourceConfig(**kw), Environment.from_bounds(BOUNDS))


def test_the_least_certain_source_is_served_first():
    pl = _planner()
    sources = [_source([2.0, 2.0, 2.0], 0.03), _source([8.0, 7.0, 6.0], 0.4)]
    pos = np.array([5.0, 5.0, 5.0])
    d = pl.decide(pos, sources, pos[None], np.array([30.0]), _coverage([pos], 30.0), 30.0)
    assert not d.stop and d.reason == "serve" and d.target_index == 1
    assert np.linalg.norm(d.goal - sources[1].position) >= pl.config.standoff_m
    assert Environment.from_bounds(BOUNDS).inside(d.goal[None])[0]
    # a far source is approached: the step covers at least half the way to approach_m
    dist = np.linalg.norm(pos - sources[1].position)
    assert np.linalg.norm(d.goal - pos) >= min(0.5 * (dist - 2.0), 4.0) - 1e-9


def test_serving_keeps_its_target_unless_another_is_much_worse():
    pl = _planner()
    a, b = _source([2.0, 2.0, 2.0], 0.30), _source([8.0, 7.0, 6.0], 0.20)
    pos = np.array([5.0, 5.0, 5.0])
    cov = _coverage([pos], 30.0)
    first = pl.decide(pos, [a, b], pos[None], np.array([30.0]), cov, 30.0)
    assert first.target_index == 0
    # now b is a little less certain than a: keep a (hysteresis) ...
    a2, b2 = _source([2.0, 2.0, 2.0], 0.20), _source([8.0, 7.0, 6.0], 0.30)
    again = pl.decide(
        first.goal, [a2, b2], np.array([pos, first.goal]), np.array([30.0, 30.0]), cov, 60.0
    )
    assert again.target_index == 0
    # ... but not when b is more than switch_ratio times worse
    b3 = _source([8.0, 7.0, 6.0], 0.9)
    switched = pl.decide(
        first.goal, [a2, b3], np.array([pos, first.goal]), np.array([30.0, 30.0]), cov, 60.0
    )
    assert switched.target_index == 1


def test_precise_sources_and_unseen_space_mean_explore_then_stop():
    pl = _planner()
    sources = [_source([2.0, 2.0, 2.0], 0.02)]
    pos = np.array([3.0, 3.0, 3.0])
    partial = _coverage([pos], 30.0)
    d = pl.decide(pos, sources, pos[None], np.array([30.0]), partial, 30.0)
    assert d.reason == "explore" and not d.stop
    assert np.linalg.norm(d.goal - pos) <= pl.config.explore_step_m + 1e-9
    # the goal heads for the chosen unobserved cell
    assert np.dot(d.goal - pos, d.target - pos) > 0
    done = _coverage([pos], 1e7)
    stop = pl.decide(pos, sources, pos[None], np.array([30.0]), done, 60.0)
    assert stop.stop and stop.reason == "converged"
    # nothing found at all: explore, never "converged"
    none = pl.decide(pos, [], pos[None], np.array([30.0]), done, 60.0)
    assert none.stop and none.reason != "converged"


def _clearance(start, goal, point) -> float:
    return float(np.sqrt(segment_distance_sq(start, np.asarray(goal)[None], point)[0]))


def test_an_exploration_leg_goes_around_a_known_source_on_its_line():
    """Every leg of a free-moving search is data: it must not crawl past a known source (the
    fit then refuses that source where the camera lingered). The straight leg toward the
    unobserved cell would run through one; the leg taken keeps the stand-off and still
    gets closer to the cell."""
    pl = _planner()
    pos = np.array([2.0, 5.0, 5.0])
    far = _source([9.0, 9.0, 9.0], 0.02)
    cov = _coverage([pos], 30.0)
    first = pl.decide(pos, [far], pos[None], np.array([30.0]), cov, 30.0)
    assert first.reason == "explore"
    ahead = (first.target - pos) / np.linalg.norm(first.target - pos)
    on_line = _source(pos + ahead * 0.5 * np.linalg.norm(first.goal - pos), 0.02)
    assert _clearance(pos, first.goal, on_line.position) < 1e-6  # the straight leg hits it
    d = _planner().decide(pos, [far, on_line], pos[None], np.array([30.0]), cov, 30.0)
    assert d.reason == "explore" and np.allclose(d.target, first.target)
    for s in (far, on_line):
        assert _clearance(pos, d.goal, s.position) >= pl.config.standoff_m * (1 - 1e-9)
    assert np.linalg.norm(d.goal - d.target) < np.linalg.norm(pos - d.target) - 0.5


@pytest.mark.parametrize("seed", range(4))
def test_a_serving_leg_keeps_the_standoff_from_every_other_source(seed):
    """The leg the heading search takes for the served source alone, with a second (precise)
    source put on it: the leg taken then keeps the stand-off from both."""
    rng = np.random.default_rng(seed)
    pos = rng.uniform(1.5, 3.0, 3)
    served = _source(rng.uniform(7.0, 8.5, 3), 0.4)
    cov = _coverage([pos], 30.0)
    alone = _planner().decide(pos, [served], pos[None], np.array([30.0]), cov, 30.0)
    other = _source(0.5 * (pos + alone.goal), 0.02)
    assert _clearance(pos, alone.goal, other.position) < 1e-6
    pl = _planner()
    d = pl.decide(pos, [served, other], pos[None], np.array([30.0]), cov, 30.0)
    assert d.reason == "serve" and d.target_index == 0
    for s in (served, other):
        assert _clearance(pos, d.goal, s.position) >= pl.config.standoff_m * (1 - 1e-9)


def test_time_limit_stops_the_mission():
    pl = _planner(time_limit_s=100.0)
    pos = np.array([3.0, 3.0, 3.0])
    d = pl.decide(
        pos,
        [_source([2.0, 2.0, 2.0], 0.5)],
        pos[None],
        np.array([30.0]),
        _coverage([pos], 30.0),
        100.0,
    )
    assert d.stop and d.reason == "time_limit"


def test_bad_planner_settings_are_refused():
    with pytest.raises(ValueError):
        MultiSourceConfig(stop_sigma_m=0.0)
    with pytest.raises(ValueError):
        CoverageMap(BOUNDS, cell_m=0.0)
