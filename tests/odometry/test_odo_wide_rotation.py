"""A delta's rotation from the wider pair (b - rotation_span, b) through chained orientations
(gm_odometry.wide_rotation): homography pairs of a translating camera read its translation as pitch,
the wide pair sees the parallax."""
import numpy as np
import pytest

from gm_odometry import synthetic as S
from gm_odometry.model_selection import MODEL_HOMOGRAPHY
from gm_odometry.odometry import OdometryParams, VisualOdometry
from gm_odometry.wide_rotation import WIDE_ROTATION_SPAN, blend_orientations, rotation_angle_deg

F = 560.0


def test_rotation_angle_keeps_precision_for_tiny_angles():
    assert rotation_angle_deg(S.rot("x", 1e-6), np.eye(3)) == pytest.approx(1e-6, rel=1e-6)
    assert rotation_angle_deg(S.rot("y", 170.0), np.eye(3)) == pytest.approx(170.0)


def test_blend_moves_along_the_geodesic():
    A0, A1 = S.rot("x", 10.0), S.rot("x", 10.0) @ S.rot("y", 4.0)
    assert rotation_angle_deg(blend_orientations(A0, A1, 0.0), A0) < 1e-9
    assert rotation_angle_deg(blend_orientations(A0, A1, 1.0), A1) < 1e-9
    half = blend_orientations(A0, A1, 0.25)
    assert rotation_angle_deg(half, A0) == pytest.approx(1.0) and rotation_angle_deg(half, A1) == pytest.approx(3.0)


@pytest.fixture(scope="module")
def bobbing_camera():
    """A camera stepping 1 cm down and 1 cm forward per frame: about a pixel of parallax per frame."""
    return S.translation_sequence(17, F, step=(0.0, -0.01, 0.01), yaw_deg=0.2)


def _chained_error_deg(imgs, poses, span):
    vo = VisualOdometry(OdometryParams(rotation_span=span))
    A, spans = np.eye(3), []
    for k, im in enumerate(imgs):
        d = vo.process(k, k, im)
        if d is not None:
            A = (d.R if d.valid else np.eye(3)) @ A
            spans.append(d.rotation_span)
    return S.rotation_angle_deg(A, poses[-1][:3, :3].T @ poses[0][:3, :3]), spans


def test_wide_pairs_stop_the_pitch_drift_of_a_translating_camera(bobbing_camera):
    """Consecutive pairs alone chain the camera's translation into rotation; with rotation_span 8 the chained
    rotation after 16 frames is several times closer to the truth (the default, 1, is the consecutive pairs)."""
    consecutive, spans_1 = _chained_error_deg(*bobbing_camera, span=1)
    wide, spans_8 = _chained_error_deg(*bobbing_camera, span=WIDE_ROTATION_SPAN)
    assert consecutive > 1.0 and wide < 0.4 * consecutive, (consecutive, wide)
    assert set(spans_1) == {1} and spans_8[0] == 1 and max(spans_8) == WIDE_ROTATION_SPAN


def test_rerun_with_zero_bias_reproduces_the_stream_from_the_windows_first_frame(bobbing_camera):
    """Inside a window starting at frame 0 the biased re-run chains the same wide pairs as the stream did, so
    b = 0 gives the stream's deltas bit for bit."""
    imgs, poses = bobbing_camera
    vo = VisualOdometry(OdometryParams(rotation_span=WIDE_ROTATION_SPAN))
    stream = [vo.process(k, k, im) for k, im in enumerate(imgs[:12])][1:]
    zero = vo.rerun_biased(list(range(12)), poses[:12], 0.0, vo.focal_px)
    for d0, d in zip(zero, stream):
        assert np.array_equal(d0.R, d.R) and np.array_equal(d0.t, d.t) and d0.rotation_span == d.rotation_span


def test_the_wide_rotation_leaves_the_pairs_own_translation(bobbing_camera):
    imgs, _ = bobbing_camera
    plain, wide = VisualOdometry(OdometryParams(rotation_span=1)), VisualOdometry(OdometryParams(rotation_span=8))
    for k, im in enumerate(imgs[:10]):
        d1, d8 = plain.process(k, k, im), wide.process(k, k, im)
        if d1 is not None:
            assert np.array_equal(d1.t, d8.t) and d1.translation_known == d8.translation_known
            assert d8.rotation_span == 1 or not np.array_equal(d1.R, d8.R)


def test_rotation_span_must_fit_the_frame_cache():
    with pytest.raises(ValueError, match="rotation_span"):
        OdometryParams(rotation_span=0)
    with pytest.raises(ValueError, match="rotation_span"):
        OdometryParams(rotation_span=50, cache_frames=20)


def _wide_models_and_error(imgs, poses, wide_model):
    vo = VisualOdometry(OdometryParams(rotation_span=WIDE_ROTATION_SPAN, wide_model=wide_model))
    A = np.eye(3)
    for k, im in enumerate(imgs):
        d = vo.process(k, k, im)
        if d is not None:
            A = (d.R if d.valid else np.eye(3)) @ A
    records = [vo._wide_pairs.get(key) for key in vo._wide_pairs.keys()]
    selected = [r.cls.model for r in records]
    used = [vo._wide_rotation(r.cls)[0] for r in records]
    return S.rotation_angle_deg(A, poses[-1][:3, :3].T @ poses[0][:3, :3]), selected, used


def test_wide_pairs_take_the_rotation_of_their_fundamental_where_selection_chose_a_homography():
    """A slowly translating camera: even 8 frames apart most pairs are explained by a homography, whose rotation
    absorbs the translation; wide_model 'fundamental' takes those pairs' E rotation (gm_odometry.wide_rotation)."""
    imgs, poses = S.translation_sequence(17, F, step=(0.0, -0.002, 0.002), yaw_deg=0.2)
    err_h, selected, used_h = _wide_models_and_error(imgs, poses, "selected")
    err_f, _, used_f = _wide_models_and_error(imgs, poses, "fundamental")
    assert set(selected) == {MODEL_HOMOGRAPHY}, selected  # the case this is for: 2 mm per frame
    assert used_h == selected and MODEL_HOMOGRAPHY not in used_f
    # 0.50 -> 0.44 deg after 16 frames here; on the mocap bags the estimator gained more (README)
    assert err_f < 0.95 * err_h, (err_f, err_h)


def test_wide_model_is_checked():
    with pytest.raises(ValueError, match="wide_model"):
        OdometryParams(wide_model="essential")
