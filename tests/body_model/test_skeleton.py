"""Skeleton body model: FK, constant bones, HN-SMPL height normalisation (thesis 4.3.1)."""
import math

import pytest
import torch

from gm_estimator.body.rotations import axis_angle_to_matrix, rot_z
from gm_estimator.body.skeleton import DEFAULT_HEIGHT_M, SkeletonModel
from gm_estimator.body.topology import JOINT_INDEX as J, NUM_JOINTS, PARENTS

torch.manual_seed(0)


@pytest.fixture(scope="module")
def model():
    return SkeletonModel(dtype=torch.float64)


def _identity(B=1, T=1):
    return torch.eye(3, dtype=torch.float64).expand(B, T, NUM_JOINTS, 3, 3).clone()


def test_rest_pose_orientation(model):
    """Rest: along +z, facing +y, left side at -x (right-handed world, real body)."""
    j = model.rest_joints(model.zero_beta())[0]
    assert j[J["head"], 2] > 0.4 and j[J["left_ankle"], 2] < -0.7
    assert j[J["left_hip"], 0] < 0 < j[J["right_hip"], 0]
    assert j[J["left_wrist"], 0] < -0.5  # T-pose arms
    assert (j[J["left_foot"], 1] - j[J["left_ankle"], 1]) > 0.05  # toes point forward (+y)


def test_fk_identity_root_translation(model):
    beta = model.zero_beta()
    t = torch.tensor([[[1.0, 2.0, 3.0]]], dtype=torch.float64)
    joints, grot = model.forward_kinematics(beta, _identity(), t)
    assert torch.allclose(joints[0, 0], model.rest_joints(beta)[0] + t[0, 0])
    assert torch.allclose(grot, _identity())


def test_fk_root_yaw_rotates_whole_body(model):
    """Root local_rot = rot_z(90 deg): every joint (x, y) -> (-y, x) about the pelvis."""
    beta = model.zero_beta()
    rot = _identity()
    rot[0, 0, 0] = rot_z(torch.tensor(math.pi / 2, dtype=torch.float64))
    joints, _ = model.forward_kinematics(beta, rot, torch.zeros(1, 1, 3, dtype=torch.float64))
    rest = model.rest_joints(beta)[0]
    expect = torch.stack([-rest[:, 1], rest[:, 0], rest[:, 2]], -1)
    assert torch.allclose(joints[0, 0], expect, atol=1e-12)


def test_fk_elbow_bend_hand_computed(model):
    """Bend the left elbow 90 deg about +z: wrist = elbow + Rz(90) @ rest offset of the wrist."""
    beta = model.zero_beta()
    rot = _identity()
    Rz = rot_z(torch.tensor(math.pi / 2, dtype=torch.float64))
    rot[0, 0, J["left_elbow"]] = Rz
    joints, _ = model.forward_kinematics(beta, rot, torch.zeros(1, 1, 3, dtype=torch.float64))
    off = model.rest_offsets(beta)[0]
    elbow = model.rest_joints(beta)[0, J["left_elbow"]]
    assert torch.allclose(joints[0, 0, J["left_elbow"]], elbow)
    assert torch.allclose(joints[0, 0, J["left_wrist"]], elbow + Rz @ off[J["left_wrist"]])
    assert torch.allclose(joints[0, 0, J["left_hand"]], elbow + Rz @ (off[J["left_wrist"]] + off[J["left_hand"]]))


def test_bone_lengths_constant_over_time(model):
    B, T = 3, 20
    beta = torch.randn(B, model.num_betas, dtype=torch.float64)
    rot = axis_angle_to_matrix(torch.randn(B, T, NUM_JOINTS, 3, dtype=torch.float64))
    joints, _ = model.forward_kinematics(beta, rot, torch.randn(B, T, 3, dtype=torch.float64))
    L = torch.stack([(joints[..., j, :] - joints[..., PARENTS[j], :]).norm(dim=-1) for j in range(1, NUM_JOINTS)], -1)
    assert torch.allclose(L, model.bone_lengths(beta)[:, None, 1:].expand_as(L), atol=1e-10)


def test_height_normalised_for_random_shapes(model):
    """HN-SMPL (4.3.1): beta changes proportions, not stature; explicit height rescales."""
    beta = 2.0 * torch.randn(64, model.num_betas, dtype=torch.float64)
    assert torch.allclose(model.height(beta), torch.full((64,), DEFAULT_HEIGHT_M, dtype=torch.float64))
    h = torch.linspace(1.5, 2.0, 64, dtype=torch.float64)
    assert torch.allclose(model.height(beta, h), h)
    ratio = model.bone_lengths(beta, h) / model.bone_lengths(beta)
    assert torch.allclose(ratio[:, 1:], (h / DEFAULT_HEIGHT_M)[:, None].expand(-1, NUM_JOINTS - 1))
    assert (model.bone_lengths(beta)[:, 1:].std(0) > 1e-4).all()  # proportions do vary


def test_fk_differentiable(model):
    beta = torch.zeros(1, model.num_betas, dtype=torch.float64, requires_grad=True)
    aa = torch.zeros(1, 2, NUM_JOINTS, 3, dtype=torch.float64, requires_grad=True)
    joints, _ = model.forward_kinematics(beta, axis_angle_to_matrix(aa), torch.zeros(1, 2, 3, dtype=torch.float64))
    joints[..., J["left_hand"], :].sum().backward()
    assert beta.grad.abs().sum() > 0 and aa.grad.abs().sum() > 0
