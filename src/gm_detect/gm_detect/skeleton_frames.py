"""Global joint rotations recovered from joint positions, for the simulated detector.

gm_msgs/GroundTruthBody carries world joint positions (24, 3) but not joint rotations,
while ``gm_estimator.body.keypoints.blazepose_from_skeleton`` needs the global rotation of
the head, hand and ankle frames to place face, finger and heel landmarks. Positions
determine rotations only partly, so this module estimates them from the rest pose
(:class:`gm_estimator.body.skeleton.SkeletonModel`), since ``FK`` gives
``p_child - p_j = R_j @ rest_offset_child``:

* joints with two or more children (pelvis, spine3): Kabsch fit of the rest child offsets
  to the posed ones (exact up to bone-length differences);
* joints with one child: the parent's rotation followed by the smallest rotation taking the
  rest bone direction (as the parent carries it) onto the posed one (twist about the bone is
  unobservable and taken as zero);
* leaves (head, hands, feet): the parent's rotation (local rotation identity).

Consequence: head yaw relative to the neck and hand twist are not reproduced; face and hand
landmarks can be a few cm off where the true motion has them. Exact rotations would need a
rotations field in GroundTruthBody.
"""
from __future__ import annotations

import functools

import numpy as np

from gm_estimator.body.topology import NUM_JOINTS, PARENTS

__all__ = ["global_rotations_from_joints", "rest_offsets", "SkeletonLandmarks"]

_CHILDREN = tuple(tuple(c for c in range(NUM_JOINTS) if PARENTS[c] == j) for j in range(NUM_JOINTS))
_EPS = 1e-9


@functools.lru_cache(maxsize=64)
def _rest_offsets_cached(beta: tuple[float, ...] | None) -> np.ndarray:
    import torch

    from gm_estimator.body.skeleton import SkeletonModel

    m = SkeletonModel(dtype=torch.float64)
    b = m.zero_beta() if beta is None else torch.tensor([beta], dtype=torch.float64)
    return m.rest_offsets(b)[0].numpy()


def rest_offsets(beta=None) -> np.ndarray:
    """(24, 3) rest offsets (joint from parent, m) of the skeleton with shape ``beta`` (K,);
    None, or a length that does not fit the shape space, gives the mean body."""
    if beta is not None and len(beta):
        try:
            return _rest_offsets_cached(tuple(float(x) for x in beta))
        except (RuntimeError, ValueError):  # K differs from the shape space
            pass
    return _rest_offsets_cached(None)


def _kabsch(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rotation R minimising sum |R a_i - b_i|^2; a, b (n, 3)."""
    u, _, vt = np.linalg.svd(a.T @ b)
    d = np.sign(np.linalg.det(vt.T @ u.T)) or 1.0
    return vt.T @ np.diag([1.0, 1.0, d]) @ u.T


def _align(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Smallest rotation taking direction a onto direction b (3,)."""
    a = a / max(np.linalg.norm(a), _EPS)
    b = b / max(np.linalg.norm(b), _EPS)
    v, c = np.cross(a, b), float(np.dot(a, b))
    if c < -1.0 + 1e-9:  # opposite: half turn about any axis perpendicular to a
        axis = np.cross(a, [1.0, 0, 0])
        if np.linalg.norm(axis) < 1e-6:
            axis = np.cross(a, [0, 1.0, 0])
        axis /= np.linalg.norm(axis)
        return 2.0 * np.outer(axis, axis) - np.eye(3)
    vx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + vx + vx @ vx / (1.0 + c)


def global_rotations_from_joints(joints: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """(24, 3) posed joints + (24, 3) rest offsets -> (24, 3, 3) estimated global rotations."""
    joints = np.asarray(joints, np.float64)
    R = np.zeros((NUM_JOINTS, 3, 3))
    for j in range(NUM_JOINTS):  # parents precede children in the SMPL order
        kids = _CHILDREN[j]
        parent_R = np.eye(3) if PARENTS[j] < 0 else R[PARENTS[j]]
        if len(kids) >= 2:
            R[j] = _kabsch(offsets[list(kids)], joints[list(kids)] - joints[j])
        elif len(kids) == 1:
            k = kids[0]
            R[j] = _align(parent_R @ offsets[k], joints[k] - joints[j]) @ parent_R
        else:
            R[j] = parent_R
    return R


class SkeletonLandmarks:
    """Callable ``(joints (24, 3), beta (K,) | None, height_m | None) -> (33, 3)`` world landmarks,
    via ``gm_estimator.body.keypoints.blazepose_from_skeleton`` and the estimated rotations."""

    def __init__(self):
        from gm_estimator.body.keypoints import blazepose_from_skeleton  # raises if absent

        self._fn = blazepose_from_skeleton

    def __call__(self, joints, beta=None, height_m=None) -> np.ndarray:
        import torch

        joints = np.asarray(joints, np.float64).reshape(NUM_JOINTS, 3)
        rot = global_rotations_from_joints(joints, rest_offsets(beta))
        h = float(height_m) if height_m is not None and height_m > 0 else None
        out = self._fn(torch.from_numpy(joints), torch.from_numpy(rot), h)
        return out.detach().numpy()
