"""Small numpy geometry: quaternions, poses, intrinsics, and the box obstacles of a scene.

Quaternions are (x, y, z, w), as in ROS messages. Rotation matrices are (..., 3, 3).
Intrinsics follow docs/CONVENTIONS.md: square pixels, principal point at the image centre,
unit focal length f_unit = f_px / image height.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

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


@dataclass(frozen=True)
class Box:
    """A box obstacle standing on the ground (terrain of procedural motion and PFST-style scenes).

    centre: (3,) metres, world. size: (3,) full extents along the box's own x, y, z axes, metres.
    yaw: rotation about world z, radians (box x axis = (cos yaw, sin yaw, 0)).
    """

    centre: np.ndarray
    size: np.ndarray
    yaw: float

    @property
    def top(self) -> float:
        """Height of the top face, metres."""
        return float(self.centre[2] + 0.5 * self.size[2])

    def contains_xy(self, xy, margin: float = 0.0) -> np.ndarray:
        """(..., 2+) world points -> (...) bool: inside the footprint (closed) grown by `margin` m."""
        d = np.asarray(xy, dtype=float)[..., :2] - self.centre[:2]
        c, s = np.cos(self.yaw), np.sin(self.yaw)
        along = d[..., 0] * c + d[..., 1] * s
        across = -d[..., 0] * s + d[..., 1] * c
        tol = margin + 1e-9
        return (np.abs(along) <= 0.5 * self.size[0] + tol) & (np.abs(across) <= 0.5 * self.size[1] + tol)

    def corners(self) -> np.ndarray:
        """(8, 3) world corners: the 4 bottom corners then the 4 top ones, counter-clockwise from above."""
        hx, hy = 0.5 * self.size[0], 0.5 * self.size[1]
        local = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])
        c, s = np.cos(self.yaw), np.sin(self.yaw)
        xy = local @ np.array([[c, s], [-s, c]]) + self.centre[:2]
        z0 = self.centre[2] - 0.5 * self.size[2]
        z1 = self.centre[2] + 0.5 * self.size[2]
        return np.concatenate([np.c_[xy, np.full(4, z0)], np.c_[xy, np.full(4, z1)]])

    def quaternion_xyzw(self) -> np.ndarray:
        """(4,) orientation as a ROS quaternion (x, y, z, w): yaw about z."""
        return np.array([0.0, 0.0, np.sin(0.5 * self.yaw), np.cos(0.5 * self.yaw)])
