"""Fixtures for the odometry tests (helpers live in odo_helpers.py: unique module name across test folders)."""
import numpy as np
import pytest

from .odo_helpers import K_mat, project, scene_points
from gm_odometry.synthetic import rot


@pytest.fixture
def motion():
    R = rot("y", 2.0) @ rot("x", -1.0) @ rot("z", 0.5)
    t = np.array([0.5, -0.1, 0.3])
    return R, t / np.linalg.norm(t)


@pytest.fixture
def correspondences(motion):
    """Noise-free pixels (N, 2) in a and b for a general motion over a 3D point cloud."""
    R, t = motion
    rng = np.random.default_rng(1)
    X = scene_points(200, rng)
    K = K_mat()
    # the real translation magnitude (metres) does not matter for F; use 0.3 m
    pa = project(K, np.eye(3), np.zeros(3), X)
    pb = project(K, R, 0.3 * t, X)
    return pa, pb
