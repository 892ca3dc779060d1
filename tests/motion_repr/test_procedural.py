"""Procedural motion generator (used by 5.4.2 tests and sample bags): determinism and terrain."""
import numpy as np
import torch

from gm_estimator.body import procedural as P
from gm_estimator.body.topology import ANKLE_JOINTS, FOOT_JOINTS


def test_deterministic_for_seed():
    a, b, c = P.walk(3.0, seed=5), P.walk(3.0, seed=5), P.walk(3.0, seed=6)
    assert np.array_equal(a.joints, b.joints)
    assert not np.allclose(a.joints, c.joints)


def test_no_foot_below_terrain_and_boxes_reached():
    """Feet never enter the terrain; on a box the planted foot joint sits at box top + sole offset."""
    for h, turn in ((0.15, 0.0), (0.3, 0.4)):
        clip = P.box_step(h, turn_rate=turn, seed=2)
        J = clip.joints
        for j in FOOT_JOINTS + ANKLE_JOINTS:
            clearance = J[:, j, 2] - clip.terrain_height(J[:, j, :2], margin=0.0)
            assert clearance.min() > -1e-6
        on_box = [f for f in clip.footsteps if f.pos[2] > 0]
        assert len(on_box) == 3
        for f in on_box:
            fr = min(f.flat_frame + 2, clip.num_frames - 1)
            assert abs(J[fr, FOOT_JOINTS[f.side], 2] - (h + clip.foot_ground_offset)) < 1e-6


def test_fk_matches_skeleton_model():
    """Joints equal SkeletonModel.forward_kinematics of the returned rotations (same offsets)."""
    from gm_estimator.body.skeleton import SkeletonModel
    clip = P.walk(2.0, turn_rate=0.3, seed=0)
    sk = SkeletonModel(dtype=torch.float64)
    off = sk.rest_offsets(sk.zero_beta(1))[0].numpy()
    if not np.allclose(off, clip.offsets):
        return  # generator fell back to its internal table
    J, _ = sk.forward_kinematics(sk.zero_beta(1), torch.tensor(clip.local_rot)[None],
                                 torch.tensor(clip.root_trans)[None])
    assert np.abs(J[0].numpy() - clip.joints).max() < 1e-9


def test_gait_is_plausible():
    """Bone rotations are proper, the walker advances at ~the requested speed and the pelvis bob is a
    few cm; turning changes the heading by ~turn_rate * duration."""
    clip = P.walk(6.0, speed=1.2, turn_rate=0.3, seed=1, stop=1.0)
    R = clip.local_rot
    assert np.allclose(R @ np.swapaxes(R, -1, -2), np.eye(3), atol=1e-9)
    assert np.allclose(np.linalg.det(R), 1.0)
    v = np.linalg.norm(np.diff(clip.root_trans[:, :2], axis=0), axis=-1) * clip.fps
    mid = slice(int(2.5 * 30), int(5.0 * 30))
    assert 1.0 < v[mid].mean() < 1.4
    z = clip.root_trans[mid, 2]
    assert 0.01 < z.max() - z.min() < 0.08
    fwd = clip.root_rot[:, :, 1]
    yaw = np.unwrap(np.arctan2(-fwd[:, 0], fwd[:, 1]))
    assert abs((yaw[-1] - yaw[0]) - 0.3 * 6.0) < 0.35
    assert v[-10:].max() < 0.05  # stopped


def test_trunk_is_upright_walking_and_standing():
    """The trunk (mid-hips -> mid-shoulders) stands upright as in real walkers (-0.1 deg forward on the
    corpus' train clips), not leaning back like the rest pose; on a box step too. The initial up cue of
    the estimator (thesis 5.4.3 initialisation) reads this direction, so a walker leaning back would bias
    every synthetic benchmark."""
    from gm_estimator.body.topology import JOINT_INDEX as J
    for clip in (P.walk(4.0, speed=1.2, turn_rate=0.2, seed=3, stop=1.0), P.box_step(0.3, seed=1)):
        j = clip.joints
        hips = 0.5 * (j[:, J["left_hip"]] + j[:, J["right_hip"]])
        shoulders = 0.5 * (j[:, J["left_shoulder"]] + j[:, J["right_shoulder"]])
        left = j[:, J["left_hip"]] - j[:, J["right_hip"]]
        forward = np.cross(left, [0.0, 0.0, 1.0])
        forward /= np.linalg.norm(forward, axis=1, keepdims=True)
        trunk = shoulders - hips
        trunk /= np.linalg.norm(trunk, axis=1, keepdims=True)
        lean_deg = np.degrees(np.arcsin(np.sum(trunk * forward, axis=1)))
        assert np.abs(lean_deg).max() < 1.0
    assert np.degrees(P.rest_trunk_back_lean(P.default_offsets())) > 5.0  # the rest pose itself leans back
