"""Retarget CMU BVH clips (two rigs) onto the skeleton model; build the shape space.

Pipeline (``retarget_bvh``): read BVH -> drop the T-pose frame 0 and all-zero rows -> BVH FK
-> file units to metres and Y-up to Z-up (a proper rotation: BVH +Z forward -> world +y,
BVH +Y up -> world +z, BVH +X (the performer's left) -> world -x) -> 24 target joint
positions per frame (``JOINT_SOURCES``) -> fit beta to the clip's bone lengths -> per-joint
global rotations: ``G_j(t) = S_j(t) S_j(0)^T`` from the BVH rotation S of the body that
carries the bone (S_j(0): the T-pose frame, which is the skeleton's rest pose), then the
minimal swing that makes the rest bone direction point at the target child (one child), or
Kabsch on all children (pelvis, spine3) -> local rotations -> resample to 30 fps (slerp)
-> height-normalise to 1.72 m -> ``Motion`` + a ``RetargetReport`` with the position error.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from . import rotations as rot
from .bvh import END_SITE_SUFFIX as END, Bvh, BvhError, bvh_fk, read_bvh
from .motion import Motion
from .skeleton import DEFAULT_HEIGHT_M, SkeletonModel
from .topology import JOINT_NAMES, MIRROR_PAIRS, NUM_JOINTS, PARENTS

BVH_TO_WORLD = np.array([[-1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]])
"""p_world = BVH_TO_WORLD @ p_bvh. det = +1 (rotation, not reflection)."""

CMU_UNIT_M = 0.056444  # CMU FAQ: 1 unit = (1/0.45) * 2.54 cm
DAZ_UNIT_M = 0.01      # centimetres
UNIT_M = {"cmu-mb": CMU_UNIT_M, "cmu-daz": DAZ_UNIT_M}
DEFAULT_FPS = 30.0

# Where a target joint lies between two BVH points, when the rig has no joint there.
SPINE3_FRACTION = 0.5  # spine3 halfway up the upper-chest segment (both rigs have spine2 == spine3 otherwise)
MB_COLLAR_FRACTION = 0.4  # cmu-mb collars have zero offset (at Spine1): put them 40 % towards the shoulder
DAZ_BALL_FRACTION = 0.66  # cmu-daz has no toe joint: ball of foot at 2/3 of ankle -> toe tip (as in cmu-mb)

# Root rotation of the conversion's reference T-pose (frame 0) is exactly zero.
TPOSE_ROOT_ROT_TOL_DEG = 1e-6


@dataclass(frozen=True)
class JointSource:
    """Target joint = a + frac * (b - a) (BVH joints); ``frame``: the BVH joint whose
    rotation carries this joint's bone (or, for leaves, its orientation)."""

    a: str
    frame: str
    b: str | None = None
    frac: float = 0.0


def _sides(spec: dict[str, tuple]) -> dict[str, JointSource]:
    out = {}
    for name, (a, frame, *rest) in spec.items():
        if "{" in name:
            for side, S, s in (("left", "Left", "l"), ("right", "Right", "r")):
                f = lambda x: None if x is None else x.format(S=S, s=s, L=S[0])  # noqa: E731
                out[name.format(side=side)] = JointSource(f(a), f(frame), *(f(r) if isinstance(r, str) else r for r in rest))
        else:
            out[name] = JointSource(a, frame, *rest)
    return out


JOINT_SOURCES: dict[str, dict[str, JointSource]] = {
    # README table (shared/data/mocap/README.md), with spine3 / collars / foot ball interpolated.
    "cmu-mb": _sides({
        "pelvis": ("Hips", "Hips"),
        "{side}_hip": ("{S}UpLeg", "{S}UpLeg"),
        "{side}_knee": ("{S}Leg", "{S}Leg"),
        "{side}_ankle": ("{S}Foot", "{S}Foot"),
        "{side}_foot": ("{S}ToeBase", "{S}ToeBase"),
        "spine1": ("Spine", "Spine"),
        "spine2": ("Spine1", "Neck"),
        "spine3": ("Spine1", "Neck", "Neck1", SPINE3_FRACTION),
        "neck": ("Neck1", "Neck1"),
        "head": ("Head" + END, "Head"),
        "{side}_collar": ("{S}Shoulder", "{S}Shoulder", "{S}Arm", MB_COLLAR_FRACTION),
        "{side}_shoulder": ("{S}Arm", "{S}Arm"),
        "{side}_elbow": ("{S}ForeArm", "{S}ForeArm"),
        "{side}_wrist": ("{S}Hand", "{S}Hand"),
        "{side}_hand": ("{S}HandIndex1" + END, "{S}Hand"),
    }),
    "cmu-daz": _sides({
        "pelvis": ("hip", "hip"),
        "{side}_hip": ("{s}Thigh", "{s}Thigh"),
        "{side}_knee": ("{s}Shin", "{s}Shin"),
        "{side}_ankle": ("{s}Foot", "{s}Foot"),
        "{side}_foot": ("{s}Foot", "{s}Foot", "{s}Foot" + END, DAZ_BALL_FRACTION),
        "spine1": ("abdomen", "abdomen"),
        "spine2": ("chest", "chest"),
        "spine3": ("chest", "chest", "neck", SPINE3_FRACTION),
        "neck": ("neck", "neck"),
        "head": ("head", "head"),
        "{side}_collar": ("{s}Collar", "{s}Collar"),
        "{side}_shoulder": ("{s}Shldr", "{s}Shldr"),
        "{side}_elbow": ("{s}ForeArm", "{s}ForeArm"),
        "{side}_wrist": ("{s}Hand", "{s}Hand"),
        "{side}_hand": ("{s}Mid1", "{s}Hand"),
    }),
}
for _k, _m in JOINT_SOURCES.items():
    assert tuple(sorted(_m)) == tuple(sorted(JOINT_NAMES)), _k

CHILDREN: tuple[tuple[int, ...], ...] = tuple(tuple(c for c in range(NUM_JOINTS) if PARENTS[c] == j) for j in range(NUM_JOINTS))


def detect_kind(bvh: Bvh) -> str:
    """'cmu-mb' or 'cmu-daz' from the joint names; BvhError otherwise."""
    names = set(bvh.names)
    for kind, m in JOINT_SOURCES.items():
        needed = {s.a for s in m.values()} | {s.frame for s in m.values()} | {s.b for s in m.values() if s.b}
        if needed <= names:
            return kind
    raise BvhError(f"{bvh.path}: unknown skeleton (root {bvh.joints[0].name!r}); expected a cmu-mb or cmu-daz rig")


def clean_frame_indices(bvh: Bvh) -> tuple[np.ndarray, list[str]]:
    """Rows to keep: drops a reference T-pose at row 0 (root rotation exactly 0) and all-zero rows."""
    keep = np.ones(bvh.num_frames, dtype=bool)
    notes = []
    root = bvh.joints[0]
    rcols = [bvh.channel_start[0] + k for k, c in enumerate(root.channels) if c.endswith("rotation")]
    if bvh.num_frames and np.all(np.abs(bvh.motion[0, rcols]) <= TPOSE_ROOT_ROT_TOL_DEG):
        keep[0] = False
        notes.append("dropped T-pose row 0")
    zero = np.all(bvh.motion == 0.0, axis=1)
    zero[0] = False
    if zero.any():
        keep &= ~zero
        notes.append(f"dropped all-zero rows {np.flatnonzero(zero).tolist()}")
    return np.flatnonzero(keep), notes


def bvh_targets(bvh: Bvh, kind: str | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Target joint positions (F, 24, 3) [m, world z-up] and carrier rotations (F, 24, 3, 3) [world]."""
    kind = kind or detect_kind(bvh)
    gpos, grot = bvh_fk(bvh)
    gpos = gpos @ BVH_TO_WORLD.T * UNIT_M[kind]
    grot = BVH_TO_WORLD @ grot @ BVH_TO_WORLD.T
    src = JOINT_SOURCES[kind]
    pos = np.empty((bvh.num_frames, NUM_JOINTS, 3))
    srot = np.empty((bvh.num_frames, NUM_JOINTS, 3, 3))
    for j, name in enumerate(JOINT_NAMES):
        s = src[name]
        p = gpos[:, bvh.index(s.a)]
        if s.b is not None:
            p = p + s.frac * (gpos[:, bvh.index(s.b)] - p)
        pos[:, j] = p
        srot[:, j] = grot[:, bvh.index(s.frame)]
    return pos, srot


def measure_lengths(pos: np.ndarray) -> np.ndarray:
    """(F, 24, 3) -> (24,) median bone length over frames [m]; entry 0 (root) is 0."""
    L = np.zeros(NUM_JOINTS)
    for j in range(1, NUM_JOINTS):
        L[j] = np.median(np.linalg.norm(pos[:, j] - pos[:, PARENTS[j]], axis=-1))
    return L


def _mirror_offsets(o: np.ndarray) -> np.ndarray:
    """(..., 24, 3) rest offsets of the mirror-image body (swap sides, flip x)."""
    perm = list(range(NUM_JOINTS))
    for l, r in MIRROR_PAIRS:
        perm[l], perm[r] = r, l
    return o[..., perm, :] * np.array([-1.0, 1.0, 1.0])


def tpose_offsets(pos_tpose: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """Rest offsets (24, 3): T-pose (frame 0) bone directions times the clip's median lengths [m]."""
    d = pos_tpose - pos_tpose[list((0,) + PARENTS[1:])]
    n = np.linalg.norm(d, axis=-1, keepdims=True)
    d = np.where(n > 0, d / np.maximum(n, 1e-12), 0.0)
    return d * lengths[:, None]


def _height_probe() -> SkeletonModel:
    zero = [[0.0, 0.0, 0.0]] * NUM_JOINTS
    return SkeletonModel({"mean_offsets": zero, "components": [zero], "joint_names": list(JOINT_NAMES)},
                         dtype=torch.float64)


# ---------------------------------------------------------------- shape space
def build_shape_space(bvh_files: list[str | Path], frame_stride: int = 10, progress=None) -> dict:
    """PCA over per-subject height-normalised T-pose rest offsets from BVH clips.

    Subjects of the cmu-daz rig share one figure (identical OFFSETs), so all of them form
    one sample. The mean is the average of the samples and their mirror images (a
    symmetric template); the K = #samples components span the samples' deviations from it,
    so every sample is exactly representable. Scaled by their std: beta ~ N(0, I).
    """
    per_sample: dict[str, list[np.ndarray]] = {}
    for f in (progress(bvh_files) if progress else bvh_files):
        try:
            b = read_bvh(f)
            kind = detect_kind(b)
        except BvhError:
            continue
        subject = Path(f).parent.name
        pos, _ = bvh_targets(b.select_frames(np.r_[0, np.arange(1, b.num_frames, frame_stride)]), kind)
        key = "cmu-daz-figure" if kind == "cmu-daz" else f"cmu-mb-{subject}"
        per_sample.setdefault(key, []).append(tpose_offsets(pos[0], measure_lengths(pos[1:])))
    if len(per_sample) < 2:
        raise ValueError("need BVH clips of at least two subjects/figures to build a shape space")
    keys = sorted(per_sample)
    raw = np.stack([np.median(per_sample[k], axis=0) for k in keys])  # (n, 24, 3)
    heights = _height_probe().raw_height(torch.from_numpy(raw)).numpy()
    X = raw * (DEFAULT_HEIGHT_M / heights)[:, None, None]
    mean = 0.5 * (X.mean(0) + _mirror_offsets(X).mean(0))
    n = len(keys)
    U, S, Vt = np.linalg.svd((X - mean).reshape(n, -1), full_matrices=False)
    keep = S > 1e-9
    std = S[keep] / np.sqrt(n)
    comps = Vt[keep] * std[:, None]
    betas = U[:, keep] * np.sqrt(n)
    return {
        "joint_names": list(JOINT_NAMES),
        "description": "PCA of real CMU BVH T-pose rest offsets (bone vectors, world z-up, facing +y, left at -x), "
                       "height-normalised to 1.72 m (gm_estimator.body.retarget.build_shape_space). "
                       "components[k] = std_k * unit PC_k [m].",
        "height_m": DEFAULT_HEIGHT_M,
        "mean_offsets": np.round(mean, 6).tolist(),
        "components": np.round(comps.reshape(-1, NUM_JOINTS, 3), 6).tolist(),
        "explained_std_m": np.round(std, 6).tolist(),
        "samples": {k: {"height_m": round(float(h), 4), "beta": np.round(bt, 4).tolist(), "clips": len(per_sample[k])}
                    for k, h, bt in zip(keys, heights, betas)},
    }


FIT_DIRECTION_WEIGHT = 0.1
"""Weight of the T-pose offsets (directions) vs bone lengths when fitting beta: lengths
decide the position error; frame 0's T-pose varies by a few degrees between clips."""
FIT_ITERATIONS = 50


def fit_beta(model: SkeletonModel, offsets_m: np.ndarray, lengths_m: np.ndarray | None = None) -> tuple[np.ndarray, float]:
    """beta (K,) for measured rest offsets (24, 3) [m] (and bone lengths (24,) [m]) + implied stature [m].

    Linear least squares on the height-normalised offsets, then (if lengths are given) a
    few L-BFGS steps on  sum (|o_j| - L_j)^2 + FIT_DIRECTION_WEIGHT * sum |o_j - O_j|^2.
    """
    dt = torch.float64
    O = torch.as_tensor(offsets_m, dtype=dt)
    mean, comps = model.mean_offsets.to(dt), model.components.to(dt)
    h = float(model.raw_height(O.to(model.mean_offsets.dtype)))
    scale = DEFAULT_HEIGHT_M / h
    target = (O * scale - mean).reshape(-1, 1)
    beta = torch.linalg.lstsq(comps.reshape(model.num_betas, -1).T, target).solution[:, 0]
    if lengths_m is not None:
        L = torch.as_tensor(lengths_m, dtype=dt) * scale
        beta = beta.clone().requires_grad_(True)
        opt = torch.optim.LBFGS([beta], max_iter=FIT_ITERATIONS, line_search_fn="strong_wolfe")

        def closure():
            opt.zero_grad()
            o = mean + torch.einsum("k,kjc->jc", beta, comps)
            loss = ((o.norm(dim=-1) - L) ** 2).sum() + FIT_DIRECTION_WEIGHT * ((o - O * scale) ** 2).sum()
            loss.backward()
            return loss

        opt.step(closure)
        beta = beta.detach()
    return beta.numpy().astype(np.float64), h


# ---------------------------------------------------------------- rotations
def solve_global_rotations(rest_offsets: torch.Tensor, pos: torch.Tensor, srot: torch.Tensor,
                           srot_rest: torch.Tensor) -> torch.Tensor:
    """Global rotations (F, 24, 3, 3) making rest bones (24, 3) [m] point along target bones.

    pos (F, 24, 3) targets, srot (F, 24, 3, 3) carrier rotations, srot_rest (24, 3, 3) the
    carrier rotations in the rest (T-)pose. Twist comes from the carriers.
    """
    G0 = srot @ srot_rest.transpose(-1, -2)
    out = []
    for j in range(NUM_JOINTS):
        ch = CHILDREN[j]
        if not ch:
            out.append(G0[:, j])
        elif len(ch) == 1:
            c = ch[0]
            u = pos[:, c] - pos[:, j]
            cur = G0[:, j] @ rest_offsets[c]
            out.append(rot.rotation_between(cur, u) @ G0[:, j])
        else:
            # Kabsch on the bone vectors themselves (not unit directions): minimises the
            # children's position error when the rig's bones are not one rigid body.
            M = 0.0
            for c in ch:
                u = pos[:, c] - pos[:, j]
                M = M + u[:, :, None] * rest_offsets[c][None, None, :]
            out.append(rot.project_to_rotation(M))
    return torch.stack(out, 1)


def resample_rotations(R: torch.Tensor, src_fps: float, dst_fps: float) -> torch.Tensor:
    """(F, ..., 3, 3) -> (F', ..., 3, 3) by slerp at times k / dst_fps within the clip."""
    idx, w = _resample_index(R.shape[0], src_fps, dst_fps)
    q = rot.matrix_to_quaternion(R)
    i0 = torch.as_tensor(idx)
    i1 = (i0 + 1).clamp(max=R.shape[0] - 1)
    q0, q1 = q[i0], q[i1]
    t = torch.as_tensor(w, dtype=R.dtype).reshape((-1,) + (1,) * (q.dim() - 2)).expand(q0.shape[:-1])
    return rot.quaternion_to_matrix(rot.slerp_quaternion(q0, q1, t))


def resample_linear(x: np.ndarray | torch.Tensor, src_fps: float, dst_fps: float):
    """(F, ...) -> (F', ...) linear interpolation at times k / dst_fps."""
    idx, w = _resample_index(x.shape[0], src_fps, dst_fps)
    i1 = np.minimum(idx + 1, x.shape[0] - 1)
    w = w.reshape((-1,) + (1,) * (x.ndim - 1))
    if isinstance(x, torch.Tensor):
        w = torch.as_tensor(w, dtype=x.dtype)
    return x[idx] * (1 - w) + x[i1] * w


def _resample_index(n: int, src_fps: float, dst_fps: float) -> tuple[np.ndarray, np.ndarray]:
    n_out = int(np.floor((n - 1) * dst_fps / src_fps + 1e-6)) + 1
    s = np.arange(n_out) * (src_fps / dst_fps)
    i0 = np.minimum(np.floor(s + 1e-9).astype(np.int64), n - 1)
    return i0, np.clip(s - i0, 0.0, 1.0)


# ---------------------------------------------------------------- retarget
@dataclass
class RetargetReport:
    """Position error of the retargeted skeleton vs the BVH targets, at the performer's scale."""

    kind: str
    frames_in: int
    frames_out: int
    mean_error_mm: float
    max_error_mm: float
    per_joint_mm: dict[str, float] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)


def retarget_bvh(src: str | Path | Bvh, model: SkeletonModel | None = None, fps: float = DEFAULT_FPS,
                 subject: str | None = None) -> tuple[Motion, RetargetReport]:
    """Retarget one BVH clip (path or parsed) onto the skeleton; see the module docstring.

    Raises BvhError for unreadable or unsupported clips and for clips left without frames.
    """
    bvh = src if isinstance(src, Bvh) else read_bvh(src)
    model = model or SkeletonModel()
    kind = detect_kind(bvh)
    keep, notes = clean_frame_indices(bvh)
    if "dropped T-pose row 0" not in notes:
        notes.append("row 0 is not a zero-rotation T-pose; used it as the rest reference anyway")
    if len(keep) < 2:
        raise BvhError(f"{bvh.path}: fewer than 2 motion frames after dropping T-pose/zero rows")
    pos_all, srot_all = bvh_targets(bvh.select_frames(np.r_[0, keep]), kind)
    srot_rest = torch.from_numpy(srot_all[0])
    pos, srot = torch.from_numpy(pos_all[1:]), torch.from_numpy(srot_all[1:])
    lengths = measure_lengths(pos_all[1:])
    beta, height_m = fit_beta(model, tpose_offsets(pos_all[0], lengths), lengths)
    # Bones at the performer's scale, to compare with the targets in metres.
    rest = model.rest_offsets(torch.from_numpy(beta).to(model.mean_offsets)[None], height_m)[0].double()
    G = solve_global_rotations(rest, pos, srot, srot_rest)
    par = [0] + list(PARENTS[1:])
    local = G[:, par].transpose(-1, -2) @ G
    local[:, 0] = G[:, 0]
    local = rot.project_to_rotation(resample_rotations(local, bvh.fps, fps))
    scale = DEFAULT_HEIGHT_M / height_m
    root = resample_linear(pos[:, 0], bvh.fps, fps) * scale
    target = resample_linear(pos, bvh.fps, fps) * scale

    dtype = model.mean_offsets.dtype
    with torch.no_grad():
        joints, _ = model.forward_kinematics(torch.from_numpy(beta).to(dtype)[None], local[None].to(dtype),
                                             root[None].to(dtype))
    joints = joints.double()
    joints = joints[0]
    err = (joints - target).norm(dim=-1) / scale * 1000.0
    name = Path(bvh.path).stem
    motion = Motion(fps, beta.astype(np.float32), local.numpy().astype(np.float32), root.numpy().astype(np.float32),
                    joints.numpy().astype(np.float32), name, subject or Path(bvh.path).parent.name, height_m,
                    {"source": str(bvh.path), "kind": kind})
    report = RetargetReport(kind, bvh.num_frames, motion.num_frames, float(err.mean()), float(err.max()),
                            {n: round(float(e), 2) for n, e in zip(JOINT_NAMES, err.mean(0))}, notes)
    return motion, report
