"""The ground's up from a pair's scene points (gm_odometry.ground_plane): the scene, not the person, fixes the
camera's pitch and roll. Synthetic correspondences with a known camera tilt, and rendered frames through
VisualOdometry."""
import math

import numpy as np
import pytest

from gm_odometry import synthetic as S
from gm_odometry.ground_plane import GroundPlaneParams, ground_plane_from_pair
from gm_odometry.odometry import VisualOdometry, focal_from_vfov

from .odo_helpers import K_mat, project

CAMERA_HEIGHT_M = 1.4
PITCH_DEG, ROLL_DEG = -12.0, 3.0  # looking down, as a handheld camera filming a walker


def _angle_deg(a, b):
    return math.degrees(math.acos(float(np.clip(np.dot(a, b) / np.linalg.norm(a) / np.linalg.norm(b), -1, 1))))


def _tilted_camera():
    """R_wc of camera a (optical frame) in a world with z up: looking along world +y, pitched and rolled."""
    look = np.array([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]])  # optical x right, y down, z forward -> world
    return look @ S.rot("x", PITCH_DEG) @ S.rot("z", ROLL_DEG)


def _scene(rng, n_ground=150, n_wall=0, n_person=40):
    """World points (z up): ground z = 0 ahead of the camera, a wall at y = 9 m, and a person-like blob."""
    g = np.stack([rng.uniform(-3, 3, n_ground), rng.uniform(2.0, 9.0, n_ground), np.zeros(n_ground)], 1)
    w = np.stack([rng.uniform(-4, 4, n_wall), np.full(n_wall, 9.0), rng.uniform(0, 3, n_wall)], 1)
    p = np.stack([rng.normal(0.3, 0.15, n_person), rng.normal(4.0, 0.1, n_person), rng.uniform(0, 1.7, n_person)], 1)
    return np.concatenate([g, w, p])


def _pair(X_world, baseline_m=0.4, noise_px=0.5, seed=0):
    """Pixels in cameras a and b (b moved sideways by baseline_m and turned 1 deg), the relative pose and
    the true up in camera b."""
    rng = np.random.default_rng(seed)
    R_wa = _tilted_camera()
    c_a = np.array([0.0, 0.0, CAMERA_HEIGHT_M])
    R_wb = R_wa @ S.rot("y", 1.0)
    c_b = c_a + R_wa @ np.array([baseline_m, 0.0, 0.0])
    Xa = (X_world - c_a) @ R_wa            # points in camera a
    R_ba = R_wb.T @ R_wa
    t_ba = R_wb.T @ (c_a - c_b)
    K = K_mat()
    pa = project(K, np.eye(3), np.zeros(3), Xa) + rng.normal(0, noise_px, (len(Xa), 2))
    pb = project(K, R_ba, t_ba, Xa) + rng.normal(0, noise_px, (len(Xa), 2))
    up_b = R_wb.T @ np.array([0.0, 0.0, 1.0])
    return pa, pb, K, R_ba, t_ba / np.linalg.norm(t_ba), up_b


def test_ground_up_from_a_moving_pair_matches_the_true_tilt():
    pa, pb, K, R, t, up_b = _pair(_scene(np.random.default_rng(1)))
    g = ground_plane_from_pair(0, 8, pa, pb, K, R, t)
    assert g.valid, g.reason
    assert _angle_deg(g.up, up_b) < 0.5
    assert g.num_inliers >= 100 and g.parallax_deg > 1.0


def test_a_wall_with_more_points_than_the_ground_is_not_taken_for_it():
    """The cone around the camera's own up leaves out walls, whose normals are near the horizontal."""
    pa, pb, K, R, t, up_b = _pair(_scene(np.random.default_rng(2), n_ground=80, n_wall=200, n_person=20))
    g = ground_plane_from_pair(0, 8, pa, pb, K, R, t, GroundPlaneParams(min_inlier_fraction=0.2))
    assert g.valid, g.reason
    assert _angle_deg(g.up, up_b) < 1.0


def test_a_scene_without_a_level_plane_gives_no_ground():
    pa, pb, K, R, t, _ = _pair(_scene(np.random.default_rng(3), n_ground=0, n_wall=200, n_person=40))
    g = ground_plane_from_pair(0, 8, pa, pb, K, R, t)
    assert not g.valid and ("no plane within" in g.reason or "plane holds" in g.reason), g.reason


def test_a_pair_without_translation_gives_no_ground():
    pa, pb, K, R, _, _ = _pair(_scene(np.random.default_rng(4)))
    g = ground_plane_from_pair(0, 8, pa, pb, K, R, np.zeros(3))
    assert not g.valid and "no translation" in g.reason


def test_too_little_parallax_is_refused_with_its_value():
    """A camera that hardly moves against the scene's depth (radial or tripod shots) triangulates noise."""
    pa, pb, K, R, t, _ = _pair(_scene(np.random.default_rng(5)), baseline_m=0.01)
    g = ground_plane_from_pair(0, 8, pa, pb, K, R, t)
    assert not g.valid and g.reason.startswith("parallax") and g.parallax_deg < 0.75


def test_parameters_out_of_range_are_refused():
    with pytest.raises(ValueError, match="max_tilt_deg"):
        GroundPlaneParams(max_tilt_deg=95.0)
    with pytest.raises(ValueError, match="min_inlier_fraction"):
        GroundPlaneParams(min_inlier_fraction=1.5)


def _floor_walk(n, f):
    """Rendered frames of a camera pitched down 12 deg and rolled 2 deg, moving sideways over a textured floor
    1.6 m below it towards a back wall (synthetic.render_planes; world = the unrotated camera's optical
    frame, y down), and the true floor up in each camera."""
    K = S.K_from(f)
    planes = [S.Plane(np.array([-8.0, 1.6, 1.0]), np.array([16.0, 0, 0]), np.array([0, 0, 14.0]),
                      S.make_texture((1400, 1600), 2)),
              S.Plane(np.array([-10.0, -8.0, 15.0]), np.array([20.0, 0, 0]), np.array([0, 9.6, 0]),
                      S.make_texture((900, 1200), 3))]
    R0 = S.rot("x", -12.0) @ S.rot("z", 2.0)
    rng = np.random.default_rng(5)
    imgs, ups = [], []
    for k in range(n):
        T = S.pose(R0 @ S.rot("y", 0.3 * k), np.array([0.08 * k, 0.0, 0.03 * k]))
        im = S.render_planes(planes, K, T).astype(np.float32) + rng.normal(0, 2.0, (S.IMAGE_SIZE[1], S.IMAGE_SIZE[0]))
        imgs.append(np.clip(im, 0, 255).astype(np.uint8))
        ups.append(T[:3, :3].T @ np.array([0.0, -1.0, 0.0]))
    return imgs, ups


def test_visual_odometry_gives_each_delta_the_ground_of_its_wide_pair():
    f = focal_from_vfov(70.0, 960)
    imgs, ups = _floor_walk(12, f)
    vo = VisualOdometry()
    vo.set_focal(f)
    deltas = [vo.process(k, k / 30.0, im) for k, im in enumerate(imgs)][1:]
    assert all(d.ground is not None and d.ground.frame_index_b == d.frame_index_b for d in deltas)
    valid = [d for d in deltas if d.ground.valid]
    assert len(valid) >= len(deltas) // 2, [d.ground.reason for d in deltas]
    errors = [_angle_deg(d.ground.up, ups[d.frame_index_b]) for d in valid]
    assert max(errors) < 1.5, errors
    assert all(d.ground.frame_index_b - d.ground.frame_index_a <= vo.params.rotation_span for d in valid)
    # the first pairs, a few cm apart, are refused for their parallax rather than guessed
    assert deltas[0].ground.reason.startswith("parallax")
