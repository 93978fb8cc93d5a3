"""gamma_loc.geometry.tf_buffer: frame-tree lookups with time interpolation, and the camera poses
made from odometry + TF (or odometry + camera_mount without TF)."""

import numpy as np
import pytest

from gamma_loc.geometry import invert_pose, make_pose, pose_from_xyz_rpy, rpy_to_matrix
from gamma_loc.geometry.tf_buffer import CameraPoses, TransformBuffer

MAP_ODOM = pose_from_xyz_rpy([2.0, -1.0, 0.0, 0.0, 0.0, 0.7])
MOUNT = pose_from_xyz_rpy([0.1, 0.0, 0.4, 0.0, 0.2, 0.0])


def base_in_odom(t: float) -> np.ndarray:
    return make_pose([0.5 * t, 0.1 * t, 0.0], rpy_to_matrix(0.0, 0.0, 0.2 * t))


def test_lookup_composes_the_chain_and_interpolates_between_samples():
    tf = TransformBuffer(tolerance_s=0.5)
    tf.add("map", "odom", 0.0, MAP_ODOM, static=True)
    for t in np.arange(0.0, 5.01, 0.5):
        assert tf.add("odom", "base_link", t, base_in_odom(t))
    tf.add("base_link", "gamma_camera", 0.0, MOUNT, static=True)
    poses, ok = tf.lookup("map", "gamma_camera", [1.25, 3.0])
    assert ok.all()
    # 1.25 s lies between samples: linear position, slerped yaw = the true motion here
    np.testing.assert_allclose(poses[0], MAP_ODOM @ base_in_odom(1.25) @ MOUNT, atol=1e-9)
    np.testing.assert_allclose(poses[1], MAP_ODOM @ base_in_odom(3.0) @ MOUNT, atol=1e-9)
    # the inverse direction, through the common ancestor
    inv, ok = tf.lookup("gamma_camera", "odom", [3.0])
    np.testing.assert_allclose(inv[0], invert_pose(base_in_odom(3.0) @ MOUNT), atol=1e-9)


def test_lookup_beyond_the_tolerance_or_unconnected_is_not_known():
    tf = TransformBuffer(tolerance_s=0.3)
    tf.add("odom", "base_link", 0.0, base_in_odom(0.0))
    tf.add("odom", "base_link", 5.0, base_in_odom(5.0))
    # a long gap between samples still interpolates (as tf2: lost messages are no outage)
    _, ok = tf.lookup("odom", "base_link", [2.5, 5.2, 5.5, -0.5])
    assert ok.tolist() == [True, True, False, False]
    _, ok = tf.lookup("map", "base_link", [0.5])
    assert not ok[0] and not tf.can_transform("map", "base_link")


def test_a_second_parent_a_cycle_and_bad_samples_are_refused():
    tf = TransformBuffer()
    assert tf.add("odom", "base_link", 0.0, np.eye(4))
    assert not tf.add("map", "base_link", 0.1, np.eye(4))  # base_link has a parent
    assert not tf.add("base_link", "odom", 0.1, np.eye(4))  # would make a cycle
    assert not tf.add("odom", "base_link", 0.0, np.eye(4))  # not newer
    bad = np.eye(4)
    bad[0, 3] = np.nan
    assert not tf.add("odom", "base_link", 1.0, bad)
    assert tf.rejected == 4


def feed(poses: CameraPoses, times, frame="odom", with_tf=True):
    out = []
    for t in times:
        if with_tf:
            poses.add_transform("map", "odom", t, MAP_ODOM)
        poses.add_odometry(frame, "base_link", t, base_in_odom(t))
        out += poses.ready()
    return out


def test_camera_poses_through_tf_use_map_to_odom_and_the_static_mount():
    poses = CameraPoses(mount=np.eye(4))  # the parameter is overridden by TF's mount
    poses.add_transform("base_link", "gamma_camera", 0.0, MOUNT, static=True)
    out = feed(poses, np.arange(0.0, 3.0, 0.05))
    assert len(out) == 60 and poses.counters.source == "tf"
    np.testing.assert_allclose(poses.current_mount, MOUNT, atol=1e-12)  # TF's, not the param
    for t, pose in out:
        np.testing.assert_allclose(pose, MAP_ODOM @ base_in_odom(t) @ MOUNT, atol=1e-9)


def test_camera_poses_wait_for_a_late_map_to_odom_then_drop_what_never_resolves():
    poses = CameraPoses(mount=MOUNT, tolerance_s=0.2, max_wait_s=1.0)
    # odometry in 'odom' and no TF: nothing for max_wait_s (TF may still come; its first
    # messages often arrive after the first /odom), then taken as in map (the old behaviour)
    assert feed(poses, np.arange(0.0, 0.95, 0.1), with_tf=False) == []
    out = feed(poses, np.arange(1.0, 2.0, 0.1), with_tf=False)
    assert len(out) == 20 and poses.counters.source == "odometry"
    np.testing.assert_allclose(out[5][1], base_in_odom(0.5) @ MOUNT, atol=1e-9)
    # once map -> odom arrives it is used; a stamp it cannot cover waits, then is dropped
    poses.add_transform("map", "odom", 2.05, MAP_ODOM)
    out = feed(poses, [2.1, 2.2], with_tf=False)
    assert [t for t, _ in out] == pytest.approx([2.1, 2.2])
    np.testing.assert_allclose(out[0][1], MAP_ODOM @ base_in_odom(2.1) @ MOUNT, atol=1e-9)
    assert feed(poses, [2.6, 3.0, 3.4], with_tf=False) == []  # map -> odom too old: wait
    assert poses.counters.dropped == 0
    assert feed(poses, [3.7], with_tf=False) == []  # 2.6 waited > 1 s: dropped
    assert poses.counters.dropped == 1
    for t in (3.0, 3.4, 3.7):  # map -> odom catches up
        poses.add_transform("map", "odom", t, MAP_ODOM)
    out = poses.ready()
    assert [t for t, _ in out] == pytest.approx([3.0, 3.4, 3.7])


def test_odometry_in_the_map_frame_needs_no_tf():
    poses = CameraPoses(mount=MOUNT)
    out = feed(poses, [0.0, 0.5, 1.0], frame="map", with_tf=False)
    np.testing.assert_allclose(out[2][1], base_in_odom(1.0) @ MOUNT, atol=1e-9)


def test_tf_heard_after_the_first_odometry_is_used_for_it():
    poses = CameraPoses(mount=MOUNT, max_wait_s=1.0)
    assert feed(poses, [0.0, 0.1, 0.2], with_tf=False) == []  # waiting for TF
    out = feed(poses, [0.3, 0.4])  # map -> odom from 0.3 on: held back to 0.0 (tolerance 0.5)
    assert [t for t, _ in out] == pytest.approx([0.0, 0.1, 0.2, 0.3, 0.4])
    assert poses.counters.from_odometry == 0
    np.testing.assert_allclose(out[0][1], MAP_ODOM @ base_in_odom(0.0) @ MOUNT, atol=1e-9)


@pytest.mark.parametrize("frame", ["odom", "odom_unlinked"])
def test_resolve_all_offline_gives_what_ready_gives_sample_by_sample(frame):
    """The offline path (all TF first, one vectorised lookup) against the live one; 'odom' is
    linked to map by a map -> odom that stops at 2.0 s (later stamps: held 0.5 s, then dropped),
    'odom_unlinked' never is (the odometry taken as in map x the mount)."""
    times = np.arange(0.0, 4.0, 0.1)

    def fill(poses: CameraPoses) -> None:
        poses.add_transform("base_link", "gamma_camera", 0.0, MOUNT, static=True)
        for t in times[times <= 2.0]:
            poses.add_transform("map", "odom", t, MAP_ODOM @ make_pose([0.1 * t, 0.0, 0.0]))

    live = CameraPoses(mount=np.eye(4), max_wait_s=0.0, tolerance_s=0.5)
    fill(live)
    one_by_one = []
    for t in times:
        live.add_odometry(frame, "base_link", t, base_in_odom(t))
        one_by_one += live.ready()
    offline = CameraPoses(mount=np.eye(4), max_wait_s=0.0, tolerance_s=0.5, history_s=np.inf)
    fill(offline)
    for t in times:
        offline.add_odometry(frame, "base_link", t, base_in_odom(t))
    at_once = offline.resolve_all()
    assert [t for t, _ in at_once] == [t for t, _ in one_by_one]
    for (_, a), (_, b) in zip(at_once, one_by_one, strict=True):
        np.testing.assert_allclose(a, b, atol=1e-12)
    a, b = offline.counters, live.counters
    assert (a.from_tf, a.from_odometry) == (b.from_tf, b.from_odometry)
    # 2.6 .. 3.9 s lie beyond the hold: dropped (live, the newest still waits for more TF)
    assert a.dropped == (14 if frame == "odom" else 0) == len(times) - len(at_once)
    assert b.dropped == max(0, a.dropped - 1)
    np.testing.assert_allclose(offline.current_mount, live.current_mount, atol=1e-12)
