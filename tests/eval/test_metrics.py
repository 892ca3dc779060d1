"""Tests of the thesis 5.6.1 metrics (gm_eval.metrics)."""

import numpy as np
import pytest

from gm_eval import metrics


def _rz(theta):
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def _rx(theta):
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _walk(T=90, seed=0):
    """A wavy root trajectory with height changes (steps), metres."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 3, T)
    return np.stack([1.3 * t, 0.4 * np.sin(2 * t), 0.9 + 0.2 * (t > 1.5) + 0.01 * rng.standard_normal(T)], 1)


def test_limited_procrustes_undoes_yaw_scale_offset_exactly():
    gt = _walk()
    est = (0.7 * gt @ _rz(0.9).T) + np.array([3.0, -2.0, 0.5])
    r = metrics.subject_position_error(est, gt)
    assert r.error_mm < 1e-6
    assert r.scale == pytest.approx(1 / 0.7)
    np.testing.assert_allclose(r.aligned, gt, atol=1e-9)


def test_limited_procrustes_keeps_pitch_error():
    gt = _walk()
    est = (gt - gt.mean(0)) @ _rx(np.radians(10)).T + gt.mean(0)
    r = metrics.subject_position_error(est, gt)
    assert r.error_mm > 20.0  # a 10 deg tilt of a ~4 m path cannot be aligned away
    # ... while the full similarity removes it.
    assert metrics.camera_path_error(est, gt).error_mm < 1e-6


def test_camera_alignment_recovers_full_similarity():
    gt = _walk(seed=3) + np.array([0, 0, 0.6])
    R = _rz(2.0) @ _rx(0.4) @ _rz(-0.3)
    est = 2.5 * gt @ R.T + np.array([10.0, 1.0, -4.0])
    r = metrics.camera_path_error(est, gt)
    assert r.error_mm < 1e-6
    assert r.scale == pytest.approx(1 / 2.5)
    np.testing.assert_allclose(r.rotation, R.T, atol=1e-9)


def test_nan_rows_dropped_and_counted():
    gt = _walk()
    est = gt + np.array([0.01, 0, 0])  # constant offset: aligned away
    est[[3, 10, 11]] = np.nan
    r = metrics.subject_position_error(est, gt)
    assert r.frames_dropped == 3 and r.frames_used == len(gt) - 3
    assert np.isnan(r.aligned[3]).all() and np.isnan(r.per_frame_mm[10])
    assert r.error_mm < 1e-6


def test_degenerate_inputs_raise():
    gt = _walk()
    with pytest.raises(ValueError, match="valid frames"):
        metrics.subject_position_error(gt[:1], gt[:1])
    with pytest.raises(ValueError, match="zero variance"):
        metrics.camera_path_error(np.ones((10, 3)), gt[:10])
    with pytest.raises(ValueError, match="shape"):
        metrics.subject_position_error(gt[:5], gt[:6])
    allnan = np.full_like(gt, np.nan)
    with pytest.raises(ValueError, match="dropped"):
        metrics.camera_path_error(allnan, gt)


def test_fov_error_of_known_K():
    H = 960
    vfov_true = 90.0
    f = 0.5 * H / np.tan(np.radians(vfov_true) / 2)
    K = np.array([[f * 1.1, 0, 270], [0, f * 1.1, 480], [0, 0, 1]])
    est = metrics.vfov_deg_from_K(K, H)
    expected = np.degrees(2 * np.arctan(0.5 * H / (1.1 * f)))
    assert metrics.fov_error(est, vfov_true) == pytest.approx(abs(expected - vfov_true))
    assert metrics.vfov_deg_from_K(np.array([[f, 0, 0], [0, f, 0], [0, 0, 1]]), H) == pytest.approx(90.0)
    # unit focal: f_unit = f / H
    assert metrics.vfov_deg_from_unit_focal(f / H) == pytest.approx(90.0)
    assert metrics.fov_error([70, np.nan, 74], 71) == pytest.approx(2.0)


def test_mpjpe_scale_fit_and_no_rotation():
    rng = np.random.default_rng(1)
    gt = rng.normal(size=(20, 24, 3)) * 0.3
    gt[:, 0] = rng.normal(size=(20, 3))
    est = 0.5 * (gt - gt[:, :1]) + np.array([5.0, 5.0, 5.0])  # smaller and elsewhere
    r = metrics.root_relative_mpjpe(est, gt)
    assert r.scale == pytest.approx(2.0)
    assert r.error_mm < 1e-6
    # A rotation is not aligned away.
    est_rot = (gt - gt[:, :1]) @ _rz(0.3).T
    assert metrics.root_relative_mpjpe(est_rot, gt).error_mm > 10
    # Known error: every non-root joint off by 1 cm along x after scale -> fit then mean.
    est_off = gt.copy()
    est_off[:, 1:, 0] += 0.01
    r2 = metrics.root_relative_mpjpe(est_off, gt)
    assert 0 < r2.error_mm < 10.0
    est_off[2] = np.nan
    assert metrics.root_relative_mpjpe(est_off, gt).frames_dropped == 1


def test_match_by_frame_index():
    est_idx = [5, 3, 4, 9, 4]
    gt_idx = [0, 1, 2, 3, 4, 5, 6]
    e, g = metrics.match_by_frame_index(est_idx, gt_idx)
    np.testing.assert_array_equal(np.asarray(est_idx)[e], [3, 4, 5])
    np.testing.assert_array_equal(np.asarray(gt_idx)[g], [3, 4, 5])
    assert e[1] == 4  # the last row for a repeated index
    with pytest.raises(ValueError):
        metrics.match_by_frame_index(est_idx, gt_idx, duplicates="error")
    with pytest.raises(ValueError):
        metrics.match_by_frame_index([1], [1, 1])


def test_split_by_view_separates_depth_lateral_and_vertical_errors():
    """A camera at the origin, subjects along +x and +y: the same world offset is depth for one and lateral
    for the other; vertical is world z; signs as documented (depth + = too far, lateral + = camera's left)."""
    cam = np.zeros((2, 3))
    gt = np.array([[3.0, 0.0, 0.9], [0.0, 4.0, 0.9]])
    est = gt + np.array([[0.05, 0.0, -0.02], [0.05, 0.0, 0.01]])
    split = metrics.split_by_view(est, gt, cam)
    np.testing.assert_allclose(split.depth_mm, [50.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(split.lateral_mm, [0.0, -50.0], atol=1e-9)  # +x is the right of a camera facing +y
    np.testing.assert_allclose(split.vertical_mm, [-20.0, 10.0], atol=1e-9)
    np.testing.assert_allclose(split.distance_m, [3.0, 4.0])


def test_split_by_view_without_a_line_of_sight_is_nan():
    """A camera straight above the subject has no horizontal ray: depth and lateral are NaN, vertical is kept."""
    gt = np.array([[1.0, 1.0, 0.9]])
    split = metrics.split_by_view(gt + 0.01, gt, np.array([[1.0, 1.0, 2.0]]))
    assert np.isnan(split.depth_mm[0]) and np.isnan(split.lateral_mm[0])
    assert split.vertical_mm[0] == pytest.approx(10.0)
    with pytest.raises(ValueError, match="three"):
        metrics.split_by_view(gt, gt[:, :2], gt)
