"""One window of the test-time optimisation (thesis 5.4.3): initialise, then Adam over the cVAE
latents Z, the initial state X_0, the body shape, the unit focal length f and per-frame camera R_t, T_t.

World frame of an estimate (docs/CONVENTIONS.md): z up, metres, fixed by the first window: the first
camera sits at x = y = 0 looking along +y (yaw 0) and the subject's first stance foot is at z = 0.
Scale: the body is the height-normalised 1.72 m skeleton, so positions are metric up to the subject's
true height (the evaluation of 5.6.1 fits one scale anyway).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Optional, Sequence

import numpy as np
import torch

from ..body import egocentric as ego
from ..body.keypoints import blazepose_from_skeleton
from ..body.rotations import axis_angle_to_matrix, matrix_to_axis_angle, matrix_to_rot6d, rot6d_to_matrix
from ..body.skeleton import DEFAULT_HEIGHT_M, SkeletonModel
from ..cvae.model import MotionCVAE
from ..cvae.rollout import default_skeleton, encode_tracking, rollout
from ..geometry import focal_from_vfov
from . import initialisation as init
from . import losses as L
from .camera import chain_rotations, gravity_aligned_rotation, lift_hip_position, relative_motion
from .config import EstimatorConfig
from .ground_memory import MERGE_FACTOR
from .observations import OdometryDelta, WindowObservations

LOG_UNIT_FOCAL_RANGE = (math.log(0.15), math.log(5.0))
"""Unit focal is kept within [0.15, 5] (vertical FoV ~ 168 deg .. 11 deg) so a bad iterate cannot run away."""

MIN_FOCAL_PRIOR_REL_STD = 0.01
"""Floor of the odometry focal prior's relative std: never trust the self-calibration beyond 1 %."""
ADAM_BETA1 = 0.9
"""Adam's first-moment decay (torch's default); the second moment's is ``EstimatorConfig.adam_beta2``."""
ROBUST_START_FACTOR = 4.0
"""The reprojection kernel starts this many times wider than ``robust_scale`` and narrows over the
first pass (graduated non-convexity)."""


def pass_lr_factor(step: int, steps: int, decay_fraction: float, final_factor: float) -> float:
    """Learning-rate multiplier of Adam step ``step`` (0-based) of a pass of ``steps``: 1 until the last
    ``decay_fraction`` of the pass, then a cosine down to ``final_factor`` at its last step, so each pass
    ends on small steps instead of Adam's constant-rate jitter around the optimum."""
    n_decay = int(round(decay_fraction * steps))
    start = steps - n_decay
    if n_decay <= 0 or step < start:
        return 1.0
    progress = (step - start + 1) / n_decay  # (0, 1]: the last step reaches final_factor
    return final_factor + (1.0 - final_factor) * 0.5 * (1.0 + math.cos(math.pi * progress))


@dataclass
class WindowOdometry:
    """Odometry deltas of a window's consecutive frame pairs (pair k = frames k, k+1).

    rotation (T-1, 3, 3) R_ba; translation (T-1, 3) unit t_ba; rot_valid, trans_known, static, rotation_only
    (T-1,) bool (static: odometry saw no camera motion, so the centre does not move either; rotation_only: a
    homography explained the pair, i.e. no parallax was seen)."""

    rotation: torch.Tensor
    translation: torch.Tensor
    rot_valid: torch.Tensor
    trans_known: torch.Tensor
    static: torch.Tensor
    rotation_only: torch.Tensor
    ground_up: Optional[torch.Tensor] = None
    ground_valid: Optional[torch.Tensor] = None
    ground_focal: Optional[torch.Tensor] = None
    _chained: Optional[tuple] = field(default=None, init=False, repr=False, compare=False)

    @classmethod
    def from_deltas(cls, frame_indices: Sequence[int], deltas: Sequence[OdometryDelta],
                    ground_ups: Optional[dict] = None) -> "WindowOdometry":
        """Match deltas to the window's pairs by (frame_a, frame_b); missing pairs count as invalid.
        ground_ups: frame index -> (odometry's ground up (3,) in that camera, the focal px it was formed with, 0 =
        unknown): ``ground_up`` (T, 3), ``ground_valid`` (T,) and ``ground_focal`` (T,) of the window's frames;
        frames without one are not valid.

        A delta spanning several frames (odometry decimating a live stream: it pairs the newest image
        with the last one it processed) stands in for the consecutive pairs inside its span that have no
        delta of their own: each gets the 1/g-th of its rotation (constant angular rate over the g
        frames) and its translation direction (the camera's heading changes little over a few frames)."""
        by_pair = {(int(d.frame_a), int(d.frame_b)): d for d in deltas}
        for d in deltas:
            a, b = int(d.frame_a), int(d.frame_b)
            if b - a > 1:
                for k in range(a, b):
                    by_pair.setdefault((k, k + 1), _fraction_of(d, k, b - a))
        n = max(len(frame_indices) - 1, 0)
        R = torch.eye(3).repeat(n, 1, 1)
        t = torch.zeros(n, 3)
        rv = torch.zeros(n, dtype=torch.bool)
        tk = torch.zeros(n, dtype=torch.bool)
        st = torch.zeros(n, dtype=torch.bool)
        ro = torch.zeros(n, dtype=torch.bool)
        for k in range(n):
            d = by_pair.get((int(frame_indices[k]), int(frame_indices[k + 1])))
            if d is None or not d.valid:
                continue
            R[k] = torch.as_tensor(d.rotation, dtype=torch.float32)
            rv[k] = True
            st[k] = d.static
            ro[k] = d.rotation_only
            tn = float(np.linalg.norm(d.translation))
            if d.translation_known and tn > 0:
                t[k] = torch.as_tensor(np.asarray(d.translation) / tn, dtype=torch.float32)
                tk[k] = True
        gu = torch.zeros(len(frame_indices), 3)
        gv = torch.zeros(len(frame_indices), dtype=torch.bool)
        gf = torch.zeros(len(frame_indices))
        for k, f in enumerate(frame_indices):
            g = (ground_ups or {}).get(int(f))
            if g is not None:
                gu[k] = torch.as_tensor(g[0], dtype=torch.float32)
                gf[k] = float(g[1])
                gv[k] = True
        return cls(R, t, rv, tk, st, ro, gu, gv, gf)

    @property
    def num_valid(self) -> int:
        return int(self.rot_valid.sum())

    def chained_orientations(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Odometry's rotations chained along the window: reference (T,) long (the first frame of frame k's
        unbroken run of valid pairs), chained (T, 3, 3) R_{k <- reference_k} = product of the deltas, and the
        mask (T,) of frames after their run's first. An invalid pair starts a new run. Cached."""
        if self._chained is None:
            n = self.rotation.shape[0]
            ref = torch.zeros(n + 1, dtype=torch.long)
            A = torch.eye(3).repeat(n + 1, 1, 1)
            for k in range(n):
                if bool(self.rot_valid[k]):
                    ref[k + 1], A[k + 1] = ref[k], self.rotation[k] @ A[k]
                else:
                    ref[k + 1] = k + 1
            self._chained = (ref, A, ref != torch.arange(n + 1))
        return self._chained

    def rotation_only_fraction(self) -> float:
        """Share of the valid pairs that only a homography explained (0 without valid pairs)."""
        n = self.num_valid
        return float(self.rotation_only.sum()) / n if n else 0.0


@dataclass
class WindowResult:
    """Estimate of one window of T frames (all tensors detached, float32).

    joints (T, 24, 3) m world; local_rot (T, 24, 3, 3) Motion convention; root_trans (T, 3);
    features (T, F) egocentric state per frame (frame 0 = X_0); R_wc (T, 3, 3), centre (T, 3)
    T_world_camera; focal_px; contact_prob (T, 2); reprojection_px (T,) (NaN without keypoints);
    beta (K,); z (T-1, D)."""

    frame_indices: np.ndarray
    joints: torch.Tensor
    local_rot: torch.Tensor
    root_trans: torch.Tensor
    features: torch.Tensor
    R_wc: torch.Tensor
    centre: torch.Tensor
    focal_px: float
    contact_prob: torch.Tensor
    reprojection_px: torch.Tensor
    beta: torch.Tensor
    z: torch.Tensor
    losses: dict = field(default_factory=dict)
    iterations: int = 0
    seconds: float = 0.0

    def camera_deltas(self) -> tuple[torch.Tensor, torch.Tensor]:
        """R_ba (T-1, 3, 3), t_ba (T-1, 3) of the estimated path (CameraDelta convention)."""
        return relative_motion(self.R_wc, self.centre)


@dataclass
class WindowState:
    """Optimisation variables of one window and their optimiser (kept across refinement passes)."""

    obs: WindowObservations
    R_init: torch.Tensor          # (T, 3, 3) camera orientations the rotation offsets apply to
    omega: torch.Tensor           # (T, 3) axis-angle offsets, R_wc = R_init @ exp(omega)
    centre: torch.Tensor          # (T, 3)
    log_f: torch.Tensor           # () log unit focal
    z: torch.Tensor               # (1, T-1, D)
    x0: torch.Tensor              # (1, F)
    root6: torch.Tensor           # (1, 6)
    root_t: torch.Tensor          # (1, 3)
    local6: torch.Tensor          # (1, 23, 6)
    beta: torch.Tensor            # (1, K)
    stance_contact: Optional[torch.Tensor] = None  # (T, 2) 1 for the observed stance foot (hip-motion rule)
    optimizer: Optional[torch.optim.Optimizer] = None
    prev_joints: Optional[torch.Tensor] = None   # (n, 24, 3) previous window's overlap frames
    prev_centre: Optional[torch.Tensor] = None   # (n, 3)
    prev_R_wc: Optional[torch.Tensor] = None     # (n, 3, 3)
    guess_joints: Optional[torch.Tensor] = None  # (T, 24, 3) the initial guess the first iterations fit
    guess_miss_m: float = 0.0  # RMS distance (m) of the initial latents' decoded joints from guess_joints
    ground_levels: Optional[torch.Tensor] = None  # (L,) m world z, remembered ground levels (ground_memory.py)
    ground_target: Optional[tuple] = None  # (target (T, 2) m, on_level (T, 2) bool): losses.assign_ground_levels
    iterations: int = 0
    seconds: float = 0.0


def _fraction_of(d: OdometryDelta, frame_a: int, gap: int) -> OdometryDelta:
    """The pair (frame_a, frame_a + 1) inside the span of ``d`` (``gap`` frames): rotation R_ba^(1/gap),
    the span's unit translation direction, the same validity and model."""
    aa = matrix_to_axis_angle(torch.as_tensor(np.asarray(d.rotation), dtype=torch.float64)) / gap
    R = axis_angle_to_matrix(aa).numpy()
    return OdometryDelta(frame_a, frame_a + 1, R, np.asarray(d.translation, np.float64), d.valid, d.translation_known,
                         d.model)


def _fixed_camera_pose(pose) -> tuple[torch.Tensor, torch.Tensor]:
    """(x, y, z, qx, qy, qz, qw) T_world_camera -> R_wc (3, 3), centre (3,)."""
    from ..geometry import quat_to_matrix

    p = [float(v) for v in pose]
    if len(p) != 7:
        raise ValueError(f"camera_pose needs 7 numbers (x, y, z, qx, qy, qz, qw), got {len(p)}")
    return (torch.as_tensor(quat_to_matrix(p[3:]), dtype=torch.float32), torch.tensor(p[:3], dtype=torch.float32))


def _odometry_directed_path(C: torch.Tensor, R_wc: torch.Tensor, odometry: WindowOdometry) -> torch.Tensor:
    """Camera centres (T, 3) whose steps take their direction from odometry where it knows the
    translation (accurate, but without scale) and their length from the stance-foot path ``C``
    (metric, from the body). Steps of other pairs keep the stance-foot path's step."""
    step = C[1:] - C[:-1]
    speed = step.norm(dim=-1, keepdim=True)
    # t_ba = R_wb^T (C_a - C_b)  =>  C_b - C_a = -R_wb t_ba (times the unknown scale)
    odo_dir = -(R_wc[1:] @ odometry.translation[..., None])[..., 0]
    step = torch.where(odometry.trans_known[:, None], odo_dir * speed, step)
    step = torch.where(odometry.static[:, None], torch.zeros_like(step), step)
    return torch.cat([C[:1], C[:1] + torch.cumsum(step, 0)])


class WindowOptimizer:
    """Initialises and optimises windows with one cVAE and one configuration."""

    def __init__(self, model: MotionCVAE, config: EstimatorConfig, skeleton: Optional[SkeletonModel] = None):
        if bool(config.fixed_ground) != bool(model.config.fixed_ground):
            raise ValueError(f"variant {config.variant!r} needs a cVAE trained with fixed_ground={config.fixed_ground}; "
                             f"the loaded weights have fixed_ground={model.config.fixed_ground} "
                             f"(train one with `gm-train-cvae --fixed-ground` and pass it as the estimator's weights)")
        self.model = model
        self.config = config
        self.skeleton = skeleton or default_skeleton()
        # (focal_px, rel_std) self-calibrated by odometry, or None (set by SlidingWindowEstimator)
        self.focal_prior: Optional[tuple[float, float]] = None
        # (K,) L_B's target from the detector's local pose (shape_target.py), or None: the mean body
        # (set by SlidingWindowEstimator when shape_from_local_pose is on)
        self.shape_target: Optional[torch.Tensor] = None
        for p in model.parameters():
            p.requires_grad_(False)

    # ------------------------------------------------------------------ initialisation
    def initialise(self, obs: WindowObservations, odometry: Optional[WindowOdometry] = None,
                   prev: Optional[WindowResult] = None, prev_offset: int = 0,
                   ground_levels: Optional[np.ndarray] = None) -> WindowState:
        """Initial guess (initialisation.py) and its encoding into latents.

        ``prev``/``prev_offset``: warm start from the previous window, whose frame ``prev_offset`` is
        this window's frame 0; its frames from there on are kept as they were estimated.
        ``ground_levels`` (L,) m world z: the ground remembered from the emitted frames (w_ground_memory)."""
        cfg = self.config
        T = obs.num_frames
        H = obs.image_size[1]
        with torch.no_grad():
            if cfg.focal_px > 0:  # known intrinsics (CameraInfo): not estimated
                unit_f = cfg.focal_px / H
            elif self.focal_prior is not None and prev is None:
                unit_f = self.focal_prior[0] / H
            elif prev is not None:
                unit_f = prev.focal_px / H
            else:
                unit_f = focal_from_vfov(cfg.initial_vfov_deg, 1.0)
            f_px = unit_f * H
            tau, _ = init.lift_translation(obs.keypoints, obs.keypoint_conf, obs.local3d, obs.local3d_conf, f_px,
                                           obs.image_size)
            n_keep = 0 if prev is None else min(prev.joints.shape[0] - prev_offset, T)
            if prev is not None:
                beta = prev.beta[None].clone()
            elif self.shape_target is not None:
                beta = self.shape_target.reshape(1, -1).clone()
            else:
                beta = self.skeleton.zero_beta(1)
            # Before shape_from_local_pose the guess's IK always used the mean body; kept so where it is off.
            ik_beta = beta if self.shape_target is not None else None
            R_wc = torch.zeros(T, 3, 3)
            if cfg.fixed_camera:  # HuMoR's setting: a static camera with a given extrinsic
                R_fix, c_fix = _fixed_camera_pose(cfg.camera_pose)
                R_wc[:] = R_fix
            elif n_keep:
                R_wc[:n_keep] = prev.R_wc[prev_offset:prev_offset + n_keep]
            else:
                up = init.up_in_camera(obs.local3d, obs.local3d_conf, obs.detected, cfg.up_lean_deg)
                R_wc[0] = gravity_aligned_rotation(torch.as_tensor(up, dtype=torch.float32))
            start = T if cfg.fixed_camera else max(n_keep, 1)
            for t in range(start, T):
                use = cfg.use_odometry and odometry is not None and bool(odometry.rot_valid[t - 1])
                R_wc[t] = R_wc[t - 1] @ odometry.rotation[t - 1].T if use else R_wc[t - 1]
            pc = init.smooth_over_time(obs.local3d + tau[:, None], init.LANDMARK_SMOOTH_FRAMES)
            R_np = R_wc.double().numpy()
            C = init.stance_foot_camera_path(pc, R_np, obs.detected, rule=cfg.resolved_stance_rule)
            C = torch.as_tensor(C, dtype=torch.float32)
            if cfg.use_odometry and odometry is not None and T > 1:
                C = _odometry_directed_path(C, R_wc, odometry)
            if cfg.fixed_camera:
                C[:] = c_fix
            elif n_keep:
                C = C - C[n_keep - 1] + prev.centre[prev_offset + n_keep - 1]
                C[:n_keep] = prev.centre[prev_offset:prev_offset + n_keep]
            lm_w = np.einsum("tij,tnj->tni", R_np, pc) + C.double().numpy()[:, None]
        new = slice(n_keep, T)
        if T - n_keep > 0:
            seam = bool(n_keep) and cfg.continue_kept_root and bool(obs.detected[n_keep - 1])
            fitted = slice(n_keep - 1, T) if seam else new  # the seam's IK also fits the last kept frame
            conf_fit = obs.keypoint_conf[fitted] * obs.detected[fitted, None]
            if n_keep:  # warm start from the kept frames' last pose: fewer IK steps (the fixed cost of a window)
                start_fit = init.warm_start_fit(prev.local_rot[prev_offset + n_keep - 1], lm_w[fitted])
                fit = init.fit_skeleton(lm_w[fitted], conf_fit, self.skeleton, beta=ik_beta,
                                        iterations=init.IK_WARM_ITERATIONS, init=start_fit)
            else:
                fit = init.fit_skeleton(lm_w[fitted], conf_fit, self.skeleton, beta=ik_beta)
            local_rot, root_trans = fit.local_rot, fit.root_trans
            if seam:
                # The guess of the last kept frame is off the optimised root by what the optimisation corrected
                # there; the new frames' guess gets the same correction, so the window does not start with a jump
                # at the seam, which the optimisation kept (27-104 mm on the mocap bags, log, twentieth session).
                offset = prev.root_trans[prev_offset + n_keep - 1] - root_trans[0]
                if cfg.seam_offset_fade:  # 1 at the seam, 0 at the window's last frame
                    n_new = root_trans.shape[0] - 1
                    offset = offset * torch.linspace(1.0, 0.0, n_new + 1)[1:, None]
                root_trans = root_trans[1:] + offset
                local_rot = local_rot[1:]
        else:
            local_rot = torch.zeros(0, 24, 3, 3)
            root_trans = torch.zeros(0, 3)
        with torch.no_grad():
            if n_keep:
                local_rot = torch.cat([prev.local_rot[prev_offset:prev_offset + n_keep], local_rot])
                root_trans = torch.cat([prev.root_trans[prev_offset:prev_offset + n_keep], root_trans])
            joints, _ = self.skeleton.forward_kinematics(beta, local_rot[None], root_trans[None])
            st = ego.egocentrize(local_rot[None, :, 0], root_trans[None], local_rot[None], joints, fps=cfg.fps,
                                 fixed_ground=cfg.fixed_ground)
            feats = ego.to_features(st)  # (1, T-1, F)
            x0 = prev.features[prev_offset][None].clone() if prev is not None else feats[:, 0].clone()
            ini = ego.InitialState(local_rot[None, 0, 0], root_trans[None, 0], local_rot[None, 0, 1:])
            z = encode_tracking(self.model, x0, ini, feats, local_rot[None, 1:, 0], root_trans[None, 1:])
        state = WindowState(
            obs=obs, R_init=R_wc, omega=torch.zeros(T, 3), centre=C.clone(),
            log_f=torch.tensor(math.log(unit_f)), z=z.clone(), x0=x0,
            root6=matrix_to_rot6d(local_rot[None, 0, 0]).clone(), root_t=root_trans[None, 0].clone(),
            local6=matrix_to_rot6d(local_rot[None, 0, 1:]).clone(), beta=beta.clone())
        if cfg.observed_contacts and T > 1:
            back = init.feet_backwards_motion(pc, R_np)
            st_idx = np.argmax(back, axis=1)
            sc = torch.zeros(T, 2)
            sc[torch.arange(1, T), torch.as_tensor(st_idx)] = 1.0  # the pair (t-1, t) is scored at frame t
            if cfg.observed_contact_margin_mps > 0:  # turning or standing: the feet do not tell stance from swing
                clear = (back.max(1) - back.min(1)) * cfg.fps >= cfg.observed_contact_margin_mps
                sc[1:] *= torch.as_tensor(clear, dtype=torch.float32)[:, None]
            state.stance_contact = sc
        state.guess_joints = joints[0].clone()
        with torch.no_grad():  # how well the encoding tracks the guess: a lost one needs a longer first pass
            chain = rollout(self.model, x0, ini, z, fixed_ground=cfg.fixed_ground, beta=beta, skeleton=self.skeleton)
            state.guess_miss_m = float((chain.joints[0] - joints[0]).square().sum(-1).mean().sqrt())
        if ground_levels is not None and len(ground_levels):
            state.ground_levels = torch.as_tensor(np.asarray(ground_levels), dtype=torch.float32)
        if n_keep:
            state.prev_joints = prev.joints[prev_offset:prev_offset + n_keep].clone()
            state.prev_centre = prev.centre[prev_offset:prev_offset + n_keep].clone()
            state.prev_R_wc = prev.R_wc[prev_offset:prev_offset + n_keep].clone()
        for p in self._params(state):
            p.requires_grad_(True)
        if cfg.fixed_camera:
            for p in (state.omega, state.centre):
                p.requires_grad_(False)
        if cfg.focal_px > 0:
            state.log_f.requires_grad_(False)
        return state

    @staticmethod
    def _params(s: WindowState) -> list[torch.Tensor]:
        return [s.z, s.x0, s.root6, s.root_t, s.local6, s.beta, s.omega, s.centre, s.log_f]

    def _optimizer(self, s: WindowState) -> torch.optim.Optimizer:
        if s.optimizer is None:
            cfg = self.config
            groups = [{"params": [s.z, s.x0, s.root6, s.root_t, s.local6, s.beta], "lr": cfg.lr}]
            if not cfg.fixed_camera:
                groups.append({"params": [s.omega, s.centre], "lr": cfg.camera_lr})
            if cfg.focal_px <= 0:
                groups.append({"params": [s.log_f], "lr": cfg.focal_lr})
            for g in groups:
                g["base_lr"] = g["lr"]
            s.optimizer = torch.optim.Adam(groups, betas=(ADAM_BETA1, cfg.adam_beta2))
        return s.optimizer

    # ------------------------------------------------------------------ objective
    def _evaluate(self, s: WindowState, odometry: Optional[WindowOdometry], b_ransac: float):
        cfg = self.config
        obs = s.obs
        H = obs.image_size[1]
        R_wc = s.R_init @ axis_angle_to_matrix(s.omega)
        ini = ego.InitialState(rot6d_to_matrix(s.root6), s.root_t, rot6d_to_matrix(s.local6))
        r = rollout(self.model, s.x0, ini, s.z, fixed_ground=cfg.fixed_ground, beta=s.beta, skeleton=self.skeleton)
        j, g = r.joints[0], r.global_rot[0]
        lm = blazepose_from_skeleton(j, g, DEFAULT_HEIGHT_M)
        f_px = torch.exp(s.log_f) * H
        kp = torch.as_tensor(obs.keypoints, dtype=torch.float32)
        kc = torch.as_tensor(obs.keypoint_conf * obs.detected[:, None], dtype=torch.float32)
        l3 = torch.as_tensor(obs.local3d, dtype=torch.float32)
        lc = torch.as_tensor(obs.local3d_conf * obs.detected[:, None], dtype=torch.float32)
        terms = {}
        # Coarse to fine: a wide robust kernel first, so that a rough start still feels every keypoint.
        anneal = min(s.iterations / max(cfg.iterations, 1), 1.0)
        scale = cfg.robust_scale * (ROBUST_START_FACTOR ** (1.0 - anneal))
        terms["rep"], px = L.reprojection_loss(lm, R_wc, s.centre, f_px, obs.image_size, kp, kc, scale)
        terms["pose"] = L.local_pose_loss(lm, R_wc, s.centre, l3, lc)
        if cfg.w_lifted_depth > 0:
            with torch.no_grad():  # the data's depth at the current focal; the focal is not moved through it
                tau, ok = lift_hip_position(kp, kc, l3, lc, f_px.detach(), obs.image_size)
            terms["lifted_depth"] = L.lifted_depth_loss(lm, R_wc, s.centre, tau[:, 2], ok, cfg.lifted_depth_robust)
        terms["shape"] = L.shape_loss(s.beta, self.shape_target)
        terms["prior"] = L.prior_loss(r.prior_nll[0], self.model.config.latent)
        contact = L.contact_weights(j, r.contact_prob[0], cfg.fps, cfg.kinematic_contacts)
        skate_contact = contact if s.stance_contact is None else torch.maximum(contact, s.stance_contact)
        terms["skate"] = L.contact_skate_loss(j, skate_contact)
        terms["camera_smooth"] = L.camera_smoothness_loss(R_wc, s.centre)
        if cfg.w_root_smooth > 0:
            terms["root_smooth"] = L.root_smoothness_loss(j, cfg.root_smooth_vertical_factor,
                                                            cfg.root_smooth_vertical_robust_m)
        terms["overlap"] = L.overlap_loss(j, s.centre, s.prev_joints, s.prev_centre)
        terms["upright"] = L.upright_loss(j, cfg.upright_axis, cfg.upright_lean_deg)
        if cfg.w_overlap_orientation > 0 and not cfg.fixed_camera:
            terms["overlap_orientation"] = L.overlap_orientation_loss(R_wc, s.prev_R_wc)
        if cfg.use_step_planes and cfg.w_step_plane > 0:
            terms["step_plane"] = L.step_plane_term(j, contact, r.step_plane_prob[0], cfg.step_plane_labels)
        if cfg.w_support > 0:
            terms["support"] = L.support_plane_loss(j, cfg.support_lag_frames, cfg.support_robust_m,
                                                     cfg.support_kernel)
        if (cfg.w_ground_memory > 0 and s.ground_levels is not None
                and s.iterations >= cfg.ground_memory_start_iteration):
            if s.ground_target is None:  # decided once, when the window's steps have formed (see the config)
                s.ground_target = L.assign_ground_levels(j, s.ground_levels, MERGE_FACTOR * cfg.ground_memory_robust_m)
            terms["ground_memory"] = L.ground_memory_loss(j, contact, *s.ground_target, cfg.ground_memory_robust_m,
                                                          cfg.ground_memory_kernel, cfg.ground_memory_moves)
        # A warm window's kept frames also hold the tilt gauge (their joints and camera centres, through the overlap
        # term and the images), so its upright prior may be weaker (upright_warm_factor < 1; tried and not taken,
        # docs/ESTIMATOR_LOG.md, thirty-second session).
        w_upright = cfg.w_upright if s.prev_joints is None else cfg.w_upright * cfg.upright_warm_factor
        w = {"rep": cfg.w_rep, "pose": cfg.w_pose, "lifted_depth": cfg.w_lifted_depth, "shape": cfg.w_shape,
             "prior": cfg.w_prior, "skate": cfg.w_skate,
             "camera_smooth": cfg.w_camera_smooth, "root_smooth": cfg.w_root_smooth, "upright": w_upright, "overlap": cfg.w_overlap,
             "overlap_orientation": cfg.w_overlap_orientation, "step_plane": cfg.w_step_plane,
             "support": cfg.w_support, "ground_memory": cfg.w_ground_memory}
        if cfg.w_camera_level > 0 and not cfg.fixed_camera:
            terms["camera_level"] = L.camera_level_loss(s.centre, cfg.support_lag_frames, cfg.fps)
            w["camera_level"] = cfg.w_camera_level
        if self.focal_prior is not None and cfg.focal_px <= 0:
            # odometry's self-calibration (singular values of E = K^T F K): a Gaussian on log f
            f0, rel = self.focal_prior
            sigma = max(float(rel), MIN_FOCAL_PRIOR_REL_STD)
            terms["focal_prior"] = ((torch.log(f_px) - math.log(f0)) / sigma).square()
            w["focal_prior"] = cfg.w_focal_prior
        if s.guess_joints is not None and s.iterations < cfg.guess_iterations:
            terms["guess"] = (j - s.guess_joints).square().sum(-1).mean()
            w["guess"] = cfg.w_guess
        if (cfg.use_odometry and odometry is not None and cfg.w_rotation_only_camera > 0
                and odometry.rotation_only_fraction() >= cfg.rotation_only_min_fraction):
            terms["rotation_only_camera"] = L.camera_speed_loss(s.centre)
            w["rotation_only_camera"] = cfg.w_rotation_only_camera
        if cfg.use_odometry and odometry is not None and cfg.w_odometry_orientation > 0 and odometry.num_valid:
            terms["odometry_orientation"] = L.odometry_orientation_loss(R_wc, *odometry.chained_orientations())
            w["odometry_orientation"] = cfg.w_odometry_orientation
        if (cfg.use_odometry and odometry is not None and cfg.w_ground_plane > 0 and odometry.ground_valid is not None
                and bool(odometry.ground_valid.any())):
            up = L.ground_up_at_focal(odometry.ground_up, odometry.ground_focal, f_px.detach())
            terms["ground_plane"] = L.ground_plane_loss(R_wc, up, odometry.ground_valid, cfg.ground_plane_robust,
                                                        cfg.ground_plane_axes)
            w["ground_plane"] = cfg.w_ground_plane
        if cfg.use_odometry and odometry is not None and cfg.w_static_camera > 0 and bool(odometry.static.any()):
            terms["static_camera"] = L.static_camera_loss(R_wc, s.centre, odometry.static)
            w["static_camera"] = cfg.w_static_camera
        if odometry is not None and b_ransac > 0 and odometry.num_valid:
            terms["bias"] = L.odometry_bias_loss(R_wc, s.centre, odometry.rotation, odometry.translation,
                                                 odometry.rot_valid, odometry.trans_known, cfg.s_rt)
            w["bias"] = b_ransac
        total = sum(w[k] * v for k, v in terms.items())
        return total, terms, r, R_wc, f_px, px

    def optimise(self, s: WindowState, iterations: int, odometry: Optional[WindowOdometry] = None,
                 b_ransac: float = 0.0) -> WindowResult:
        """Run ``iterations`` Adam steps (continuing the state's optimiser) and return the estimate."""
        opt = self._optimizer(s)
        cfg = self.config
        t0 = time.perf_counter()
        for i in range(int(iterations)):
            factor = pass_lr_factor(i, int(iterations), cfg.lr_decay_fraction, cfg.lr_final_factor)
            for g in opt.param_groups:
                g["lr"] = g["base_lr"] * factor
            opt.zero_grad(set_to_none=True)
            total, _, _, _, _, _ = self._evaluate(s, odometry, b_ransac)
            if not torch.isfinite(total):
                raise FloatingPointError("window objective is not finite")
            total.backward()
            opt.step()
            with torch.no_grad():
                s.log_f.clamp_(*LOG_UNIT_FOCAL_RANGE)
                if cfg.shape_bound > 0:
                    s.beta.clamp_(-cfg.shape_bound, cfg.shape_bound)
            s.iterations += 1
        s.seconds += time.perf_counter() - t0
        with torch.no_grad():
            total, terms, r, R_wc, f_px, px = self._evaluate(s, odometry, b_ransac)
        return WindowResult(
            frame_indices=s.obs.frame_indices.copy(), joints=r.joints[0].detach().clone(),
            local_rot=r.local_rot[0].detach().clone(), root_trans=r.root_trans[0].detach().clone(),
            features=r.features[0].detach().clone(), R_wc=R_wc.detach().clone(), centre=s.centre.detach().clone(),
            focal_px=float(f_px), contact_prob=r.contact_prob[0].detach().clone(), reprojection_px=px.detach().clone(),
            beta=s.beta[0].detach().clone(), z=s.z[0].detach().clone(),
            losses={k: float(v) for k, v in terms.items()} | {"total": float(total)},
            iterations=s.iterations, seconds=s.seconds)
