"""Joint rotations and body shape for the regressed joint positions (mode ``static_unknown``).

The static-camera regressor (thesis 4.4) outputs joint *positions*; the thesis' network regresses SMPL
angles and an HN-SMPL shape instead. ``gm_msgs/GlobalEstimate`` carries rotations and a shape too (BVH export,
reports), so they are derived here, deterministically and without optimisation:

* **beta**: the skeleton's shape fitted (``body.retarget.fit_beta``) to the median bone lengths of the
  sequence's detected frames along the mean body's rest directions; the body stays height-normalised
  (1.72 m, thesis 4.3.1), like the regressor's output.
* **rotations**: per frame, in parent order, each joint's global rotation is its parent's turned by the
  minimal swing that points the rest bone at the regressed child joint (one child), or the Kabsch rotation
  of all rest child bones onto the regressed ones (pelvis, spine3: three children). Leaves (head, feet,
  hands) keep their parent's rotation. The twist about a bone is therefore inherited from its parent, not
  observed. ``local_rot[:, 0]`` is the pelvis orientation in world (the rest pose faces +y).
  Forward kinematics of (beta, local_rot, root) reproduces the joints up to the per-frame bone-length
  differences of the regression (:func:`fk_error_m`).
* **no foot contacts**: thresholding the regressed foot speed (thesis eq. 5.6) agreed with the true
  contacts on only 46-60 % of frames of a procedural walk (the per-frame regression jitters by more than
  c_fc = 0.3 m/s even after smoothing), so the static mode publishes no contact estimate (NaN).

Frames and units as in :mod:`gm_estimator.static_camera` (world = the ground-camera frame G, z up, metres).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from ..body.retarget import CHILDREN, fit_beta, measure_lengths
from ..body.rotations import project_to_rotation, rotation_between
from ..body.skeleton import SkeletonModel, global_to_local
from ..body.topology import NUM_JOINTS, PARENTS

@dataclass
class Articulation:
    """beta (K,); global_rot and local_rot (T, 24, 3, 3) (local: parent-relative, [0] = pelvis in world);
    rest_offsets (24, 3) [m] of the fitted body at 1.72 m."""

    beta: np.ndarray
    global_rot: np.ndarray
    local_rot: np.ndarray
    rest_offsets: np.ndarray


def fit_shape(joints: np.ndarray, valid: np.ndarray, skeleton: SkeletonModel) -> tuple[np.ndarray, np.ndarray]:
    """beta (K,) and rest offsets (24, 3) [m, 1.72 m body] from the median bone lengths of the valid frames.

    joints (T, 24, 3) [m]; valid (T,) bool (at least one True)."""
    valid = np.asarray(valid, bool)
    if not valid.any():
        raise ValueError("fit_shape needs at least one valid frame")
    lengths = measure_lengths(np.asarray(joints, np.float64)[valid])
    offsets = skeleton.directions.double().numpy() * lengths[:, None]
    beta, _ = fit_beta(skeleton, offsets, lengths)
    rest = skeleton.rest_offsets(torch.as_tensor(beta, dtype=skeleton.mean_offsets.dtype)[None])[0]
    return beta, rest.double().numpy()


def global_rotations(joints: np.ndarray, rest_offsets: np.ndarray) -> np.ndarray:
    """(T, 24, 3, 3) global joint rotations pointing the rest bones (24, 3) at the joints (T, 24, 3)
    (rule in the module docstring)."""
    pos = torch.as_tensor(np.asarray(joints, np.float64))
    rest = torch.as_tensor(np.asarray(rest_offsets, np.float64))
    T = pos.shape[0]
    G: list[torch.Tensor] = [None] * NUM_JOINTS  # type: ignore[list-item]
    eye = torch.eye(3, dtype=torch.float64).expand(T, 3, 3)
    for j in range(NUM_JOINTS):  # PARENTS[j] < j: parents are done first
        base = G[PARENTS[j]] if j > 0 else eye
        ch = CHILDREN[j]
        if not ch:
            G[j] = base
        elif len(ch) == 1:
            c = ch[0]
            cur = base @ rest[c]
            G[j] = rotation_between(cur, pos[:, c] - pos[:, j]) @ base
        else:
            M = sum((pos[:, c] - pos[:, j])[:, :, None] * rest[c][None, None, :] for c in ch)
            G[j] = project_to_rotation(M)
    return torch.stack(G, 1).numpy()


def articulate(joints: np.ndarray, valid: np.ndarray, skeleton: SkeletonModel,
               rows: np.ndarray | None = None) -> Articulation:
    """Shape and rotations of a regressed sequence: joints (T, 24, 3) [m] in G, valid (T,) bool
    (frames whose joints the network produced; the shape is fitted on those only). ``rows`` (R,) int:
    the frames whose rotations are wanted (default all); the rotation arrays then have R rows."""
    beta, rest = fit_shape(joints, valid, skeleton)
    J = np.asarray(joints, np.float64)
    G = global_rotations(J if rows is None else J[np.asarray(rows, np.int64)], rest)
    local = global_to_local(torch.as_tensor(G)).numpy()
    return Articulation(beta, G, local, rest)


def fk_error_m(art: Articulation, root: np.ndarray, joints: np.ndarray, skeleton: SkeletonModel) -> np.ndarray:
    """(T,) mean distance [m] between forward kinematics of (beta, local_rot, root (T, 3)) and joints (T, 24, 3)."""
    dt = skeleton.mean_offsets.dtype
    j, _ = skeleton.forward_kinematics(torch.as_tensor(art.beta, dtype=dt)[None],
                                       torch.as_tensor(art.local_rot, dtype=dt)[None],
                                       torch.as_tensor(root, dtype=dt)[None])
    return np.linalg.norm(j[0].double().numpy() - np.asarray(joints, np.float64), axis=-1).mean(-1)


__all__ = ["Articulation", "articulate", "fit_shape", "global_rotations", "fk_error_m"]
