"""Camera view {pitch, roll, height, FoV} of a static camera and its pose in the ground-camera frame.

Ground-camera frame ``G`` (the world frame of everything in :mod:`gm_estimator.static_camera`):
right-handed, metres, **z up**, the ground plane is z = 0; the camera centre is at
(0, 0, height) and the camera's optical axis, projected onto the ground, points along **+y**
(the camera's yaw is arbitrary and not inferable from 2D motion, so it fixes the world yaw;
thesis 4.3.2). x is then the camera's right.

Camera: the OpenCV optical frame (x right, y down, z forward), pose ``T_world_camera``
(docs/CONVENTIONS.md): ``p_world = R_wc @ p_cam + c``. With pitch p and roll r:

    R_wc = R_LEVEL @ Rx(-p) @ Rz(r)

``R_LEVEL`` is the level camera looking along +y (x_cam = +x, y_cam = -z, z_cam = +y);
**pitch > 0 looks down**; roll turns the camera about its optical axis (r > 0: the camera's x axis tips
down towards -z, so a level world line appears rising to the right in the image).
Angles in degrees in the public functions. Heights are at the 1.72 m body scale (thesis 4.3.1).
"""
from __future__ import annotations

import math

import numpy as np

R_LEVEL = np.array([[1.0, 0.0, 0.0],
                    [0.0, 0.0, 1.0],
                    [0.0, -1.0, 0.0]])
"""R_wc of a level camera (pitch = roll = 0) looking along +y: columns are the camera's x, y, z axes in G."""


def _rx(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _rz(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rotation_from_view(pitch_deg: float, roll_deg: float) -> np.ndarray:
    """(3, 3) R_wc (camera-to-G rotation) of a camera with the given pitch and roll [deg]."""
    return R_LEVEL @ _rx(-math.radians(pitch_deg)) @ _rz(math.radians(roll_deg))


def view_from_rotation(R_wc: np.ndarray) -> tuple[float, float]:
    """Inverse of :func:`rotation_from_view` for any R_wc (its yaw is ignored): (pitch, roll) [deg]."""
    R = np.asarray(R_wc, dtype=np.float64)
    z_c, x_c = R[:, 2], R[:, 0]
    pitch = math.asin(float(np.clip(-z_c[2], -1.0, 1.0)))
    roll = math.asin(float(np.clip(-x_c[2] / max(math.cos(pitch), 1e-12), -1.0, 1.0)))
    return math.degrees(pitch), math.degrees(roll)


def camera_pose(pitch_deg: float, roll_deg: float, height_m: float) -> np.ndarray:
    """(4, 4) T_world_camera in G: camera at (0, 0, height_m), rotation :func:`rotation_from_view`."""
    T = np.eye(4)
    T[:3, :3] = rotation_from_view(pitch_deg, roll_deg)
    T[2, 3] = height_m
    return T


def focal_px_from_fov(fov_deg: float, size_px: float) -> float:
    """Focal length [px] giving the FoV ``fov_deg`` across ``size_px`` pixels (square pixels)."""
    return 0.5 * size_px / math.tan(math.radians(fov_deg) / 2.0)


def fov_from_focal_px(focal_px: float, size_px: float) -> float:
    """FoV [deg] across ``size_px`` pixels of a camera with focal length ``focal_px``."""
    return math.degrees(2.0 * math.atan(0.5 * size_px / focal_px))


__all__ = ["R_LEVEL", "rotation_from_view", "view_from_rotation", "camera_pose", "focal_px_from_fov",
           "fov_from_focal_px"]
