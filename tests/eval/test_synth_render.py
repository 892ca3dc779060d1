"""Renderer and degradations of gm_eval.synth."""

import numpy as np
import pytest

from gm_eval.synth import terrain as tr
from gm_eval.synth.camera_paths import camera_path, look_at
from gm_eval.synth.degrade import DegradeConfig, Degrader, blur_vector_px
from gm_eval.synth.render import (LABEL_BODY, LABEL_BOX, LABEL_GROUND, SHIRT_RGB, SHOES_RGB, SKIN_RGB,
                                  TROUSERS_RGB, Renderer, build_textures, intrinsics_from_vfov)
from .synth_fixtures import walking_body

W, H = 540, 960


def _pose(c, target):
    T = np.eye(4)
    T[:3, :3] = look_at(np.asarray(c, float)[None], np.asarray(target, float)[None])[0]
    T[:3, 3] = c
    return T


def _project(T_wc, K, pts):
    pc = (np.atleast_2d(pts) - T_wc[:3, 3]) @ T_wc[:3, :3]
    return pc[:, :2] / pc[:, 2:3] @ K[:2, :2].T + K[:2, 2]


def _body_coloured(rgb):
    """A Lambert-shaded body albedo: rgb = k * albedo for one of the body colours."""
    rgb = rgb.astype(float)
    for alb in (SHIRT_RGB, TROUSERS_RGB, SKIN_RGB, SHOES_RGB):
        a = np.asarray(alb, float)
        k = rgb @ a / (a @ a)
        if np.abs(rgb - k * a).max() <= 2.0 and 0.3 < k <= 1.01:
            return True
    return False


@pytest.fixture(scope="module")
def walk_scene():
    J = walking_body(T=90)
    terrain = tr.obstacle_layout("single-step", (0.5, 0.6), 0.0, n_obstacles=1, first_distance=1.5)
    P = camera_path("lateral90", J[:, 0], seed=2)
    scene = build_textures(terrain, np.vstack([J[:, 0, :2], P[:, :2, 3]]), seed=5, margin=8.0)
    return J, P, scene, Renderer(scene, W, H)


@pytest.mark.parametrize("vfov", [115.0, 71.0])
def test_projected_joints_land_on_the_body(walk_scene, vfov):
    J, P, scene, r = walk_scene
    K = intrinsics_from_vfov(vfov, W, H)
    for i in (0, 45, 89):
        res = r.render(P[i], K, J[i])
        empty = r.render(P[i], K, None)
        for j in (0, 15, 3, 9):  # pelvis, head, spine joints: inside the body's volume
            u, v = _project(P[i], K, J[i, j])[0]
            px = (int(v), int(u))
            assert res.labels[px] == LABEL_BODY, (i, j)
            assert _body_coloured(res.image[px]), (i, j, res.image[px])
            assert (res.image[px] != empty.image[px]).any()
        assert res.image.shape == (H, W, 3) and res.image.dtype == np.uint8
        # A person-sized blob: a few thousand pixels, not the whole frame.
        n_body = int((res.labels == LABEL_BODY).sum())
        assert 500 < n_body < 0.3 * W * H


def test_ground_marker_reprojects_to_its_world_point():
    terrain = tr.TerrainScene("flat")
    markers = [(0.9, 0.0, 0.05, (255, 0, 0)), (0.2, 1.0, 0.05, (0, 255, 0))]
    pts = np.array([[-3.0, -3.0], [3.0, 3.0]])
    with_m = build_textures(terrain, pts, seed=9, margin=6.0, markers=markers)
    without = build_textures(terrain, pts, seed=9, margin=6.0)
    T = _pose([0.3, -2.6, 1.55], [0.6, 0.2, 0.0])
    T[:3, :3] = T[:3, :3] @ np.array([[np.cos(0.05), -np.sin(0.05), 0], [np.sin(0.05), np.cos(0.05), 0], [0, 0, 1]])
    for vfov in (103.0, 71.0):
        K = intrinsics_from_vfov(vfov, W, H)
        a = Renderer(with_m, W, H).render(T, K).image.astype(int)
        b = Renderer(without, W, H).render(T, K).image.astype(int)
        diff = np.abs(a - b).sum(axis=2) > 60
        for mx, my, _, col in markers:
            uv = _project(T, K, [mx, my, 0.0])[0]
            assert 40 < uv[0] < W - 40 and 40 < uv[1] < H - 40
            near = np.zeros_like(diff)
            ui, vi = int(uv[0]), int(uv[1])
            near[max(0, vi - 40):vi + 40, max(0, ui - 40):ui + 40] = True
            ys, xs = np.nonzero(diff & near)
            assert len(xs) > 20
            centroid = np.array([xs.mean() + 0.5, ys.mean() + 0.5])  # pixel centres, corner origin
            assert np.linalg.norm(centroid - uv) < 1.0, (vfov, centroid, uv)
            ch = int(np.argmax(col))
            assert a[vi, ui, ch] > 150 and a[vi, ui].sum() - a[vi, ui, ch] < 120


def test_box_occludes_what_is_behind_it():
    box = tr.Box(np.array([1.5, 0.0, 0.7]), np.array([0.4, 1.0, 1.4]), 0.0)
    terrain = tr.TerrainScene("single-step", 0.0, (box,))
    J = walking_body(T=1)[0] + np.array([3.0, 0.0, 0.0])
    scene = build_textures(terrain, np.array([[0.0, 0.0], [3.0, 0.0]]), seed=1, margin=6.0)
    T = _pose([0.0, 0.0, 1.5], [3.0, 0.0, 0.9])
    K = intrinsics_from_vfov(90.0, W, H)
    res = Renderer(scene, W, H).render(T, K, J)
    u, v = _project(T, K, J[0])[0]  # the ray to the pelvis passes x = 1.3 at 1.26 m: into the box
    assert res.labels[int(v), int(u)] == LABEL_BOX
    u, v = _project(T, K, J[15])[0]  # head above the box
    assert res.labels[int(v), int(u)] == LABEL_BODY
    # Depth of the box face (x = 1.3) along the optical axis, at the pelvis pixel.
    u, v = _project(T, K, J[0])[0]
    ray = np.linalg.inv(K) @ np.array([int(u) + 0.5, int(v) + 0.5, 1.0])
    d = T[:3, :3] @ ray
    assert res.depth[int(v), int(u)] == pytest.approx((1.3 - 0.0) / d[0], rel=1e-3)
    # Ground in front of the box.
    u, v = _project(T, K, [1.2, 0.0, 0.0])[0]
    assert res.labels[int(v), int(u)] == LABEL_GROUND


def test_render_is_deterministic(walk_scene):
    J, P, scene, r = walk_scene
    K = intrinsics_from_vfov(90.0, W, H)
    again = build_textures(scene.terrain, np.vstack([J[:, 0, :2], P[:, :2, 3]]), seed=5, margin=8.0)
    a = r.render(P[10], K, J[10]).image
    b = Renderer(again, W, H).render(P[10], K, J[10]).image
    np.testing.assert_array_equal(a, b)


def test_degradations(walk_scene):
    J, P, scene, r = walk_scene
    K = intrinsics_from_vfov(90.0, W, H)
    res = r.render(P[20], K, J[20])
    blur = blur_vector_px(P[19], P[20], K, float(res.depth[H // 2, W // 2]))
    assert np.all(np.isfinite(blur))
    d1 = Degrader(60, seed=3)
    d2 = Degrader(60, seed=3)
    out1 = d1.apply(20, res.image, blur)
    np.testing.assert_array_equal(out1, d2.apply(20, res.image, blur))
    assert out1.shape == res.image.shape and out1.dtype == np.uint8
    assert not np.array_equal(out1, res.image)
    assert abs(out1.astype(float).mean() - res.image.astype(float).mean()) < 40

    # Pure yaw by a known angle: the centre moves by f * tan(angle) horizontally.
    T0 = np.eye(4)
    ang = np.radians(1.0)
    T1 = T0.copy()
    T1[:3, :3] = np.array([[np.cos(ang), 0, np.sin(ang)], [0, 1, 0], [-np.sin(ang), 0, np.cos(ang)]])
    bv = blur_vector_px(T0, T1, K, 5.0)
    assert bv[0] == pytest.approx(-K[0, 0] * np.tan(ang), rel=1e-6) and abs(bv[1]) < 1e-6
    sharp = Degrader(10, seed=0, config=DegradeConfig(noise=False, jpeg=False, exposure=False, low_texture=False))
    blurred = sharp.apply(0, res.image, np.array([30.0, 0.0]))
    gx = lambda im: np.abs(np.diff(im.astype(float), axis=1)).mean()
    assert gx(blurred) < 0.7 * gx(res.image)

    # Low-texture stretches drop contrast; with them forced on every frame.
    low = Degrader(10, seed=0, config=DegradeConfig(low_texture_rate_hz=1e6, noise=False, jpeg=False,
                                                    exposure=False))
    assert low.low_texture.all()
    assert low.apply(0, res.image).std() < 0.5 * res.image.std()
    # Exposure schedule: drifts, bounded.
    ex = Degrader(900, seed=1).exposure_stops
    assert 0.01 < ex.std() < 0.6
    with pytest.raises(ValueError):
        d1.apply(60, res.image)
