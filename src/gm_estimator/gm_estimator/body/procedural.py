"""Procedural walking generator (our own code, no mocap): gait, turns, stops, stepping onto boxes.

Used for tests and sample bags. The motion is built kinematically so that it agrees with its terrain
by construction (thesis 5.4.2 needs contacts on known step planes):

1. a pelvis centre line from a script of phases (speed, turn rate, duration), smoothed;
2. footsteps: alternating feet on a fixed cadence, each placed where the centre line will be at the
   foot's mid-stance, offset by half the step width; a step is skipped when the foot is already there
   (standing, stopping). Boxes are placed on straight "box" phases with their front/back edges midway
   between footprints, then every footstep gets the terrain height under it;
3. feet: planted (exactly still) between landing and lift-off; swing along a smooth arc that clears
   the source/target heights, with toe-off plantarflexion and swing dorsiflexion;
4. pelvis: centre line + lateral sway, vertical bob, yaw/roll oscillation, a constant forward tilt that
   holds the trunk upright; height from the smoothed support height under the feet, clamped so both legs
   reach;
5. legs by analytic two-bone IK (knee towards the foot's forward direction), arms swing opposite to
   the legs, thorax counter-rotates; joints by forward kinematics.

Rest offsets: from ``skeleton.SkeletonModel`` (mean body) when its shape space loads, otherwise an
internal SMPL-like table (:data:`FALLBACK_OFFSETS`); pass ``offsets`` to use another body. Joints are
computed by :func:`forward_kinematics_np`, which is the same FK as ``SkeletonModel.forward_kinematics``
for the same offsets. Units: metres, seconds, radians; world z up, body faces +y at rest; its left side is
whichever x sign the offsets give the left hip (-x for skeleton.py: right-handed, z up, facing +y).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional, Sequence

import numpy as np

from ..geometry import Box
from .topology import JOINT_INDEX, NUM_JOINTS, PARENTS

FPS = 30.0
SOLE_BELOW_FOOT = 0.02
"""Height of the foot (toe) joint above the sole when the foot is flat, m (so ground contact puts the
foot joint at terrain + 0.02 m)."""
STEP_PERIOD = 0.52      # s per step (~115 steps/min, normal walking cadence)
SWING_FRACTION = 0.8    # swing = 0.8 step periods (40 % of the gait cycle)
MID_STANCE_DELAY = 1.4  # step periods from lift-off to the placed foot's mid-stance
STEP_WIDTH = 0.18       # m between the feet, laterally
MIN_STEP = 0.03         # m; a foot closer than this to its target does not step
MIN_TURN_STEP = np.radians(6.0)
SWING_CLEARANCE = 0.08  # m of ankle lift in mid swing on level ground
TOE_OFF = 0.6           # rad foot pitch (heel up, about the toe) at lift-off of a full step
HEEL_STRIKE = 0.3       # rad foot pitch (toe up, about the heel) at landing of a full step
LOADING_TIME = 0.12     # s from heel strike to foot flat
HEEL_RISE_FRACTION = 0.45  # step periods of heel rise before lift-off
REACH = 0.985           # fraction of the straight-leg length the IK is allowed to use
BOX_WIDTH = 1.2         # m, box size across the path
TRUNK_FORWARD_LEAN = 0.0
"""rad forward lean of the trunk (mid-hips -> mid-shoulders) against the vertical, standing and walking. Real
walkers hold it upright: -0.1 deg on the walking frames of the motion corpus' train clips (BlazePose landmarks
of the mean body). The rest pose's trunk leans back (8.6 deg for skeleton.py's mean body), so the pelvis tilts
the whole trunk forward by that; before, the figure walked with its trunk 5.3 deg back."""
_J = JOINT_INDEX

FALLBACK_OFFSETS = np.zeros((NUM_JOINTS, 3))
"""Internal rest offsets (24, 3), m, joint from its parent; SMPL-like T-pose, stature ~1.72 m, body left
at -x like skeleton.py's shape space."""
for _name, _off in {
    "left_hip": (-0.09, 0.0, -0.07), "right_hip": (0.09, 0.0, -0.07), "spine1": (0.0, -0.01, 0.10),
    "left_knee": (-0.0, 0.0, -0.40), "right_knee": (-0.0, 0.0, -0.40), "spine2": (0.0, 0.0, 0.13),
    "left_ankle": (-0.0, 0.0, -0.40), "right_ankle": (-0.0, 0.0, -0.40), "spine3": (0.0, 0.0, 0.06),
    "left_foot": (-0.0, 0.13, -0.06), "right_foot": (-0.0, 0.13, -0.06), "neck": (0.0, 0.0, 0.22),
    "left_collar": (-0.07, 0.0, 0.12), "right_collar": (0.07, 0.0, 0.12), "head": (0.0, 0.02, 0.10),
    "left_shoulder": (-0.11, 0.0, 0.02), "right_shoulder": (0.11, 0.0, 0.02),
    "left_elbow": (-0.26, 0.0, 0.0), "right_elbow": (0.26, 0.0, 0.0),
    "left_wrist": (-0.25, 0.0, 0.0), "right_wrist": (0.25, 0.0, 0.0),
    "left_hand": (-0.08, 0.0, 0.0), "right_hand": (0.08, 0.0, 0.0),
}.items():
    FALLBACK_OFFSETS[_J[_name]] = _off


def default_offsets() -> np.ndarray:
    """(24, 3) rest offsets of the mean skeleton (SkeletonModel) or :data:`FALLBACK_OFFSETS`."""
    try:
        import torch

        from .skeleton import SkeletonModel
        sk = SkeletonModel(dtype=torch.float64)
        return sk.rest_offsets(sk.zero_beta(1))[0].numpy()
    except Exception:  # shape space not built yet: internal table
        return FALLBACK_OFFSETS.copy()


# ------------------------------------------ math --------------------------------------------
def _rz(a):
    a = np.asarray(a, dtype=float)
    c, s = np.cos(a), np.sin(a)
    z, o = np.zeros_like(a), np.ones_like(a)
    return np.stack([c, -s, z, s, c, z, z, z, o], -1).reshape(a.shape + (3, 3))


def _rx(a):
    a = np.asarray(a, dtype=float)
    c, s = np.cos(a), np.sin(a)
    z, o = np.zeros_like(a), np.ones_like(a)
    return np.stack([o, z, z, z, c, -s, z, s, c], -1).reshape(a.shape + (3, 3))


def _ry(a):
    a = np.asarray(a, dtype=float)
    c, s = np.cos(a), np.sin(a)
    z, o = np.zeros_like(a), np.ones_like(a)
    return np.stack([c, z, s, z, o, z, -s, z, c], -1).reshape(a.shape + (3, 3))


def _unit(v, eps=1e-12):
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), eps)


def _smoothstep(x):
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3 - 2 * x)


def _gauss_smooth(x: np.ndarray, sigma: float) -> np.ndarray:
    """Gaussian smoothing along axis 0 with edge padding; sigma in samples."""
    if sigma <= 0:
        return x.copy()
    r = int(np.ceil(3 * sigma))
    k = np.exp(-0.5 * (np.arange(-r, r + 1) / sigma) ** 2)
    k /= k.sum()
    pad = np.concatenate([np.repeat(x[:1], r, 0), x, np.repeat(x[-1:], r, 0)], 0)
    out = np.zeros_like(x, dtype=float)
    for i, w in enumerate(k):
        out += w * pad[i:i + len(x)]
    return out


def _bone_frame(direction, lateral):
    """Orthonormal frame [l, d x l, d] from a bone direction d and a lateral hint (..., 3)."""
    d = _unit(direction)
    l_ = _unit(lateral - (lateral * d).sum(-1, keepdims=True) * d)
    return np.stack([l_, np.cross(d, l_), d], -1)


def forward_kinematics_np(offsets: np.ndarray, local_rot: np.ndarray, root_trans: np.ndarray):
    """Numpy FK, same as SkeletonModel.forward_kinematics. offsets (24, 3); local_rot (T, 24, 3, 3)
    ([0] = root orientation); root_trans (T, 3). Returns joints (T, 24, 3), global_rot (T, 24, 3, 3)."""
    g_rot = [local_rot[:, 0]]
    g_pos = [root_trans]
    for j in range(1, NUM_JOINTS):
        p = PARENTS[j]
        g_pos.append(g_pos[p] + np.einsum("tij,j->ti", g_rot[p], offsets[j]))
        g_rot.append(g_rot[p] @ local_rot[:, j])
    return np.stack(g_pos, 1), np.stack(g_rot, 1)


# ------------------------------------------ data --------------------------------------------
def terrain_height(boxes: Sequence[Box], xy: np.ndarray, margin: float = 0.0) -> np.ndarray:
    """Ground height (m) at (..., 2) points: the highest box top covering them, else 0."""
    xy = np.asarray(xy, dtype=float)
    h = np.zeros(xy.shape[:-1])
    for b in boxes:
        h = np.where(b.contains_xy(xy, margin), np.maximum(h, b.top), h)
    return h


@dataclass
class Phase:
    """One part of a walking script: ``duration`` s at ``speed`` m/s turning at ``turn_rate`` rad/s
    (positive = left). ``box_height`` > 0 puts a box of that height on this phase's path (keep the
    phase straight and long enough for ``box_steps`` + 3 steps)."""

    duration: float
    speed: float = 1.2
    turn_rate: float = 0.0
    box_height: float = 0.0
    box_steps: int = 3


@dataclass
class Footstep:
    """A foot placement: side 0 left / 1 right; ground point under the ankle ``pos`` (3,) m; ``yaw``
    rad; swing from ``t_lift`` to ``t_land`` s (-inf for the initial stance); land_frame = first frame at
    or after heel strike, flat_frame = first frame with the foot flat (foot joint planted); p_on / p_off
    = heel-strike / toe-off foot pitch, rad."""

    side: int
    pos: np.ndarray
    yaw: float
    t_lift: float
    t_land: float
    land_frame: int = 0
    flat_frame: int = 0
    p_on: float = 0.0
    p_off: float = 0.0


@dataclass
class ProceduralClip:
    """Generated motion. root_rot (T, 3, 3), root_trans (T, 3) m, local_rot (T, 24, 3, 3) ([0] =
    root_rot, Motion convention), joints (T, 24, 3) m; boxes: the terrain; footsteps: the plan."""

    fps: float
    root_rot: np.ndarray
    root_trans: np.ndarray
    local_rot: np.ndarray
    joints: np.ndarray
    offsets: np.ndarray
    boxes: list = field(default_factory=list)
    footsteps: list = field(default_factory=list)
    foot_ground_offset: float = SOLE_BELOW_FOOT

    @property
    def num_frames(self) -> int:
        return int(self.root_trans.shape[0])

    def terrain_height(self, xy: np.ndarray, margin: float = 0.0) -> np.ndarray:
        return terrain_height(self.boxes, xy, margin)

    def to_motion(self, name: str = "procedural"):
        """As a ``motion.Motion`` (beta = zeros: the mean body)."""
        from .motion import Motion
        try:
            from .skeleton import SkeletonModel
            k = SkeletonModel().num_betas
        except Exception:
            k = 0
        return Motion(fps=self.fps, beta=np.zeros(k), local_rot=self.local_rot.copy(),
                      root_trans=self.root_trans.copy(), joints=self.joints.copy(), name=name,
                      meta={"source": "gm_estimator.body.procedural"})


# ---------------------------------------- generator -----------------------------------------
def generate(script: Sequence[Phase], fps: float = FPS, seed: int = 0, stand: float = 0.5,
             offsets: Optional[np.ndarray] = None) -> ProceduralClip:
    """Generate a clip from a script of phases, preceded by ``stand`` s standing still.

    Deterministic for a seed: the seed varies cadence (+-4 %), step width, sway, bob and arm swing
    amplitudes and adds +-1 cm footstep noise.
    """
    rng = np.random.default_rng(seed)
    off = default_offsets() if offsets is None else np.asarray(offsets, dtype=float)
    Ts = STEP_PERIOD * rng.uniform(0.96, 1.04)
    Tsw = SWING_FRACTION * Ts
    width = STEP_WIDTH * rng.uniform(0.85, 1.15)
    amp = {k: rng.uniform(0.8, 1.2) for k in ("sway", "bob", "arm", "yaw", "roll")}
    first_side = int(rng.integers(0, 2))

    phases = [Phase(stand, 0.0, 0.0)] + list(script)
    duration = sum(p.duration for p in phases)
    T = int(round(duration * fps)) + 1
    # extended grid: footsteps look ahead up to MID_STANCE_DELAY step periods
    ext = int(np.ceil((MID_STANCE_DELAY + 2) * Ts * fps))
    Te = T + ext
    t = np.arange(Te) / fps
    bounds = np.cumsum([0.0] + [p.duration for p in phases])
    pidx = np.clip(np.searchsorted(bounds, t, side="right") - 1, 0, len(phases) - 1)
    v_tgt = np.array([phases[k].speed for k in pidx])
    w_tgt = np.array([phases[k].turn_rate for k in pidx])
    sig = 0.25 * fps  # ~0.6 s from standing to full speed
    v = np.maximum(_gauss_smooth(v_tgt, sig), 0.0)
    omega = _gauss_smooth(w_tgt, sig)
    v[0] = omega[0] = 0.0
    psi = np.concatenate([[0.0], np.cumsum(omega[:-1]) / fps])
    fwd = np.stack([-np.sin(psi), np.cos(psi)], -1)       # Rz(psi) e_y
    lat = np.stack([np.cos(psi), np.sin(psi)], -1)        # Rz(psi) e_x: body left
    centre = np.concatenate([[[0.0, 0.0]], np.cumsum((v[:-1, None] * fwd[:-1]) / fps, 0)])
    arc = np.concatenate([[0.0], np.cumsum(v[:-1]) / fps])
    v_nom = max(max((p.speed for p in phases), default=1.0), 1e-6)
    gait = np.clip(v / v_nom, 0.0, 1.0)                   # 0 standing .. 1 full walk

    def at(x, tt):  # linear interpolation of a per-frame array at time tt
        return np.array([np.interp(tt, t, x[..., i]) for i in range(x.shape[-1])]) if x.ndim > 1 \
            else float(np.interp(tt, t, x))

    # lateral side of each leg (+1: +x of the body); skeleton.py puts the left side at -x
    sign = tuple(float(np.sign(off[_J[n], 0]) or (1.0 - 2 * k)) for k, n in enumerate(("left_hip", "right_hip")))
    arm_x = float(np.sign(off[_J["left_elbow"], 0]) or 1.0)  # x sign of the left arm at rest (T-pose)
    # --- footsteps (xy only; heights after the boxes are placed) ---
    steps: list[list[Footstep]] = [[], []]
    for s in (0, 1):
        steps[s].append(Footstep(s, np.r_[centre[0] + sign[s] * width / 2 * lat[0], 0.0], 0.0,
                                 -np.inf, -np.inf))
    windows = []  # (t_lift, side) of every candidate step window, for the oscillations
    k = 0
    t_first = stand - 0.15 * Ts
    while True:
        tl = t_first + k * Ts
        if tl + Tsw > t[T - 1] + Ts:
            break
        s = (first_side + k) % 2
        windows.append((tl, s))
        tm = tl + MID_STANCE_DELAY * Ts
        c, ps = at(centre, tm), at(psi, tm)
        target = c + sign[s] * width / 2 * np.array([np.cos(ps), np.sin(ps)])
        target = target + rng.uniform(-0.01, 0.01, 2) * (at(gait, tm) > 0.2)
        cur = steps[s][-1]
        dyaw = np.angle(np.exp(1j * (ps - cur.yaw)))
        if np.linalg.norm(target - cur.pos[:2]) > MIN_STEP or abs(dyaw) > MIN_TURN_STEP:
            steps[s].append(Footstep(s, np.r_[target, 0.0], cur.yaw + dyaw, tl, tl + Tsw))
        k += 1

    # --- boxes on box phases: edges midway between the toe of one foot and the heel of the next ---
    toe_fwd = float(off[_J["left_foot"], 1]) + 0.04   # toe tip ahead of the ankle, m
    heel_back = 0.06                                  # heel behind the ankle, m
    boxes: list[Box] = []
    moving = sorted((f for f in steps[0] + steps[1] if np.isfinite(f.t_land)), key=lambda f: f.t_land)
    for pi, ph in enumerate(phases):
        if ph.box_height <= 0:
            continue
        a, b = bounds[pi], bounds[pi + 1]
        fs = [f for f in moving if a + 0.15 * (b - a) <= f.t_land <= b]
        n = ph.box_steps
        if len(fs) < n + 2:
            raise ValueError(f"phase {pi}: {len(fs)} steps, need {n + 2} for a box (lengthen it)")
        ps = at(psi, fs[0].t_land)
        d = np.array([-np.sin(ps), np.cos(ps)])
        proj = [float(f.pos[:2] @ d) for f in fs]
        front = 0.5 * ((proj[0] + toe_fwd) + (proj[1] - heel_back))
        back = 0.5 * ((proj[n] + toe_fwd) + (proj[n + 1] - heel_back))
        mid_xy = fs[1].pos[:2] - (proj[1] - 0.5 * (front + back)) * d
        lateral_c = np.array([np.cos(ps), np.sin(ps)])
        mid_xy = mid_xy - (mid_xy - at(centre, fs[1].t_land)) @ lateral_c * lateral_c  # centre on path
        boxes.append(Box(np.r_[mid_xy, ph.box_height / 2], np.array([BOX_WIDTH, back - front, ph.box_height]),
                         float(ps)))
    for s in (0, 1):
        for f in steps[s]:
            f.pos[2] = float(terrain_height(boxes, f.pos[:2]))
            f.land_frame = 0 if not np.isfinite(f.t_land) else int(np.ceil(f.t_land * fps - 1e-9))

    # --- feet: ankle position, support height, yaw, pitch per frame ---
    n_ = T
    tt = t[:n_]
    ankle_h = -float(off[_J["left_foot"], 2]) + SOLE_BELOW_FOOT
    toe_q = off[_J["left_foot"]].copy()                 # toe pivot rel. ankle (flat foot)
    heel_q = np.array([0.0, -heel_back, -ankle_h])      # heel pivot rel. ankle
    ankle_flat = lambda f: f.pos + np.array([0.0, 0.0, ankle_h])  # noqa: E731

    def rolled(f, pitch, q):  # ankle when the flat foot f is rolled by pitch about pivot q
        return ankle_flat(f) + _rz(f.yaw) @ (q - _rx(pitch) @ q)

    for s in (0, 1):  # roll amplitudes scale with step length (tiny stopping steps stay flat)
        seq = steps[s]
        for j, f in enumerate(seq):
            d_in = np.linalg.norm(f.pos[:2] - seq[j - 1].pos[:2]) if j > 0 else 0.0
            f.p_on = HEEL_STRIKE * float(np.clip(d_in / 0.8, 0.0, 1.0))
        for j, f in enumerate(seq):
            d_out = np.linalg.norm(seq[j + 1].pos[:2] - f.pos[:2]) if j + 1 < len(seq) else 0.0
            f.p_off = TOE_OFF * float(np.clip(d_out / 0.8, 0.0, 1.0))
    t_load, t_rise = LOADING_TIME, HEEL_RISE_FRACTION * Ts
    ankle = np.zeros((2, n_, 3))
    support_z = np.zeros((2, n_))
    foot_yaw = np.zeros((2, n_))
    foot_pitch = np.zeros((2, n_))
    swinging = np.zeros((2, n_), dtype=bool)
    for s in (0, 1):
        seq = steps[s]
        j = 0
        for i, ti in enumerate(tt):
            while j + 1 < len(seq) and seq[j + 1].t_lift <= ti:
                j += 1
            cur = seq[j]
            nxt = seq[j + 1] if j + 1 < len(seq) else None
            if np.isfinite(cur.t_land) and ti < cur.t_land:  # swinging from seq[j-1] to cur
                src = seq[j - 1]
                phi = (ti - cur.t_lift) / (cur.t_land - cur.t_lift)
                h = _smoothstep(phi)
                a0, a1 = rolled(src, -src.p_off, toe_q), rolled(cur, cur.p_on, heel_q)
                dz = cur.pos[2] - src.pos[2]
                if dz > 0.02:    # stepping up: rise early
                    sv = _smoothstep(phi / 0.55)
                elif dz < -0.02:  # stepping down: stay high until past the edge
                    sv = _smoothstep((phi - 0.45) / 0.55)
                else:
                    sv = h
                lift = (SWING_CLEARANCE + 0.3 * abs(dz)) * np.sin(np.pi * phi)
                ankle[s, i] = np.r_[a0[:2] + h * (a1[:2] - a0[:2]), a0[2] + sv * (a1[2] - a0[2]) + lift]
                support_z[s, i] = src.pos[2] + dz * h
                foot_yaw[s, i] = src.yaw + h * (cur.yaw - src.yaw)
                foot_pitch[s, i] = -src.p_off + (src.p_off + cur.p_on) * _smoothstep(phi / 0.8)
                swinging[s, i] = True
                continue
            support_z[s, i] = cur.pos[2]
            foot_yaw[s, i] = cur.yaw
            if np.isfinite(cur.t_land) and ti < cur.t_land + t_load:          # heel strike -> flat
                # ease-out: the toe keeps moving through heel strike (no false contact), stops at flat
                p = cur.p_on * (1.0 - np.clip((ti - cur.t_land) / t_load, 0.0, 1.0)) ** 2
                ankle[s, i], foot_pitch[s, i] = rolled(cur, p, heel_q), p
            elif nxt is not None and ti > nxt.t_lift - t_rise:                  # heel rise (toe-off)
                p = -cur.p_off * _smoothstep((ti - nxt.t_lift + t_rise) / t_rise)
                ankle[s, i], foot_pitch[s, i] = rolled(cur, p, toe_q), p
            else:
                ankle[s, i] = ankle_flat(cur)
    # safety: lift the swinging ankle where its toe would dip below the terrain
    for s in (0, 1):
        G = _rz(foot_yaw[s]) @ _rx(foot_pitch[s])
        toe = ankle[s] + G @ toe_q
        heel = ankle[s] + G @ heel_q
        for pt, clear in ((toe, SOLE_BELOW_FOOT), (heel, 0.0)):
            deficit = terrain_height(boxes, pt[:, :2], margin=0.03) + clear - pt[:, 2]
            ankle[s, :, 2] += np.where(swinging[s], np.maximum(deficit, 0.0), 0.0)
    for s in (0, 1):
        for f in steps[s]:  # frame where the foot joint settles (foot flat after heel strike)
            f.flat_frame = 0 if not np.isfinite(f.t_land) else int(np.ceil((f.t_land + t_load) * fps - 1e-9))

    # --- gait oscillations from the step windows (zero when standing via ``gait``) ---
    g = gait[:n_]
    sway = np.zeros(n_)
    bob = np.zeros(n_)
    yaw_osc = np.zeros(n_)
    roll = np.zeros(n_)
    arm = np.zeros(n_)
    for tl, s in windows:
        m = (tt >= tl) & (tt < tl + Ts)
        ph = (tt[m] - tl) / Ts
        sd = sign[s]                     # lateral side of the swing leg
        sway[m] = -sd * 0.02 * amp["sway"] * np.sin(np.pi * ph)     # towards the stance foot
        bob[m] = 0.015 * amp["bob"] * np.cos(2 * np.pi * (ph - 0.4))
        yaw_osc[m] = -sd * 0.07 * amp["yaw"] * np.cos(np.pi * ph)  # swing-side hip: back -> forward
        roll[m] = sd * 0.04 * amp["roll"] * np.sin(np.pi * ph)      # swing side drops (Ry(+) drops +x)
        # left arm angle (forward +): forward while the left leg is back, i.e. opposite the legs
        arm[m] = (1.0 if s == 0 else -1.0) * 0.35 * amp["arm"] * np.cos(np.pi * ph)
    sway, bob, yaw_osc, roll, arm = (x * g for x in (sway, bob, yaw_osc, roll, arm))
    # the pelvis tilts the trunk from the rest pose's back lean to TRUNK_FORWARD_LEAN
    lean = rest_trunk_back_lean(off) + TRUNK_FORWARD_LEAN

    # --- pelvis ---
    yaw_p = psi[:n_] + yaw_osc
    R0 = _rz(yaw_p) @ _rx(-lean) @ _ry(roll)
    xy = centre[:n_] + sway[:, None] * lat[:n_]
    hip_idx = (_J["left_hip"], _J["right_hip"])
    l1 = np.linalg.norm(off[_J["left_knee"]])
    l2 = np.linalg.norm(off[_J["left_ankle"]])
    hip_rel = np.stack([R0 @ off[hip_idx[s]] for s in (0, 1)])   # (2, T, 3)
    stand_h = -float(np.mean(hip_rel[:, 0, 2])) + 0.995 * REACH * (l1 + l2) + ankle_h
    support = _gauss_smooth(support_z.mean(0), 0.3 * Ts * fps)
    z_nom = support + stand_h - 0.02 * g + bob

    def reach_limit(lim):
        dxy = np.linalg.norm(xy[None] + hip_rel[..., :2] - ankle[..., :2], axis=-1)
        zmax = ankle[..., 2] + np.sqrt(np.maximum((lim * (l1 + l2)) ** 2 - dxy ** 2, 0.0)) - hip_rel[..., 2]
        return zmax.min(0)

    z = np.minimum(z_nom, reach_limit(REACH))
    z = np.minimum(_gauss_smooth(z, 1.5), reach_limit(0.999))
    root = np.concatenate([xy, z[:, None]], -1)

    # --- legs: two-bone IK ---
    local = np.tile(np.eye(3), (n_, NUM_JOINTS, 1, 1))
    local[:, 0] = R0
    G_foot_all = []
    for s, (hip_j, knee_j, ankle_j) in enumerate(((1, 4, 7), (2, 5, 8))):
        H = root + hip_rel[s]
        A = ankle[s]
        fwd_foot = np.stack([-np.sin(foot_yaw[s]), np.cos(foot_yaw[s]), np.zeros(n_)], -1)
        fwd_pel = R0[:, :, 1] * np.array([1.0, 1.0, 0.0])
        pole = _unit(fwd_foot + fwd_pel)
        dvec = A - H
        dist = np.clip(np.linalg.norm(dvec, axis=-1), 1e-6, (l1 + l2) * 0.99999)
        u = _unit(dvec)
        w = _unit(pole - (pole * u).sum(-1, keepdims=True) * u)
        ca = np.clip((l1 ** 2 + dist ** 2 - l2 ** 2) / (2 * l1 * dist), -1.0, 1.0)
        K = H + l1 * (ca[:, None] * u + np.sqrt(1 - ca ** 2)[:, None] * w)
        hinge = np.cross(u, w)  # knee axis, body left-ish; rest lateral = +x
        G_thigh = _bone_frame(K - H, hinge) @ _bone_frame(off[knee_j], np.array([1.0, 0, 0])).T
        G_shin = _bone_frame(A - K, hinge) @ _bone_frame(off[ankle_j], np.array([1.0, 0, 0])).T
        G_foot = _rz(foot_yaw[s]) @ _rx(foot_pitch[s])
        local[:, hip_j] = np.swapaxes(R0, -1, -2) @ G_thigh
        local[:, knee_j] = np.swapaxes(G_thigh, -1, -2) @ G_shin
        local[:, ankle_j] = np.swapaxes(G_shin, -1, -2) @ G_foot
        G_foot_all.append(G_foot)

    # --- upper body ---
    for name in ("spine1", "spine2", "spine3"):
        local[:, _J[name]] = _rz(-0.4 * yaw_osc)                 # thorax counter-rotation
    # the head and the hanging arms keep their rest pitch: the neck and shoulders undo the pelvis' tilt
    local[:, _J["neck"]] = _rz(0.2 * yaw_osc) @ _rx(lean)
    arm_down = 1.35
    # Ry(+a) takes +x down, Ry(-a) takes -x down; Rx(+) swings a hanging arm forward (+y);
    # Rz(+) bends a +x forearm forward.
    local[:, _J["left_shoulder"]] = _rx(lean + arm) @ _ry(arm_x * arm_down)
    local[:, _J["right_shoulder"]] = _rx(lean - arm) @ _ry(-arm_x * arm_down)
    local[:, _J["left_elbow"]] = _rz(arm_x * (0.25 + 0.3 * np.maximum(arm, 0)))
    local[:, _J["right_elbow"]] = _rz(-arm_x * (0.25 + 0.3 * np.maximum(-arm, 0)))

    joints, _ = forward_kinematics_np(off, local, root)
    footsteps = sorted(steps[0] + steps[1], key=lambda f: (f.t_land, f.side))
    return ProceduralClip(fps=float(fps), root_rot=local[:, 0].copy(), root_trans=root, local_rot=local,
                          joints=joints, offsets=off, boxes=boxes, footsteps=footsteps,
                          foot_ground_offset=SOLE_BELOW_FOOT)


def rest_trunk_back_lean(offsets: np.ndarray) -> float:
    """Backward lean (rad, positive = shoulders behind the hips) of the rest pose's trunk, mid-hips ->
    mid-shoulders, for rest offsets (24, 3) m of a body facing +y, z up."""
    o = np.asarray(offsets, dtype=float)
    hips = 0.5 * (o[_J["left_hip"]] + o[_J["right_hip"]])
    chest = o[_J["spine1"]] + o[_J["spine2"]] + o[_J["spine3"]]
    shoulders = chest + 0.5 * (o[_J["left_collar"]] + o[_J["left_shoulder"]]
                               + o[_J["right_collar"]] + o[_J["right_shoulder"]])
    trunk = shoulders - hips
    return float(np.arctan2(-trunk[1], trunk[2]))


# ------------------------------------------ presets -----------------------------------------
def walk(duration: float = 6.0, speed: float = 1.2, turn_rate: float = 0.0, fps: float = FPS,
         seed: int = 0, stop: float = 0.0) -> ProceduralClip:
    """Walk for ``duration`` s (turning at ``turn_rate`` rad/s), then stand ``stop`` s."""
    script = [Phase(duration, speed, turn_rate)] + ([Phase(stop, 0.0)] if stop > 0 else [])
    return generate(script, fps=fps, seed=seed)


def box_step(step_height: float = 0.2, speed: float = 1.1, turn_rate: float = 0.0, duration: float = 9.0,
             fps: float = FPS, seed: int = 0, box_steps: int = 3, stop: float = 1.0) -> ProceduralClip:
    """Walk onto a box of ``step_height`` m, take ``box_steps`` steps on top, step down, then walk
    (turning at ``turn_rate`` after the box) and stop. ``duration`` s of walking in total."""
    box_phase = min(duration, 2.0 + (box_steps + 3) * STEP_PERIOD * 1.1)
    script = [Phase(box_phase, speed, 0.0, box_height=step_height, box_steps=box_steps)]
    if duration > box_phase:
        script.append(Phase(duration - box_phase, speed, turn_rate))
    if stop > 0:
        script.append(Phase(stop, 0.0))
    return generate(script, fps=fps, seed=seed)
