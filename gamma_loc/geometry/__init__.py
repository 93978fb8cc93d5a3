"""Foundation geometry shared by every stage: rigid transforms (4x4 poses, quaternions, RPY),
time-stamped pose buffers with per-event interpolation, and camera trajectories.

Pure numpy (no ROS). :mod:`transforms` is re-exported here because nearly every module needs it.
"""

from gamma_loc.geometry.transforms import (
    interpolate_pose,
    invert_pose,
    make_pose,
    matrix_to_quaternion,
    matrix_to_rpy,
    pose_from_xyz_rpy,
    quaternion_to_matrix,
    rpy_to_matrix,
    slerp,
    transform_points,
)

__all__ = [
    "interpolate_pose",
    "invert_pose",
    "make_pose",
    "matrix_to_quaternion",
    "matrix_to_rpy",
    "pose_from_xyz_rpy",
    "quaternion_to_matrix",
    "rpy_to_matrix",
    "slerp",
    "transform_points",
]
