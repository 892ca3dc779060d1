"""The one mapping skeleton -> 33 BlazePose landmarks (docs/CONVENTIONS.md).

``blazepose_from_skeleton(joints, global_rot, height=None) -> (..., 33, 3)``. Twelve
landmarks are body joints (:data:`BLAZEPOSE_JOINT_PAIRS`, for losses); the others are
fixed offsets in a joint's frame (face: head frame; hands: hand frame; heels: ankle frame)
or an extension of the foot bone (foot_index). Offsets are for a 1.72 m body, expressed in
the rest frame (x = the body's right, y = forward, z = up; the rest pose's left side is at
-x) and scale with the body. Definitions (left side; the right side mirrors x):

* nose: nose tip, 11 cm in front of / 4.5 cm above the head joint (skull base);
* left_eye_inner / left_eye / left_eye_outer: inner corner, centre, outer corner of the
  eye, 1.5 / 3.2 / 4.5 cm to the left, ~8.5 cm forward, 8 cm up;
* left_ear: ear canal, 7.5 cm to the left, 6 cm up, level with the head joint;
* mouth_left: mouth corner, 2.5 cm left, 9 cm forward, 1 cm up;
* left_shoulder/elbow/wrist, left_hip/knee/ankle: the skeleton joints themselves;
* left_index / left_pinky: index / little-finger knuckles, offsets from the hand joint
  (middle knuckles) in the hand frame (T-pose palm down, thumb forward);
* left_thumb: thumb tip, 3 cm back towards the wrist, 4.5 cm forward, 1 cm down from the hand joint;
* left_heel: back of the heel, 5 cm behind and 5 cm below the ankle, in the ankle frame;
* left_foot_index: big-toe tip, the ankle -> foot(ball) bone extended by 40 %.
"""

from __future__ import annotations

import torch

from .skeleton import DEFAULT_HEIGHT_M
from .topology import BLAZEPOSE_INDEX, BLAZEPOSE_NAMES, JOINT_INDEX, NUM_BLAZEPOSE

BLAZEPOSE_JOINT_PAIRS: tuple[tuple[int, int], ...] = tuple(
    (BLAZEPOSE_INDEX[f"{s}_{p}"], JOINT_INDEX[f"{s}_{p}"])
    for p in ("shoulder", "elbow", "wrist", "hip", "knee", "ankle") for s in ("left", "right")
)
"""(BlazePose landmark index, skeleton joint index) pairs that are the same body point."""

FOOT_INDEX_EXTENSION = 0.4
"""foot_index = foot + FOOT_INDEX_EXTENSION * (foot - ankle): the ball-to-toe-tip distance is
~40 % of ankle-to-ball."""

# (landmark stem, joint stem, offset for the LEFT side [m, 1.72 m body, rest frame]).
# A "stem" without side is a midline landmark/joint.
_LEFT_OFFSETS: tuple[tuple[str, str, tuple[float, float, float]], ...] = (
    ("eye_inner", "head", (-0.015, 0.090, 0.080)),
    ("eye", "head", (-0.032, 0.085, 0.080)),
    ("eye_outer", "head", (-0.045, 0.075, 0.080)),
    ("ear", "head", (-0.075, 0.000, 0.060)),
    ("mouth", "head", (-0.025, 0.090, 0.010)),
    ("index", "hand", (0.000, 0.020, 0.000)),
    ("pinky", "hand", (0.010, -0.035, 0.000)),
    ("thumb", "hand", (0.030, 0.045, -0.010)),
    ("heel", "ankle", (0.000, -0.050, -0.050)),
)
_NOSE_OFFSET = (0.0, 0.110, 0.045)


def _build_tables():
    lm, jt, off = [BLAZEPOSE_INDEX["nose"]], [JOINT_INDEX["head"]], [_NOSE_OFFSET]
    for stem, joint, (x, y, z) in _LEFT_OFFSETS:
        for side, sx in (("left", 1.0), ("right", -1.0)):
            name = f"mouth_{side}" if stem == "mouth" else f"{side}_{stem}"
            lm.append(BLAZEPOSE_INDEX[name])
            jt.append(JOINT_INDEX["head"] if joint == "head" else JOINT_INDEX[f"{side}_{joint}"])
            off.append((sx * x, y, z))
    return tuple(lm), tuple(jt), tuple(off)


_OFF_LANDMARKS, _OFF_JOINTS, _OFF_VALUES = _build_tables()
_FOOT_INDEX = tuple((BLAZEPOSE_INDEX[f"{s}_foot_index"], JOINT_INDEX[f"{s}_foot"], JOINT_INDEX[f"{s}_ankle"])
                    for s in ("left", "right"))
assert len(set(_OFF_LANDMARKS) | {p[0] for p in BLAZEPOSE_JOINT_PAIRS} | {f[0] for f in _FOOT_INDEX}) == NUM_BLAZEPOSE

# Leg + spine chain used to infer the body scale from the joints themselves (pose invariant).
_SCALE_BONES = tuple((JOINT_INDEX[a], JOINT_INDEX[b]) for a, b in (
    ("left_hip", "left_knee"), ("left_knee", "left_ankle"), ("right_hip", "right_knee"),
    ("right_knee", "right_ankle"), ("pelvis", "spine1"), ("spine1", "spine2"), ("spine2", "spine3"),
    ("spine3", "neck"), ("neck", "head")))
_REF_CHAIN_M: float | None = None


def _ref_chain() -> float:
    """Length of _SCALE_BONES on the mean 1.72 m skeleton (computed once)."""
    global _REF_CHAIN_M
    if _REF_CHAIN_M is None:
        from .skeleton import SkeletonModel
        m = SkeletonModel()
        j = m.rest_joints(m.zero_beta())[0]
        _REF_CHAIN_M = float(sum((j[a] - j[b]).norm() for a, b in _SCALE_BONES))
    return _REF_CHAIN_M


def body_scale(joints: torch.Tensor) -> torch.Tensor:
    """(..., 24, 3) -> (...) size relative to the mean 1.72 m body, from leg and spine bone lengths."""
    chain = sum((joints[..., a, :] - joints[..., b, :]).norm(dim=-1) for a, b in _SCALE_BONES)
    return chain / _ref_chain()


def blazepose_from_skeleton(joints: torch.Tensor, global_rot: torch.Tensor,
                            height: torch.Tensor | float | None = None) -> torch.Tensor:
    """Skeleton -> BlazePose 33 landmarks in the same frame and units as ``joints``.

    joints (..., 24, 3), global_rot (..., 24, 3, 3) (from SkeletonModel.forward_kinematics);
    height [m] (scalar or (...)) sets the size of the offsets (height / 1.72); None infers
    it from the joints (:func:`body_scale`). Returns (..., 33, 3). Differentiable.
    """
    if height is None:
        s = body_scale(joints)
    else:
        s = torch.as_tensor(height, dtype=joints.dtype, device=joints.device) / DEFAULT_HEIGHT_M
    s = s.expand(joints.shape[:-2])[..., None, None]
    out = joints.new_zeros(joints.shape[:-2] + (NUM_BLAZEPOSE, 3))
    lm_d, j_d = zip(*[(a, b) for a, b in BLAZEPOSE_JOINT_PAIRS])
    out[..., list(lm_d), :] = joints[..., list(j_d), :]
    off = torch.tensor(_OFF_VALUES, dtype=joints.dtype, device=joints.device) * s  # (..., n, 3)
    jj = list(_OFF_JOINTS)
    out[..., list(_OFF_LANDMARKS), :] = joints[..., jj, :] + (global_rot[..., jj, :, :] @ off[..., None])[..., 0]
    for lm, foot, ankle in _FOOT_INDEX:
        out[..., lm, :] = joints[..., foot, :] + FOOT_INDEX_EXTENSION * (joints[..., foot, :] - joints[..., ankle, :])
    return out


__all__ = ["BLAZEPOSE_JOINT_PAIRS", "BLAZEPOSE_NAMES", "blazepose_from_skeleton", "body_scale", "FOOT_INDEX_EXTENSION"]
