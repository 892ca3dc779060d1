"""A homography is a rotation only for a camera that does not translate. A floor seen by a camera that walks
beside the subject also gives one homography, R + t n^T / d; reading it as a rotation folds the translation into
the rotation (the roll and pitch drift of the mocap bag mo1). planar_rotation_from_homography decomposes it."""
import numpy as np
import pytest

from gm_odometry.biased_ransac import MODEL_H, RansacParams, run_ransac
from gm_odometry.homography import homography_dlt, planar_rotation_from_homography, rotation_from_homography

C = np.array([[500.0, 0.0, 270.0], [0.0, 500.0, 480.0], [0.0, 0.0, 1.0]])


def _rot(axis, deg):
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    t = np.radians(deg)
    return np.eye(3) + np.sin(t) * K + (1 - np.cos(t)) * K @ K


def _pair(points_a, R_ba, t_ba, noise_px=0.0, seed=0):
    """Pixels of 3D points (N, 3) in camera a, and in camera b with x_b = R_ba x_a + t_ba."""
    rng = np.random.default_rng(seed)
    pb = points_a @ R_ba.T + t_ba

    def px(p):
        u = p @ C.T
        return u[:, :2] / u[:, 2:3] + rng.normal(0.0, noise_px, (len(p), 2))

    return px(points_a), px(pb)


def _floor(n=200, seed=1, height=1.5):
    """Points of the floor 1.5 m below camera a (camera y is down), 2-9 m ahead, pitched 12 deg down."""
    rng = np.random.default_rng(seed)
    level = np.stack([rng.uniform(-3, 3, n), np.full(n, height), rng.uniform(2, 9, n)], 1)
    return level @ _rot([1, 0, 0], -12.0).T


def _angle_deg(R1, R2):
    return np.degrees(np.arccos(np.clip((np.trace(R1 @ R2.T) - 1) / 2, -1, 1)))


def test_a_floor_seen_by_a_translating_camera_gives_the_planes_rotation():
    R_true = _rot([0.2, 1.0, 0.1], 0.6)
    pa, pb = _pair(_floor(), R_true, np.array([0.05, -0.005, 0.01]))
    H = homography_dlt(pa, pb)
    R, planar = planar_rotation_from_homography(H, C, pa, pb)
    assert planar
    assert _angle_deg(R, R_true) < 0.01
    assert _angle_deg(rotation_from_homography(H, C), R_true) > 0.2  # the rotation reading is biased


def test_a_rotating_camera_keeps_the_rotation_reading():
    R_true = _rot([0.3, 1.0, -0.2], 1.5)
    rng = np.random.default_rng(3)
    scene = np.stack([rng.uniform(-4, 4, 150), rng.uniform(-2, 2, 150), rng.uniform(3, 20, 150)], 1)
    pa, pb = _pair(scene, R_true, np.zeros(3))
    H = homography_dlt(pa, pb)
    R, planar = planar_rotation_from_homography(H, C, pa, pb)
    assert not planar
    np.testing.assert_allclose(R, rotation_from_homography(H, C))
    assert _angle_deg(R, R_true) < 0.01


def test_a_wall_is_not_taken_for_the_floor():
    """A plane facing the camera (normal along the view) is outside the floor's cone: the rotation reading."""
    rng = np.random.default_rng(4)
    wall = np.stack([rng.uniform(-3, 3, 200), rng.uniform(-2, 2, 200), np.full(200, 6.0)], 1)
    pa, pb = _pair(wall, _rot([0, 1, 0], 0.5), np.array([0.05, 0.0, 0.0]))
    H = homography_dlt(pa, pb)
    R, planar = planar_rotation_from_homography(H, C, pa, pb)
    assert not planar
    np.testing.assert_allclose(R, rotation_from_homography(H, C))


@pytest.mark.parametrize("planar", [False, True])
def test_ransac_reads_the_floor_homography_by_its_option(planar):
    R_true = _rot([0.1, 1.0, 0.0], 0.4)
    pa, pb = _pair(_floor(300, seed=5), R_true, np.array([0.04, 0.0, 0.0]), noise_px=0.3, seed=6)
    res = run_ransac(MODEL_H, pa, pb, C, RansacParams(planar_homography=planar), seed=0)
    err = _angle_deg(res.R, R_true)
    assert (err < 0.05) if planar else (err > 0.15)


def test_gm_estimate_passes_the_option_to_its_odometry():
    """gm-estimate --odometry-set planar_homography=false reaches the odometry's RANSAC parameters."""
    from gm_eval.offline import _odometry_params
    from gm_odometry.odometry import OdometryParams

    kw = _odometry_params(["planar_homography=false", "rotation_span=4"])
    params = OdometryParams(**kw)
    assert not params.ransac.planar_homography and params.rotation_span == 4
    assert OdometryParams().ransac.planar_homography  # on by default
