"""Differentiable motion egocentrization Phi and de-egocentrization Phi' with z-traversal.

Thesis 5.4.1 (and 3.3.3, listing 5.1), rewritten for gm's frames (docs/CONVENTIONS.md: world z up,
metres; rest pose faces +y; skeleton.py puts its left side at -x, as a right-handed z-up frame must).

A motion of T frames is kept absolute at frame 0 and egocentric for frames i = 1..T-1:

* ``dphi``      (..., T-1)        yaw rate about world z, rad/s: heading(i) - heading(i-1), wrapped.
* ``root_pr``   (..., T-1, 3, 3)  root orientation with the yaw removed ("theta_1^pitch"):
                                  ``root_rot_i = Rz(heading_i) @ root_pr_i``.
* ``local_rot`` (..., T-1, 23, 3, 3) the 23 non-root local joint rotations (unchanged: the kinematic
                                  chain makes them egocentric already, 5.4.1).
* ``trans_vel`` (..., T-1, 3)     root translation velocity, m/s, expressed in the *previous* frame's
                                  heading frame ``Rz(heading_{i-1})``: x = body right, y = forward,
                                  z = up. The z component is integrated too: that is the z-traversal.
* ``root_height`` (..., T-1)      absolute root z, m. Only *used* by the ``fixed_ground`` variant
                                  (HuMoR / thesis chapter 3, listing 3.1 ``trans_heights``), where the
                                  height is taken absolute instead of integrating ``trans_vel[..., 2]``.
* ``joints_rel`` (..., T-1, 23, 3) optional, joints 1..23 minus the pelvis joint, in the frame's own
                                  heading frame (m). No absolute height anywhere.
* ``joint_vel``  (..., T-1, 24, 3) optional, world joint velocities (m/s) in the previous heading frame.

Heading. ``heading_i = atan2(-f_x, f_y)`` with ``f = root_rot_i @ e_y`` the body's forward axis
(rest pose faces +y). We take the yaw from the root orientation, not from the hip vector as listing
3.1 does, because then ``root_rot = Rz(heading) @ root_pr`` holds exactly and Phi' is an exact
inverse. It is singular only when the pelvis forward axis is vertical (lying flat).

Numerics. Phi' is a cumulative sum (``torch.cumsum``, no Python loop). A float32 running sum would
accumulate rounding error over long clips (~1e-5..1e-4 m over 600 frames of 20 m travel); on CPU we
measured only 1.5e-8 m with ``accum_dtype=None`` on a 616-frame clip (torch seems to accumulate in
double there); CUDA is not measured. Both functions
therefore compute in ``accum_dtype`` (default float64) and cast the results back to the input dtype;
the round trip is then limited by the final float32 cast (~1e-6 m). Pass ``accum_dtype=None`` to
compute in the input dtype (e.g. on GPUs without fast float64) and accept the larger drift.
Casting is differentiable, so gradients flow either way.

Rotation helpers come from ``body/rotations.py``; 6D = the first two *columns* of the matrix,
concatenated ``[R[:, 0], R[:, 1]]`` (Zhou et al. 2019).
"""
from __future__ import annotations

from dataclasses import dataclass, fields, replace
from typing import Optional

import torch

from .rotations import matrix_to_rot6d, rot6d_to_matrix, rot_z, yaw_angle
from .topology import NUM_JOINTS

NUM_LOCAL = NUM_JOINTS - 1  # 23 non-root joints
ROT6D = 6
DEFAULT_FPS = 30.0

# ---------------------------------------------------------------------------------------------
# Feature layout (per egocentric frame i > 0). Sizes in floats.
#   [0:1]     dphi                 rad/s
#   [1:4]     trans_vel (x, y, z)  m/s, previous heading frame. fixed_ground: z slot = root height (m)
#   [4:10]    root_pr as 6D
#   [10:148]  23 local rotations as 6D (joint order 1..23 of topology.JOINT_NAMES)
#   -- only with joints --
#   [148:217] joints_rel, 23 x 3   m, own heading frame
#   [217:289] joint_vel, 24 x 3    m/s, previous heading frame
# ---------------------------------------------------------------------------------------------
FEATURE_SLICES: dict[str, slice] = {
    "dphi": slice(0, 1),
    "trans_vel": slice(1, 4),
    "root_pr": slice(4, 10),
    "local_rot": slice(10, 10 + NUM_LOCAL * ROT6D),
    "joints_rel": slice(148, 148 + NUM_LOCAL * 3),
    "joint_vel": slice(217, 217 + NUM_JOINTS * 3),
}
FEATURE_SIZE_NO_JOINTS = 10 + NUM_LOCAL * ROT6D  # 148
FEATURE_SIZE = FEATURE_SIZE_NO_JOINTS + NUM_LOCAL * 3 + NUM_JOINTS * 3  # 289
assert FEATURE_SLICES["joint_vel"].stop == FEATURE_SIZE


def feature_size(with_joints: bool = True) -> int:
    """Length of the flat per-frame feature vector (289 with joints, 148 without)."""
    return FEATURE_SIZE if with_joints else FEATURE_SIZE_NO_JOINTS


# ------------------------------------ rotation helpers --------------------------------------
# rot_z, yaw_angle (== heading), 6D <-> matrix come from body/rotations.py (same conventions).
matrix_to_6d = matrix_to_rot6d
heading_angle = yaw_angle
_rot_z = rot_z


def rotate_z(angle: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """Rz(angle) @ v for v (..., 3) and angle broadcastable to v[..., 0]; cheaper than a matmul."""
    c, s = torch.cos(angle), torch.sin(angle)
    x, y = v[..., 0], v[..., 1]
    return torch.stack([c * x - s * y, s * x + c * y, v[..., 2]], dim=-1)


def _wrap(a: torch.Tensor) -> torch.Tensor:
    """Wrap angles to (-pi, pi], smooth (gradient 1) away from the cut."""
    return torch.atan2(torch.sin(a), torch.cos(a))


# ---------------------------------------- data types ----------------------------------------
@dataclass
class InitialState:
    """Absolute frame 0 (X_0 of 5.4.1).

    root_rot (..., 3, 3); root_trans (..., 3) m; local_rot (..., 23, 3, 3) or None.
    """

    root_rot: torch.Tensor
    root_trans: torch.Tensor
    local_rot: Optional[torch.Tensor] = None


@dataclass
class EgoState:
    """Egocentric frames 1..T-1 (X_i, i > 0, of 5.4.1). Shapes in the module docstring."""

    dphi: torch.Tensor
    root_pr: torch.Tensor
    local_rot: torch.Tensor
    trans_vel: torch.Tensor
    root_height: torch.Tensor
    fps: float = DEFAULT_FPS
    fixed_ground: bool = False
    joints_rel: Optional[torch.Tensor] = None
    joint_vel: Optional[torch.Tensor] = None
    initial: Optional[InitialState] = None

    @property
    def num_frames(self) -> int:
        """Number of egocentric frames (T - 1)."""
        return self.dphi.shape[-1]

    def to(self, *args, **kwargs) -> "EgoState":
        """Tensor.to on every tensor field (and the initial state)."""
        upd = {f.name: getattr(self, f.name).to(*args, **kwargs) for f in fields(self)
               if isinstance(getattr(self, f.name), torch.Tensor)}
        if self.initial is not None:
            ini = self.initial
            upd["initial"] = InitialState(ini.root_rot.to(*args, **kwargs), ini.root_trans.to(*args, **kwargs),
                                          None if ini.local_rot is None else ini.local_rot.to(*args, **kwargs))
        return replace(self, **upd)


# ------------------------------------------- Phi --------------------------------------------
def egocentrize(root_rot: torch.Tensor, root_trans: torch.Tensor, local_rot: torch.Tensor,
                joints: Optional[torch.Tensor] = None, fps: float = DEFAULT_FPS, *,
                fixed_ground: bool = False,
                accum_dtype: Optional[torch.dtype] = torch.float64) -> EgoState:
    """Phi: absolute motion -> egocentric state (thesis 5.4.1 / eq. 3.3-3.6).

    Args:
        root_rot: (..., T, 3, 3) pelvis global orientation.
        root_trans: (..., T, 3) root translation, m, world z up.
        local_rot: (..., T, 23, 3, 3) local rotations of joints 1..23, or (..., T, 24, 3, 3) in the
            Motion convention (index 0 = root orientation, dropped here).
        joints: optional (..., T, 24, 3) world joint positions, m (for the cVAE features).
        fps: frame rate, Hz. Velocities are per second, so the representation is fps-independent.
        fixed_ground: mark the state as the HuMoR/chapter-3 variant (height absolute, not integrated).
        accum_dtype: dtype to compute in (see module docstring); None = input dtype.
    Returns:
        EgoState of T-1 frames, tensors in the input dtype, ``initial`` = absolute frame 0.
    """
    out_dtype = root_trans.dtype
    cd = accum_dtype or out_dtype
    if local_rot.shape[-3] == NUM_JOINTS:
        local_rot = local_rot[..., 1:, :, :]
    R = root_rot.to(cd)
    t = root_trans.to(cd)
    phi = heading_angle(R)  # (..., T)
    # root_pr = Rz(-phi) @ R: the pitch/roll part in the frame's own heading frame.
    root_pr = _rot_z(-phi) @ R
    dphi = _wrap(phi[..., 1:] - phi[..., :-1]) * fps
    dt = t[..., 1:, :] - t[..., :-1, :]
    trans_vel = rotate_z(-phi[..., :-1], dt) * fps
    joints_rel = joint_vel = None
    if joints is not None:
        j = joints.to(cd)
        rel = j[..., 1:, 1:, :] - j[..., 1:, :1, :]
        joints_rel = rotate_z(-phi[..., 1:, None], rel)
        joint_vel = rotate_z(-phi[..., :-1, None], j[..., 1:, :, :] - j[..., :-1, :, :]) * fps
    o = lambda x: None if x is None else x.to(out_dtype)  # noqa: E731
    return EgoState(
        dphi=o(dphi), root_pr=o(root_pr[..., 1:, :, :]), local_rot=local_rot[..., 1:, :, :, :],
        trans_vel=o(trans_vel), root_height=o(t[..., 1:, 2]), fps=float(fps), fixed_ground=fixed_ground,
        joints_rel=o(joints_rel), joint_vel=o(joint_vel),
        initial=InitialState(root_rot[..., 0, :, :], root_trans[..., 0, :], local_rot[..., 0, :, :, :]))


# ------------------------------------------- Phi' -------------------------------------------
def deegocentrize(initial: Optional[InitialState], ego: EgoState, *,
                  accum_dtype: Optional[torch.dtype] = torch.float64):
    """Phi': forward integration of an egocentric sequence (thesis eq. 5.2-5.3, listing 5.1).

    heading_i = heading_0 + sum_{k<=i} dphi_k / fps;   root_rot_i = Rz(heading_i) @ root_pr_i;
    root_trans_i = root_trans_0 + sum_{k<=i} Rz(heading_{k-1}) @ trans_vel_k / fps
    (fixed_ground: only x, y integrated; z_i = root_height_i).

    Args:
        initial: absolute frame 0; None = ``ego.initial``.
        ego: egocentric frames 1..T-1.
        accum_dtype: dtype of the cumulative sums (see module docstring); None = input dtype.
    Returns:
        root_rot (..., T, 3, 3), root_trans (..., T, 3) m, local_rot (..., T, 23, 3, 3) (frame 0 from
        ``initial.local_rot``; if that is None, local_rot covers frames 1..T-1 only).
    """
    initial = initial if initial is not None else ego.initial
    if initial is None:
        raise ValueError("deegocentrize needs the absolute frame 0 (InitialState)")
    out_dtype = ego.trans_vel.dtype
    cd = accum_dtype or out_dtype
    R0 = initial.root_rot.to(cd)
    t0 = initial.root_trans.to(cd)
    phi0 = heading_angle(R0)
    phi = phi0[..., None] + torch.cumsum(ego.dphi.to(cd), dim=-1) / ego.fps  # (..., T-1)
    phi_prev = torch.cat([phi0[..., None], phi[..., :-1]], dim=-1)
    step = rotate_z(phi_prev, ego.trans_vel.to(cd)) / ego.fps  # world displacement per frame
    t = t0[..., None, :] + torch.cumsum(step, dim=-2)
    if ego.fixed_ground:
        t = torch.cat([t[..., :2], ego.root_height.to(cd)[..., None]], dim=-1)
    R = _rot_z(phi) @ ego.root_pr.to(cd)
    root_rot = torch.cat([initial.root_rot[..., None, :, :], R.to(out_dtype)], dim=-3)
    root_trans = torch.cat([initial.root_trans[..., None, :], t.to(out_dtype)], dim=-2)
    local = ego.local_rot
    if initial.local_rot is not None:
        local = torch.cat([initial.local_rot[..., None, :, :, :].to(local.dtype), local], dim=-4)
    return root_rot, root_trans, local


# ---------------------------------------- features ------------------------------------------
def to_features(ego: EgoState, with_joints: Optional[bool] = None) -> torch.Tensor:
    """Pack an EgoState into (..., T-1, F) floats, F = 289 (with joints) or 148 (FEATURE_SLICES).

    In the fixed_ground variant the z slot of ``trans_vel`` carries the absolute root height (m).
    """
    if with_joints is None:
        with_joints = ego.joints_rel is not None
    tv = ego.trans_vel
    if ego.fixed_ground:
        tv = torch.cat([tv[..., :2], ego.root_height[..., None]], dim=-1)
    parts = [ego.dphi[..., None], tv, matrix_to_6d(ego.root_pr),
             matrix_to_6d(ego.local_rot).flatten(-2)]
    if with_joints:
        if ego.joints_rel is None or ego.joint_vel is None:
            raise ValueError("with_joints=True but the EgoState has no joint features")
        parts += [ego.joints_rel.flatten(-2), ego.joint_vel.flatten(-2)]
    return torch.cat(parts, dim=-1)


def from_features(feat: torch.Tensor, fps: float = DEFAULT_FPS, *, fixed_ground: bool = False,
                  initial: Optional[InitialState] = None) -> EgoState:
    """Unpack (..., T-1, F) features (F = 148 or 289) into an EgoState; rotations re-orthonormalised.

    fixed_ground: the z slot is the absolute root height; ``trans_vel[..., 2]`` is then 0.
    """
    F = feat.shape[-1]
    if F not in (FEATURE_SIZE, FEATURE_SIZE_NO_JOINTS):
        raise ValueError(f"feature size {F}, expected {FEATURE_SIZE_NO_JOINTS} or {FEATURE_SIZE}")
    S = FEATURE_SLICES
    tv = feat[..., S["trans_vel"]]
    if fixed_ground:
        height = tv[..., 2]
        tv = torch.cat([tv[..., :2], torch.zeros_like(tv[..., 2:])], dim=-1)
    else:
        height = torch.full_like(tv[..., 2], float("nan"))  # unknown without integration
    lead = feat.shape[:-1]
    ego = EgoState(
        dphi=feat[..., 0], trans_vel=tv, root_height=height,
        root_pr=rot6d_to_matrix(feat[..., S["root_pr"]]),
        local_rot=rot6d_to_matrix(feat[..., S["local_rot"]].reshape(*lead, NUM_LOCAL, ROT6D)),
        fps=float(fps), fixed_ground=fixed_ground, initial=initial)
    if F == FEATURE_SIZE:
        ego.joints_rel = feat[..., S["joints_rel"]].reshape(*lead, NUM_LOCAL, 3)
        ego.joint_vel = feat[..., S["joint_vel"]].reshape(*lead, NUM_JOINTS, 3)
    return ego


__all__ = [
    "EgoState", "InitialState", "egocentrize", "deegocentrize", "to_features", "from_features",
    "feature_size", "FEATURE_SLICES", "FEATURE_SIZE", "FEATURE_SIZE_NO_JOINTS", "heading_angle",
    "matrix_to_6d", "rot6d_to_matrix", "NUM_LOCAL", "rotate_z",
]
