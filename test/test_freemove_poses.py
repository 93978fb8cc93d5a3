"""Free-moving imaging: pose interpolation per event, world cones, motion plans, trajectories."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gamma_loc.geometry import interpolate_pose, make_pose, rpy_to_matrix
from gamma_loc.geometry.poses import PoseBuffer
from gamma_loc.geometry.trajectory import Trajectory, live_intervals
from gamma_loc.imaging.cones import ConeSet
from gamma_loc.imaging.world_cones import cones_from_buffer, world_cones
from gamma_loc.sim.paths import MotionPlan


def _random_pose(rng) -> np.ndarray:
    return make_pose(rng.uniform(-5, 5, 3), rpy_to_matrix(*rng.uniform(-np.pi, np.pi, 3)))


def test_vectorised_interpolation_matches_the_scalar_reference():
    rng = np.random.default_rng(1)
    times = np.cumsum(rng.uniform(0.02, 0.2, 40))
    poses = [_random_pose(rng) for _ in times]
    buf = PoseBuffer(max_gap_s=1.0)
    assert buf.extend(times, poses) == len(times)
    tq = rng.uniform(times[0], times[-1], 500)
    pos, rot, posed = buf.at(tq)
    assert posed.all()
    for k in rng.choice(len(tq), 50, replace=False):
        j = int(np.searchsorted(times, tq[k], side="right") - 1)
        ref = interpolate_pose(times[j], poses[j], times[j + 1], poses[j + 1], tq[k])
        np.testing.assert_allclose(pos[k], ref[:3, 3], atol=1e-9)
        np.testing.assert_allclose(rot[k], ref[:3, :3], atol=1e-7)
    # rotations stay orthonormal
    np.testing.assert_allclose(
        np.einsum("nij,nkj->nik", rot, rot), np.tile(np.eye(3), (500, 1, 1)), atol=1e-9
    )


def test_unposed_times_are_flagged_and_bad_samples_refused():
    buf = PoseBuffer(max_gap_s=0.5)
    assert buf.add(0.0, np.eye(4)) and buf.add(1.0, np.eye(4))
    assert not buf.add(0.5, np.eye(4))  # out of order
    bad = np.eye(4)
    bad[0, 3] = np.nan
    assert not buf.add(2.0, bad)
    assert buf.add(5.0, make_pose([1.0, 0, 0]))
    _, _, posed = buf.at(np.array([-1.0, 0.2, 0.9, 3.0, 5.3, 6.0]))
    # before the start and after the end beyond max_gap, and inside the 4 s gap: unposed
    assert posed.tolist() == [False, True, True, False, True, False]


def test_world_cones_keep_the_cone_geometry():
    """The angle between a cone's axis and the direction to a point is frame-independent."""
    rng = np.random.default_rng(2)
    n = 20
    axis = rng.normal(size=(n, 3))
    axis /= np.linalg.norm(axis, axis=1)[:, None]
    apex = rng.uniform(-0.01, 0.01, (n, 3))
    z = np.zeros(n)
    zi = np.zeros(n, dtype=np.int64)
    cones = ConeSet(
        apex, axis, np.cos(rng.uniform(0.2, 2, n)), z + 0.1, z + 662, z, zi, zi, zi, zi
    )
    poses = [_random_pose(rng) for _ in range(n)]
    wc = world_cones(
        cones, np.array([p[:3, 3] for p in poses]), np.array([p[:3, :3] for p in poses])
    )
    point_cam = rng.uniform(-3, 3, (n, 3))
    point_world = np.array(
        [p[:3, :3] @ q + p[:3, 3] for p, q in zip(poses, point_cam, strict=True)]
    )

    def angle(a, x, v):
        d = x - a
        return np.arccos(np.einsum("ni,ni->n", d / np.linalg.norm(d, axis=1)[:, None], v))

    np.testing.assert_allclose(
        angle(wc.apex, point_world, wc.axis), angle(apex, point_cam, axis), atol=1e-9
    )
    np.testing.assert_allclose(wc.in_camera_frame(), axis, atol=1e-12)


def test_cones_from_buffer_drops_events_without_a_pose():
    buf = PoseBuffer(max_gap_s=0.6)
    buf.extend([0.0, 1.0], [np.eye(4), make_pose([1.0, 0, 0])])
    n = 3
    z = np.zeros(n)
    zi = np.zeros(n, dtype=np.int64)
    ax = np.tile([0.0, 0.0, 1.0], (n, 1))
    cones = ConeSet(
        np.zeros((n, 3)), ax, z, z + 0.1, z + 662, np.array([0.5, 0.75, 3.0]), zi, zi, zi, zi
    )
    wc, dropped = cones_from_buffer(cones, buf)
    assert dropped == 1 and len(wc) == 2
    np.testing.assert_allclose(wc.apex[:, 0], [0.5, 0.75])


def test_motion_plan_drives_turns_and_patrols():
    wps = [[0.0, 0.0, 0.0], [2.0, 0.0, 0.0], [2.0, 1.0, 0.0]]
    plan = MotionPlan(wps, speed=0.5, turn_rate=1.0)
    # 2 m at 0.5 m/s, a 90 deg turn at 1 rad/s, 1 m
    assert plan.duration == pytest.approx(4.0 + math.pi / 2 + 2.0)
    np.testing.assert_allclose(plan.base_pose(2.0)[:3, 3], [1.0, 0, 0])
    mid_turn = plan.base_pose(4.0 + math.pi / 4)
    np.testing.assert_allclose(mid_turn[:3, 3], [2.0, 0, 0])
    np.testing.assert_allclose(mid_turn[:3, :3], rpy_to_matrix(0, 0, math.pi / 4), atol=1e-12)
    assert plan.distance_m() == pytest.approx(3.0)
    patrol = MotionPlan(wps[:2], speed=0.5, back_and_forth=True, duration=30.0)
    assert patrol.duration == pytest.approx(30.0)
    # back and forth along 2 m with turns of pi s: the robot is never outside the segment
    xs = [patrol.base_pose(t)[0, 3] for t in np.linspace(0, 30, 301)]
    assert min(xs) >= -1e-9 and max(xs) <= 2.0 + 1e-9
    assert patrol.distance_m() == pytest.approx(
        0.5 * (30.0 - 2 * math.pi * 30 / (8 + 2 * math.pi)), rel=0.15
    )
    times, base = patrol.odometry(10.0)
    assert len(times) == len(base) and times[-1] == pytest.approx(patrol.t_end)


def test_trajectory_weights_are_the_live_time():
    buf = PoseBuffer.from_function(lambda t: make_pose([0.1 * t, 0, 0]), 0.0, 20.0, rate_hz=10)
    traj = Trajectory.from_buffer(buf, [(0.0, 5.0), (10.0, 12.5)], step_s=0.3)
    assert traj.live_s == pytest.approx(7.5)
    assert traj.positions[:, 0].min() > 0.0 and traj.positions[:, 0].max() < 1.25
    dwell = Trajectory.from_poses([np.eye(4), make_pose([1, 2, 3])], [60.0, 30.0])
    assert dwell.live_s == 90.0 and len(Trajectory.concatenate([traj, dwell])) == len(traj) + 2
    with pytest.raises(ValueError):
        Trajectory.from_poses([np.eye(4)], [-1.0])


def test_live_intervals_split_at_gaps():
    t = np.r_[np.linspace(0, 10, 50), np.linspace(30, 40, 50)]
    assert live_intervals(t, max_gap_s=5.0) == [(0.0, 10.0), (30.0, 40.0)]
    assert live_intervals(np.array([]), 5.0) == []
