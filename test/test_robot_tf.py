"""sim_robot publishes map -> odom -> base_link like a real stack; msg_adapters.tf turns /odom in
``odom`` + /tf + the mount on /tf_static into map-frame camera poses (real processes, DDS)."""

from __future__ import annotations

import numpy as np
import pytest
from nav_msgs.msg import Odometry
from ros_harness import ConsoleProcess, spin_until

from gamma_loc.geometry import invert_pose, pose_from_xyz_rpy
from msg_adapters.tf import HAVE_TF, CameraPoseInput, publish_mount

pytestmark = pytest.mark.ros

MAP_TO_ODOM = [2.0, -1.0, 0.0, 0.0, 0.0, 0.7]
MOUNT = pose_from_xyz_rpy([0.1, 0.0, 0.4, 0.0, 0.3, 0.0])
START = np.array([1.0, 2.0, 0.5])


def test_tf_from_sim_robot_places_the_camera_in_map(ros_node):
    assert HAVE_TF, "tf2_msgs was not built by the set-up (make setup)"
    got: list[tuple[float, np.ndarray]] = []
    odom_poses: list = []
    core_mount = pose_from_xyz_rpy([0.0, 0.0, 1.0])  # what the core composes with
    pose_input = CameraPoseInput(
        ros_node, "/odom", lambda t, p: got.append((t, p)), core_mount, "map", "gamma_camera"
    )
    ros_node.create_subscription(Odometry, "/odom", odom_poses.append, 10)
    keep = publish_mount(ros_node, MOUNT, "base_link", "gamma_camera")
    args = ["--ros-args", "-p", f"start:={START.tolist()}", "-p", "start_yaw:=0.4"]
    args += ["-p", f"map_to_odom:={MAP_TO_ODOM}"]
    with ConsoleProcess("sim_robot", args) as robot:
        assert spin_until(ros_node, lambda: len(got) >= 10 and odom_poses, 60.0), (
            robot.output(),
            pose_input.status(),
        )
    assert keep is not None
    status = pose_input.status()
    assert status["pose_source"] == "tf", status
    assert {"map", "odom", "base_link", "gamma_camera"} <= set(status["tf_frames"].split(","))
    # /odom is in odom: it is not the map pose ...
    odom = odom_poses[-1]
    assert odom.header.frame_id == "odom"
    p = odom.pose.pose.position
    in_odom = invert_pose(pose_from_xyz_rpy(MAP_TO_ODOM)) @ pose_from_xyz_rpy([*START, 0, 0, 0.4])
    np.testing.assert_allclose([p.x, p.y, p.z], in_odom[:3, 3], atol=1e-6)
    assert np.linalg.norm(in_odom[:3, 3] - START) > 0.5
    # ... but the camera pose the core gets is map -> base_link (the start) x the TF mount
    expected = pose_from_xyz_rpy([*START, 0.0, 0.0, 0.4]) @ MOUNT @ invert_pose(core_mount)
    np.testing.assert_allclose(got[-1][1], expected, atol=1e-6)


TF_NODES = ("mlem_imager", "radiation_mapper", "fim_planner")


def test_tf_times_are_read_only_parameters_with_ranges_in_every_tf_node_and_shipped_file():
    import yaml

    from gamma_loc.errors import InputError
    from gamma_loc.tooling.node_graph import default_params_file
    from gamma_loc.tooling.params_check import check_node_values, declared

    specs = declared(TF_NODES)
    for node in TF_NODES:
        shipped = yaml.safe_load(default_params_file(node).read_text())[node]["ros__parameters"]
        for name in ("tf_hold_s", "tf_wait_s"):
            spec = specs[node][name]
            assert spec.read_only and spec.range is not None, (node, spec)
            assert shipped[name] == spec.default, (node, name)  # the file says what runs
        with pytest.raises(InputError, match=rf"{node}\.tf_hold_s: 0.0 is outside"):
            check_node_values("p.yaml", node, {"tf_hold_s": 0.0}, specs)
        with pytest.raises(InputError, match=rf"{node}\.tf_wait_s: -1.0 is outside"):
            check_node_values("p.yaml", node, {"tf_wait_s": -1.0}, specs)


def test_tf_wait_parameter_reaches_the_pose_input(ros_node):
    """tf_wait_s 0: /odom in a frame TF never links to map is taken as in map at once (with
    the default 20 s of stamp time it would wait; the stamps here span under 6 s)."""
    from builtin_interfaces.msg import Time

    from gamma_loc.geometry import make_pose
    from msg_adapters.qos import sensor_qos
    from msg_adapters.transforms import matrix_to_odometry

    got: list = []
    params = {"tf_hold_s": 0.5, "tf_wait_s": 0.0}
    pose_input = CameraPoseInput(
        ros_node, "/odom_tf_wait", lambda t, p: got.append((t, p)), np.eye(4), params=params
    )
    pub = ros_node.create_publisher(Odometry, "/odom_tf_wait", sensor_qos(50))
    k = 0

    def publish_and_check() -> bool:
        nonlocal k
        if k < 500:
            t = 100.0 + 0.01 * k
            stamp = Time(sec=int(t), nanosec=int(round((t % 1) * 1e9)))
            pub.publish(matrix_to_odometry(make_pose([1.0, 2.0, 0.5]), "odom_x", stamp=stamp))
            k += 1
        return len(got) >= 3

    assert spin_until(ros_node, publish_and_check, 60.0), pose_input.status()
    assert pose_input.status()["pose_source"] == "odometry"
    np.testing.assert_allclose(got[-1][1][:3, 3], [1.0, 2.0, 0.5], atol=1e-9)
