"""The planner's messages: the goal (``/goal_pose``) and the mission state (``/mission/state``).

- Goal: ``geometry_msgs/PoseStamped`` of the *base_link* pose that brings the camera to the
  planned camera position (the planner plans camera positions; the robot carries the camera at
  its mount), yawed along the move.
- State: a ``diagnostic_msgs/DiagnosticArray`` with one status named :data:`STATE_STATUS_NAME`
  whose key/values are the mission's state (phase, waypoint count, stop reason, ...); level OK,
  WARN when stopped other than ``converged``, ERROR with the error text.
"""

from __future__ import annotations

import math

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped
from std_msgs.msg import Header

from gamma_loc.geometry import make_pose, rpy_to_matrix
from msg_adapters.transforms import matrix_to_pose, pose_to_matrix

STATE_STATUS_NAME = "gamma_loc/mission"
CONVERGED = "converged"


def goal_message(
    camera_goal, camera_position, base_pose, mount: np.ndarray, frame: str, stamp=None
) -> PoseStamped:
    """PoseStamped of the base_link goal that puts the camera at ``camera_goal``."""
    rot = np.eye(3) if base_pose is None else np.asarray(base_pose)[:3, :3]
    goal = np.asarray(camera_goal, dtype=float)
    base_goal = goal - rot @ np.asarray(mount)[:3, 3]
    d = goal - np.asarray(camera_position, dtype=float)
    yaw = math.atan2(d[1], d[0]) if math.hypot(d[0], d[1]) > 1e-9 else 0.0
    header = Header(frame_id=frame, stamp=stamp) if stamp is not None else Header(frame_id=frame)
    msg = PoseStamped(header=header)
    msg.pose = matrix_to_pose(make_pose(base_goal, rpy_to_matrix(0.0, 0.0, yaw)))
    return msg


def goal_from_message(msg: PoseStamped) -> np.ndarray:
    """The 4x4 base_link goal pose of a ``/goal_pose`` message."""
    return pose_to_matrix(msg.pose)


def state_message(
    values: dict[str, str], frame: str, stamp=None, error: str = "", hardware_id: str = ""
) -> DiagnosticArray:
    """The ``/mission/state`` message of the mission's state values."""
    reason = values.get("stop_reason", "")
    if error:
        level, text = DiagnosticStatus.ERROR, error
    elif reason:
        level = DiagnosticStatus.OK if reason == CONVERGED else DiagnosticStatus.WARN
        text = f"stopped: {reason}"
    else:
        level, text = DiagnosticStatus.OK, values.get("phase", "")
    header = Header(frame_id=frame, stamp=stamp) if stamp is not None else Header(frame_id=frame)
    msg = DiagnosticArray(header=header)
    msg.status.append(
        DiagnosticStatus(
            level=level,
            name=STATE_STATUS_NAME,
            message=text,
            hardware_id=hardware_id,
            values=[KeyValue(key=str(k), value=str(v)) for k, v in values.items()],
        )
    )
    return msg


def state_from_message(msg: DiagnosticArray) -> dict[str, str]:
    """The mission's state values ({} when the message carries no mission status)."""
    for s in msg.status:
        if s.name == STATE_STATUS_NAME:
            return {kv.key: kv.value for kv in s.values}
    return {}
