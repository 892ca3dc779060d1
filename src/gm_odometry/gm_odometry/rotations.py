"""Rotation matrix <-> quaternion (x, y, z, w) (ROS order) and geometry_msgs/Pose-like -> (4, 4). No ROS import."""
from __future__ import annotations

import numpy as np


def quat_from_matrix(R: np.ndarray) -> np.ndarray:
    """(3, 3) rotation -> unit quaternion (x, y, z, w) with w >= 0 (Shepperd's method)."""
    m = np.asarray(R, float)
    tr = np.trace(m)
    if tr > 0:
        s = 2.0 * np.sqrt(tr + 1.0)
        q = np.array([(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, 0.25 * s])
    else:
        i = int(np.argmax(np.diag(m)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(max(1e-300, 1.0 + m[i, i] - m[j, j] - m[k, k]))
        q = np.zeros(4)
        q[i] = 0.25 * s
        q[j] = (m[j, i] + m[i, j]) / s
        q[k] = (m[k, i] + m[i, k]) / s
        q[3] = (m[k, j] - m[j, k]) / s
    q /= np.linalg.norm(q)
    return -q if q[3] < 0 else q


def matrix_from_quat(q) -> np.ndarray:
    """Quaternion (x, y, z, w) (any norm > 0) -> (3, 3) rotation."""
    x, y, z, w = np.asarray(q, float) / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def matrix_from_pose(p) -> np.ndarray:
    """Object with .position.{x,y,z} and .orientation.{x,y,z,w} (geometry_msgs/Pose) -> (4, 4) T."""
    T = np.eye(4)
    o = p.orientation
    T[:3, :3] = matrix_from_quat([o.x, o.y, o.z, o.w])
    T[:3, 3] = [p.position.x, p.position.y, p.position.z]
    return T
