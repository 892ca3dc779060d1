"""Skeleton body model: 24 SMPL-topology joints, bone-length shape space, height-normalised.

Replaces SMPL (DESIGN.md "Substitutions"). Rest pose (all local rotations identity):
a T-pose standing along +z, facing +y. **Handedness:** the world is right-handed, so a real
(non-mirrored) person facing +y with +z up has their *left* side at **-x** and right side at
+x. (A body with its left at +x while facing +y would be a mirror image; BVH/SMPL bodies are
converted with a proper rotation, never a reflection.)

Shape: ``beta`` (B, K) are coefficients of a PCA over per-subject rest offsets (bone
vectors of the T-pose) measured on real CMU BVH skeletons (``shape_space.json``, built by ``gm-data shape-space``). Components
are scaled by their standard deviation, so ``beta ~ N(0, I)`` over the training subjects.
Every sample was height-normalised to :data:`DEFAULT_HEIGHT_M` before the PCA (HN-SMPL,
thesis 4.3.1), so ``beta`` changes proportions, not stature; the rest offsets are
additionally rescaled so that :meth:`SkeletonModel.height` is exactly the requested height
(default 1.72 m). The mean is left/right symmetrised.

Stature definition (the skeleton has no head top or sole): ``height = STATURE_OVER_HEAD_ANKLE
* (z_head - mean z_ankle)`` in the rest pose (see :data:`STATURE_OVER_HEAD_ANKLE`).
"""

from __future__ import annotations

import json
from pathlib import Path

import torch

from .topology import JOINT_NAMES, NUM_JOINTS, PARENTS, JOINT_INDEX

DEFAULT_HEIGHT_M = 1.72
"""Assumed stature of every subject (thesis 4.3.1: the average height implied by SMPL)."""

STATURE_OVER_HEAD_ANKLE = 1.72 / (1.72 - 0.20 - 0.08)
"""Stature / (head joint height - ankle joint height) at rest. The head joint sits at the
skull base (about 0.20 m below the vertex for a 1.72 m adult) and the ankle joint about
0.08 m above the sole; both CMU rigs measure ~1.41 m head-to-ankle, i.e. ~1.68 m stature."""

SHAPE_SPACE_FILE = Path(__file__).with_name("shape_space.json")

# Joints on the path ankle -> ... -> head whose bone lengths make up the head-ankle height.
_HEAD = JOINT_INDEX["head"]
_ANKLES = (JOINT_INDEX["left_ankle"], JOINT_INDEX["right_ankle"])


def _depth_levels() -> tuple[tuple[list[int], list[int]], ...]:
    """The non-root joints grouped by depth in the tree: ((joints, their parents), ...), root's children first."""
    depth = [0] * NUM_JOINTS
    for j in range(1, NUM_JOINTS):
        depth[j] = depth[PARENTS[j]] + 1
    levels = []
    for d in range(1, max(depth) + 1):
        joints = [j for j in range(NUM_JOINTS) if depth[j] == d]
        levels.append((joints, [PARENTS[j] for j in joints]))
    return tuple(levels)


_DEPTH_LEVELS = _depth_levels()


def _chain_to_root(j: int) -> list[int]:
    out = []
    while j > 0:
        out.append(j)
        j = PARENTS[j]
    return out


def load_shape_space(path: str | Path = SHAPE_SPACE_FILE) -> dict:
    """Read the shape-space JSON (directions, mean lengths, components)."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path} missing: build it with `gm-data shape-space --bvh <mocap dir> --out {path}`")
    d = json.loads(path.read_text())
    if tuple(d["joint_names"]) != JOINT_NAMES:
        raise ValueError(f"{path}: joint names differ from gm_estimator.body.topology")
    return d


class SkeletonModel(torch.nn.Module):
    """Batched, differentiable skeleton. Buffers move with ``.to(device)``.

    Buffers: ``mean_offsets`` (24, 3) [m] rest offset of joint j from its parent (row 0
    zero; a T-pose of the mean figure, left/right symmetric), ``components`` (K, 24, 3)
    [m per unit beta]. Shape changes bone lengths *and* rest directions (e.g. hip width
    and depth), because real rigs differ in both.
    """

    def __init__(self, shape_space: dict | str | Path | None = None, dtype: torch.dtype = torch.float32):
        super().__init__()
        d = shape_space if isinstance(shape_space, dict) else load_shape_space(shape_space or SHAPE_SPACE_FILE)
        self.register_buffer("mean_offsets", torch.tensor(d["mean_offsets"], dtype=dtype).reshape(NUM_JOINTS, 3))
        self.register_buffer("components", torch.tensor(d["components"], dtype=dtype).reshape(-1, NUM_JOINTS, 3))
        # Coefficient of each offset's z in (z_head - mean z_ankle) at rest (linear in offsets).
        coef = torch.zeros(NUM_JOINTS, dtype=dtype)
        for j in _chain_to_root(_HEAD):
            coef[j] += 1.0
        for a in _ANKLES:
            for j in _chain_to_root(a):
                coef[j] -= 1.0 / len(_ANKLES)
        self.register_buffer("_height_coef", coef)

    @property
    def num_betas(self) -> int:
        return int(self.components.shape[0])

    @property
    def directions(self) -> torch.Tensor:
        """(24, 3) unit rest directions of the mean body (row 0 zero)."""
        n = self.mean_offsets.norm(dim=-1, keepdim=True)
        return torch.where(n > 0, self.mean_offsets / n.clamp_min(1e-12), torch.zeros_like(self.mean_offsets))

    def zero_beta(self, batch: int = 1) -> torch.Tensor:
        """(batch, K) zeros: the mean body."""
        return torch.zeros(batch, self.num_betas, dtype=self.mean_offsets.dtype, device=self.mean_offsets.device)

    def raw_height(self, offsets: torch.Tensor) -> torch.Tensor:
        """Stature [m] implied by rest offsets (..., 24, 3). -> (...)."""
        return STATURE_OVER_HEAD_ANKLE * (offsets[..., 2] * self._height_coef).sum(-1)

    def rest_offsets(self, beta: torch.Tensor, height: torch.Tensor | float | None = None) -> torch.Tensor:
        """(B, K) -> (B, 24, 3) offset of each joint from its parent at rest [m]; row 0 is zero.

        ``height`` (B,) or scalar [m], default 1.72: the stature the body is scaled to.
        """
        raw = self.mean_offsets + torch.einsum("bk,kjc->bjc", beta, self.components)
        h = torch.as_tensor(DEFAULT_HEIGHT_M if height is None else height, dtype=raw.dtype, device=raw.device)
        # Rescale so the stature is exactly h (the PCA space is already height-preserving up to rounding).
        return raw * (h / self.raw_height(raw))[..., None, None]

    def bone_lengths(self, beta: torch.Tensor, height: torch.Tensor | float | None = None) -> torch.Tensor:
        """(B, K) -> (B, 24) [m]; entry j is the bone PARENTS[j] -> j (0 for the root)."""
        return self.rest_offsets(beta, height).norm(dim=-1)

    def height(self, beta: torch.Tensor, height: torch.Tensor | float | None = None) -> torch.Tensor:
        """(B, K) -> (B,) stature [m] of the body (== ``height``, default 1.72; a consistency check)."""
        return self.raw_height(self.rest_offsets(beta, height))

    def rest_joints(self, beta: torch.Tensor, height: torch.Tensor | float | None = None) -> torch.Tensor:
        """(B, K) -> (B, 24, 3) rest-pose joint positions with the pelvis at the origin [m]."""
        off = self.rest_offsets(beta, height)
        out = [off[:, 0]]
        for j in range(1, NUM_JOINTS):
            out.append(out[PARENTS[j]] + off[:, j])
        return torch.stack(out, 1)

    def forward_kinematics(self, beta: torch.Tensor, local_rot: torch.Tensor, root_trans: torch.Tensor,
                           height: torch.Tensor | float | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """Posed joints.

        Args: beta (B, K); local_rot (B, T, 24, 3, 3), joint j relative to its parent,
        joint 0 = pelvis orientation in world; root_trans (B, T, 3) pelvis position in world [m];
        height as in :meth:`rest_offsets`.
        Returns: joints (B, T, 24, 3) [m, world], global_rot (B, T, 24, 3, 3).
        """
        off = self.rest_offsets(beta, height)[:, None]  # (B, 1, 24, 3)
        g_rot: list = [None] * NUM_JOINTS
        g_pos: list = [None] * NUM_JOINTS
        g_rot[0], g_pos[0] = local_rot[:, :, 0], root_trans
        # One batched step per depth of the tree instead of one per joint: the same products, fewer ops.
        for joints, parents in _DEPTH_LEVELS:
            parent_rot = torch.stack([g_rot[p] for p in parents], 2)  # (B, T, n, 3, 3)
            parent_pos = torch.stack([g_pos[p] for p in parents], 2)
            pos = parent_pos + (parent_rot @ off[:, :, joints, :, None])[..., 0]
            rot = parent_rot @ local_rot[:, :, joints]
            for j, r, q in zip(joints, rot.unbind(2), pos.unbind(2)):
                g_rot[j], g_pos[j] = r, q
        return torch.stack(g_pos, 2), torch.stack(g_rot, 2)

    forward = forward_kinematics


def global_to_local(global_rot: torch.Tensor) -> torch.Tensor:
    """(..., 24, 3, 3) global joint rotations -> local (parent-relative) rotations."""
    par = [0] + list(PARENTS[1:])
    parent_rot = global_rot[..., par, :, :]
    local = parent_rot.transpose(-1, -2) @ global_rot
    return torch.cat([global_rot[..., :1, :, :], local[..., 1:, :, :]], dim=-3)
