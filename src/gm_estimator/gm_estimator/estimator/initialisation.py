"""Initial guess of a window before the cVAE optimisation (thesis 5.4.3 "sensible initialisation").

Steps, all per window of T frames:

1. ``lift_translation``: the hip-centred local pose (camera axes) is placed in front of the camera
   where it best reprojects onto the 2D keypoints with the current focal: a linear least-squares
   problem in the 3 unknowns of the pelvis position (the pose's rotation is already camera-relative).
2. ``up_in_camera``: world "up" in camera axes from the mean torso and leg directions of the local
   pose, leaned back by the forward lean these directions have in real walking (``up_lean_deg``: the
   ankles sit behind the hips). The window optimisation hardly turns this tilt gauge afterwards: the
   first window's camera pitch error follows the cue's (nineteenth session, docs/ESTIMATOR_LOG.md).
3. ``stance_foot_camera_path``: camera centres from the assumption that the stance foot (the lower one,
   or the one moving back against the hips: ``STANCE_RULES``) does not move in the world (a person is a
   legged odometer): C_{t+1} - C_t = R_t f_t - R_{t+1} f_{t+1} for the stance foot's camera-frame
   position f, smoothed. This gives the camera translation a metric scale
   (the body's) where the cVAE would otherwise start from a static camera and have to climb out of
   the "walking in place" basin.
4. ``fit_skeleton``: per-frame inverse kinematics of the skeleton to the world landmarks (batched
   Adam over 6D joint rotations), the pose whose egocentric features are encoded into the initial
   latents (HuMoR's stage 1-2 followed by encoding).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from ..body.keypoints import blazepose_from_skeleton
from ..body.rotations import matrix_to_rot6d, rot6d_to_matrix, rot_z
from ..body.skeleton import DEFAULT_HEIGHT_M, SkeletonModel
from ..body.topology import BLAZEPOSE_INDEX, NUM_JOINTS
from .camera import lift_hip_position
from .losses import second_difference

_B = BLAZEPOSE_INDEX
L_HIP, R_HIP = _B["left_hip"], _B["right_hip"]
L_SHO, R_SHO = _B["left_shoulder"], _B["right_shoulder"]
L_ANK, R_ANK = _B["left_ankle"], _B["right_ankle"]
FOOT_LANDMARKS = ((_B["left_heel"], _B["left_foot_index"]), (_B["right_heel"], _B["right_foot_index"]))

STANCE_RULES = ("lower_foot", "hip_motion")
"""How ``stance_foot_camera_path`` picks the stance foot (its docstring)."""
STANCE_SMOOTH_FRAMES = 9
"""Moving-average length of the stance-foot camera velocity (depth from 2D scale is noisy)."""
LANDMARK_SMOOTH_FRAMES = 5
"""Moving-average length of the lifted camera-frame landmarks before IK: per-frame detector noise
(several cm in depth) would otherwise look like foot motion and hide every contact from the cVAE."""
IK_ITERATIONS = 120
IK_WARM_ITERATIONS = 40
"""IK steps when the new frames start from the previous window's last pose (``warm_start_fit``): on the
dev bags 40 warm steps reach the landmark error of 120 cold ones (a cold start begins at the rest pose)."""
IK_LR = 0.05
IK_REST_WEIGHT = 1e-3
"""Pull of unobserved rotational freedom (e.g. spine twist, wrists) towards the rest pose."""
IK_SMOOTH_WEIGHT = 1.0
"""Temporal smoothness of the fitted joints (per frame^2 joint acceleration, relative weight)."""


def lift_translation(keypoints: np.ndarray, keypoint_conf: np.ndarray, local3d: np.ndarray,
                     local3d_conf: np.ndarray, focal_px: float, image_size: tuple[int, int]
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Mid-hip position in camera coordinates per frame (``camera.lift_hip_position``).

    keypoints (T, 33, 2) px, local3d (T, 33, 3) m hip-centred camera axes, confidences (T, 33).
    Returns tau (T, 3) m and ok (T,) bool; frames without enough landmarks are interpolated from their
    neighbours (ok False; all-False windows get a pose 3 m in front of the camera).
    """
    data = [torch.as_tensor(np.asarray(a), dtype=torch.float64) for a in (keypoints, keypoint_conf, local3d, local3d_conf)]
    tau_t, ok_t = lift_hip_position(*data, float(focal_px), image_size)
    tau, ok = tau_t.numpy(), ok_t.numpy()
    return _fill(tau, ok, default=np.array([0.0, 0.0, 3.0])), ok


def smooth_over_time(x: np.ndarray, frames: int) -> np.ndarray:
    """Centred moving average along axis 0 (edges padded by repetition); x (T, ...)."""
    k = max(1, min(int(frames), x.shape[0]))
    if k == 1:
        return x.copy()
    pad = np.concatenate([np.repeat(x[:1], k // 2, 0), x, np.repeat(x[-1:], k - 1 - k // 2, 0)])
    c = np.cumsum(np.concatenate([np.zeros_like(x[:1]), pad]), 0)
    return (c[k:] - c[:-k]) / k


def _fill(x: np.ndarray, ok: np.ndarray, default: np.ndarray) -> np.ndarray:
    """Linear interpolation over frames (T, D) where ok is False (held at the ends)."""
    if not ok.any():
        return np.broadcast_to(default, x.shape).copy()
    idx = np.arange(x.shape[0])
    return np.stack([np.interp(idx, idx[ok], x[ok, d]) for d in range(x.shape[1])], 1)


def up_in_camera(local3d: np.ndarray, local3d_conf: np.ndarray, detected: np.ndarray,
                 lean_deg: float = 0.0) -> np.ndarray:
    """World up (3,) unit, in camera axes, from torso (hips -> shoulders) and legs (ankles -> hips).

    local3d (T, 33, 3) m, camera axes; local3d_conf (T, 33); detected (T,) bool. lean_deg: the mean
    forward lean of those two directions in the body (degrees, forward positive); the mean direction is
    turned back by it about the hips' left-right axis (:func:`lean_back`). Falls back to the camera's -y
    axis (an upright camera) when no frame has the landmarks."""
    vecs, lefts = [], []
    for t in np.nonzero(detected)[0]:
        c = local3d_conf[t]
        p = local3d[t]
        if min(c[L_HIP], c[R_HIP]) > 0:
            lefts.append(_unit(p[L_HIP] - p[R_HIP]))
        if min(c[L_HIP], c[R_HIP], c[L_SHO], c[R_SHO]) > 0:
            vecs.append(_unit(0.5 * (p[L_SHO] + p[R_SHO]) - 0.5 * (p[L_HIP] + p[R_HIP])))
        if min(c[L_HIP], c[R_HIP], c[L_ANK], c[R_ANK]) > 0:
            vecs.append(_unit(0.5 * (p[L_HIP] + p[R_HIP]) - 0.5 * (p[L_ANK] + p[R_ANK])))
    if not vecs:
        return np.array([0.0, -1.0, 0.0])
    up = _unit(np.mean(vecs, 0))
    return lean_back(up, np.mean(lefts, 0), lean_deg) if lefts else up


def lean_back(up: np.ndarray, left: np.ndarray, lean_deg: float) -> np.ndarray:
    """``up`` (3,) turned back by ``lean_deg`` degrees about the body's left axis ``left`` (3,), i.e. away
    from the body's forward direction (left x up). A unit vector; unchanged for lean_deg 0 or a left axis
    parallel to up."""
    forward = np.cross(left, up)
    n = float(np.linalg.norm(forward))
    if lean_deg == 0.0 or n < 1e-9:
        return up
    a = np.radians(lean_deg)
    return _unit(np.cos(a) * up - np.sin(a) * forward / n)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / max(float(np.linalg.norm(v)), 1e-9)


def _foot_positions(landmarks_cam: np.ndarray) -> np.ndarray:
    """(T, 33, 3) landmarks -> (T, 2, 3) left and right foot (mean of heel and toe), same frame."""
    return np.stack([landmarks_cam[:, list(ids)].mean(1) for ids in FOOT_LANDMARKS], 1)


def stance_foot_camera_path(landmarks_cam: np.ndarray, R_wc: np.ndarray, detected: np.ndarray,
                            smooth_frames: int = STANCE_SMOOTH_FRAMES, rule: str = "lower_foot") -> np.ndarray:
    """Camera centres (T, 3) m from a static stance foot; frame 0's centre is at x = y = 0 with the
    frame-0 lower foot at z = 0 (so the world ground starts at height 0).

    landmarks_cam (T, 33, 3) camera coordinates; R_wc (T, 3, 3) camera orientations; detected (T,).
    ``rule`` picks the stance foot between frames t and t + 1 (:data:`STANCE_RULES`):

    * ``lower_foot``: the lower of the two feet;
    * ``hip_motion``: the foot moving most *backwards relative to the hips* along the body's facing
      direction (:func:`stance_foot_by_hip_motion`). A planted foot moves back against the hips at walking
      speed; the swinging one moves forwards. Under several cm of detector noise the lower foot is nearly a
      coin toss, and taking the swing foot makes the camera path too short. The mean ratio of a window's
      initial camera displacement to the truth on the dev bags d1-d10 was 0.75 with ``lower_foot`` and
      0.92 with ``hip_motion``. The optimisation does not correct that speed afterwards (README, *Measured
      numbers*, sixth session).
    """
    if rule not in STANCE_RULES:
        raise ValueError(f"stance rule {rule!r}: one of {', '.join(STANCE_RULES)}")
    T = landmarks_cam.shape[0]
    feet = _foot_positions(landmarks_cam)
    fw = np.einsum("tij,tfj->tfi", R_wc, feet)  # camera-centred, world axes
    stance = stance_foot_by_hip_motion(landmarks_cam, R_wc) if rule == "hip_motion" else np.argmin(fw[:-1, :, 2], axis=1)
    vel = np.zeros((max(T - 1, 0), 3))
    ok = np.zeros(max(T - 1, 0), bool)
    for t in range(T - 1):
        if detected[t] and detected[t + 1]:
            s = int(stance[t])
            vel[t] = fw[t, s] - fw[t + 1, s]
            ok[t] = True
    if T > 1:
        vel = smooth_over_time(_fill(vel, ok, default=np.zeros(3)), smooth_frames)
    c = np.zeros((T, 3))
    c[1:] = np.cumsum(vel, 0)
    first = np.nonzero(detected)[0]
    ground = fw[first[0], :, 2].min() + c[first[0], 2] if len(first) else -1.5
    c[:, 2] -= ground
    return c


def stance_foot_by_hip_motion(landmarks_cam: np.ndarray, R_wc: np.ndarray) -> np.ndarray:
    """(T - 1,) index (0 = left, 1 = right) of the stance foot between frames t and t + 1.

    The foot (mean of heel and toe landmarks) whose hip-relative displacement, in world axes, points
    furthest backwards along the body's horizontal facing direction (the hip line crossed with world
    up; the body faces away from its right-to-left hip vector turned by -90 deg about z).
    landmarks_cam (T, 33, 3) camera coordinates; R_wc (T, 3, 3).
    """
    if landmarks_cam.shape[0] < 2:
        return np.zeros(0, int)
    return np.argmax(feet_backwards_motion(landmarks_cam, R_wc), axis=1)


def feet_backwards_motion(landmarks_cam: np.ndarray, R_wc: np.ndarray) -> np.ndarray:
    """(T - 1, 2) m per frame: how far each foot (left, right) moves backwards against the hips along the
    body's facing direction between frames t and t + 1 (:func:`stance_foot_by_hip_motion`'s measure). In a
    walk the stance foot's is about +speed / fps and the swing foot's about -speed / fps."""
    T = landmarks_cam.shape[0]
    feet = _foot_positions(landmarks_cam)
    hips = 0.5 * (landmarks_cam[:, L_HIP] + landmarks_cam[:, R_HIP])
    rel = np.einsum("tij,tfj->tfi", R_wc, feet - hips[:, None])
    left = np.einsum("tij,tj->ti", R_wc, landmarks_cam[:, L_HIP] - landmarks_cam[:, R_HIP])
    forward = np.cross(left, np.array([0.0, 0.0, 1.0]))
    forward[:, 2] = 0.0
    forward /= np.maximum(np.linalg.norm(forward, axis=1, keepdims=True), 1e-9)
    return -np.einsum("tfi,ti->tf", rel[1:] - rel[:-1], forward[:-1])


@dataclass
class SkeletonFit:
    """local_rot (T, 24, 3, 3) parent-relative ([0] = root in world), root_trans (T, 3) m,
    joints (T, 24, 3) m, landmark_error_m (T,) mean confidence-weighted landmark distance."""

    local_rot: torch.Tensor
    root_trans: torch.Tensor
    joints: torch.Tensor
    landmark_error_m: torch.Tensor


def _root_yaw(landmarks_w: np.ndarray, conf: np.ndarray) -> np.ndarray:
    """Per-frame body yaw (T,) from the hip and shoulder lines: the rest pose faces +y with its
    left side at -x, so Rz(yaw) @ (-1, 0, 0) is the right-to-left direction."""
    lr = (landmarks_w[:, L_HIP] - landmarks_w[:, R_HIP]) + (landmarks_w[:, L_SHO] - landmarks_w[:, R_SHO])
    yaw = np.arctan2(-lr[:, 1], -lr[:, 0])
    return np.unwrap(yaw)


def warm_start_fit(last_local_rot: torch.Tensor, landmarks_w: np.ndarray) -> SkeletonFit:
    """IK start for new frames from the last estimated frame's pose: its joint rotations (24, 3, 3) for
    every frame, the root at each frame's landmark mid-hip (T, 33, 3) m world. For ``fit_skeleton(init=)``."""
    T = landmarks_w.shape[0]
    hips = torch.as_tensor(0.5 * (landmarks_w[:, L_HIP] + landmarks_w[:, R_HIP]), dtype=torch.float32)
    return SkeletonFit(last_local_rot.float().expand(T, -1, -1, -1).clone(), hips, torch.zeros(T, 0, 3), torch.zeros(T))


def fit_skeleton(landmarks_w: np.ndarray, conf: np.ndarray, skeleton: SkeletonModel,
                 beta: torch.Tensor | None = None, iterations: int = IK_ITERATIONS, lr: float = IK_LR,
                 init: SkeletonFit | None = None) -> SkeletonFit:
    """Per-frame IK of the skeleton to BlazePose landmarks.

    landmarks_w (T, 33, 3) m world, conf (T, 33). Optimises the 24 joint rotations (6D) and the root
    position of every frame at once; ``init`` warm-starts (e.g. from the previous window).
    """
    T = landmarks_w.shape[0]
    target = torch.as_tensor(landmarks_w, dtype=torch.float32)
    w = torch.as_tensor(conf, dtype=torch.float32)
    beta = skeleton.zero_beta(1) if beta is None else beta.reshape(1, -1).float()
    if init is not None:
        rot0, trans0 = init.local_rot.float(), init.root_trans.float()
    else:
        yaw = torch.as_tensor(_root_yaw(landmarks_w, conf), dtype=torch.float32)
        rot0 = torch.eye(3).expand(T, NUM_JOINTS, 3, 3).clone()
        rot0[:, 0] = rot_z(yaw)
        trans0 = 0.5 * (target[:, L_HIP] + target[:, R_HIP])
    rest6 = matrix_to_rot6d(torch.eye(3)).expand(T, NUM_JOINTS - 1, 6)
    p6 = matrix_to_rot6d(rot0).clone().requires_grad_(True)
    tr = trans0.clone().requires_grad_(True)
    opt = torch.optim.Adam([p6, tr], lr=lr)
    denom = w.sum().clamp(min=1.0)

    def landmarks():
        R = rot6d_to_matrix(p6)
        j, g = skeleton.forward_kinematics(beta, R[None], tr[None])
        return R, j[0], blazepose_from_skeleton(j[0], g[0], DEFAULT_HEIGHT_M)

    for _ in range(int(iterations)):
        opt.zero_grad()
        _, j, lm = landmarks()
        loss = ((lm - target).square().sum(-1) * w).sum() / denom
        loss = loss + IK_REST_WEIGHT * (p6[:, 1:] - rest6).square().sum() / T
        if T > 2:
            loss = loss + IK_SMOOTH_WEIGHT * second_difference(j).square().sum(-1).mean()
        loss.backward()
        opt.step()
    with torch.no_grad():
        R, j, lm = landmarks()
        err = ((lm - target).norm(dim=-1) * w).sum(-1) / w.sum(-1).clamp(min=1e-6)
    return SkeletonFit(R.detach(), tr.detach(), j.detach(), err)
