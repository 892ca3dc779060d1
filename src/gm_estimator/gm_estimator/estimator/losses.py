"""Loss terms of the window optimisation (thesis 5.4.3 eq. 5.13-5.19, 5.5.2). Pure torch.

Every term is a mean (per frame, landmark or frame pair) so that its weight does not depend on the
window length. Units are stated per function; the weights in ``EstimatorConfig`` make them comparable.
"""
from __future__ import annotations

import math
from typing import Optional

import numpy as np
import torch

from ..body.contacts import C_FC, same_plane_streaks, step_plane_labels, step_plane_loss
from ..body.topology import BLAZEPOSE_INDEX, FOOT_JOINTS, JOINT_INDEX
from .camera import MIN_DEPTH_M, project, relative_motion, to_camera
from .config import (GROUND_MEMORY_KERNEL_CHOICES, GROUND_MEMORY_MOVES_CHOICES, GROUND_PLANE_AXES_CHOICES,
                     SUPPORT_KERNEL_CHOICES, UPRIGHT_AXIS_CHOICES)

L_HIP, R_HIP = BLAZEPOSE_INDEX["left_hip"], BLAZEPOSE_INDEX["right_hip"]
NECK = JOINT_INDEX["neck"]
PELVIS = JOINT_INDEX["pelvis"]
CONTACT_SOFTNESS = 0.05
"""m/s: width of the soft step from contact to swing around c_fc in ``contact_weights``."""
ANKLES = (JOINT_INDEX["left_ankle"], JOINT_INDEX["right_ankle"])
HIPS = (JOINT_INDEX["left_hip"], JOINT_INDEX["right_hip"])


def reprojection_loss(landmarks_w: torch.Tensor, R_wc: torch.Tensor, centre: torch.Tensor, focal_px: torch.Tensor,
                      image_size: tuple[int, int], keypoints: torch.Tensor, conf: torch.Tensor,
                      robust_scale: float) -> tuple[torch.Tensor, torch.Tensor]:
    """L_rep (eq. 5.15), confidence weighted and robust (Geman-McClure on the image-height-normalised
    residual, scale ``robust_scale``), so gross keypoint outliers cost at most their weight.

    landmarks_w (T, 33, 3) m; keypoints (T, 33, 2) px; conf (T, 33). Returns (loss, per-frame mean
    pixel error (T,) for reporting; NaN where a frame has no confident keypoint). Points behind the
    camera add a quadratic penalty on their depth deficit (m^2).
    """
    uv, depth = project(landmarks_w, R_wc, centre, focal_px, image_size)
    h = float(image_size[1])
    r2 = ((uv - keypoints) / h).square().sum(-1)
    rho = r2 / (r2 + robust_scale ** 2)
    wsum = conf.sum().clamp(min=1e-6)
    behind = torch.relu(MIN_DEPTH_M - depth).square()
    loss = (rho * conf).sum() / wsum + (behind * (conf > 0)).mean()
    with torch.no_grad():
        px = (uv - keypoints).norm(dim=-1)
        cs = conf.sum(-1)
        per_frame = torch.where(cs > 0, (px * conf).sum(-1) / cs.clamp(min=1e-6), torch.full_like(cs, float("nan")))
    return loss, per_frame


def local_pose_loss(landmarks_w: torch.Tensor, R_wc: torch.Tensor, centre: torch.Tensor, local3d: torch.Tensor,
                    conf: torch.Tensor) -> torch.Tensor:
    """L_P (eq. 5.17 in joint form): the model's landmarks seen from the camera, re-centred on the
    mid-hip point, against the detector's local pose (camera axes). The camera rotation thereby
    compensates the root orientation as in 5.17. Confidence-weighted mean squared distance, m^2."""
    pc = to_camera(landmarks_w, R_wc, centre)
    pc = pc - 0.5 * (pc[:, L_HIP:L_HIP + 1] + pc[:, R_HIP:R_HIP + 1])
    d2 = (pc - local3d).square().sum(-1)
    return (d2 * conf).sum() / conf.sum().clamp(min=1e-6)


def lifted_depth_loss(landmarks_w: torch.Tensor, R_wc: torch.Tensor, centre: torch.Tensor,
                      lifted_depth: torch.Tensor, valid: torch.Tensor, robust: float) -> torch.Tensor:
    """The model's mid-hip depth against ``lifted_depth`` (camera.lift_hip_position's tau_z: where the
    detector's local pose, which has metric proportions, reprojects onto the 2D keypoints).

    landmarks_w (T, 33, 3) m; lifted_depth (T,) m; valid (T,) bool. Geman-McClure of log(z / z_lifted)
    with scale ``robust`` (unitless), mean over valid frames; 0 if none.
    """
    pc = to_camera(landmarks_w[:, [L_HIP, R_HIP]], R_wc, centre).mean(1)
    z = pc[:, 2].clamp(min=MIN_DEPTH_M)
    r2 = torch.log(z / lifted_depth.clamp(min=MIN_DEPTH_M)).square()
    rho = r2 / (r2 + robust ** 2)
    return (rho * valid).sum() / valid.sum().clamp(min=1)


def shape_loss(beta: torch.Tensor, target: Optional[torch.Tensor] = None) -> torch.Tensor:
    """L_B (eq. 5.18): the body shape (1, K) towards the target (K,): the shape the detector's local
    pose implies (shape_target.py), or the mean body (zeros) without one. Mean square of the difference
    (the thesis' L1 would pull at full strength however close the shape already is)."""
    return (beta if target is None else beta - target).square().mean()


def prior_loss(prior_nll: torch.Tensor, latent_size: int) -> torch.Tensor:
    """Latents under the learned conditional prior: mean -log p(z_t | x_{t-1}) per latent dim (nats)."""
    return prior_nll.mean() / float(latent_size)


def contact_weights(joints: torch.Tensor, contact_prob: torch.Tensor, fps: float, kinematic: bool,
                    threshold: float = C_FC, softness: float = CONTACT_SOFTNESS) -> torch.Tensor:
    """Per-frame foot contact weights (T, 2) in [0, 1], constants for the losses.

    The cVAE's contact head (HuMoR) alone; with ``kinematic`` also the estimate's own slow feet
    (a soft step at the 5.4.2 threshold c_fc on the foot speed), whichever is larger: on noisy
    detections the decoded feet are rarely clean enough for the head to fire, and then neither the
    skating term nor the step planes would engage."""
    w = contact_prob.detach()
    if kinematic:
        feet = joints.detach()[:, list(FOOT_JOINTS)]
        speed = torch.cat([torch.zeros_like(feet[:1, :, 0]), (feet[1:] - feet[:-1]).norm(dim=-1) * fps])
        w = torch.maximum(w, torch.sigmoid((threshold - speed) / softness))
    return w


def contact_skate_loss(joints: torch.Tensor, contact_prob: torch.Tensor) -> torch.Tensor:
    """Feet the cVAE predicts in contact do not move (HuMoR's contact velocity term):
    mean over frames of p_contact * |foot displacement|^2, (m/frame)^2. joints (T, 24, 3), prob (T, 2)."""
    feet = joints[:, list(FOOT_JOINTS)]
    d2 = (feet[1:] - feet[:-1]).square().sum(-1)
    return (contact_prob[1:].detach() * d2).mean()


def step_plane_term(joints: torch.Tensor, contact_prob: torch.Tensor, step_plane_prob: torch.Tensor,
                    labels: str = "cvae") -> torch.Tensor:
    """L_S (eq. 5.13) with the streaks from contact weights (``contact_weights``) and step-plane labels S
    (constants in each evaluation). Mean |height deviation| per contact, m.

    labels: "cvae" takes the cVAE's step-plane head (5.4.2); "geometry" labels consecutive contacts as one
    plane when the estimate's own contact heights are within the label tolerance (``step_plane_labels``,
    the rule that made the training labels); "both" needs the two to agree. The head's label is close to
    unpredictable (model card), and where it is wrong across a real step, L_S pulls the two feet to one
    height."""
    c = contact_prob.detach().numpy() > 0.5
    onset = np.zeros_like(c)
    onset[0] = c[0]
    onset[1:] = c[1:] & ~c[:-1]
    if labels == "geometry":
        S = step_plane_labels(joints.detach(), onset)
    elif labels in ("cvae", "both"):
        S = step_plane_prob.detach().numpy() > 0.5
        if labels == "both":
            S = S & step_plane_labels(joints.detach(), onset)
    else:
        raise ValueError(f"step-plane labels {labels!r}: cvae, geometry or both")
    streaks = same_plane_streaks(onset, S)
    return step_plane_loss(joints, streaks, reduction="mean")


SUPPORT_SOFTMIN_M = 0.01
"""m: temperature of the soft minimum over the feet heights in ``support_height`` (smooth where the
lower foot changes at a step)."""


def support_height(joints: torch.Tensor, softmin_m: float = SUPPORT_SOFTMIN_M) -> torch.Tensor:
    """Height of what carries the body: a soft minimum over the foot joints' z, (T,) m, world z up.
    joints (T, 24, 3) m."""
    z = joints[:, list(FOOT_JOINTS), 2]
    return -softmin_m * torch.logsumexp(-z / softmin_m, dim=-1)


def support_plane_loss(joints: torch.Tensor, lag_frames: int, robust_m: float,
                       kernel: str = "geman_mcclure") -> torch.Tensor:
    """The ground is piecewise flat: the support height ``support_height`` changes little over
    ``lag_frames`` (about one step) except where the subject steps onto another plane.

    Geman-McClure on the lagged difference d_t = h_{t+L} - h_t with scale ``robust_m``: a slow drift
    (a walk tilted by a wrong world up, a body rising on z-traversal noise) stays in the quadratic part
    and is pulled flat, while a real step (d of 10 cm and more for a while) saturates and costs a
    bounded amount. Lagged rather than frame-to-frame so that the heel-to-toe roll within a step,
    which repeats every step, cancels. Dimensionless mean over the frame pairs (0 if T <= L).

    kernel: "geman_mcclure" d^2 / (d^2 + s^2), or "welsch" 1 - exp(-d^2 / (2 s^2)). Geman-McClure's pull on a
    step falls only as 2 s^2 / d^3 (at a 17 cm step with s = 3 cm about 1/60 of its peak, but never zero);
    Welsch's pull vanishes beyond about 3 s, so it leaves a full step alone and pulls a drift of a few cm per
    step flat as before. Both still flattened real steps in the estimator (a step in the making is small
    first), which is why the term is off by default (docs/ESTIMATOR_LOG.md, fifteenth session)."""
    h = support_height(joints)
    L = int(lag_frames)
    if h.shape[0] <= L or L < 1:
        return h.new_zeros(())
    d2 = (h[L:] - h[:-L]).square()
    s2 = robust_m ** 2
    if kernel == "welsch":
        return (1.0 - torch.exp(-0.5 * d2 / s2)).mean()
    if kernel == "geman_mcclure":
        return (d2 / (d2 + s2)).mean()
    raise ValueError(f"support kernel {kernel!r}: one of {', '.join(SUPPORT_KERNEL_CHOICES)}")


def assign_ground_levels(joints: torch.Tensor, levels: torch.Tensor, gate_m: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Which remembered level each foot stands on, decided once per window (``ground_memory_loss``): the
    nearest level (T, 2) m, and whether the foot is within ``gate_m`` of it (T, 2) bool. A foot farther from
    every level is on new ground (a box, a step down) and stays free. joints (T, 24, 3) m world z up."""
    z = joints.detach()[:, list(FOOT_JOINTS), 2]
    d = (z[..., None] - levels.to(z)).abs()  # (T, 2, L)
    nearest = d.argmin(-1)
    return levels.to(z)[nearest], d.gather(-1, nearest[..., None])[..., 0] <= gate_m


def ground_memory_loss(joints: torch.Tensor, contact: torch.Tensor, target: torch.Tensor, on_level: torch.Tensor,
                       robust_m: float, kernel: str = "welsch", moves: str = "feet") -> torch.Tensor:
    """Planted feet stand on a ground already walked on (``ground_memory.GroundMemory``): each planted foot's
    height against its level (``assign_ground_levels``), Welsch 1 - exp(-r^2 / (2 s^2)) with s = ``robust_m``,
    weighted by its contact. A window that climbs a few cm is pulled back onto the level, while feet the
    assignment found on new ground are free. Dimensionless mean over frames x feet.

    kernel: "welsch", or "quadratic" r^2 / (2 s^2) (the same curvature at the level; it keeps pulling a foot that
    has overshot its level by more than 3 s, where the Welsch pull has faded).

    moves: "feet" (the gradient reaches the foot joints, so the legs may stretch rather than the body come down)
    or "root" (the foot heights are the pelvis height plus a constant offset, so only the pelvis height feels the
    pull and the body is lowered as a whole). The value is the same.

    joints (T, 24, 3) m world z up; contact (T, 2) weights of FOOT_JOINTS (constants); target (T, 2) m;
    on_level (T, 2) bool."""
    z = joints[:, list(FOOT_JOINTS), 2]
    if moves == "root":
        pelvis = joints[:, PELVIS:PELVIS + 1, 2]
        z = pelvis + (z - pelvis).detach()
    elif moves != "feet":
        raise ValueError(f"ground memory moves {moves!r}: one of {', '.join(GROUND_MEMORY_MOVES_CHOICES)}")
    u = 0.5 * (z - target).square() / robust_m ** 2
    if kernel == "welsch":
        rho = 1.0 - torch.exp(-u)
    elif kernel == "quadratic":
        rho = u
    else:
        raise ValueError(f"ground memory kernel {kernel!r}: one of {', '.join(GROUND_MEMORY_KERNEL_CHOICES)}")
    return (contact.detach() * on_level.to(z) * rho).mean()


def camera_level_loss(centre: torch.Tensor, lag_frames: int, fps: float) -> torch.Tensor:
    """A handheld or robot camera is carried at a roughly constant height: mean squared vertical speed of
    the camera over ``lag_frames`` (about one step, so the carrier's bob cancels), (m/s)^2. centre (T, 3) m,
    world z up. Fixes the tilt gauge that reprojection leaves free (camera and body tilted together):
    without it 7 of 10 dev bags' paths sank 0.28-0.61 m over 4.5 s, and the support term then flattens
    real steps to keep the body's feet level with that sinking camera. 0 if T <= lag_frames."""
    L = int(lag_frames)
    if centre.shape[0] <= L or L < 1:
        return centre.new_zeros(())
    vz = (centre[L:, 2] - centre[:-L, 2]) * (float(fps) / L)
    return vz.square().mean()


def second_difference(x: torch.Tensor) -> torch.Tensor:
    """(T, ...) -> (T - 2, ...) x[t+1] - 2 x[t] + x[t-1] along the first (time) axis: the per-frame^2
    acceleration of a path sampled once per frame."""
    return x[2:] - 2 * x[1:-1] + x[:-2]


def camera_smoothness_loss(R_wc: torch.Tensor, centre: torch.Tensor) -> torch.Tensor:
    """Handheld cameras move smoothly: mean squared second difference of the centres (m/frame^2)^2
    plus that of the orientation matrices (Frobenius, per frame^2)."""
    if centre.shape[0] < 3:
        return centre.new_zeros(())
    acc = second_difference(centre)
    racc = second_difference(R_wc)
    return acc.square().sum(-1).mean() + racc.square().sum((-1, -2)).mean()


def root_smoothness_loss(joints: torch.Tensor, vertical_factor: float = 1.0,
                         vertical_robust_m: float = 0.0) -> torch.Tensor:
    """The subject's centre of mass moves smoothly: mean squared second difference of the pelvis
    (joint 0) over the window, (m/frame^2)^2, its vertical part weighted by ``vertical_factor``.

    vertical_robust_m > 0 (m/frame^2) puts the vertical part through a Geman-McClure kernel of that scale,
    a^2 s^2 / (a^2 + s^2): jitter well below s costs as before, while the few large accelerations of a real step
    down or up (11-18 mm/frame^2 at the landings of the mocap obstacle walks, under 3 mm/frame^2 for the median
    frame) cost at most s^2 each. joints (T, 24, 3) metres, world frame, z up."""
    if joints.shape[0] < 3:
        return joints.new_zeros(())
    acc = second_difference(joints[:, 0]).square()
    vertical = acc[:, 2]
    if vertical_robust_m > 0:
        s2 = float(vertical_robust_m) ** 2
        vertical = vertical * s2 / (vertical + s2)
    return (acc[:, 0] + acc[:, 1] + float(vertical_factor) * vertical).mean()


def odometry_bias_loss(R_wc: torch.Tensor, centre: torch.Tensor, odo_R: torch.Tensor, odo_t: torch.Tensor,
                       rot_valid: torch.Tensor, trans_known: torch.Tensor, s_rt: float) -> torch.Tensor:
    """Distance of the cVAE camera path to the odometry deltas (5.5.2, the same form as eq. 5.22):
    s_RT * |R_cVAE - R_8P|_F + |t_cVAE - t_8P| per frame pair, t as unit directions (the odometry has
    no scale). odo_R (T-1, 3, 3), odo_t (T-1, 3), masks (T-1,) bool. Mean over the valid pairs."""
    R_ba, t_ba = relative_motion(R_wc, centre)
    rv = rot_valid.float()
    tk = trans_known.float()
    if rv.sum() == 0:
        return centre.new_zeros(())
    dr = (R_ba - odo_R).square().sum((-1, -2)).clamp(min=1e-12).sqrt()
    tn = t_ba / t_ba.norm(dim=-1, keepdim=True).clamp(min=1e-6)
    dt = (tn - odo_t).square().sum(-1).clamp(min=1e-12).sqrt()
    return (s_rt * dr * rv + dt * tk).sum() / rv.sum()


def odometry_orientation_loss(R_wc: torch.Tensor, reference: torch.Tensor, chained: torch.Tensor,
                              mask: torch.Tensor) -> torch.Tensor:
    """Camera orientations against odometry's chained rotations: mean over the masked frames k of the
    squared Frobenius distance between the estimate's R_{k <- ref_k} =
    R_wc[k]^T R_wc[ref_k] and odometry's product of deltas from frame ref_k to k (``chained``).

    The per-pair bias (odometry_bias_loss) costs a slow drift of 0.05 deg/frame almost nothing per pair,
    and such a drift of the pitch lifts a person on flat ground (README, eleventh session); chained over a
    window, the odometry's wide-baseline rotations (gm_odometry.wide_rotation) hold it. R_wc (T, 3, 3);
    reference (T,) long: first frame of k's unbroken odometry chain; chained (T, 3, 3); mask (T,) bool
    (frames after their chain's first). Dimensionless; 0 without masked frames."""
    m = mask.float()
    if m.sum() == 0:
        return R_wc.new_zeros(())
    R_rel = R_wc.transpose(-1, -2) @ R_wc[reference]
    return ((R_rel - chained).square().sum((-1, -2)) * m).sum() / m.sum()


def ground_up_at_focal(up: torch.Tensor, formed_px: torch.Tensor, focal_px: torch.Tensor) -> torch.Tensor:
    """Odometry's ground ups (T, 3), formed with focal lengths formed_px (T,) px (0 = unknown: left as they are),
    as they would be at the estimate's focal_px (scalar px), to first order: rays (u/f, v/f, 1) formed with f_o
    instead of f stretch the scene by f/f_o across the view, which turns a plane's normal (n_x, n_y, n_z) into
    (n_x, n_y, n_z f/f_o) up to scale; this undoes it. A 9 % short focal (m6 of the mocap bags, 436 against 480 px)
    tilted the floor by -2.2 deg on average, -0.9 deg after this (-0.2 deg formed at the true focal)."""
    ratio = torch.where(formed_px > 0, formed_px / focal_px, torch.ones_like(formed_px))
    u = up * torch.stack([torch.ones_like(ratio), torch.ones_like(ratio), ratio], -1)
    return u / u.norm(dim=-1, keepdim=True).clamp(min=1e-9)


def ground_plane_loss(R_wc: torch.Tensor, up: torch.Tensor, valid: torch.Tensor, robust: float,
                      axes: str = "tilt") -> torch.Tensor:
    """The window's camera tilt against odometry's ground plane: odometry's up of the scene's dominant level
    plane in each valid camera k (gm_odometry.ground_plane), turned into the world by the estimated camera,
    w_k = R_wc[k] up_k, is vertical when the estimate's pitch and roll are right. The term is the squared
    horizontal part of the robust mean of the w_k (dimensionless, about the squared tilt in radians; 0 without
    valid frames).

    Only the window's mean tilt is held: each frame's measurement is noisy (about 1 deg), and odometry's
    rotations already fix the camera's turning within the window, so a per-frame pull would shake the camera
    and with it the person's world position. The mean is weighted by Geman-McClure weights of each frame's
    own residual |w_k - e_z| at scale ``robust`` (held constant within a step), which bounds what a wrong
    plane (a ramp, a large box side within the cone) can do. The image of the person does not fix this gauge
    (tilting camera and body together changes no observation); the scene does, where the camera moves enough
    to triangulate it. R_wc (T, 3, 3); up (T, 3) unit, optical frames; valid (T,) bool.

    ``axes`` (:data:`GROUND_PLANE_AXES_CHOICES`): ``tilt`` holds both pitch and roll; ``roll`` only the part along
    the cameras' mean horizontal right axis. A wrong focal steepens or flattens the triangulated floor, which
    moves its pitch but not its roll (ground_up_at_focal), so ``roll`` leaves the pitch to the posture prior."""
    if axes not in GROUND_PLANE_AXES_CHOICES:
        raise ValueError(f"ground-plane axes {axes!r}: one of {', '.join(GROUND_PLANE_AXES_CHOICES)}")
    m = valid.float()
    if m.sum() == 0:
        return R_wc.new_zeros(())
    w = (R_wc @ up.unsqueeze(-1)).squeeze(-1)  # (T, 3) the measured up in the estimate's world
    with torch.no_grad():
        r2 = (w - w.new_tensor([0.0, 0.0, 1.0])).square().sum(-1)
        weight = m / (1.0 + r2 / (robust * robust)).square()
    mean = (w * weight[:, None]).sum(0) / weight.sum().clamp(min=1e-12)
    if axes == "roll":
        with torch.no_grad():
            right = (R_wc[:, :2, 0] * m[:, None]).sum(0)
            right = right / right.norm().clamp(min=1e-9)
        return (mean[:2] * right).sum().square()
    return mean[:2].square().sum()


def static_camera_loss(R_wc: torch.Tensor, centre: torch.Tensor, static: torch.Tensor) -> torch.Tensor:
    """Pairs odometry found static (no image motion of the background) keep the camera where it was:
    squared centre step (m^2) plus squared rotation change (Frobenius) per static pair, mean over the
    static pairs. R_wc (T, 3, 3), centre (T, 3), static (T-1,) bool. Unlike the bias term this needs no
    schedule: a static verdict is not an estimate to be traded against the body."""
    m = static.float()
    if m.sum() == 0:
        return centre.new_zeros(())
    d2 = (centre[1:] - centre[:-1]).square().sum(-1) + (R_wc[1:] - R_wc[:-1]).square().sum((-1, -2))
    return (d2 * m).sum() / m.sum()


def camera_speed_loss(centre: torch.Tensor) -> torch.Tensor:
    """Mean squared step of the camera centre, (m/frame)^2. centre (T, 3) m; 0 if T < 2.

    For windows in which odometry saw no parallax (nearly every pair a homography): the camera turned
    but hardly moved. Nothing else stops the estimated camera from drifting along the view axis (the
    subject's size fits at every depth; the legs fix only its motion in the world). A soft prior, not a
    pin; off by default (``w_rotation_only_camera`` 0), because odometry on real videos also returns
    homographies for a camera that follows the person (README, tenth session)."""
    if centre.shape[0] < 2:
        return centre.new_zeros(())
    return (centre[1:] - centre[:-1]).square().sum(-1).mean()


def upright_loss(joints: torch.Tensor, axis: str = "trunk", lean_deg: float = 0.0) -> torch.Tensor:
    """Gravity: averaged over the window, a body axis leans forward by ``lean_deg`` and not sideways. Fixes
    the tilt gauge that reprojection and the local pose leave free (tilting camera and body together changes
    neither), which otherwise lets a flat walk drift up or down a slope. Squared horizontal difference
    between the mean unit axis and the unit vector ``lean_deg`` forward of vertical (dimensionless; forward:
    the hips' facing direction averaged over the window); per-frame lean is left free. joints (T, 24, 3) m,
    world z up.

    ``axis`` (:data:`UPRIGHT_AXIS_CHOICES`):

    * ``trunk``: pelvis -> neck. People lean their trunk by several degrees, and not all alike: over the
      windows of the mocap_dev bags its true forward lean is +1.3 +- 5.2 deg (mean +- sd; 03_03, a walk over
      obstacles, +6.5 to +16.6 deg), and the estimated camera's pitch error follows the difference
      (twenty-fifth session).
    * ``ankles_neck``: the ankles' midpoint -> neck, the whole body's line: +3.2 +- 1.5 deg on the same
      windows, +1.2 +- 0.6 on the procedural dev bags (the trunk: +3.5 +- 0.0).
    """
    if axis == "trunk":
        v = joints[:, NECK] - joints[:, PELVIS]
    elif axis == "ankles_neck":
        v = joints[:, NECK] - joints[:, list(ANKLES)].mean(1)
    else:
        raise ValueError(f"upright axis {axis!r}: one of {', '.join(UPRIGHT_AXIS_CHOICES)}")
    u = v / v.norm(dim=-1, keepdim=True).clamp(min=1e-6)
    target = u.new_zeros(2)
    if lean_deg != 0.0:
        with torch.no_grad():  # the facing direction says where forward is; it is not what the term moves
            left = (joints[:, HIPS[0]] - joints[:, HIPS[1]]).mean(0)[:2]
            n = float(left.norm())
            if n > 1e-9:
                target = math.sin(math.radians(lean_deg)) * torch.stack([left[1], -left[0]]) / n  # left x up
    return (u.mean(0)[:2] - target).square().sum()


def overlap_loss(joints: torch.Tensor, centre: torch.Tensor, prev_joints: Optional[torch.Tensor],
                 prev_centre: Optional[torch.Tensor]) -> torch.Tensor:
    """Continuity with the previous window on the overlapping frames (first frames of this window):
    mean squared joint and camera-centre distance, m^2."""
    if prev_joints is None or prev_joints.shape[0] == 0:
        return joints.new_zeros(())
    n = prev_joints.shape[0]
    return (joints[:n] - prev_joints).square().sum(-1).mean() + (centre[:n] - prev_centre).square().sum(-1).mean()


def overlap_orientation_loss(R_wc: torch.Tensor, prev_R_wc: Optional[torch.Tensor]) -> torch.Tensor:
    """Continuity of the camera's orientation with the previous window on the overlapping frames (the first
    n of this window): mean squared Frobenius distance between R_wc[:n] (T, 3, 3) and prev_R_wc (n, 3, 3),
    dimensionless (about twice the squared angle in radians); 0 without an overlap.

    The odometry orientation term holds each window's camera turning relative to its own first frame, and
    the overlap term holds joints and camera centres, which a small rotation of the whole window about the
    camera barely moves; so a window could tilt its whole camera path (36_01 climbing a box, followed at
    115 deg: 7.8 deg at one window start, the person then sank through the floor)."""
    if prev_R_wc is None or prev_R_wc.shape[0] == 0:
        return R_wc.new_zeros(())
    n = prev_R_wc.shape[0]
    return (R_wc[:n] - prev_R_wc).square().sum((-1, -2)).mean()
