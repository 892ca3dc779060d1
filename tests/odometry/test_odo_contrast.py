"""Faded frames (a camera sweeping past a dim stretch, auto-exposure lagging, defocus) keep their texture at a
fraction of its contrast, and SIFT's absolute contrast threshold then finds almost nothing: the held-out obstacle
bag mo11 lost 41 consecutive deltas that way. The odometry gains such a frame up to ``min_contrast_range`` DN
before SIFT (features.raise_contrast) and leaves frames of normal contrast untouched."""
import numpy as np
import pytest

from gm_odometry import synthetic as S
from gm_odometry.features import (DEFAULT_MIN_CONTRAST_RANGE, MAX_CONTRAST_GAIN, FeatureExtractor, FeatureParams,
                                  intensity_range, raise_contrast)
from gm_odometry.model_selection import MODEL_NONE
from gm_odometry.odometry import OdometryParams, VisualOdometry, delta_from_poses, focal_from_vfov

F = focal_from_vfov(70.0, 960)
FADE = 0.15
"""Contrast left in a faded frame. The test texture spans 217 DN, so this leaves about 34 DN, the range of mo11's
faded frames (33-45 DN: its scene at DegradeConfig.low_texture_contrast 0.3)."""


def _fade(img, contrast=FADE, seed=0):
    """``img`` with its contrast scaled about its mean, plus 2 DN of sensor noise, as uint8."""
    rng = np.random.default_rng(seed)
    m = img.astype(np.float32).mean()
    out = m + contrast * (img.astype(np.float32) - m) + rng.normal(0.0, 2.0, img.shape)
    return np.clip(out, 0, 255).astype(np.uint8)


@pytest.fixture(scope="module")
def faded_sequence():
    imgs, poses = S.translation_sequence(3, F)
    return [_fade(im, seed=k) for k, im in enumerate(imgs)], poses


def test_a_frame_of_normal_contrast_is_left_as_it_is():
    img = S.make_texture((960, 540), 3)
    lo, hi, _ = intensity_range(img)
    assert hi - lo >= DEFAULT_MIN_CONTRAST_RANGE
    assert raise_contrast(img, DEFAULT_MIN_CONTRAST_RANGE) is img


def test_a_faded_frame_is_gained_about_its_mean_up_to_the_range():
    img = _fade(S.make_texture((960, 540), 3))
    lo, hi, mean = intensity_range(img)
    assert hi - lo < DEFAULT_MIN_CONTRAST_RANGE / 2
    lo2, hi2, mean2 = intensity_range(raise_contrast(img, DEFAULT_MIN_CONTRAST_RANGE))
    assert abs((hi2 - lo2) - DEFAULT_MIN_CONTRAST_RANGE) <= 3.0
    assert abs(mean2 - mean) < 1.5


def test_a_nearly_uniform_frame_is_gained_at_most_by_the_cap():
    rng = np.random.default_rng(1)
    img = np.clip(120 + rng.normal(0, 1.0, (960, 540)), 0, 255).astype(np.uint8)
    lo, hi, _ = intensity_range(img)
    lo2, hi2, _ = intensity_range(raise_contrast(img, DEFAULT_MIN_CONTRAST_RANGE))
    assert (hi2 - lo2) <= MAX_CONTRAST_GAIN * (hi - lo) + 2.0
    assert (hi2 - lo2) < DEFAULT_MIN_CONTRAST_RANGE / 2


def test_features_of_a_faded_frame_come_back(faded_sequence):
    imgs, _ = faded_sequence
    n_off = len(FeatureExtractor(FeatureParams(min_contrast_range=0.0)).detect(imgs[0]))
    n_on = len(FeatureExtractor().detect(imgs[0]))
    assert n_on >= 4 * max(n_off, 1) and n_on >= 200, (n_off, n_on)


def test_a_faded_pair_gets_a_valid_delta_with_the_true_rotation(faded_sequence):
    """Off, the faded pair has too few matches (no delta); on, it is a valid pair with the true rotation."""
    imgs, poses = faded_sequence
    R_gt, _ = delta_from_poses(poses[0], poses[1])
    off = VisualOdometry(OdometryParams(features=FeatureParams(min_contrast_range=0.0)))
    on = VisualOdometry()
    for vo in (off, on):
        vo.set_focal(F)
        vo.process(0, 0.0, imgs[0])
    d_off, d_on = off.process(1, 1 / 30, imgs[1]), on.process(1, 1 / 30, imgs[1])
    assert d_off.model == MODEL_NONE and not d_off.valid, d_off.reason
    assert d_on.valid, d_on.reason
    assert S.rotation_angle_deg(d_on.R, R_gt) < 0.3


def test_min_contrast_range_outside_the_8_bit_range_is_refused():
    with pytest.raises(ValueError, match="min_contrast_range"):
        FeatureParams(min_contrast_range=300.0)


def test_gm_estimate_passes_min_contrast_range_to_its_odometry():
    from gm_eval.offline import OfflineError, _odometry_params

    params = OdometryParams(**_odometry_params(["min_contrast_range=0"]))
    assert params.features.min_contrast_range == 0.0
    assert OdometryParams().features.min_contrast_range == DEFAULT_MIN_CONTRAST_RANGE  # on by default
    with pytest.raises(OfflineError, match="min_contrast_range"):
        _odometry_params(["min_contrast_range=-1"])
