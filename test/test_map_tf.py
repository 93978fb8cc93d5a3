"""``gamma-loc map`` poses the camera from the bag's TF, as the nodes do live: a bag whose /odom is
in ``odom``, with ``map -> odom`` (not the identity) on /tf and the mount only on /tf_static, maps
its dwells and sources in ``map`` (before, the odometry was taken to be in ``map``: every dwell
2.5 m off and turned 0.6 rad)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from ros_harness import run_cli
from test_mapper_cli import MOUNT_Z, T0, TRUTH, _pose_at, _timeline

from gamma_loc.geometry import invert_pose, make_pose, pose_from_xyz_rpy
from gamma_loc.physics.isotopes import UCI_TO_BQ
from gamma_loc.sim.camera import CameraSimulator
from gamma_loc.sim.world import PointSource, World
from msg_adapters.bag import BagWriter
from msg_adapters.events import hits_to_pointcloud2
from msg_adapters.stamps import from_sec
from msg_adapters.tf import HAVE_TF, bag_camera_poses, matrix_to_transform_stamped, tf_message
from msg_adapters.transforms import matrix_to_odometry

MAP_ODOM = pose_from_xyz_rpy([1.5, -2.0, 0.0, 0.0, 0.0, 0.6])
MOUNT = make_pose([0.0, 0.0, MOUNT_Z])
STOPS = [(x, 0.8, 0.2) for x in (1.0, 2.0, 3.0, 4.0)]


def write_tf_bag(path, seed: int = 21, chunk: float = 0.5) -> None:
    """The stop-and-go drive of test_mapper_cli, recorded as a real stack would: /odom in odom at
    10 Hz, map -> odom on /tf at 2 Hz (a localiser), base_link -> gamma_camera on /tf_static."""
    world = World(
        sources=[PointSource(iso, 100.0 * UCI_TO_BQ, pos) for iso, pos in TRUTH.items()],
        background_cps=5.0,
    )
    sim = CameraSimulator(world, seed)
    segs = _timeline(STOPS)
    odom_map = invert_pose(MAP_ODOM)
    with BagWriter(path) as bag:
        mount = matrix_to_transform_stamped(MOUNT, "base_link", "gamma_camera", from_sec(0.0))
        bag.write("/tf_static", tf_message([mount]), int(T0 * 1e9))
        for t in np.arange(T0, segs[-1][1], 0.1):
            stamp, t_ns = from_sec(t), int(round(t * 1e9))
            odom = matrix_to_odometry(odom_map @ _pose_at(segs, t), "odom", stamp=stamp)
            bag.write("/odom", odom, t_ns)
            if round((t - T0) * 10) % 5 == 0:
                tr = matrix_to_transform_stamped(MAP_ODOM, "map", "odom", stamp)
                bag.write("/tf", tf_message([tr]), t_ns)
        for t in np.arange(T0, segs[-1][1], chunk):
            moving = any(a <= t < b and not np.array_equal(p0, p1) for a, b, p0, p1 in segs)
            pose = (lambda s: _pose_at(segs, s) @ MOUNT) if moving else _pose_at(segs, t) @ MOUNT
            hits, _ = sim.simulate(pose, chunk, t)
            if hits.size:
                cloud = hits_to_pointcloud2(hits, stamp_sec=t)
                bag.write("/gamma_camera/events", cloud, int(round((t + chunk) * 1e9)))


@pytest.fixture(scope="module")
def tf_bag(tmp_path_factory):
    assert HAVE_TF, "tf2_msgs was not built by the set-up (make setup)"
    path = tmp_path_factory.mktemp("bag") / "tf.mcap"
    write_tf_bag(path)
    return path


def test_bag_camera_poses_follow_tf_into_map(tf_bag):
    found = bag_camera_poses(tf_bag, "/odom", np.eye(4))
    resolved, poses = found.poses, found.made_by
    assert found.bad_messages == 0 and poses.counters.dropped == 0
    assert poses.counters.from_odometry == 0 and len(found.odometry) == len(resolved)
    segs = _timeline(STOPS)
    times = np.array(sorted(resolved))
    assert times.size == poses.counters.from_tf > 1000
    for t in times[:: max(1, times.size // 50)]:  # the true T_map_camera, not odom's
        np.testing.assert_allclose(resolved[t], _pose_at(segs, t) @ MOUNT, atol=1e-6)
    np.testing.assert_allclose(poses.current_mount, MOUNT, atol=1e-12)  # TF's, not the eye given


def test_map_places_the_dwells_and_sources_in_map_from_tf(tf_bag, tmp_path):
    res = run_cli(["map", tf_bag, "--json", "--out", tmp_path / "out"], timeout=300)
    assert res.returncode == 0, res.stderr
    assert "through TF, 0 from /odom alone, 0 dropped" in res.stderr, res.stderr
    summary = json.loads(res.stdout)
    assert summary["poses_from_tf"] == summary["odom_messages"] and summary["poses_dropped"] == 0
    dwells = np.array([[d[k] for k in "xyz"] for d in summary["dwell_list"]])
    expected = np.array(STOPS) + np.array([0.0, 0.0, MOUNT_Z])  # where the camera stood, in map
    assert dwells.shape == expected.shape, summary["dwell_list"]
    np.testing.assert_allclose(dwells, expected, atol=1e-6)
    for iso, pos in TRUTH.items():
        mine = [s for s in summary["sources"] if s["isotope"] == iso]
        assert mine, summary["sources"]
        err = float(np.linalg.norm([mine[0][k] for k in "xyz"] - pos))
        print(f"{iso}: error {err:.3f} m")
        assert err < 0.3, mine[0]


def test_without_the_camera_frame_the_given_mount_beats_tf_static(tf_bag):
    """What ``map --camera-mount`` does: map -> base_link still from TF, the mount it was given."""
    mount = make_pose([0.0, 0.0, 0.5])
    found = bag_camera_poses(tf_bag, "/odom", mount, camera_frame="")
    resolved, poses = found.poses, found.made_by
    segs = _timeline(STOPS)
    t = sorted(resolved)[len(resolved) // 2]
    np.testing.assert_allclose(resolved[t], _pose_at(segs, t) @ mount, atol=1e-6)
    np.testing.assert_allclose(poses.current_mount, mount, atol=1e-12)
