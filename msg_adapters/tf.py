"""``/tf``, ``/tf_static`` (tf2_msgs/TFMessage) and ``/odom`` -> camera poses for the cores.

The buffer and the pose logic are in :mod:`gamma_loc.geometry.tf_buffer`; this module converts
messages and wires subscriptions. ``tf2_msgs`` is built by the set-up (``interfaces/tf2_msgs``);
where it is missing, :data:`HAVE_TF` is False and the nodes read ``/odom`` + ``camera_mount`` only.

Nodes use :class:`CameraPoseInput`: it hands ``on_pose(t, T_map_base)`` samples to a core that
composes them with its own ``camera_mount`` (the cores' contract), so that the camera pose the
core ends up with is TF's ``map_frame -> ... -> camera_frame`` whenever TF connects it.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from geometry_msgs.msg import Quaternion, Transform, TransformStamped, Vector3
from nav_msgs.msg import Odometry

from gamma_loc.geometry import invert_pose, make_pose, matrix_to_quaternion, quaternion_to_matrix
from gamma_loc.geometry.tf_buffer import CameraPoses
from msg_adapters.qos import latched_qos, sensor_qos
from msg_adapters.stamps import to_sec
from msg_adapters.transforms import odometry_to_matrix

try:
    from tf2_msgs.msg import TFMessage

    HAVE_TF = True
except ImportError:  # a venv set up without the interface build
    TFMessage = None
    HAVE_TF = False

TF_STATIC_DEPTH = 100  # tf2's static broadcaster: reliable, transient local
# Defaults of how far past its newest sample an edge is held, and how long an odometry stamp
# waits for TF (both in the stamps' time). /tf and /odom are separate subscriptions: a node that
# is busy, or runs on 10x simulated time, handles one behind the other. With 0.5 s / 1 s a TF demo
# at 10x on a loaded machine dropped 4018 of 4901 poses (its mission failed), with 5 s / 3 s 1311
# of 2028; a pose that comes late is better than none, and map -> odom moves slowly.
HOLD_S = 5.0
WAIT_S = 20.0
# (name, default, description, range) of the node parameters that set them: every node that
# reads TF declares these (read-only) and hands its values to CameraPoseInput(params=...)
TF_PARAMETERS = [
    ("tf_hold_s", HOLD_S, "TF: a moving edge (a slow map -> odom) is held this long past its "
     "newest sample, s", (0.01, 3600.0)),
    ("tf_wait_s", WAIT_S, "TF: an odometry stamp waits this long for the transforms it needs, "
     "then its pose is dropped (poses_dropped), s", (0.0, 3600.0)),
]  # fmt: skip


def transform_to_matrix(tr: Transform) -> np.ndarray:
    q = np.array([tr.rotation.x, tr.rotation.y, tr.rotation.z, tr.rotation.w])
    if not np.isfinite(q).all() or np.linalg.norm(q) < 1e-9:
        raise ValueError("transform rotation is not a valid quaternion")
    t = tr.translation
    return make_pose([t.x, t.y, t.z], quaternion_to_matrix(q))


def matrix_to_transform_stamped(t: np.ndarray, parent: str, child: str, stamp) -> TransformStamped:
    q = matrix_to_quaternion(t[:3, :3])
    x, y, z = (float(v) for v in t[:3, 3])
    msg = TransformStamped(child_frame_id=child)
    msg.header.frame_id, msg.header.stamp = parent, stamp
    msg.transform = Transform(
        translation=Vector3(x=x, y=y, z=z),
        rotation=Quaternion(x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3])),
    )
    return msg


def tf_message(transforms: list[TransformStamped]):
    return TFMessage(transforms=transforms)


def publish_static(node, transforms: list[TransformStamped]):
    """Latch ``transforms`` on ``/tf_static`` (keep the returned publisher alive); None without
    tf2_msgs."""
    if not HAVE_TF:
        return None
    pub = node.create_publisher(TFMessage, "/tf_static", latched_qos(TF_STATIC_DEPTH))
    pub.publish(tf_message(transforms))
    return pub


def publish_mount(node, mount: np.ndarray, base_frame: str, camera_frame: str):
    """Latch ``base_frame -> camera_frame`` = ``mount`` on ``/tf_static`` (stamp 0, as URDF's
    robot_state_publisher does); keep the returned publisher alive."""
    from builtin_interfaces.msg import Time

    msg = matrix_to_transform_stamped(mount, base_frame, camera_frame, Time())
    return publish_static(node, [msg])


def tf_times(params: Mapping[str, Any]) -> tuple[float, float]:
    """(hold, wait) seconds from a node's parameters (:data:`TF_PARAMETERS`), else the defaults."""
    return float(params.get("tf_hold_s", HOLD_S)), float(params.get("tf_wait_s", WAIT_S))


class CameraPoseInput:
    """Subscribes odometry, ``/tf`` and ``/tf_static`` on ``node``; calls ``on_pose(t, T)`` with
    ``T = T_map_camera @ inv(mount)`` in time order (``mount``: the core's camera mount).

    ``true_base``: hand ``T_map_base`` instead, with the mount TF has (``current_mount``; the
    ``mount`` parameter where TF has none), for a node that turns camera goals into base goals.
    ``params``: the node's parameters; ``tf_hold_s`` / ``tf_wait_s`` set the TF times.
    """

    def __init__(
        self,
        node,
        odom_topic: str,
        on_pose: Callable[[float, np.ndarray], None],
        mount: np.ndarray,
        map_frame: str = "map",
        camera_frame: str = "gamma_camera",
        true_base: bool = False,
        params: Mapping[str, Any] | None = None,
    ) -> None:
        self.node, self.on_pose, self.true_base = node, on_pose, true_base
        self.mount = np.asarray(mount, dtype=np.float64)
        self.unmount = invert_pose(self.mount)
        hold, wait = tf_times(params or {})
        self.poses = CameraPoses(map_frame, camera_frame, self.mount, hold, wait)
        self.bad_messages = 0
        self._notes_logged = 0
        node.create_subscription(Odometry, odom_topic, self._on_odom, sensor_qos(50))
        if HAVE_TF:
            node.create_subscription(TFMessage, "/tf", self._on_tf, 100)
            node.create_subscription(
                TFMessage, "/tf_static", self._on_tf_static, latched_qos(TF_STATIC_DEPTH)
            )
        else:
            node.get_logger().warning("tf2_msgs not installed: TF not read, /odom is in map")

    def _now(self) -> float:
        return self.node.get_clock().now().nanoseconds * 1e-9

    def _on_odom(self, msg: Odometry) -> None:
        try:
            pose = odometry_to_matrix(msg)
        except ValueError:
            self.bad_messages += 1
            return
        t = to_sec(msg.header.stamp)
        t = t if t > 0 else self._now()
        self.poses.add_odometry(msg.header.frame_id, msg.child_frame_id, t, pose)
        self._flush()

    def _add(self, msg, static: bool) -> None:
        for tr in msg.transforms:
            try:
                pose = transform_to_matrix(tr.transform)
            except ValueError:
                self.bad_messages += 1
                continue
            t = to_sec(tr.header.stamp)
            self.poses.add_transform(tr.header.frame_id, tr.child_frame_id, t, pose, static)
        self._flush()

    def _on_tf(self, msg) -> None:
        self._add(msg, static=False)

    def _on_tf_static(self, msg) -> None:
        self._add(msg, static=True)

    def _flush(self) -> None:
        for t, camera in self.poses.ready():
            unmount = invert_pose(self.current_mount) if self.true_base else self.unmount
            self.on_pose(t, camera @ unmount)
        notes = self.poses.counters.notes
        for line in notes[self._notes_logged :]:
            self.node.get_logger().info(line)
        self._notes_logged = len(notes)

    @property
    def current_mount(self) -> np.ndarray:
        """T_base_camera of the last pose: from TF where it has one, else the parameter."""
        return self.poses.current_mount

    def status(self) -> dict[str, str]:
        c = self.poses.counters
        return {
            "pose_source": c.source,
            "poses_from_tf": str(c.from_tf),
            "poses_from_odometry": str(c.from_odometry),
            "poses_dropped": str(c.dropped),
            "bad_pose_messages": str(self.bad_messages),
            "tf_frames": ",".join(sorted(self.poses.tf.frames)),
        }


@dataclass
class BagPoses:
    """The camera poses of a bag (:func:`bag_camera_poses`)."""

    poses: dict[float, np.ndarray]  # odometry time -> T_map_camera (unresolved ones left out)
    odometry: list[tuple[int, float]]  # (log time ns, odometry time) of each message, in order
    made_by: CameraPoses  # counters, notes, current_mount
    bad_messages: int  # odometry and transforms that could not be read
    tf_topics: list[str]  # the bag's TF topics that were read ([]: none, /odom alone)


def bag_camera_poses(
    path,
    odom_topic: str,
    mount: np.ndarray,
    map_frame: str = "map",
    camera_frame: str = "gamma_camera",
    hold_s: float = HOLD_S,
) -> BagPoses:
    """``T_map_camera`` at every odometry stamp of a bag, as the nodes make it live.

    Offline, every ``/tf`` and ``/tf_static`` message of the bag is read first, then the
    odometry, so nothing waits and no TF is missed for arriving late; where TF does not connect
    the odometry to ``map_frame`` the odometry is taken as in ``map_frame`` and composed with
    ``mount``. ``camera_frame`` '': ignore a mount TF has (a mount given on the command line)."""
    from msg_adapters.bag import bag_topics, read_messages

    have = {t.name: t.type_name for t in bag_topics(path)}
    poses = CameraPoses(map_frame, camera_frame, mount, hold_s, max_wait_s=0.0, history_s=np.inf)
    tf_topics = [t for t in ("/tf", "/tf_static") if have.get(t) == "tf2_msgs/msg/TFMessage"]
    if tf_topics and not HAVE_TF:
        poses.counters.notes.append("tf2_msgs not installed: the bag's TF is not read")
    bad, log = 0, []
    tf_topics = tf_topics if HAVE_TF else []
    tf_messages = read_messages(path, tf_topics) if tf_topics else []
    for topic, msg, _ in tf_messages:
        for tr in msg.transforms:
            try:
                pose = transform_to_matrix(tr.transform)
            except ValueError:
                bad += 1
                continue
            t, static = to_sec(tr.header.stamp), topic == "/tf_static"
            poses.add_transform(tr.header.frame_id, tr.child_frame_id, t, pose, static)
    for _, msg, t_ns in read_messages(path, [odom_topic]):
        try:
            pose = odometry_to_matrix(msg)
        except ValueError:
            bad += 1
            continue
        t = to_sec(msg.header.stamp) or t_ns * 1e-9  # stamp 0: the time it was logged
        log.append((t_ns, t))
        poses.add_odometry(msg.header.frame_id, msg.child_frame_id, t, pose)
    return BagPoses(dict(poses.resolve_all()), log, poses, bad, tf_topics)
