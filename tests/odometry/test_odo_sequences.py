"""End-to-end VisualOdometry on rendered images: rotation -> homography, static, translation -> fundamental,
textureless -> invalid (no exception), biased re-runs on cached matches."""
import numpy as np
import pytest

from gm_odometry import synthetic as S
from gm_odometry.model_selection import MODEL_FUNDAMENTAL, MODEL_HOMOGRAPHY, MODEL_NONE, MODEL_STATIC
from gm_odometry.odometry import VisualOdometry, answer_bias_target, delta_from_poses, focal_from_vfov

F = focal_from_vfov(70.0, 960)


def _run(imgs, vo=None):
    vo = vo or VisualOdometry()
    out = [vo.process(k, k / 30.0, im) for k, im in enumerate(imgs)]
    assert out[0] is None
    return vo, out[1:]


@pytest.fixture(scope="module")
def translation():
    imgs, poses = S.translation_sequence(5, F)
    vo, deltas = _run(imgs)
    return vo, deltas, poses


def test_pure_rotation_is_homography_and_recovered():
    imgs, poses = S.rotation_sequence(5, F)
    vo, deltas = _run(imgs)
    for k, d in enumerate(deltas, start=1):
        R_gt, _ = delta_from_poses(poses[k - 1], poses[k])
        assert d.model == MODEL_HOMOGRAPHY and d.valid and not d.translation_known, d.reason
        assert S.rotation_angle_deg(d.R, R_gt) < 0.15
        assert np.all(d.t == 0)
    assert vo.summary()["homography"] == 4


def test_identical_frames_are_static():
    img = S.make_texture((960, 540), 3)
    vo, deltas = _run([img, img, img.copy()])
    for d in deltas:
        assert d.model == MODEL_STATIC and d.valid and d.median_shift_px < 0.05
        assert np.array_equal(d.R, np.eye(3)) and np.all(d.t == 0)


def test_translation_is_fundamental_with_direction(translation):
    vo, deltas, poses = translation
    errs_t, errs_r = [], []
    for k, d in enumerate(deltas, start=1):
        R_gt, t_gt = delta_from_poses(poses[k - 1], poses[k])
        assert d.model == MODEL_FUNDAMENTAL and d.valid and d.translation_known, d.reason
        errs_r.append(S.rotation_angle_deg(d.R, R_gt))
        errs_t.append(S.angle_deg(d.t, t_gt))
    assert max(errs_r) < 0.3
    assert np.median(errs_t) < 8.0 and max(errs_t) < 20.0
    assert vo.summary()["fundamental"] == 4


@pytest.mark.parametrize("kind", ["flat", "gradient", "tiny_noise"])
def test_textureless_gives_invalid_not_exception(kind):
    h, w = 960, 540
    if kind == "flat":
        img = np.full((h, w), 128, np.uint8)
    elif kind == "gradient":
        img = np.tile(np.linspace(0, 255, w, dtype=np.uint8), (h, 1))
    else:
        img = (128 + np.random.default_rng(0).integers(-1, 2, (h, w))).astype(np.uint8)
    vo, deltas = _run([img, img])
    assert deltas[0].model == MODEL_NONE and not deltas[0].valid and "too few matches" in deltas[0].reason
    assert vo.summary()["invalid"] == 1


def test_rerun_b_zero_equals_process_and_strong_bias_follows_target(translation):
    vo, deltas, poses = translation
    idx = list(range(5))
    zero = vo.rerun_biased(idx, poses, 0.0, vo.focal_px, window_id=3, iteration=1)
    for d0, d in zip(zero, deltas):
        assert np.array_equal(d0.R, d.R) and np.array_equal(d0.t, d.t) and d0.num_inliers == d.num_inliers
        assert d0.window_id == 3 and d0.iteration == 1 and np.isfinite(d0.d_cvae)
    # Target: the true path with a 15 deg yaw error per pair -> a strong bias pulls the result there,
    # while the GT target keeps the data answer.
    bad = poses.copy()
    for k in range(1, 5):
        bad[k, :3, :3] = bad[k - 1, :3, :3] @ S.rot("y", 4.0) @ (poses[k - 1, :3, :3].T @ poses[k, :3, :3])
    strong = vo.rerun_biased(idx, bad, 1e4, vo.focal_px)
    weak = vo.rerun_biased(idx, bad, 1.0, vo.focal_px)
    for k, (ds, dw) in enumerate(zip(strong, weak), start=1):
        R_bad, _ = delta_from_poses(bad[k - 1], bad[k])
        R_gt, _ = delta_from_poses(poses[k - 1], poses[k])
        assert S.rotation_angle_deg(ds.R, R_bad) < S.rotation_angle_deg(dw.R, R_bad)
        assert S.rotation_angle_deg(dw.R, R_gt) < 0.5
        assert ds.d_cvae < dw.d_cvae


def test_rerun_unknown_pair_is_invalid_and_release(translation):
    vo, _, poses = translation
    out = vo.rerun_biased([100, 101], poses[:2], 10.0)
    assert len(out) == 1 and not out[0].valid and out[0].model == MODEL_NONE
    vo2 = VisualOdometry()
    imgs, _ = S.rotation_sequence(3, F)
    _run(imgs, vo2)
    assert vo2.cached_pairs() == [(0, 1), (1, 2)]
    vo2.release([0, 1])
    assert vo2.cached_pairs() == [(1, 2)]


def test_frames_behind_the_estimators_window_are_evicted():
    """Issue 6: matches are cached for biased re-runs and evicted once a window is final (the odometry
    node calls release_before(first frame of the latest bias target))."""
    imgs, poses = S.translation_sequence(6, F)
    vo, _ = _run(imgs)
    assert (0, 1) in set(vo.cached_pairs()) and (4, 5) in set(vo.cached_pairs())
    released = vo.release_before(3)
    assert released >= 3
    pairs = set(vo.cached_pairs())
    assert all(a >= 3 for a, _ in pairs) and (3, 4) in pairs and (4, 5) in pairs
    again = vo.rerun_biased([1, 2], poses[1:3], 1.0)  # evicted: answered, but invalid
    assert len(again) == 1 and not again[0].valid
    assert vo.rerun_biased([3, 4, 5], poses[3:6], 1.0)[0].valid  # the current window still works


def test_bias_target_answer_focal_rules_and_eviction():
    """answer_bias_target (the node's and gm-estimate's handling of a BiasTarget): the estimator's focal is
    used for the re-run and adopted when asked, ignored while the own self-calibration is well posed or when
    it is no focal (<= 0, NaN); frames before the window are released afterwards."""
    imgs, poses = S.translation_sequence(6, F)
    vo, _ = _run(imgs)
    f0 = vo.focal_px
    out = answer_bias_target(vo, [3, 4, 5], poses[3:6], 1.0, 1.1 * f0, 4, 2, adopt_focal=False)
    assert [d.focal_px for d in out] == pytest.approx([1.1 * f0] * 2) and vo.focal_px == f0
    assert all(d.window_id == 4 and d.iteration == 2 and d.valid for d in out)
    assert all(a >= 3 for a, _ in vo.cached_pairs())
    for focal, own in ((1.2 * f0, True), (0.0, False), (float("nan"), False)):
        out = answer_bias_target(vo, [3, 4, 5], poses[3:6], 1.0, focal, adopt_focal=True, own_focal_well_posed=own)
        assert vo.focal_px == f0 and [d.focal_px for d in out] == pytest.approx([f0] * 2)
    answer_bias_target(vo, [4, 5], poses[4:6], 1.0, 1.1 * f0, adopt_focal=True)
    assert vo.focal_px == pytest.approx(1.1 * f0) and all(a >= 4 for a, _ in vo.cached_pairs())
    assert answer_bias_target(vo, [], np.zeros((0, 4, 4)), 1.0, 0.0) == []
