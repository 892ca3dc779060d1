"""The inference API: shipped weights, determinism, reprojection on held-out motion, frames, missing frames."""
import math
import warnings

import numpy as np
import pytest

from gm_estimator.body.keypoints import BLAZEPOSE_JOINT_PAIRS
from gm_estimator.known_camera import (DEFAULT_WEIGHTS, NoDetectionsError, StaticCameraEstimate,
                                       load_known_camera_regressor, predict_known)
from gm_estimator.known_camera.data import single_clip_sequence
from gm_estimator.static_camera.data import ClipCycle

MAX_WEIGHTS_BYTES = 20 * 2 ** 20
REPROJECTION_BOUND_PX = 10.0
"""Bound on the per-sequence median px distance of the 12 joint landmarks to the detections. Measured on these
3 sequences: 7.6, 5.7, 5.7 px with the shipped weights (the detections themselves are ~5 px from the true
projections); 35.6, 8.9, 9.1 px with an untrained generator (random weights, the pinhole start)."""
HELD_OUT_SEQUENCES = 3
_LM, _JT = (list(x) for x in zip(*BLAZEPOSE_JOINT_PAIRS))


@pytest.fixture(scope="module")
def model():
    return load_known_camera_regressor()


@pytest.fixture(scope="module")
def held_out(walk_clips, skeleton):
    """Procedural walks (never trained on), one per sequence, each filmed by a random static camera."""
    rng = np.random.default_rng(123)
    out = []
    while len(out) < HELD_OUT_SEQUENCES:
        s = single_clip_sequence(ClipCycle([walk_clips[len(out)]], rng), rng, skeleton)
        if s.detected.mean() > 0.8:
            out.append(s)
    return out


def _run(model, s, T_wc=None):
    c = s.camera
    return predict_known(model, s.keypoints_px, s.confidence, c.width, c.height, c.focal_px,
                         c.T_world_camera if T_wc is None else T_wc)


def _reprojection_px(est, s):
    """Median px distance of the estimate's 12 joint landmarks, projected by the known camera, to the detections."""
    T, K = s.camera.T_world_camera, s.camera.K
    p = (est.joints[:, _JT] - T[:3, 3]) @ T[:3, :3]
    uv = (p @ K.T)[..., :2] / p[..., 2:3]
    ok = (s.confidence[:, _LM] > 0) & est.valid[:, None]
    return float(np.median(np.linalg.norm(uv - s.keypoints_px[:, _LM], axis=-1)[ok]))


def test_shipped_weights_load_and_predict_deterministically(model, held_out):
    assert DEFAULT_WEIGHTS.stat().st_size < MAX_WEIGHTS_BYTES
    s = held_out[0]
    a, b = _run(model, s), _run(load_known_camera_regressor(), s)
    T = s.num_frames
    assert isinstance(a, StaticCameraEstimate)
    assert a.joints.shape == (T, 24, 3) and a.root.shape == (T, 3) and np.isfinite(a.joints).all()
    assert np.array_equal(a.joints, b.joints) and np.array_equal(a.root, b.root)
    c = s.camera
    assert np.array_equal(a.T_world_camera, c.T_world_camera) and a.focal_px == c.focal_px
    assert abs(a.pitch_deg - c.pitch_deg) < 1e-6 and abs(a.roll_deg - c.roll_deg) < 1e-6
    assert abs(a.camera_height_m - c.height_m) < 1e-9 and abs(a.vfov_deg - c.vfov_deg) < 1e-6
    assert np.allclose(a.joints[:, 0], a.root)


def test_world_joints_reproject_near_the_input_keypoints(model, held_out):
    errs = [_reprojection_px(_run(model, s), s) for s in held_out]
    assert max(errs) < REPROJECTION_BOUND_PX, errs


def test_result_follows_the_camera_into_any_world(model, held_out):
    """The same camera placed with another yaw and ground position: the same motion, moved with it."""
    s = held_out[1]
    a = 1.3
    M = np.eye(4)
    M[:2, :2] = [[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]]
    M[:2, 3] = [4.0, -2.5]
    est, moved = _run(model, s), _run(model, s, M @ s.camera.T_world_camera)
    assert np.allclose(moved.joints, est.joints @ M[:3, :3].T + M[:3, 3], atol=1e-4)
    assert np.array_equal(moved.T_world_camera, M @ s.camera.T_world_camera)


def test_missing_and_short_sequences(model, held_out):
    s = held_out[2]
    kp, conf = s.keypoints_px.copy(), s.confidence.copy()
    gap = slice(40, 70)
    conf[gap] = 0.0
    kp[gap] = np.nan
    c = s.camera
    est = predict_known(model, kp, conf, c.width, c.height, c.focal_px, c.T_world_camera)
    assert est.interpolated[gap].all() and not est.valid[gap].any() and np.isfinite(est.joints).all()
    assert np.isnan(est.view_per_frame[gap]).all() and np.isfinite(est.view_per_frame[est.valid]).all()
    a, b, mid = est.root[gap.start - 1], est.root[gap.stop], est.root[(gap.start + gap.stop) // 2]
    assert np.linalg.norm(mid - 0.5 * (a + b)) < 0.05 * np.linalg.norm(b - a) + 1e-6
    short = predict_known(model, s.keypoints_px[:20], s.confidence[:20], c.width, c.height, c.focal_px,
                          c.T_world_camera)  # shorter than the 64-frame window
    assert short.joints.shape == (20, 24, 3) and np.isfinite(short.joints).all()
    with pytest.raises(NoDetectionsError):
        predict_known(model, np.zeros((5, 33, 2)), np.zeros((5, 33)), c.width, c.height, c.focal_px, c.T_world_camera)


def test_camera_outside_the_training_ranges_warns(model, held_out):
    s = held_out[0]
    c = s.camera
    with pytest.warns(UserWarning, match="hfov_deg"):
        predict_known(model, s.keypoints_px, s.confidence, c.width, c.height, c.focal_px * 3.0, c.T_world_camera)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        _run(model, s)  # inside the ranges: no warning
