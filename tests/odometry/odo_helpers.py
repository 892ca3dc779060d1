"""Helpers for the odometry tests (world = camera a optical frame)."""
import numpy as np

from gm_odometry.synthetic import rot

F_PX = 685.0
SIZE = (540, 960)


def K_mat(f=F_PX, size=SIZE):
    w, h = size
    return np.array([[f, 0, (w - 1) / 2.0], [0, f, (h - 1) / 2.0], [0, 0, 1.0]])


def project(K, R, t, X):
    """Pixels of world points X (N, 3) in camera b with p_b = R X + t."""
    p = X @ R.T + t
    x = p @ K.T
    return x[:, :2] / x[:, 2:3]


def scene_points(n, rng, depth=(3.0, 12.0)):
    z = rng.uniform(*depth, n)
    x = rng.uniform(-0.35, 0.35, n) * z
    y = rng.uniform(-0.6, 0.6, n) * z
    return np.stack([x, y, z], 1)


