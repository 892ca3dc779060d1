"""Skeleton -> BlazePose 33 regressor sanity (DESIGN: L_P compares joint positions)."""
import torch

from gm_estimator.body.keypoints import BLAZEPOSE_JOINT_PAIRS, blazepose_from_skeleton
from gm_estimator.body.rotations import axis_angle_to_matrix, rot_z
from gm_estimator.body.skeleton import SkeletonModel
from gm_estimator.body.topology import BLAZEPOSE_INDEX as B, JOINT_INDEX as J, NUM_JOINTS

torch.manual_seed(0)
MODEL = SkeletonModel()


def _pose(yaw: float, T: int = 1, noise: float = 0.0):
    rot = axis_angle_to_matrix(noise * torch.randn(1, T, NUM_JOINTS, 3))
    rot[:, :, 0] = rot_z(torch.tensor(yaw)) @ rot[:, :, 0]
    return MODEL.forward_kinematics(MODEL.zero_beta(), rot, torch.zeros(1, T, 3))


def test_direct_landmarks_are_joints():
    joints, grot = _pose(0.7, T=4, noise=0.3)
    kp = blazepose_from_skeleton(joints, grot)
    assert kp.shape == (1, 4, 33, 3)
    for lm, j in BLAZEPOSE_JOINT_PAIRS:
        assert torch.allclose(kp[..., lm, :], joints[..., j, :])
    assert len(BLAZEPOSE_JOINT_PAIRS) == 12


def test_nose_in_front_of_head_in_facing_direction():
    for yaw in (0.0, 1.0, 2.5, -2.0):
        joints, grot = _pose(yaw)
        kp = blazepose_from_skeleton(joints, grot)[0, 0]
        facing = rot_z(torch.tensor(yaw)) @ torch.tensor([0.0, 1.0, 0.0])
        d = kp[B["nose"]] - joints[0, 0, J["head"]]
        assert (d @ facing) > 0.08
        # left ear on the body's left: left = up x facing (= -x at rest)
        left = torch.linalg.cross(torch.tensor([0.0, 0.0, 1.0]), facing)
        assert ((kp[B["left_ear"]] - kp[B["right_ear"]]) @ left) > 0.1


def test_heels_behind_and_toes_in_front_of_ankles():
    joints, grot = _pose(0.0)
    kp = blazepose_from_skeleton(joints, grot)[0, 0]
    for s in ("left", "right"):
        ank = joints[0, 0, J[f"{s}_ankle"]]
        assert kp[B[f"{s}_heel"], 1] < ank[1] < kp[B[f"{s}_foot_index"], 1]
        assert kp[B[f"{s}_heel"], 2] < ank[2]


def test_offsets_scale_with_body_size():
    joints, grot = _pose(0.3)
    kp1 = blazepose_from_skeleton(joints, grot)
    kp2 = blazepose_from_skeleton(2.0 * joints, grot)  # inferred scale
    assert torch.allclose(kp2, 2.0 * kp1, atol=1e-5)
    assert torch.allclose(blazepose_from_skeleton(2.0 * joints, grot, height=2 * 1.72), kp2, atol=1e-5)
