"""Heading search (eq. 13): optimality against brute force, constraints, and Fig. 4's behaviour."""

from __future__ import annotations

import numpy as np
import pytest

from gamma_loc.planning.environment import Environment, segment_distance_sq
from gamma_loc.planning.fisher import accumulated_fims, fim_bearing, fim_range, objective
from gamma_loc.planning.metrics import approach_metrics, oracle_trajectory
from gamma_loc.planning.mission import MissionConfig
from gamma_loc.planning.search import SearchProblem, headings_to_offsets, score, search_heading
from gamma_loc.planning.steps import FixedStep

ENV = Environment.from_bounds([[0, 0, 0], [15, 15, 15]])
SOURCE = np.array([7.5, 7.5, 7.5])
Q0 = 626.0  # photons/s at 1 m: 500 uCi Cs-137 on a 2 x 2 x 1.5 cm crystal (docs/planning.md)


def _problem(position, past, source=SOURCE, env=ENV, planar=False, standoff=1.0):
    past = np.asarray(past, dtype=float).reshape(-1, 3)
    fr, fb = accumulated_fims(past, source, Q0 * 30.0, 0.05, bearing_prior=12 / 225)
    return SearchProblem(
        np.asarray(position, dtype=float), source, fr, fb, Q0 * 30.0, 0.05, env, standoff, planar
    )


def test_score_is_eq12_with_accumulated_information():
    past = np.array([[1.0, 2.0, 3.0], [2.0, 2.5, 3.0]])
    prob = _problem(past[-1], past)
    cands = past[-1] + np.array([[0.5, 0.0, 0.0], [0.0, 0.0, -0.5], [0.3, 0.3, 0.3]])
    r = cands - SOURCE
    fr = prob.info_range + fim_range(r, Q0 * 30.0)
    fb = prob.info_bearing + fim_bearing(r, 0.05)
    assert np.allclose(score(prob, cands), objective(fr, fb), rtol=1e-10)


@pytest.mark.parametrize("seed", range(4))
def test_search_matches_dense_brute_force(seed):
    rng = np.random.default_rng(seed)
    past = rng.uniform(1, 14, (int(rng.integers(1, 4)), 3))
    prob = _problem(past[-1], past)
    step = float(rng.uniform(0.3, 4.0))
    best = search_heading(prob, step)
    assert best is not None
    az, el = np.meshgrid(
        np.radians(np.arange(-180, 180, 0.5)), np.radians(np.arange(-90, 90.1, 0.5))
    )
    dense = score(prob, past[-1] + headings_to_offsets(az.ravel(), el.ravel(), step)).max()
    assert best.objective >= dense - 1e-4 * abs(dense)
    assert np.isclose(np.linalg.norm(best.goal - past[-1]), step)
    assert np.isclose(score(prob, best.goal[None, :])[0], best.objective)


def test_planar_mode_keeps_height_and_is_optimal_in_the_plane():
    past = np.array([[1.0, 1.0, 0.3]])
    prob = _problem(past[-1], past, planar=True)
    best = search_heading(prob, 1.0)
    assert best is not None and best.goal[2] == pytest.approx(0.3) and best.elevation == 0.0
    az = np.radians(np.arange(-180, 180, 0.1))
    dense = score(prob, past[-1] + headings_to_offsets(az, np.zeros_like(az), 1.0)).max()
    assert best.objective >= dense - 1e-6 * abs(dense)


def test_bounds_are_respected_from_a_corner():
    corner = np.array([0.3, 0.3, 0.3])  # just inside the 0.25 m margin
    prob = _problem(corner, [corner])
    for step in (0.5, 2.0, 4.0):
        best = search_heading(prob, step)
        assert best is not None
        assert ENV.inside(best.goal[None, :])[0]


def test_standoff_sphere_is_never_entered():
    # The range term pulls straight at the source; a 2 m stand-off must hold it off.
    pos = SOURCE + np.array([2.5, 0.0, 0.0])
    prob = _problem(pos, [pos], standoff=2.0)
    best = search_heading(prob, 1.0)
    assert best is not None
    assert np.linalg.norm(best.goal - SOURCE) >= 2.0 - 1e-9
    free = search_heading(_problem(pos, [pos], standoff=0.1), 1.0)
    assert np.linalg.norm(free.goal - SOURCE) < 2.0  # the constraint was binding


def test_obstacle_blocks_the_path_and_the_goal():
    pos = np.array([4.0, 7.5, 7.5])
    free = search_heading(_problem(pos, [pos]), 2.0)
    assert free is not None
    # A wall across the preferred direction, 1 m ahead.
    d = (free.goal - pos) / 2.0
    centre = pos + 1.0 * d
    wall = Environment.from_bounds(
        [[0, 0, 0], [15, 15, 15]], obstacles=[(centre - 0.6, centre + 0.6)], margin=0.25
    )
    blocked = search_heading(_problem(pos, [pos], env=wall), 2.0)
    assert blocked is not None
    assert wall.path_clear(pos, blocked.goal[None, :])[0]
    assert not wall.path_clear(pos, free.goal[None, :])[0]
    assert blocked.objective < free.objective


def test_no_feasible_heading_returns_none():
    tiny = Environment.from_bounds([[0, 0, 0], [1, 1, 1]], margin=0.25)
    prob = _problem([0.5, 0.5, 0.5], [[0.5, 0.5, 0.5]], source=np.array([0.5, 0.5, 2.0]), env=tiny)
    assert search_heading(prob, 3.0) is None


def _fig4(step: float, start) -> object:
    # Stand-off 1 m, well inside the 3 m where the approach is measured: the shape is the FIM's.
    cfg = MissionConfig(
        ENV, step=FixedStep(step), q0=Q0, standoff_m=1.0, time_limit_s=1e9, max_waypoints=1000
    )
    waypoints, _ = oracle_trajectory(cfg, np.array(start, float), SOURCE, Q0, max_path_m=30.0)
    return approach_metrics(waypoints, SOURCE, near_m=3.0)


STARTS = ([1.0, 1.0, 1.0], [14.0, 2.0, 7.0], [3.0, 12.0, 12.0], [13.0, 13.0, 2.0])


def test_fig4_larger_fixed_steps_approach_more_directly_smaller_steps_circle():
    steps = (0.3, 1.0, 2.0, 4.0)
    m = {s: [_fig4(s, st) for st in STARTS] for s in steps}
    eff = {s: np.mean([x.radial_efficiency for x in m[s]]) for s in steps}
    swept = {s: np.mean([x.swept_deg_per_m for x in m[s]]) for s in steps}
    print("radial efficiency", eff, "swept deg per m", swept)
    # Progressively more direct (Fig. 4); circling (angle swept per metre closed) at small steps.
    assert eff[0.3] < eff[1.0] < eff[2.0] < eff[4.0]
    assert eff[4.0] > 0.75 and eff[0.3] < 0.65
    assert swept[0.3] > 1.4 * swept[4.0]
    # Every trajectory did get near the source.
    assert all(x.closest_m < 3.0 for xs in m.values() for x in xs)


def test_a_robot_inside_the_standoff_sphere_may_still_move_away():
    # An estimate 0.9 m away with a 1.5 m stand-off (a one-dwell map's ray fragment): no step
    # up to 0.6 m leaves the sphere; the robot must get no closer, but it must be able to move.
    pos = SOURCE + np.array([0.9, 0.0, 0.0])
    prob = _problem(pos, [pos], standoff=1.5)
    for step in (0.6, 0.3, 0.1):
        best = search_heading(prob, step)
        assert best is not None, step
        assert np.linalg.norm(best.goal - SOURCE) >= 0.9 - 1e-9


def test_segment_distance_matches_dense_sampling():
    rng = np.random.default_rng(3)
    start = rng.uniform(0, 5, 3)
    ends = rng.uniform(0, 5, (50, 3))
    ends[0] = start  # a zero-length segment
    point = rng.uniform(0, 5, 3)
    t = np.linspace(0.0, 1.0, 20001)
    for end, got in zip(ends, segment_distance_sq(start, ends, point), strict=True):
        path = start + t[:, None] * (end - start)
        want = np.min(np.sum((path - point) ** 2, axis=1))
        assert got == pytest.approx(want, abs=1e-6)


def test_a_path_that_hops_across_the_standoff_sphere_is_infeasible():
    # A 5 m step straight through the source lands 2.5 m beyond it, outside the 2 m sphere:
    # the waypoint alone is fine, the path passes through the source.
    pos = SOURCE + np.array([2.5, 0.0, 0.0])
    prob = _problem(pos, [pos], standoff=2.0)
    across = pos + np.array([-5.0, 0.0, 0.0])
    beside = pos + np.array([0.0, 5.0, 0.0])
    j = score(prob, np.array([across, beside]))
    assert not np.isfinite(j[0])
    assert np.isfinite(j[1])


@pytest.mark.parametrize("step", [2.0, 4.0, 6.0])
def test_no_fixed_step_path_enters_the_standoff_sphere(step):
    # Robots just outside a 2 m stand-off with one or two past dwells: the FIM pulls them round
    # and across the source; every chosen path must keep its whole length outside the sphere.
    rng = np.random.default_rng(11)
    for _ in range(12):
        u = rng.normal(size=3)
        pos = SOURCE + rng.uniform(2.05, 3.0) * u / np.linalg.norm(u)
        past = [pos, pos + rng.normal(scale=1.0, size=3)]
        best = search_heading(_problem(pos, past, standoff=2.0), step)
        assert best is not None
        closest = np.sqrt(segment_distance_sq(pos, best.goal[None, :], SOURCE)[0])
        assert closest >= 2.0 - 1e-6, (pos, best.goal, closest)


def test_a_robot_inside_the_standoff_sphere_takes_no_path_that_gets_closer():
    pos = SOURCE + np.array([0.9, 0.0, 0.0])
    for step in (0.6, 2.0, 4.0):
        best = search_heading(_problem(pos, [pos], standoff=1.5), step)
        assert best is not None, step
        closest = np.sqrt(segment_distance_sq(pos, best.goal[None, :], SOURCE)[0])
        assert closest >= 0.9 - 1e-6, (step, closest)
