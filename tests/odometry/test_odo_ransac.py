"""Biased RANSAC (eq. 5.21-5.23): plain behaviour, b = 0 reproduces plain RANSAC, the bias moves the choice."""
import numpy as np

from .odo_helpers import K_mat, project, scene_points
from gm_odometry.biased_ransac import MODEL_F, MODEL_H, PoseTarget, RansacParams, run_ransac
from gm_odometry.synthetic import angle_deg, rot, rotation_angle_deg


def _two_motion_data(rng, n_a=150, n_b=90, noise=0.5):
    """Two rigid motions A (majority) and B (minority) seen in one pair: a moving object, or ambiguity."""
    K = K_mat()
    RA, tA = rot("y", 2.0), np.array([1.0, 0.0, 0.2])
    RB, tB = rot("x", -3.0) @ rot("z", 2.0), np.array([-0.2, 1.0, 0.1])
    tA, tB = tA / np.linalg.norm(tA), tB / np.linalg.norm(tB)
    XA, XB = scene_points(n_a, rng), scene_points(n_b, rng)
    pa = np.r_[project(K, np.eye(3), np.zeros(3), XA), project(K, np.eye(3), np.zeros(3), XB)]
    pb = np.r_[project(K, RA, 0.3 * tA, XA), project(K, RB, 0.3 * tB, XB)]
    pa += rng.normal(0, noise, pa.shape)
    pb += rng.normal(0, noise, pb.shape)
    return K, pa, pb, (RA, tA), (RB, tB)


def test_plain_ransac_with_outliers(correspondences, motion):
    pa, pb = correspondences
    rng = np.random.default_rng(5)
    pa = pa + rng.normal(0, 0.5, pa.shape)
    pb = pb + rng.normal(0, 0.5, pb.shape)
    out = rng.random(len(pa)) < 0.3
    pb[out] = rng.uniform([0, 0], [540, 960], (out.sum(), 2))
    r = run_ransac(MODEL_F, pa, pb, K_mat(), RansacParams(), seed=1)
    assert rotation_angle_deg(r.R, motion[0]) < 0.2 and angle_deg(r.t, motion[1]) < 3.0
    assert (r.inliers & out).sum() <= 3 and (r.inliers & ~out).sum() > 0.9 * (~out).sum()


def test_b_zero_reproduces_plain_exactly():
    K, pa, pb, (RA, tA), (RB, tB) = _two_motion_data(np.random.default_rng(6))
    p = RansacParams()
    for model in (MODEL_F, MODEL_H):
        plain = run_ransac(model, pa, pb, K, p, seed=11)
        zero = run_ransac(model, pa, pb, K, p, seed=11, target=PoseTarget(RB, tB), bias_weight=0.0)
        assert np.array_equal(plain.M, zero.M) and np.array_equal(plain.inliers, zero.inliers)
        assert plain.score == zero.score and plain.chosen == zero.chosen
        again = run_ransac(model, pa, pb, K, p, seed=11)
        assert np.array_equal(plain.M, again.M)           # same seed -> same result


def test_bias_moves_chosen_hypothesis_as_specified():
    K, pa, pb, (RA, tA), (RB, tB) = _two_motion_data(np.random.default_rng(7))
    p = RansacParams(min_iterations=256)
    plain = run_ransac(MODEL_F, pa, pb, K, p, seed=3)
    assert rotation_angle_deg(plain.R, RA) < 0.3 and angle_deg(plain.t, tA) < 3   # majority motion
    b = 1000.0
    biased = run_ransac(MODEL_F, pa, pb, K, p, seed=3, target=PoseTarget(RB, tB), bias_weight=b)
    # The same hypothesis set is scored; the choice is argmin d_rep + b * d_cVAE (eq. 5.23) ...
    n = plain.n_hypotheses
    assert np.array_equal(biased.hyp_d_rep[:n], plain.hyp_d_rep)    # + target-guided ones appended
    assert biased.n_hypotheses in (n + 1, n + 2)
    s_rt = p.s_rt
    assert biased.chosen == int(np.argmin(biased.hyp_d_rep + b * biased.hyp_d_cvae))
    # ... and with a strong bias the result follows the minority motion B, the target.
    assert rotation_angle_deg(biased.R, RB) < 0.5 and angle_deg(biased.t, tB) < 5
    assert biased.d_cvae < 0.1 and np.isclose(biased.score, biased.d_rep + b * biased.d_cvae)
    # A weak bias does not override the data.
    weak = run_ransac(MODEL_F, pa, pb, K, p, seed=3, target=PoseTarget(RB, tB), bias_weight=1.0)
    assert rotation_angle_deg(weak.R, RA) < 0.3
    assert s_rt == 2.0


def test_bias_in_homography_model():
    rng = np.random.default_rng(8)
    K = K_mat()
    RA, RB = rot("y", 2.0), rot("x", -2.5)
    pa = rng.uniform([0, 0], [540, 960], (200, 2))
    Hs = [K @ R @ np.linalg.inv(K) for R in (RA, RB)]
    x = np.c_[pa, np.ones(200)]
    pb = np.where(np.arange(200)[:, None] < 130, (x @ Hs[0].T)[:, :2] / (x @ Hs[0].T)[:, 2:],
                  (x @ Hs[1].T)[:, :2] / (x @ Hs[1].T)[:, 2:]) + rng.normal(0, 0.3, (200, 2))
    plain = run_ransac(MODEL_H, pa, pb, K, RansacParams(), seed=2)
    assert plain.t is None and rotation_angle_deg(plain.R, RA) < 0.1
    biased = run_ransac(MODEL_H, pa, pb, K, RansacParams(), seed=2, target=PoseTarget(RB, None),
                        bias_weight=1000.0)
    assert rotation_angle_deg(biased.R, RB) < 0.1
