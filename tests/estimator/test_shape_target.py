"""L_B's target from the detector's local 3D pose (thesis eq. 5.18: the body shape towards the mean shape an
off-the-shelf estimator gives over the frames; ``shape_from_local_pose``, ``estimator/shape_target.py``).

The shape space is height-normalised, so the target carries proportions (trunk, neck, limbs), and a free scale
takes the subject's metric size."""
import numpy as np
import pytest
import torch

from gm_estimator.body import procedural
from gm_estimator.body.keypoints import blazepose_from_skeleton
from gm_estimator.body.skeleton import DEFAULT_HEIGHT_M, SkeletonModel
from gm_estimator.body.topology import BLAZEPOSE_INDEX, JOINT_INDEX
from gm_estimator.estimator import losses as L
from gm_estimator.estimator.config import EstimatorConfig
from gm_estimator.estimator.observations import WindowObservations
from gm_estimator.estimator.shape_target import (MIN_TARGET_FRAMES, SHAPE_PAIRS, ShapeTarget, fit_shape_to_distances,
                                                 landmark_pair_distances, model_pair_distances)
from gm_estimator.estimator.window import WindowOptimizer

from .synthetic_window import walk_scene

torch.set_num_threads(1)
# A long trunk and a short neck (subject 36's kind of body, beta_1 about -2.6 in this space).
TRUE_BETA = torch.tensor([[-2.0, 0.6, 0.3, -0.4, 0.5, 0.0, -0.3, 0.2]])


@pytest.fixture(scope="module")
def skeleton():
    return SkeletonModel()


def _trunk_and_neck(sk: SkeletonModel, beta: torch.Tensor) -> np.ndarray:
    j = sk.rest_joints(beta.reshape(1, -1))[0]
    return np.array([float((j[JOINT_INDEX["pelvis"]] - j[JOINT_INDEX["neck"]]).norm()),
                     float((j[JOINT_INDEX["neck"]] - j[JOINT_INDEX["head"]]).norm())])


def test_the_fit_recovers_a_shape_and_its_metric_scale_from_exact_rest_distances(skeleton):
    d = model_pair_distances(skeleton, TRUE_BETA)[0].detach().numpy() * 1.1  # a 1.89 m person
    beta, scale = fit_shape_to_distances(skeleton, d)
    assert scale == pytest.approx(1.1, rel=0.01)
    # within 1 cm: the fit's weak pull to the mean body (SHAPE_FIT_PRIOR) costs a few millimetres
    np.testing.assert_allclose(_trunk_and_neck(skeleton, torch.as_tensor(beta)), _trunk_and_neck(skeleton, TRUE_BETA),
                               atol=0.01)


def test_an_unobserved_pair_is_left_out_of_the_fit(skeleton):
    d = model_pair_distances(skeleton, TRUE_BETA)[0].detach().numpy()
    d[0] = np.nan
    beta, scale = fit_shape_to_distances(skeleton, d)
    assert np.isfinite(beta).all() and scale == pytest.approx(1.0, rel=0.01)


def test_low_confidence_landmarks_give_no_distance():
    x = np.random.default_rng(0).normal(size=(2, 33, 3))
    c = np.ones((2, 33))
    c[1, BLAZEPOSE_INDEX["left_knee"]] = 0.1
    d = landmark_pair_distances(x, c)
    knee_pairs = [k for k, (a, b) in enumerate(SHAPE_PAIRS) if BLAZEPOSE_INDEX["left_knee"] in a + b]
    assert len(knee_pairs) == 2
    assert np.isfinite(d[0]).all()
    assert np.isnan(d[1, knee_pairs]).all() and np.isfinite(np.delete(d[1], knee_pairs)).all()


def _walking_local_poses(sk: SkeletonModel, frames: int, noise_m: float, seed: int = 0):
    clip = procedural.walk(duration=frames / 30.0 + 0.5, speed=1.3)
    lr = torch.as_tensor(clip.local_rot[:frames], dtype=torch.float32)[None]
    rt = torch.as_tensor(clip.root_trans[:frames], dtype=torch.float32)[None]
    joints, grot = sk.forward_kinematics(TRUE_BETA, lr, rt)
    lm = blazepose_from_skeleton(joints[0], grot[0], DEFAULT_HEIGHT_M).numpy().astype(np.float64)
    lm = lm + np.random.default_rng(seed).normal(0, noise_m, lm.shape)
    return lm - lm[:, [BLAZEPOSE_INDEX["left_hip"], BLAZEPOSE_INDEX["right_hip"]]].mean(1, keepdims=True)


def test_the_target_from_noisy_walking_poses_has_the_subjects_trunk_and_neck(skeleton):
    target = ShapeTarget(skeleton)
    for x in _walking_local_poses(skeleton, 60, noise_m=0.02):
        target.add(x, np.ones(33))
    beta = target.beta()
    truth, mean = _trunk_and_neck(skeleton, TRUE_BETA), _trunk_and_neck(skeleton, skeleton.zero_beta())
    err = np.abs(_trunk_and_neck(skeleton, beta) - truth)
    assert (err < 0.25 * np.abs(mean - truth)).all(), (err, np.abs(mean - truth))


def test_no_target_before_enough_frames_and_none_after_a_reset(skeleton):
    target = ShapeTarget(skeleton)
    poses = _walking_local_poses(skeleton, MIN_TARGET_FRAMES, noise_m=0.0)
    for x in poses[:-1]:
        target.add(x, np.ones(33))
    assert target.beta() is None
    target.add(poses[-1], np.ones(33))
    assert target.beta() is not None
    target.reset()
    assert len(target) == 0 and target.beta() is None


def test_the_shape_loss_is_zero_at_its_target_and_at_the_mean_body_without_one():
    b = TRUE_BETA.clone()
    assert float(L.shape_loss(b, b[0])) == 0.0
    assert float(L.shape_loss(torch.zeros(1, 8))) == 0.0
    assert float(L.shape_loss(b)) > 0.0


def test_a_cold_window_starts_from_the_target_and_a_warm_one_from_its_predecessor():
    from gm_estimator.cvae.rollout import load_pretrained
    frames, _, _ = walk_scene(16, seed=3)
    opt = WindowOptimizer(load_pretrained(), EstimatorConfig.for_variant("cvae", window_frames=16, stride_frames=8))
    assert torch.equal(opt.initialise(WindowObservations.stack(frames)).beta, torch.zeros(1, 8))
    opt.shape_target = TRUE_BETA[0]
    s = opt.initialise(WindowObservations.stack(frames))
    assert torch.equal(s.beta.detach(), TRUE_BETA)


def test_a_pair_never_seen_confidently_is_left_out_and_the_rest_still_fit(skeleton):
    target = ShapeTarget(skeleton)
    conf = np.ones(33)
    conf[BLAZEPOSE_INDEX["left_ear"]] = 0.0  # no ear: the ears-above-shoulders pair is never measured
    for x in _walking_local_poses(skeleton, MIN_TARGET_FRAMES, noise_m=0.0):
        target.add(x, conf)
    d = target.median_distances()
    assert np.isnan(d[-1]) and np.isfinite(d[:-1]).all()
    assert target.beta() is not None
