"""Synthetic but real rendered images for tests and benchmarks (no downloads).

Procedural textures (multi-scale noise + drawn shapes) are mapped onto planes with cv2.warpPerspective, so
frames have true parallax (planes at several depths) or exact pure rotation (infinite homography K R K^-1).
World frame here = camera 0 optical frame (x right, y down, z forward); poses are T_world_camera (4, 4).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import List, Tuple

import cv2
import numpy as np

from .wide_rotation import rotation_angle_deg  # noqa: F401 (re-exported for the tests)

#: Default portrait image size (width, height), as the project's videos.
IMAGE_SIZE = (540, 960)


def make_texture(size: Tuple[int, int], seed: int) -> np.ndarray:
    """(h, w) uint8 texture: multi-scale blurred noise plus random circles, rectangles, lines and text."""
    h, w = size
    rng = np.random.default_rng(seed)
    img = np.zeros((h, w), np.float32)
    for sigma, amp in ((1.0, 0.25), (3.0, 0.5), (8.0, 0.8), (24.0, 1.0)):
        n = cv2.GaussianBlur(rng.standard_normal((h, w)).astype(np.float32), (0, 0), sigma)
        img += amp * n / (n.std() + 1e-6)
    img = cv2.normalize(img, None, 40, 215, cv2.NORM_MINMAX)
    img = img.astype(np.uint8)
    area = h * w
    for _ in range(int(area / 2500)):
        kind = rng.integers(4)
        c = int(rng.integers(0, 256))
        x, y = int(rng.integers(0, w)), int(rng.integers(0, h))
        s = int(rng.integers(4, max(6, min(h, w) // 12)))
        if kind == 0:
            cv2.circle(img, (x, y), s, c, -1 if rng.random() < 0.6 else 2)
        elif kind == 1:
            cv2.rectangle(img, (x, y), (x + s, y + int(s * rng.uniform(0.5, 2))), c, -1 if rng.random() < 0.6 else 2)
        elif kind == 2:
            cv2.line(img, (x, y), (x + int(rng.integers(-3 * s, 3 * s)), y + int(rng.integers(-3 * s, 3 * s))), c, 2)
        else:
            cv2.putText(img, str(int(rng.integers(0, 1000))), (x, y), cv2.FONT_HERSHEY_SIMPLEX,
                        s / 30.0, c, max(1, s // 15))
    return cv2.GaussianBlur(img, (0, 0), 0.7)


def K_from(f_px: float, size=IMAGE_SIZE) -> np.ndarray:
    w, h = size
    return np.array([[f_px, 0, (w - 1) / 2.0], [0, f_px, (h - 1) / 2.0], [0, 0, 1.0]])


def rot(axis: str, deg: float) -> np.ndarray:
    a = math.radians(deg)
    c, s = math.cos(a), math.sin(a)
    if axis == "x":
        return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    if axis == "y":
        return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def pose(R_wc: np.ndarray, c: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R_wc, c
    return T


@dataclass
class Plane:
    """A textured rectangle: corner origin O (3,), edge vectors U, V (3,) in metres, texture (h, w) uint8."""

    O: np.ndarray
    U: np.ndarray
    V: np.ndarray
    texture: np.ndarray


def default_scene(seed: int = 0) -> List[Plane]:
    """Back wall at 12 m, ground 1.6 m below the camera, and boxes' faces at 3-7 m (real parallax)."""
    rng = np.random.default_rng(seed)
    planes = [Plane(np.array([-12.0, -16.0, 12.0]), np.array([24.0, 0, 0]), np.array([0, 18.0, 0]),
                    make_texture((900, 1200), seed + 1)),
              Plane(np.array([-4.0, 1.6, 2.5]), np.array([8.0, 0, 0]), np.array([0, 0, 9.5]),
                    make_texture((900, 1200), seed + 2))]
    for i, z in enumerate((7.0, 5.5, 4.0, 3.0)):
        x = rng.uniform(-2.0, 1.0)
        y = rng.uniform(-2.5, 0.0)
        s = rng.uniform(0.9, 1.6)
        planes.append(Plane(np.array([x, y, z]), np.array([s, 0, 0.0]), np.array([0, 1.5 * s, 0.0]),
                            make_texture((360, 240), seed + 10 + i)))
    return planes


def render_planes(planes: List[Plane], K: np.ndarray, T_wc: np.ndarray, size=IMAGE_SIZE,
                  background: int = 90) -> np.ndarray:
    """Render planes (painter's order, far first) for camera T_world_camera. Returns (h, w) uint8."""
    w, h = size
    R_cw = T_wc[:3, :3].T
    c = T_wc[:3, 3]
    img = np.full((h, w), background, np.uint8)
    def depth(p):
        return float((R_cw @ (p.O + 0.5 * p.U + 0.5 * p.V - c))[2])
    for p in sorted(planes, key=depth, reverse=True):
        th, tw = p.texture.shape
        corners = [p.O, p.O + p.U, p.O + p.V, p.O + p.U + p.V]
        if min(float((R_cw @ (q - c))[2]) for q in corners) <= 0.05:
            raise ValueError("plane crosses the camera plane; move the camera or the plane")
        M = np.column_stack([p.U / tw, p.V / th, p.O - c])
        H = K @ R_cw @ M
        warped = cv2.warpPerspective(p.texture, H, (w, h), flags=cv2.INTER_LINEAR)
        mask = cv2.warpPerspective(np.full((th, tw), 255, np.uint8), H, (w, h), flags=cv2.INTER_NEAREST)
        img[mask > 0] = warped[mask > 0]
    return img


def rotation_sequence(n: int, f_px: float, step_deg=(0.8, 0.5, 0.3), size=IMAGE_SIZE, seed: int = 0,
                      noise: float = 2.0):
    """Pure-rotation frames: a wide texture at infinity warped by K R_k K_base^-1.

    Returns (images list of (h, w) uint8, poses (n, 4, 4) T_world_camera with centres at 0)."""
    w, h = size
    bw, bh = w + 1000, h + 1000
    base = make_texture((bh, bw), seed)
    Kb = np.array([[f_px, 0, (bw - 1) / 2.0], [0, f_px, (bh - 1) / 2.0], [0, 0, 1.0]])
    K = K_from(f_px, size)
    rng = np.random.default_rng(seed + 99)
    imgs, poses = [], []
    for k in range(n):
        R_wc = rot("y", step_deg[0] * k) @ rot("x", step_deg[1] * k) @ rot("z", step_deg[2] * k)
        H = K @ R_wc.T @ np.linalg.inv(Kb)      # base (world-aligned) rays -> camera k pixels
        im = cv2.warpPerspective(base, H, (w, h), flags=cv2.INTER_LINEAR).astype(np.float32)
        im += rng.normal(0, noise, im.shape)
        imgs.append(np.clip(im, 0, 255).astype(np.uint8))
        poses.append(pose(R_wc, np.zeros(3)))
    return imgs, np.array(poses)


def translation_sequence(n: int, f_px: float, step=(0.06, -0.01, 0.04), yaw_deg: float = 0.3, size=IMAGE_SIZE,
                         seed: int = 0, noise: float = 2.0):
    """Camera translating (metres per frame, camera-0 axes) with a slow yaw through default_scene().

    Returns (images, poses (n, 4, 4) T_world_camera)."""
    planes = default_scene(seed)
    K = K_from(f_px, size)
    rng = np.random.default_rng(seed + 77)
    imgs, poses = [], []
    for k in range(n):
        T = pose(rot("y", yaw_deg * k) @ rot("x", 0.1 * k), np.asarray(step, float) * k)
        im = render_planes(planes, K, T, size).astype(np.float32)
        im += rng.normal(0, noise, im.shape)
        imgs.append(np.clip(im, 0, 255).astype(np.uint8))
        poses.append(T)
    return imgs, np.array(poses)


def angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    """Angle between two vectors in degrees."""
    c = float(np.dot(a, b) / (np.linalg.norm(a) * np.linalg.norm(b) + 1e-300))
    return math.degrees(math.acos(max(-1.0, min(1.0, c))))
