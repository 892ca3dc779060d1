"""Building gm_msgs/Keypoints2D and gm_msgs/LocalPose3D (rclpy) from numpy, and reading them back.

Shared by the real and the simulated detector so both fill the contract identically:
``person_detected=False`` -> empty ``names``/``u``/``v``/``confidence``/``xyz``.
"""
from __future__ import annotations

import array

import numpy as np

from gm_estimator.body.topology import BLAZEPOSE_NAMES

__all__ = ["f32_array", "make_keypoints2d", "make_local_pose3d", "keypoints2d_to_numpy",
           "local_pose3d_to_numpy", "SIMULATED_PREFIX"]

SIMULATED_PREFIX = "SIMULATED:"
"""``detector`` field prefix of every simulated detection (gm_msgs/Keypoints2D)."""


def f32_array(x) -> array.array:
    """numpy-like -> ``array.array('f')``, the fast path for rclpy float32[] fields."""
    out = array.array("f")
    out.frombytes(np.ascontiguousarray(x, dtype=np.float32).reshape(-1).tobytes())
    return out


def make_keypoints2d(header, frame_index: int, detector: str, person_detected: bool,
                     image_size: tuple[int, int], uv=None, confidence=None,
                     names=BLAZEPOSE_NAMES):
    """gm_msgs/Keypoints2D. uv: (N, 2) pixels; confidence: (N,) in [0, 1];
    image_size: (width, height) pixels. Arrays are ignored when ``person_detected`` is False."""
    from gm_msgs.msg import Keypoints2D

    m = Keypoints2D()
    m.header = header
    m.frame_index = int(frame_index)
    m.detector = detector
    m.person_detected = bool(person_detected)
    m.image_width, m.image_height = int(image_size[0]), int(image_size[1])
    if person_detected:
        uv = np.asarray(uv, dtype=np.float32).reshape(-1, 2)
        m.names = list(names)
        m.u = f32_array(uv[:, 0])
        m.v = f32_array(uv[:, 1])
        m.confidence = f32_array(confidence)
    return m


def make_local_pose3d(header, frame_index: int, detector: str, person_detected: bool,
                      xyz=None, confidence=None, names=BLAZEPOSE_NAMES):
    """gm_msgs/LocalPose3D. xyz: (N, 3) metres, mid-hip origin, camera optical axes."""
    from gm_msgs.msg import LocalPose3D

    m = LocalPose3D()
    m.header = header
    m.frame_index = int(frame_index)
    m.detector = detector
    m.person_detected = bool(person_detected)
    if person_detected:
        m.names = list(names)
        m.xyz = f32_array(xyz)
        m.confidence = f32_array(confidence)
    return m


def keypoints2d_to_numpy(msg) -> tuple[np.ndarray, np.ndarray]:
    """Keypoints2D -> (uv (N, 2) float32 px, confidence (N,) float32); N = 0 if no person."""
    uv = np.stack([np.asarray(msg.u, np.float32), np.asarray(msg.v, np.float32)], axis=-1)
    return uv.reshape(-1, 2), np.asarray(msg.confidence, np.float32)


def local_pose3d_to_numpy(msg) -> tuple[np.ndarray, np.ndarray]:
    """LocalPose3D -> (xyz (N, 3) float32 m, confidence (N,) float32)."""
    return np.asarray(msg.xyz, np.float32).reshape(-1, 3), np.asarray(msg.confidence, np.float32)
