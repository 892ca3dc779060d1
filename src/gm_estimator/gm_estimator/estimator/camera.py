"""Pinhole camera of the estimator (thesis eq. 5.14) and camera-path geometry. Pure torch.

Frames (docs/CONVENTIONS.md): world z up, metres; camera optical frame x right, y down, z forward.
A camera pose is T_world_camera: ``R_wc`` (..., 3, 3) maps camera axes to world axes and ``centre``
(..., 3) is the camera position in world, so ``p_cam = R_wc^T (p_world - centre)``.
The focal length is the *unit* focal f = f_px / image height (square pixels, principal point at the
image centre), optimised as log f so that it stays positive.
"""
from __future__ import annotations

import torch

MIN_DEPTH_M = 0.1
"""Points nearer than this in front of the camera are clamped before the perspective division, so a
bad iterate cannot divide by zero; they are penalised by the reprojection loss instead."""


def to_camera(points_world: torch.Tensor, R_wc: torch.Tensor, centre: torch.Tensor) -> torch.Tensor:
    """(T, N, 3) world points, R_wc (T, 3, 3), centre (T, 3) -> (T, N, 3) camera-frame points."""
    return (points_world - centre[:, None]) @ R_wc


def project(points_world: torch.Tensor, R_wc: torch.Tensor, centre: torch.Tensor, focal_px: torch.Tensor,
            image_size: tuple[int, int]) -> tuple[torch.Tensor, torch.Tensor]:
    """Pixels (T, N, 2) and depths (T, N) of world points (T, N, 3) through T_world_camera and f_px."""
    pc = to_camera(points_world, R_wc, centre)
    z = pc[..., 2]
    zc = z.clamp(min=MIN_DEPTH_M)
    w, h = image_size
    uv = torch.stack([focal_px * pc[..., 0] / zc + 0.5 * w, focal_px * pc[..., 1] / zc + 0.5 * h], -1)
    return uv, z


MIN_LIFT_LANDMARKS = 4
"""Landmarks with 2D and 3D confidence needed to place a frame's pose in depth."""


def lift_hip_position(keypoints: torch.Tensor, keypoint_conf: torch.Tensor, local3d: torch.Tensor,
                      local3d_conf: torch.Tensor, focal_px: float | torch.Tensor,
                      image_size: tuple[int, int]) -> tuple[torch.Tensor, torch.Tensor]:
    """Where the detector's hip-centred local pose reprojects best onto its 2D keypoints, per frame.

    keypoints (T, 33, 2) px; local3d (T, 33, 3) m, hip-centred, camera axes; confidences (T, 33); focal_px
    scalar. Each landmark with position tau + l must project to its pixel (u, v): f (tau_x + l_x) =
    u (tau_z + l_z), and the same in y, linear in the mid-hip position tau. Weighted (sqrt(c_2D c_3D))
    least squares over the landmarks, solved through its 3x3 normal equations, batched over frames.
    Returns tau (T, 3) m camera coordinates and ok (T,) bool: at least MIN_LIFT_LANDMARKS landmarks and
    the pose in front of the camera (tau is zero where not ok). Not differentiated (inputs are data).
    """
    w_img, h_img = image_size
    u = keypoints[..., 0] - 0.5 * w_img
    v = keypoints[..., 1] - 0.5 * h_img
    w = (keypoint_conf * local3d_conf).clamp(min=0.0)  # row weight sqrt(c c), squared in the normal equations
    f = torch.as_tensor(focal_px, dtype=keypoints.dtype)
    lx, ly, lz = local3d.unbind(-1)
    zero = torch.zeros_like(u)
    # rows (x then y): [f, 0, -u] tau = u l_z - f l_x ; [0, f, -v] tau = v l_z - f l_y
    ax = torch.stack([f.expand_as(u), zero, -u], -1)
    ay = torch.stack([zero, f.expand_as(v), -v], -1)
    bx, by = u * lz - f * lx, v * lz - f * ly
    ata = torch.einsum("tn,tni,tnj->tij", w, ax, ax) + torch.einsum("tn,tni,tnj->tij", w, ay, ay)
    atb = torch.einsum("tn,tni,tn->ti", w, ax, bx) + torch.einsum("tn,tni,tn->ti", w, ay, by)
    enough = (w > 0).sum(-1) >= MIN_LIFT_LANDMARKS
    eye = torch.eye(3, dtype=ata.dtype).expand_as(ata)
    ata = torch.where(enough[:, None, None], ata, eye)
    tau = torch.linalg.solve(ata, torch.where(enough[:, None], atb, torch.zeros_like(atb)))
    ok = enough & (tau[:, 2] > 0)
    return torch.where(ok[:, None], tau, torch.zeros_like(tau)), ok


def relative_motion(R_wc: torch.Tensor, centre: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Consecutive deltas of a path (T poses) in the CameraDelta convention p_b = R_ba p_a + t_ba.

    Returns R_ba (T-1, 3, 3) and t_ba (T-1, 3) metres (not normalised), a = t, b = t + 1.
    """
    Ra, Rb = R_wc[:-1], R_wc[1:]
    R_ba = Rb.transpose(-1, -2) @ Ra
    t_ba = (Rb.transpose(-1, -2) @ (centre[:-1] - centre[1:])[..., None])[..., 0]
    return R_ba, t_ba


def chain_rotations(R_wc0: torch.Tensor, R_ba: torch.Tensor) -> torch.Tensor:
    """Camera orientations (T, 3, 3) from the first one and T-1 deltas: R_wb = R_wa R_ba^T."""
    out = [R_wc0]
    for k in range(R_ba.shape[0]):
        out.append(out[-1] @ R_ba[k].T)
    return torch.stack(out)


def gravity_aligned_rotation(up_cam: torch.Tensor) -> torch.Tensor:
    """R_wc (3, 3) of a camera that sees world "up" along ``up_cam`` (3,) (camera axes), with yaw 0:
    the camera's forward axis, projected on the ground, is world +y."""
    z_w = up_cam / up_cam.norm()
    fwd = torch.tensor([0.0, 0.0, 1.0], dtype=up_cam.dtype)
    y_w = fwd - (fwd @ z_w) * z_w
    if y_w.norm() < 1e-6:  # looking straight down/up: any horizontal direction will do
        y_w = torch.tensor([0.0, -1.0, 0.0], dtype=up_cam.dtype) - z_w[1] * z_w
    y_w = y_w / y_w.norm()
    x_w = torch.linalg.cross(y_w, z_w)
    return torch.stack([x_w, y_w, z_w])  # rows: world axes in camera coordinates

