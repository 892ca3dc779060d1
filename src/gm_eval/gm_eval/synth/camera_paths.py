"""Handheld camera paths of the five PFST-Handheld types (thesis 5.3, figures 5.2/5.3), plus a tripod.

Every path follows the subject's root trajectory (T, 3) and returns per-frame poses
T_world_camera (T, 4, 4), OpenCV optical frame (x right, y down, z forward), metres.

* lateral90: the operator walks alongside, the view at 90 deg to the walking direction.
* lateral45: the operator walks behind-beside, the view at 45 deg to the walking direction.
* radial: the operator stands near a fixed point beside the walk and turns to follow
  (slowly drifting on a small circle); the subject walks towards, past and away from it.
* follow-fast: the operator walks close behind and keeps up (short lag).
* follow-slow-fade: the operator starts behind and walks slower, falling behind.
* static: a tripod, far enough to keep the whole walk in view.

Handheld model: the operator (not the camera) follows a target position with a
first-order lag; camera height 1.4-1.7 m (seeded); walking bob ~1.5 cm at step frequency
and ~1 cm sideways sway at half of it, scaled by the operator's speed; aiming at the
subject with a lag; rotation jitter of a few tenths of a degree and a small slow roll.
Everything is deterministic for a seed.
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import gaussian_filter1d

PATH_KINDS = ("lateral90", "lateral45", "radial", "follow-fast", "follow-slow-fade")
ALL_PATH_KINDS = PATH_KINDS + ("static",)

CAMERA_HEIGHT_RANGE_M = (1.4, 1.7)
"""Handheld camera height above the ground (chest to eye height)."""
AIM_ABOVE_ROOT_M = 0.1
"""The operator aims slightly above the pelvis, at the body's middle."""
AIM_LAG_S = 0.15
"""Time constant of the operator's aim following the subject."""
BOB_AMPLITUDE_M = 0.015
"""Vertical walking bob of a handheld camera (1-2 cm)."""
SWAY_AMPLITUDE_M = 0.01
"""Sideways sway at half the step frequency."""
STEP_FREQUENCY_HZ = 1.9
"""Operator's step frequency at normal walking speed."""
WALK_SPEED_FOR_FULL_BOB_MPS = 1.0
"""Bob and sway scale with operator speed up to this speed (none when standing)."""
JITTER_STD_DEG = 0.3
"""Fast hand tremor, per axis (yaw, pitch); roll gets half."""
JITTER_SMOOTH_S = 0.05
WANDER_STD_DEG = 0.8
"""Slow aiming wander of the operator, per axis."""
WANDER_SMOOTH_S = 0.6
ROLL_STD_DEG = 1.0
"""Small slow roll: a handheld camera is never perfectly level."""
ROLL_SMOOTH_S = 1.5
HEADING_SMOOTH_S = 0.5
"""Smoothing of the subject's walking direction (removes gait sway from the heading)."""

# Per-type geometry (distances metres, lags seconds).
LATERAL_DISTANCE_M = 3.0
LATERAL_LAG_S = 0.5
FOLLOW_FAST_DISTANCE_M = 2.2
FOLLOW_FAST_LAG_S = 0.25
FOLLOW_SLOW_START_M = 2.2
FOLLOW_SLOW_SPEED_RATIO = 0.75
"""The slow follower walks at this fraction of the subject's speed along the path."""
FOLLOW_SLOW_MAX_DISTANCE_M = 8.0
"""... but stops falling behind beyond this distance (the subject must stay a person, not a dot)."""
RADIAL_SIDE_OFFSET_M = 2.5
"""The radial operator's fixed point sits this far beside the middle of the walk."""
RADIAL_CIRCLE_RADIUS_M = 0.4
STATIC_MIN_DISTANCE_M = 4.0
STATIC_FIT_MARGIN = 1.3
"""The tripod stands far enough that the walk spans 1/1.3 of the horizontal FoV."""


def _lowpass(x: np.ndarray, tau_s: float, fps: float) -> np.ndarray:
    """Causal first-order lag along axis 0 (an operator reacts, it does not anticipate)."""
    a = 1.0 - np.exp(-1.0 / (max(tau_s, 1e-6) * fps))
    y = np.empty_like(x, dtype=float)
    y[0] = x[0]
    for i in range(1, len(x)):
        y[i] = y[i - 1] + a * (x[i] - y[i - 1])
    return y


def _smooth_noise(rng: np.random.Generator, T: int, std: float, smooth_s: float, fps: float) -> np.ndarray:
    """(T,) zero-mean Gaussian noise low-passed over smooth_s seconds, with standard deviation std.

    Scaled by the filter's theoretical output std (white noise through a Gaussian of sigma
    samples has std 1 / sqrt(2 sqrt(pi) sigma)), not by the clip's own: for a clip shorter
    than smooth_s the latter would inflate a tiny slow offset into a large one.
    """
    sigma = max(smooth_s * fps, 0.5)
    pad = int(4 * sigma) + 1
    n = gaussian_filter1d(rng.standard_normal(T + 2 * pad), sigma)[pad:pad + T]
    return n * std * np.sqrt(2.0 * np.sqrt(np.pi) * sigma)


def _headings(root_xy: np.ndarray, fps: float) -> np.ndarray:
    """(T, 2) unit walking direction per frame, smoothed; holds the last direction when standing."""
    v = np.gradient(root_xy, axis=0) * fps
    v = gaussian_filter1d(v, HEADING_SMOOTH_S * fps, axis=0, mode="nearest")
    speed = np.linalg.norm(v, axis=1)
    moving = speed > 0.2
    total = root_xy[-1] - root_xy[0]
    default = total / np.linalg.norm(total) if np.linalg.norm(total) > 1e-6 else np.array([1.0, 0.0])
    h = np.empty_like(v)
    last = default if not moving.any() else v[np.argmax(moving)] / speed[np.argmax(moving)]
    for i in range(len(v)):
        if moving[i]:
            last = v[i] / speed[i]
        h[i] = last
    return h


def _rot2(h: np.ndarray, angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.stack([c * h[:, 0] - s * h[:, 1], s * h[:, 0] + c * h[:, 1]], axis=1)


def look_at(centres: np.ndarray, targets: np.ndarray) -> np.ndarray:
    """(T, 3) camera centres and (T, 3) look-at targets -> (T, 3, 3) R_world_camera, level (no roll).

    Optical frame: z forward (towards the target), x right, y down; world up is +z.
    """
    f = targets - centres
    f = f / np.linalg.norm(f, axis=1, keepdims=True)
    right = np.cross(f, np.array([0.0, 0.0, 1.0]))
    n = np.linalg.norm(right, axis=1, keepdims=True)
    if (n < 1e-6).any():
        raise ValueError("look_at: looking straight up or down, the roll is undefined")
    right = right / n
    down = np.cross(f, right)
    return np.stack([right, down, f], axis=2)


def _axis_angle(axis: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """(T,) angles (rad) about a fixed unit axis -> (T, 3, 3) rotations (Rodrigues)."""
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    s, c = np.sin(angles)[:, None, None], np.cos(angles)[:, None, None]
    return np.eye(3) + s * K + (1 - c) * (K @ K)


def _poses(R: np.ndarray, c: np.ndarray) -> np.ndarray:
    T = np.tile(np.eye(4), (len(c), 1, 1))
    T[:, :3, :3] = R
    T[:, :3, 3] = c
    return T


def _arc_length(xy: np.ndarray) -> np.ndarray:
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(xy, axis=0), axis=1))])


def _operator_base(kind: str, root_xy: np.ndarray, head: np.ndarray, fps: float,
                   rng: np.random.Generator, side: float) -> np.ndarray:
    """(T, 2) operator ground position for a handheld path type (before bob and sway)."""
    T = len(root_xy)
    if kind == "lateral90":
        # Beside the subject: the view direction (operator -> subject) is perpendicular to the walk.
        return _lowpass(root_xy + LATERAL_DISTANCE_M * _rot2(head, side * np.pi / 2), LATERAL_LAG_S, fps)
    if kind == "lateral45":
        # Behind-beside: the view direction makes 45 deg with the walking direction.
        return _lowpass(root_xy + LATERAL_DISTANCE_M * _rot2(head, side * 3 * np.pi / 4), LATERAL_LAG_S, fps)
    if kind == "follow-fast":
        return _lowpass(root_xy - FOLLOW_FAST_DISTANCE_M * head, FOLLOW_FAST_LAG_S, fps)
    if kind == "follow-slow-fade":
        # The operator walks along the subject's own path, slower, starting a little behind.
        s_subj = _arc_length(root_xy)
        t = np.arange(T) / fps
        duration = max(t[-1], 1e-6)
        mean_speed = s_subj[-1] / duration
        s_op = np.maximum(FOLLOW_SLOW_SPEED_RATIO * mean_speed * t - FOLLOW_SLOW_START_M,
                          s_subj - FOLLOW_SLOW_MAX_DISTANCE_M)
        s_op = np.minimum(s_op, s_subj - FOLLOW_SLOW_START_M)
        behind = s_op < 0  # before the path start: extend the path backwards along the first heading
        on_path = np.stack([np.interp(np.clip(s_op, 0, None), s_subj, root_xy[:, k]) for k in range(2)], 1)
        on_path[behind] = root_xy[0] + head[0] * s_op[behind, None]
        return _lowpass(on_path, FOLLOW_FAST_LAG_S, fps)
    if kind == "radial":
        # A fixed point beside the middle of the walk; a slow partial circle around it.
        mid = len(root_xy) // 2
        centre = root_xy[mid] + RADIAL_SIDE_OFFSET_M * _rot2(head[mid:mid + 1], side * np.pi / 2)[0]
        phase = rng.uniform(0, 2 * np.pi) + np.linspace(0, rng.uniform(0.5, 1.5), T)
        return centre + RADIAL_CIRCLE_RADIUS_M * np.stack([np.cos(phase), np.sin(phase)], 1)
    raise ValueError(f"unknown camera path kind {kind!r}, expected one of {ALL_PATH_KINDS}")


def _handheld_rotation(R: np.ndarray, rng: np.random.Generator, fps: float) -> np.ndarray:
    """Apply tremor, aiming wander and slow roll in the camera frame to level look-at rotations."""
    T = len(R)
    yaw = (_smooth_noise(rng, T, np.radians(JITTER_STD_DEG), JITTER_SMOOTH_S, fps)
           + _smooth_noise(rng, T, np.radians(WANDER_STD_DEG), WANDER_SMOOTH_S, fps))
    pitch = (_smooth_noise(rng, T, np.radians(JITTER_STD_DEG), JITTER_SMOOTH_S, fps)
             + _smooth_noise(rng, T, np.radians(WANDER_STD_DEG), WANDER_SMOOTH_S, fps))
    roll = (_smooth_noise(rng, T, np.radians(JITTER_STD_DEG / 2), JITTER_SMOOTH_S, fps)
            + _smooth_noise(rng, T, np.radians(ROLL_STD_DEG), ROLL_SMOOTH_S, fps))
    # Camera frame axes: y (down) = yaw, x (right) = pitch, z (forward) = roll.
    J = (_axis_angle(np.array([0.0, 1.0, 0.0]), yaw) @ _axis_angle(np.array([1.0, 0.0, 0.0]), pitch)
         @ _axis_angle(np.array([0.0, 0.0, 1.0]), roll))
    return R @ J


def camera_path(kind: str, root, *, fps: float = 30.0, seed: int = 0, ground_height: float = 0.0,
                camera_height: float | None = None, side: float | None = None,
                vfov_deg: float = 71.0, aspect: float = 540 / 960) -> np.ndarray:
    """T_world_camera (T, 4, 4) of a handheld PFST path type (or "static") following `root`.

    kind: one of PATH_KINDS or "static".
    root: (T, 3) subject root (pelvis) positions, metres, world z up, at `fps` frames/s.
    seed: every random choice (height, side, shake) comes from it.
    ground_height: the operator walks on this plane (it does not climb the obstacles).
    camera_height: metres above the ground; default drawn in CAMERA_HEIGHT_RANGE_M.
    side: +1 the operator is left of the walking direction, -1 right; default drawn.
    vfov_deg, aspect (width / height): only used by "static" to fit the walk into view.
    """
    root = np.asarray(root, dtype=float)
    if root.ndim != 2 or root.shape[1] != 3 or len(root) < 2:
        raise ValueError(f"root must have shape (T >= 2, 3), got {root.shape}")
    if not np.isfinite(root).all():
        raise ValueError("root trajectory contains NaN")
    rng = np.random.default_rng(seed)
    h_cam = rng.uniform(*CAMERA_HEIGHT_RANGE_M) if camera_height is None else float(camera_height)
    side_ = (1.0 if rng.random() < 0.5 else -1.0) if side is None else float(np.sign(side) or 1.0)
    if kind == "static":
        return static_camera_path(root, camera_height=h_cam, ground_height=ground_height, side=side_,
                                  vfov_deg=vfov_deg, aspect=aspect)
    T = len(root)
    head = _headings(root[:, :2], fps)
    base = _operator_base(kind, root[:, :2], head, fps, rng, side_)

    # Walking bob / sway, driven by a step phase that advances with the operator's speed.
    speed = np.linalg.norm(np.gradient(base, axis=0), axis=1) * fps
    gait = np.clip(speed / WALK_SPEED_FOR_FULL_BOB_MPS, 0.0, 1.0)
    phase = rng.uniform(0, 2 * np.pi) + 2 * np.pi * np.cumsum(STEP_FREQUENCY_HZ * gait / fps)
    op_dir = gaussian_filter1d(np.gradient(base, axis=0), 0.3 * fps, axis=0, mode="nearest")
    op_dir_n = np.linalg.norm(op_dir, axis=1, keepdims=True)
    op_dir = np.where(op_dir_n > 1e-9, op_dir / np.maximum(op_dir_n, 1e-12), head)
    op_left = _rot2(op_dir, np.pi / 2)
    centres = np.empty((T, 3))
    centres[:, :2] = base + (SWAY_AMPLITUDE_M * gait * np.sin(0.5 * phase))[:, None] * op_left
    centres[:, 2] = ground_height + h_cam + BOB_AMPLITUDE_M * gait * np.sin(phase)

    target = _lowpass(root + np.array([0.0, 0.0, AIM_ABOVE_ROOT_M]), AIM_LAG_S, fps)
    R = _handheld_rotation(look_at(centres, target), rng, fps)
    return _poses(R, centres)


def static_camera_path(root, *, camera_height: float = 1.5, ground_height: float = 0.0, side: float = 1.0,
                       vfov_deg: float = 71.0, aspect: float = 540 / 960) -> np.ndarray:
    """Tripod T_world_camera (T, 4, 4): one fixed pose that keeps the whole walk in view.

    The camera stands beside the walk's centre (perpendicular to its main direction), far
    enough that the walk's extent fits the horizontal FoV (from vfov_deg and aspect =
    width / height) with margin, aimed level at the walk's centre.
    """
    root = np.asarray(root, dtype=float)
    xy = root[:, :2]
    centre_xy = 0.5 * (xy.min(axis=0) + xy.max(axis=0))
    d = xy - centre_xy
    # Main direction of the walk: principal axis of the xy spread.
    w, V = np.linalg.eigh(d.T @ d)
    main = V[:, 1]
    normal = np.array([-main[1], main[0]]) * side
    half_extent = float(np.abs(d @ main).max()) + 0.5
    hfov = 2 * np.arctan(aspect * np.tan(np.radians(vfov_deg) / 2))
    dist = max(STATIC_MIN_DISTANCE_M, STATIC_FIT_MARGIN * half_extent / np.tan(hfov / 2)
               + float(np.abs(d @ normal).max()))
    c = np.r_[centre_xy + dist * normal, ground_height + camera_height]
    target = np.r_[centre_xy, float(root[:, 2].mean()) + AIM_ABOVE_ROOT_M]
    R = look_at(c[None], target[None])[0]
    return _poses(np.repeat(R[None], len(root), axis=0), np.repeat(c[None], len(root), axis=0))
