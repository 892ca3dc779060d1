"""Eight-point F, E = C^T F C, decomposition with cheirality, homography rotation, quaternions."""
import numpy as np

from .odo_helpers import K_mat, project, scene_points
from gm_odometry.eight_point import (decompose_essential, eight_point, essential_from_fundamental,
                                     essential_from_pose, rays, sampson_sq)
from gm_odometry.homography import homography_dlt, rotation_from_homography, transfer_sq
from gm_estimator.geometry import matrix_to_quat, quat_to_matrix
from gm_odometry.synthetic import angle_deg, rot, rotation_angle_deg


def _pose_from(pa, pb, K, F):
    E = essential_from_fundamental(F, K)
    R, t, nf = decompose_essential(E[None], rays(pa, K), rays(pb, K))
    return R[0], t[0], int(nf[0])


def test_eight_point_noise_free_exact(correspondences, motion):
    pa, pb = correspondences
    K = K_mat()
    F = eight_point(pa, pb)
    assert np.abs(sampson_sq(F, pa, pb)).max() < 1e-8
    R, t, nf = _pose_from(pa, pb, K, F)
    assert nf == len(pa)                      # cheirality: all points in front of both cameras
    assert np.allclose(R, motion[0], atol=1e-7)
    assert np.allclose(t, motion[1], atol=1e-7)


def test_minimal_samples_batched_exact(correspondences):
    pa, pb = correspondences
    rng = np.random.default_rng(0)
    idx = np.stack([rng.choice(len(pa), 8, replace=False) for _ in range(16)])
    F = eight_point(pa[idx], pb[idx])
    assert F.shape == (16, 3, 3)
    err = sampson_sq(F, pa, pb)             # (16, N): every minimal F explains all noise-free points
    assert np.median(err) < 1e-6


def test_eight_point_noisy_close(correspondences, motion):
    pa, pb = correspondences
    rng = np.random.default_rng(2)
    pa = pa + rng.normal(0, 0.5, pa.shape)
    pb = pb + rng.normal(0, 0.5, pb.shape)
    R, t, _ = _pose_from(pa, pb, K_mat(), eight_point(pa, pb))
    assert rotation_angle_deg(R, motion[0]) < 0.2
    assert angle_deg(t, motion[1]) < 3.0


def test_decomposition_picks_cheiral_solution(motion):
    R, t = motion
    rng = np.random.default_rng(3)
    X = scene_points(50, rng)
    ra, rb = X / X[:, 2:3], (X @ R.T + t) / (X @ R.T + t)[:, 2:3]
    for sign in (1.0, -1.0):                  # E is defined up to sign; the decomposition must not care
        Rh, th, nf = decompose_essential(sign * essential_from_pose(R, t)[None], ra, rb)
        assert np.allclose(Rh[0], R, atol=1e-9) and np.allclose(th[0], t, atol=1e-9) and nf[0] == 50


def test_homography_rotation_exact():
    K = K_mat()
    R = rot("y", 3.0) @ rot("x", 1.0)
    rng = np.random.default_rng(4)
    pa = rng.uniform([0, 0], [540, 960], (60, 2))
    x = np.c_[pa, np.ones(60)] @ (K @ R @ np.linalg.inv(K)).T
    pb = x[:, :2] / x[:, 2:3]
    H = homography_dlt(pa, pb)
    assert transfer_sq(H, pa, pb).max() < 1e-10
    assert rotation_angle_deg(rotation_from_homography(H, K), R) < 1e-6


def test_quaternion_roundtrip():
    for R in (np.eye(3), rot("x", 179.0), rot("y", -90.0) @ rot("z", 33.0)):
        q = matrix_to_quat(R)
        assert abs(np.linalg.norm(q) - 1) < 1e-12 and q[3] >= 0
        assert np.allclose(quat_to_matrix(q), R, atol=1e-12)


def test_singular_homography_hypothesis_has_infinite_error_not_an_exception():
    """A degenerate minimal sample (collinear points) gives a rank-2 H; RANSAC must score it, not crash.
    Regression: frame 14 of bags/sample raised LinAlgError('Singular matrix') inside the node."""
    rng = np.random.default_rng(0)
    pa = rng.uniform(0, 500, (20, 2))
    H_ok = np.array([[1.0, 0.01, 3.0], [0.0, 1.0, -2.0], [0.0, 0.0, 1.0]])
    H_rank2 = np.array([[1.0, 2.0, 3.0], [2.0, 4.0, 6.0], [0.0, 0.0, 1.0]])
    pb = pa + np.array([3.0, -2.0])
    err = transfer_sq(np.stack([H_ok, H_rank2]), pa, pb)
    assert np.isfinite(err[0]).all() and np.isinf(err[1]).all()
    assert np.isinf(transfer_sq(H_rank2, pa, pb)).all()
