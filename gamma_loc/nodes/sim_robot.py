"""``sim_robot``: a simulated robot that drives straight to each goal and publishes odometry.

Subscribes ``/goal_pose`` (geometry_msgs/PoseStamped in ``map``; a new goal replaces the current
one) and publishes, at ``rate`` Hz of the node's clock (so with ``use_sim_time`` it follows
``/clock``), what a real stack publishes: ``/odom`` (nav_msgs/Odometry in ``frame_id``, child
``base_link``) and, on ``/tf``, ``map -> frame_id`` (the localisation's correction,
``map_to_odom``) and ``frame_id -> base_link`` (the odometry). The default ``map_to_odom`` is the
identity, so ``/odom`` read as if in ``map`` is still right; with another one only TF readers
are. With ``frame_id: map`` it publishes ``/odom`` in ``map`` and ``map -> base_link``.
Kinematics: ``gamma_loc.sim.robot.StraightLineRobot`` (3D, or planar at the start height).
"""

from __future__ import annotations

import math

import numpy as np
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry
from rclpy.node import Node

from gamma_loc.geometry import invert_pose, pose_from_xyz_rpy
from gamma_loc.nodes.common import ParamSpec, TopicSpec, declare_parameters, latched_qos, run_node
from gamma_loc.sim.robot import StraightLineRobot
from msg_adapters.tf import HAVE_TF, TFMessage, matrix_to_transform_stamped, tf_message
from msg_adapters.transforms import matrix_to_odometry

NODE_NAME = "sim_robot"

PARAMETERS = [
    ParamSpec(
        "start", [1.0, 1.0, 1.0], "start position in map [x, y, z], m", (-1e4, 1e4), length=3
    ),
    ParamSpec("start_yaw", 0.0, "start heading, rad", range=(-math.pi, math.pi)),
    ParamSpec("speed", 0.5, "driving speed, m/s", range=(0.001, 100.0)),
    ParamSpec("planar", False, "ground robot: never changes height"),
    ParamSpec("rate", 20.0, "odometry rate, Hz (node clock)", range=(0.1, 1000.0)),
    ParamSpec("frame_id", "odom", "odometry frame", read_only=True),
    ParamSpec("map_frame", "map", "frame of the goals and of TF's root", read_only=True),
    ParamSpec(
        "map_to_odom",
        [0.0] * 6,
        "map -> frame_id on /tf [x, y, z (m), roll, pitch, yaw (rad)]",
        (-1e4, 1e4),
        length=6,
        read_only=True,
    ),
    ParamSpec("publish_tf", True, "publish map -> frame_id -> base_link on /tf", read_only=True),
    ParamSpec("child_frame_id", "base_link", "robot frame", read_only=True),
    ParamSpec("goal_topic", "/goal_pose", "goals to drive to", read_only=True),
    ParamSpec("odom_topic", "/odom", "odometry output", read_only=True),
]

TOPICS = [
    TopicSpec(
        "/goal_pose",
        "geometry_msgs/msg/PoseStamped",
        "sub",
        "goal in map (orientation ignored: the robot faces its direction of travel)",
        "reliable, transient local, depth 1",
    ),
    TopicSpec("/odom", "nav_msgs/msg/Odometry", "pub", "pose in frame_id, twist in base_link"),
    TopicSpec("/tf", "tf2_msgs/msg/TFMessage", "pub", "map -> odom -> base_link"),
]


class SimRobot(Node):
    """Steps :class:`StraightLineRobot` on the node clock and publishes its odometry."""

    def __init__(self) -> None:
        super().__init__(NODE_NAME)
        self.p = declare_parameters(self, PARAMETERS)
        self.robot = StraightLineRobot(
            np.asarray(self.p["start"], dtype=float),
            speed=float(self.p["speed"]),
            planar=bool(self.p["planar"]),
            yaw=float(self.p["start_yaw"]),
        )
        self.pub = self.create_publisher(Odometry, self.p["odom_topic"], 50)
        self.map_odom = pose_from_xyz_rpy(list(self.p["map_to_odom"]))
        if self.p["frame_id"] == self.p["map_frame"]:
            self.map_odom = np.eye(4)
        self.odom_map = invert_pose(self.map_odom)
        self.pub_tf = None
        if self.p["publish_tf"] and HAVE_TF:
            self.pub_tf = self.create_publisher(TFMessage, "/tf", 100)
        self.create_subscription(PoseStamped, self.p["goal_topic"], self._on_goal, latched_qos(1))
        self.last_t: float | None = None
        self.goals = 0
        self.create_timer(1.0 / float(self.p["rate"]), self._step)
        self.get_logger().info(
            f"ready at {np.round(self.robot.position, 3).tolist()}, "
            f"{self.robot.speed} m/s, {'planar' if self.robot.planar else '3D'}"
        )

    def _on_goal(self, msg: PoseStamped) -> None:
        frame = msg.header.frame_id
        p = msg.pose.position
        goal = np.array([p.x, p.y, p.z], dtype=float)
        if frame not in ("", self.p["map_frame"]):
            self.get_logger().warning(
                f"goal in frame {frame!r} ignored (need {self.p['map_frame']})"
            )
            return
        if not np.isfinite(goal).all():
            self.get_logger().warning("goal with non-finite coordinates ignored")
            return
        self.robot.set_goal(goal)
        self.goals += 1
        left = self.robot.remaining_m()
        self.get_logger().info(
            f"goal {self.goals}: {np.round(goal, 3).tolist()} "
            f"({left:.2f} m, {left / self.robot.speed:.1f} s)"
        )

    def _step(self) -> None:
        now = self.get_clock().now()
        t = now.nanoseconds * 1e-9
        if self.last_t is not None and t > self.last_t:
            # Clamp: a paused or restarted clock must not teleport the robot.
            arrived = self.robot.advance(min(t - self.last_t, 5.0))
            if arrived:
                self.get_logger().info(
                    f"arrived at {np.round(self.robot.position, 3).tolist()} "
                    f"(odometer {self.robot.odometer_m:.2f} m)"
                )
        self.last_t = t if self.last_t is None else max(self.last_t, t)
        pose = self.robot.pose()  # in map
        v_base = pose[:3, :3].T @ self.robot.velocity
        odom_pose = self.odom_map @ pose
        stamp = now.to_msg()
        msg = matrix_to_odometry(
            odom_pose,
            frame_id=self.p["frame_id"],
            child_frame_id=self.p["child_frame_id"],
            stamp=stamp,
            linear_velocity=v_base,
        )
        self.pub.publish(msg)
        if self.pub_tf is not None:
            odom, base = self.p["frame_id"], self.p["child_frame_id"]
            chain = [matrix_to_transform_stamped(odom_pose, odom, base, stamp)]
            if odom != self.p["map_frame"]:
                chain.insert(
                    0, matrix_to_transform_stamped(self.map_odom, self.p["map_frame"], odom, stamp)
                )
            self.pub_tf.publish(tf_message(chain))


def main(args: list[str] | None = None) -> int:
    return run_node(SimRobot, args)


if __name__ == "__main__":
    raise SystemExit(main())
