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
