"""Rotation helpers (used everywhere: 6D decoder outputs, yaw for egocentrization, thesis 3.3.3)."""
import math

import torch

from gm_estimator.body import rotations as R

torch.manual_seed(0)


def test_axis_angle_round_trip():
    aa = torch.randn(500, 3, dtype=torch.float64)
    aa = aa / aa.norm(dim=-1, keepdim=True) * torch.rand(500, 1, dtype=torch.float64) * (math.pi - 1e-3)
    assert torch.allclose(R.matrix_to_axis_angle(R.axis_angle_to_matrix(aa)), aa, atol=1e-8)


def test_axis_angle_matrix_is_rotation():
    M = R.axis_angle_to_matrix(torch.randn(100, 3) * 3)
    assert torch.allclose(M.transpose(-1, -2) @ M, torch.eye(3).expand(100, 3, 3), atol=1e-5)
    assert torch.allclose(torch.det(M), torch.ones(100), atol=1e-5)


def test_axis_angle_gradient_finite_at_identity():
    aa = torch.zeros(3, requires_grad=True)
    (R.axis_angle_to_matrix(aa) @ torch.tensor([1.0, 2.0, 3.0])).sum().backward()
    assert torch.isfinite(aa.grad).all()


def test_rot6d_round_trip_and_gram_schmidt():
    M = R.axis_angle_to_matrix(torch.randn(100, 3))
    assert torch.allclose(R.rot6d_to_matrix(R.matrix_to_rot6d(M)), M, atol=1e-5)
    N = R.rot6d_to_matrix(torch.randn(100, 6))
    assert torch.allclose(torch.det(N), torch.ones(100), atol=1e-5)


def test_quaternion_round_trip_near_pi():
    aa = torch.tensor([[math.pi - 1e-6, 0, 0], [0, 0, math.pi], [1e-9, 0, 0]], dtype=torch.float64)
    M = R.axis_angle_to_matrix(aa)
    assert torch.allclose(R.quaternion_to_matrix(R.matrix_to_quaternion(M)), M, atol=1e-6)


def test_yaw_of_pure_yaw_and_remove_yaw():
    a = torch.rand(50) * 6 - 3
    assert torch.allclose(R.yaw_angle(R.rot_z(a)), a, atol=1e-5)
    tilt = R.axis_angle_to_matrix(torch.tensor([0.3, 0.0, 0.0]))  # pitch about x keeps yaw 0
    M = R.rot_z(a) @ tilt
    assert torch.allclose(R.yaw_angle(M), a, atol=1e-5)
    assert torch.allclose(R.remove_yaw(M), tilt.expand(50, 3, 3), atol=1e-5)


def test_rotation_between_and_slerp():
    a, b = torch.randn(100, 3), torch.randn(100, 3)
    v = (R.rotation_between(a, b) @ a[..., None])[..., 0]
    assert torch.allclose(v / v.norm(dim=-1, keepdim=True), b / b.norm(dim=-1, keepdim=True), atol=1e-5)
    q0 = R.matrix_to_quaternion(torch.eye(3))
    q1 = R.matrix_to_quaternion(R.rot_z(torch.tensor(1.0)))
    mid = R.quaternion_to_matrix(R.slerp_quaternion(q0, q1, torch.tensor(0.5)))
    assert torch.allclose(R.yaw_angle(mid), torch.tensor(0.5), atol=1e-6)


def test_orthonormalize_rot6d_is_the_6d_of_the_gram_schmidt_matrix_without_building_it():
    d6 = torch.randn(50, 24, 6, generator=torch.Generator().manual_seed(3))
    assert torch.equal(R.orthonormalize_rot6d(d6), R.matrix_to_rot6d(R.rot6d_to_matrix(d6)))
