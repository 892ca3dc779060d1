"""Small numpy geometry used at message boundaries: quaternions, poses, intrinsics.

Quaternions are (x, y, z, w), as in ROS messages. Rotation matrices are (..., 3, 3).
Intrinsics follow docs/CONVENTIONS.md: square pixels, principal point at the image centre,
unit focal length f_unit = f_px / image height.
"""
from __future__ import annotations

import math

import numpy as np


def quat_to_matrix(q) -> np.ndarray:
    """(..., 4) quaternion (x, y, z, w) -> (..., 3, 3) rotation matrix (normalises q)."""
    q = np.asarray(q, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    x, y, z, w = np.moveaxis(q, -1, 0)
    return np.stack([
        1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),
        2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
        2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y),
    ], axis=-1).reshape(q.shape[:-1] + (3, 3))


def matrix_to_quat(R) -> np.ndarray:
    """(..., 3, 3) rotation matrix -> (..., 4) quaternion (x, y, z, w) with w >= 0."""
    R = np.asarray(R, dtype=np.float64)
    flat = R.reshape(-1, 3, 3)
    out = np.empty((flat.shape[0], 4))
    for i, m in enumerate(flat):
        tr = m[0, 0] + m[1, 1] + m[2, 2]
        if tr > 0:
            s = math.sqrt(tr + 1.0) * 2
            out[i] = [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, 0.25 * s]
        elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
            s = math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2]) * 2
            out[i] = [0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s]
        elif m[1, 1] > m[2, 2]:
            s = math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2]) * 2
            out[i] = [(m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s]
        else:
            s = math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1]) * 2
            out[i] = [(m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s, (m[1, 0] - m[0, 1]) / s]
    out /= np.linalg.norm(out, axis=-1, keepdims=True)
    out[out[:, 3] < 0] *= -1
    return out.reshape(R.shape[:-2] + (4,))


def make_pose(R, t) -> np.ndarray:
    """(3, 3) rotation and (3,) translation -> (4, 4) homogeneous transform."""
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    return T


def pose_to_matrix(pose) -> np.ndarray:
    """geometry_msgs/Pose (anything with .position.{x,y,z} and .orientation.{x,y,z,w}: rclpy or
    rosbags) -> (4, 4) homogeneous transform."""
    o, p = pose.orientation, pose.position
    return make_pose(quat_to_matrix([o.x, o.y, o.z, o.w]), [p.x, p.y, p.z])


def focal_from_vfov(vfov_deg: float, height_px: int) -> float:
    """Focal length in pixels of a camera with vertical field of view `vfov_deg`."""
    return 0.5 * height_px / math.tan(math.radians(vfov_deg) / 2)


def vfov_from_focal(focal_px: float, height_px: int) -> float:
    """Vertical field of view in degrees from the focal length in pixels."""
    return math.degrees(2 * math.atan(0.5 * height_px / focal_px))


def intrinsics(focal_px: float, width: int, height: int) -> np.ndarray:
    """(3, 3) K with square pixels and the principal point at the image centre."""
    return np.array([[focal_px, 0, width / 2], [0, focal_px, height / 2], [0, 0, 1.0]])
