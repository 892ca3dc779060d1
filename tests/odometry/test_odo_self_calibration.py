"""Focal self-calibration from fundamental matrices (self_calibration.py) and its VisualOdometry hooks."""
import math

import cv2
import numpy as np
import pytest

from .odo_helpers import F_PX, SIZE, K_mat, project
from gm_odometry import synthetic as S
from gm_odometry.eight_point import eight_point
from gm_odometry.odometry import OdometryParams, VisualOdometry, estimate_focal_from_images
from gm_odometry.self_calibration import (SelfCalibParams, design_conditioning, estimate_focal,
                                          estimate_focal_rotating, focal_range_px, rotation_gap, singular_value_gap)
from gm_odometry.synthetic import rot


def _pair(rng, R, t, noise=0.0, n=300, f=F_PX):
    """Correspondences (pa, pb) (N, 2) px of a random cloud seen by a (identity) and b (p_b = R p_a + t)."""
    K = K_mat(f)
    # Points inside the view of camera a at depths 3-12 m, whatever the focal.
    uv = rng.uniform((0.0, 0.0), SIZE, (n, 2))
    X = np.c_[uv, np.ones(n)] @ np.linalg.inv(K).T * rng.uniform(3.0, 12.0, (n, 1))
    pa = project(K, np.eye(3), np.zeros(3), X)
    pb = project(K, R, t, X)
    inside = (pb[:, 0] > 0) & (pb[:, 0] < SIZE[0]) & (pb[:, 1] > 0) & (pb[:, 1] < SIZE[1])
    pa, pb = pa[inside], pb[inside]
    return pa + rng.normal(0, noise, pa.shape), pb + rng.normal(0, noise, pb.shape)


def _random_motion(rng, rot_deg, t_norm=0.3):
    axis = rng.normal(size=3)
    R = cv2.Rodrigues(axis / np.linalg.norm(axis) * math.radians(rot_deg))[0]
    t = rng.normal(size=3)
    return R, t_norm * t / np.linalg.norm(t)


def _fundamentals(seed, n_pairs, rot_deg, noise, t_norm=0.3, f=F_PX):
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n_pairs):
        R, t = _random_motion(rng, rot_deg, t_norm)
        out.append(eight_point(*_pair(rng, R, t, noise, f=f)))
    return np.stack(out)


def test_gap_is_zero_exactly_at_the_true_focal():
    F = _fundamentals(0, 1, 5.0, 0.0)[0]
    f = np.array([0.8 * F_PX, F_PX, 1.25 * F_PX])
    c = singular_value_gap(F, f, SIZE)
    assert c[1] < 1e-8 and c[0] > 1e-3 and c[2] > 1e-3


def test_exact_correspondences_general_motion_within_1_percent():
    est = estimate_focal(_fundamentals(1, 6, 5.0, 0.0), SIZE)
    assert abs(est.focal_px / F_PX - 1.0) < 0.01
    assert est.well_posed and est.confidence > 0.9 and est.pairs_used == 6


def test_noisy_correspondences_within_a_few_percent():
    est = estimate_focal(_fundamentals(2, 12, 4.0, 0.7), SIZE)
    assert abs(est.focal_px / F_PX - 1.0) < 0.03
    assert est.well_posed
    # The reported uncertainty is honest: the error is within 3 of its standard deviations.
    assert abs(math.log(est.focal_px / F_PX)) < 3.0 * est.rel_std


@pytest.mark.parametrize("noise", [0.0, 0.5])
def test_pure_translation_is_flagged_not_well_posed(noise):
    rng = np.random.default_rng(3)
    Fs = [eight_point(*_pair(rng, np.eye(3), _random_motion(rng, 0.0)[1], noise)) for _ in range(8)]
    est = estimate_focal(Fs, SIZE)
    assert not est.well_posed and est.confidence < 0.5


def test_rotation_about_the_optical_axis_is_flagged_not_well_posed():
    rng = np.random.default_rng(4)
    Fs = [eight_point(*_pair(rng, rot("z", 3.0 + k), _random_motion(rng, 0.0)[1], 0.3)) for k in range(8)]
    est = estimate_focal(Fs, SIZE)
    assert not est.well_posed and est.confidence < 0.5


def test_rotation_only_pairs_are_never_confidently_wrong():
    """A rotation-only F is one arbitrary member of [e]_x K R K^-1; E(f_true) is essential for every e, so it may
    even give the right focal, but it must never be a confident wrong one."""
    for seed in range(6):
        rng = np.random.default_rng(10 + seed)
        Fs = [eight_point(*_pair(rng, _random_motion(rng, 3.0)[0], np.zeros(3), 0.7)) for _ in range(6)]
        est = estimate_focal(Fs, SIZE)
        assert (not est.well_posed) or abs(est.focal_px / F_PX - 1.0) < 0.05, (seed, est)


def test_rotation_only_pairs_with_conditioning_are_dropped_and_flagged():
    rng = np.random.default_rng(11)
    pairs = [_pair(rng, _random_motion(rng, 3.0)[0], np.zeros(3), 0.7) for _ in range(8)]
    Fs = [eight_point(pa, pb) for pa, pb in pairs]
    est = estimate_focal(Fs, SIZE, conditioning=[design_conditioning(pa, pb) for pa, pb in pairs])
    assert est.pairs_rejected == 8 and est.pairs_used == 0
    assert not est.well_posed and math.isnan(est.focal_px)


def test_design_conditioning_separates_rotation_only_from_general_motion():
    rng = np.random.default_rng(5)
    R, t = _random_motion(rng, 3.0)
    general = design_conditioning(*_pair(rng, R, t, 0.5))
    rotation_only = design_conditioning(*_pair(rng, R, np.zeros(3), 0.5))
    assert general > 5.0 and rotation_only < 2.0


def test_focal_outside_the_range_is_clamped_and_flagged():
    f_true = SIZE[1] / (2.0 * math.tan(math.radians(10.0) / 2.0))      # vfov 10 deg: beyond the 20 deg limit
    est = estimate_focal(_fundamentals(6, 6, 1.0, 0.0, f=f_true), SIZE)
    f_lo, f_hi = focal_range_px(SIZE[1])
    assert f_lo <= est.focal_px <= f_hi and est.focal_px == pytest.approx(f_hi)
    assert est.at_bound and not est.well_posed and est.confidence == 0.0


def test_custom_range_is_respected():
    p = SelfCalibParams(vfov_range_deg=(100.0, 140.0))                 # truth (vfov ~70 deg) outside
    est = estimate_focal(_fundamentals(7, 6, 5.0, 0.0), SIZE, params=p)
    f_lo, f_hi = focal_range_px(SIZE[1], p.vfov_range_deg)
    assert f_lo - 1e-9 <= est.focal_px <= f_hi + 1e-9 and 100.0 - 1e-6 <= est.vfov_deg <= 140.0 + 1e-6
    assert not est.well_posed


def test_a_wrong_pair_does_not_move_the_estimate():
    Fs = _fundamentals(8, 10, 5.0, 0.3)
    rng = np.random.default_rng(9)
    bad = eight_point(rng.uniform(0, 540, (40, 2)), rng.uniform(0, 960, (40, 2)))
    good = estimate_focal(Fs, SIZE).focal_px
    est = estimate_focal(np.concatenate([Fs, bad[None]]), SIZE, weights=np.r_[np.ones(10), 3.0])
    assert abs(est.focal_px / good - 1.0) < 0.01


def test_no_usable_pairs_gives_nan_not_an_exception():
    est = estimate_focal(np.full((2, 3, 3), np.nan), SIZE)
    assert math.isnan(est.focal_px) and not est.well_posed and est.pairs_used == 0


def test_match_pair_keeps_F_without_changing_the_odometry_outputs():
    f = 560.0
    imgs, _ = S.translation_sequence(9, f, step=(0.05, -0.01, 0.03), yaw_deg=0.6)
    ref, vo = VisualOdometry(OdometryParams()), VisualOdometry(OdometryParams())
    for k, im in enumerate(imgs):
        d_ref = ref.process(k, k, im)
        d = vo.process(k, k, im)
        if k == 8:
            assert vo.match_pair(0, 8) is not None
        if d_ref is not None:
            assert d.model == d_ref.model and np.allclose(d.R, d_ref.R) and d.num_inliers == d_ref.num_inliers
    assert vo.summary() == ref.summary() and (0, 8) not in vo.cached_pairs()
    assert [p[:2] for p in vo.fundamental_pairs(min_span=2)] == [(0, 8)]
    assert vo.match_pair(0, 99) is None                       # frame 99 never processed


def test_offline_estimate_from_rendered_images():
    f = 560.0
    imgs, _ = S.translation_sequence(31, f, step=(0.05, -0.01, 0.03), yaw_deg=0.4)
    est = estimate_focal_from_images(imgs, spans=(6,), stride=2)
    assert 6 <= est.pairs_used <= 13 and est.groups_used >= 4    # b = 6, 8, .., 30 (the fundamental ones), blocks of 6
    assert est.well_posed and abs(est.focal_px / f - 1.0) < 0.05


# ---------------------------------------------------------------- rotating camera (homographies)

def _rotation_homographies(seed, n_pairs, rot_deg, noise, f=F_PX):
    """DLT homographies of a camera that only rotates (pan / tilt about random axes), noisy correspondences."""
    from gm_odometry.homography import homography_dlt
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n_pairs):
        R, _ = _random_motion(rng, rot_deg)
        out.append(homography_dlt(*_pair(rng, R, np.zeros(3), noise, f=f)))
    return np.stack(out)


def test_rotation_gap_is_zero_exactly_at_the_true_focal():
    """H = K R K^-1: K(f)^-1 H K(f) is a scaled rotation only at the true f (rotating-camera calibration)."""
    K = K_mat(F_PX)
    H = K @ rot("y", 6.0) @ rot("x", 3.0) @ np.linalg.inv(K)
    c = rotation_gap(H, np.array([0.8 * F_PX, F_PX, 1.25 * F_PX]), SIZE)
    assert c[1] < 1e-8 and c[0] > 1e-3 and c[2] > 1e-3


def test_rotating_camera_focal_from_noisy_homographies_within_a_few_percent():
    est = estimate_focal_rotating(_rotation_homographies(3, 12, 6.0, 0.5), SIZE)
    assert est.well_posed and abs(est.focal_px / F_PX - 1.0) < 0.03, est


def test_rotation_about_the_optical_axis_alone_gives_no_rotating_camera_focal():
    K = K_mat(F_PX)
    Hs = np.stack([K @ rot("z", d) @ np.linalg.inv(K) for d in (3.0, 5.0, 7.0, 9.0, 11.0)])
    assert not estimate_focal_rotating(Hs, SIZE).well_posed


def test_a_panning_camera_gets_its_focal_from_homographies_when_no_F_is_found():
    """Rendered images of a camera that turns in place (the PFST radial operator): every pair is a
    homography, so the fundamental self-calibration has nothing, and the tracker adopts the rotating one."""
    from gm_odometry.focal_tracker import FocalTracker
    f = 560.0
    imgs, _ = S.rotation_sequence(41, f)
    vo = VisualOdometry(OdometryParams())
    tracker = FocalTracker(vo, span=8, stride=2, update_every=40)  # one update, at frame 39: 5 time blocks
    est = None
    for k, im in enumerate(imgs):
        vo.process(k, k, im)
        est = tracker.after_frame(k) or est
    assert not vo.focal_estimate(min_span=8, max_span=8).well_posed
    assert len(vo.homography_pairs(min_span=8, max_span=8)) >= 4
    assert est is not None and est.well_posed and abs(est.focal_px / f - 1.0) < 0.03, est
    assert vo.focal_px == pytest.approx(est.focal_px)


def test_the_tracker_estimates_on_demand_from_the_pairs_after_its_last_update():
    """FocalTracker.estimate_now (the end of a recorded bag): the pairs matched since the last periodic
    update count, here with no periodic update at all."""
    from gm_odometry.focal_tracker import FocalTracker
    f = 560.0
    imgs, _ = S.rotation_sequence(41, f)
    vo = VisualOdometry(OdometryParams())
    tracker = FocalTracker(vo, span=8, stride=2, update_every=1000)
    for k, im in enumerate(imgs):
        vo.process(k, k, im)
        assert tracker.after_frame(k) is None
    est = tracker.estimate_now()
    assert est.well_posed and abs(est.focal_px / f - 1.0) < 0.03, est
    assert tracker.latest is est and vo.focal_px == pytest.approx(est.focal_px)


def test_a_focal_only_pass_describes_every_second_frame_and_estimates_as_the_full_odometry():
    """The whole-bag focal pass (gm_eval.offline.whole_bag_focal) needs features only of the frames of its
    8-frame pairs (FocalTracker.uses_frame): with VisualOdometry.add_features on those alone it makes the same
    estimate as the full odometry, which also pairs consecutive frames."""
    from gm_odometry.focal_tracker import FocalTracker
    imgs, _ = S.rotation_sequence(41, 560.0)
    estimates, described = [], []
    for full in (True, False):
        vo = VisualOdometry(OdometryParams())
        tracker = FocalTracker(vo, span=8, stride=2, update_every=10)
        n = 0
        for k, im in enumerate(imgs):
            if full:
                vo.process(k, k, im)
            elif tracker.uses_frame(k):
                vo.add_features(k, k, im)
                n += 1
            tracker.after_frame(k)
        estimates.append(tracker.estimate_now())
        described.append(n)
    assert described[1] == 21  # frames 0, 2, ..., 40
    assert estimates[0].well_posed and estimates[1].focal_px == estimates[0].focal_px
    assert estimates[1].pairs_used == estimates[0].pairs_used
