"""Joint rotations recovered from positions (for the simulated detector's landmarks)."""
import numpy as np
import pytest
import torch

from gm_detect.skeleton_frames import SkeletonLandmarks, global_rotations_from_joints, rest_offsets
from gm_estimator.body.skeleton import SkeletonModel
from gm_estimator.body.topology import JOINT_INDEX, NUM_JOINTS


def _rot(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


def _fk(local):
    m = SkeletonModel(dtype=torch.float64)
    j, g = m.forward_kinematics(m.zero_beta(), torch.from_numpy(local)[None, None],
                                torch.tensor([[[0.3, -0.2, 1.0]]], dtype=torch.float64))
    return j[0, 0].numpy(), g[0, 0].numpy()


def test_rigid_body_rotation_is_recovered_exactly():
    local = np.tile(np.eye(3), (NUM_JOINTS, 1, 1))
    local[0] = _rot([0.3, 0.2, 1.0], 1.1)
    joints, g = _fk(local)
    est = global_rotations_from_joints(joints, rest_offsets())
    np.testing.assert_allclose(est, g, atol=1e-9)


def test_posed_body_branching_joints_exact_and_landmarks_close():
    rng = np.random.default_rng(0)
    local = np.stack([_rot(rng.normal(size=3), rng.uniform(0, 0.5)) for _ in range(NUM_JOINTS)])
    joints, g = _fk(local)
    est = global_rotations_from_joints(joints, rest_offsets())
    for name in ("pelvis", "spine3"):
        np.testing.assert_allclose(est[JOINT_INDEX[name]], g[JOINT_INDEX[name]], atol=1e-9)
    # every estimated rotation is a proper rotation
    np.testing.assert_allclose(est @ est.transpose(0, 2, 1), np.tile(np.eye(3), (NUM_JOINTS, 1, 1)),
                               atol=1e-9)
    assert np.allclose(np.linalg.det(est), 1.0)
    pytest.importorskip("gm_estimator.body.keypoints")
    from gm_estimator.body.keypoints import blazepose_from_skeleton

    true = blazepose_from_skeleton(torch.from_numpy(joints), torch.from_numpy(g)).numpy()
    got = SkeletonLandmarks()(joints, None, None)
    err = np.linalg.norm(got - true, axis=1)
    assert err.max() < 0.08 and np.median(err) < 0.01  # twist is unobservable: cm, not dm
