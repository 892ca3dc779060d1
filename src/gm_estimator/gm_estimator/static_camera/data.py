"""Synthetic training data for the static-camera regressor (thesis 4.3.2, BlazePose keypoints).

One synthetic sequence (:func:`synthesize_sequence`):

1. a random body shape ``beta ~ N(0, I)`` (truncated at :data:`BETA_CLIP`) of the skeleton's
   height-normalised shape space (stature 1.72 m, thesis 4.3.1; ``body.skeleton.SkeletonModel``);
2. motion clips of the corpus, concatenated without transitions until the sequence is long
   enough (60 s for evaluation; training draws shorter lengths too). Every clip is re-posed on the
   sequence's body by forward kinematics, re-grounded (its low-percentile foot height is kept, so a
   longer-legged body does not sink into the ground), rotated by a random yaw about its mean root
   position and put down at a random ground position around the subject area (the "ground offset");
3. one static camera per sequence (:func:`sample_camera`): horizontal FoV ~ U[34, 80] deg
   (thesis 4.5.2), an image size from :data:`IMAGE_SIZES`, a height, a subject-area distance at
   which the view is a few metres wide, the pitch that looks at the subject area plus jitter, and a
   roll. Ranges: :class:`CameraRanges`;
4. the body model's 33 BlazePose landmarks (``body.keypoints.blazepose_from_skeleton``) projected by
   that camera (``gm_detect.simulated.project_to_camera``) and passed through the simulated
   detector's noise model (``gm_detect.simulated.SimulatedDetector``, default
   :class:`~gm_detect.simulated.NoiseParams`); frames where the person is out of view (fewer than
   ``min_joints_in_image`` landmarks inside the image) or randomly missed get confidence 0.

These replace the thesis' rendered SURREAL bodies + DensePose IUV points.

Frames: everything is in the ground-camera frame ``G`` of :mod:`.view` (z up, ground z = 0, camera
at (0, 0, height) looking along +y). Units: metres at the 1.72 m body scale, degrees, pixels.
Split: the corpus' own split (validation subjects 07 and 36, :data:`gm_estimator.data.corpus.DEFAULT_VAL_SUBJECTS`);
``load_motion_clips(path, "train")`` never returns a validation clip.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np
import torch

from ..body.keypoints import blazepose_from_skeleton
from ..body.skeleton import DEFAULT_HEIGHT_M, SkeletonModel
from ..body.topology import NUM_BLAZEPOSE, NUM_JOINTS
from ..geometry import intrinsics
from .view import camera_pose, focal_px_from_fov, fov_from_focal_px

FPS = 30.0
BETA_CLIP = 2.5
"""Shape coefficients are drawn from N(0, 1) truncated at +-BETA_CLIP standard deviations."""
GROUND_PERCENTILE = 5.0
"""A clip's ground reference: this percentile over frames of the lowest joint's height."""
MAX_CLIP_S = 20.0
"""Longer clips contribute a random crop of this length (more clips, more variety per sequence)."""
EVAL_SEQUENCE_S = 60.0
"""Minimum length of an evaluation sequence (thesis 4.3.2: at least 60 s)."""
DETECTOR_SEED_RANGE = 2 ** 31
"""Each sequence's simulated detector gets a seed drawn from [0, DETECTOR_SEED_RANGE)."""
IMAGE_SIZES: tuple[tuple[int, int], ...] = ((1000, 1000), (540, 960), (960, 540))
"""(width, height) px: square (as the thesis), portrait (phones, our bags) and landscape."""


@dataclass(frozen=True)
class CameraRanges:
    """Distributions of the per-sequence static camera (all uniform unless stated)."""

    hfov_deg: tuple[float, float] = (34.0, 80.0)
    """Horizontal field of view (thesis 4.5.2)."""
    height_m: tuple[float, float] = (0.5, 4.0)
    """Camera centre above the ground, 1.72 m body scale: from a low tripod to a first floor window."""
    roll_deg: tuple[float, float] = (-8.0, 8.0)
    pitch_deg: tuple[float, float] = (-15.0, 65.0)
    """Pitch (> 0 looks down) is clamped to this range after aiming + jitter."""
    pitch_jitter_deg: float = 5.0
    """Std of the Gaussian added to the pitch that aims the camera at the subject area."""
    view_halfwidth_m: tuple[float, float] = (1.5, 4.5)
    """Half-width of the view (along its narrower image axis) at the subject-area distance: sets that distance."""
    aim_height_m: tuple[float, float] = (0.5, 1.2)
    """Height of the point the camera aims at, above the subject area's ground."""
    lateral_frac: float = 0.3
    """Subject-area centre at x ~ U[-f, f] * half-width (so the person is not always centred)."""
    clip_offset_frac: float = 0.3
    """Each clip's mean root position ~ N(area centre, (f * half-width)^2) per ground axis."""
    image_sizes: tuple[tuple[int, int], ...] = IMAGE_SIZES


@dataclass
class MotionClip:
    """A clip of the corpus: local_rot (T, 24, 3, 3) ([0] = pelvis in world), root_trans (T, 3) m,
    ground_ref [m] (:data:`GROUND_PERCENTILE` of the lowest joint height on its own body)."""

    name: str
    subject: str
    local_rot: np.ndarray
    root_trans: np.ndarray
    ground_ref: float

    @property
    def num_frames(self) -> int:
        return int(self.root_trans.shape[0])


def _ground_ref(joints: np.ndarray) -> float:
    return float(np.percentile(joints[..., 2].min(axis=-1), GROUND_PERCENTILE))


def clip_from_motion(m) -> MotionClip:
    """A ``body.motion.Motion`` (or ``ProceduralClip.to_motion()``) -> :class:`MotionClip`."""
    return MotionClip(m.name, m.subject, np.asarray(m.local_rot, np.float32), np.asarray(m.root_trans, np.float32),
                      _ground_ref(np.asarray(m.joints)))


def load_motion_clips(path: str | Path, split: str | None) -> list[MotionClip]:
    """Clips of a ``gm-data build`` corpus npz, only ``split`` ('train' / 'val') unless None.

    Reads every array once (``data.corpus.load_corpus`` re-reads them per clip, which takes
    tens of seconds on the full corpus).
    """
    with np.load(path, allow_pickle=False) as z:
        if abs(float(z["fps"]) - FPS) > 1e-6:
            raise ValueError(f"{path}: corpus at {float(z['fps'])} fps, expected {FPS}")
        a = {k: z[k] for k in ("local_rot", "root_trans", "joints", "clip_start", "clip_len", "name", "subject",
                                "split")}
    out = []
    for c in range(len(a["clip_len"])):
        if split is not None and str(a["split"][c]) != split:
            continue
        s = slice(int(a["clip_start"][c]), int(a["clip_start"][c] + a["clip_len"][c]))
        out.append(MotionClip(str(a["name"][c]), str(a["subject"][c]), a["local_rot"][s], a["root_trans"][s],
                              _ground_ref(a["joints"][s])))
    if not out:
        raise ValueError(f"{path}: no clips in split {split!r}")
    return out


@dataclass
class Camera:
    """A sampled static camera: image (width, height) px, focal [px], FoVs [deg], pose view, and the
    subject area (centre (x, y) on the ground [m], half-width [m])."""

    width: int
    height: int
    focal_px: float
    hfov_deg: float
    vfov_deg: float
    pitch_deg: float
    roll_deg: float
    height_m: float
    area_xy: np.ndarray
    halfwidth_m: float

    @property
    def K(self) -> np.ndarray:
        return intrinsics(self.focal_px, self.width, self.height)

    @property
    def T_world_camera(self) -> np.ndarray:
        return camera_pose(self.pitch_deg, self.roll_deg, self.height_m)


def sample_camera(rng: np.random.Generator, ranges: CameraRanges = CameraRanges()) -> Camera:
    """One static camera (module docstring, step 3)."""
    W, H = ranges.image_sizes[int(rng.integers(len(ranges.image_sizes)))]
    hfov = float(rng.uniform(*ranges.hfov_deg))
    f = focal_px_from_fov(hfov, W)
    vfov = fov_from_focal_px(f, H)
    h = float(rng.uniform(*ranges.height_m))
    w = float(rng.uniform(*ranges.view_halfwidth_m))
    dist = w / math.tan(math.radians(min(hfov, vfov)) / 2.0)
    x = float(rng.uniform(-ranges.lateral_frac, ranges.lateral_frac)) * w
    aim = float(rng.uniform(*ranges.aim_height_m))
    pitch = math.degrees(math.atan2(h - aim, dist)) + float(rng.normal(0.0, ranges.pitch_jitter_deg))
    pitch = float(np.clip(pitch, *ranges.pitch_deg))
    roll = float(rng.uniform(*ranges.roll_deg))
    return Camera(W, H, f, hfov, vfov, pitch, roll, h, np.array([x, dist]), w)


@dataclass
class SyntheticSequence:
    """One synthetic sequence (module docstring). T frames at :data:`FPS`.

    keypoints_px (T, 33, 2) detector output [px] (u right, v down), confidence (T, 33) in [0, 1]
    (all 0 where the person is not detected), detected (T,) bool, joints (T, 24, 3) true joints in G [m],
    landmarks (T, 33, 3) true BlazePose landmarks in G [m], camera, beta (K,), clip names.
    """

    keypoints_px: np.ndarray
    confidence: np.ndarray
    detected: np.ndarray
    joints: np.ndarray
    landmarks: np.ndarray
    camera: Camera
    beta: np.ndarray
    clips: list[str] = field(default_factory=list)

    @property
    def num_frames(self) -> int:
        return int(self.joints.shape[0])

    @property
    def view(self) -> np.ndarray:
        """(4,) the regression target V: pitch [deg], roll [deg], camera height [m], vertical FoV [deg]."""
        c = self.camera
        return np.array([c.pitch_deg, c.roll_deg, c.height_m, c.vfov_deg], np.float32)


def _rz(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]], np.float32)


class ClipCycle:
    """Draws clips in shuffled order without repeats until all were used (then reshuffles)."""

    def __init__(self, clips: Sequence[MotionClip], rng: np.random.Generator):
        self.clips, self.rng, self.order = list(clips), rng, []

    def next(self) -> MotionClip:
        if not self.order:
            self.order = list(self.rng.permutation(len(self.clips)))
        return self.clips[self.order.pop()]


def synthesize_sequence(cycle: ClipCycle, rng: np.random.Generator, min_frames: int,
                        skeleton: SkeletonModel, ranges: CameraRanges = CameraRanges(),
                        noise=None, camera: Camera | None = None) -> SyntheticSequence:
    """One sequence of at least ``min_frames`` frames (module docstring).

    cycle: source of clips; rng: all random draws (shape, placement, camera, detector seed);
    noise: ``gm_detect.simulated.NoiseParams`` (None = its defaults); camera: None = :func:`sample_camera`.
    """
    from gm_detect.simulated import NoiseParams, SimulatedDetector, project_to_camera

    beta = np.clip(rng.standard_normal(skeleton.num_betas), -BETA_CLIP, BETA_CLIP).astype(np.float32)
    cam = camera or sample_camera(rng, ranges)
    max_clip = int(MAX_CLIP_S * FPS)
    rots, trans, pieces, names, total = [], [], [], [], 0
    while total < min_frames:
        c = cycle.next()
        s = int(rng.integers(0, c.num_frames - max_clip + 1)) if c.num_frames > max_clip else 0
        n = min(c.num_frames, max_clip)
        rots.append(c.local_rot[s:s + n])
        trans.append(c.root_trans[s:s + n])
        pieces.append((total, n, c.ground_ref))
        names.append(c.name)
        total += n
    L = torch.as_tensor(np.concatenate(rots))[None]
    tr = torch.as_tensor(np.concatenate(trans))[None]
    with torch.no_grad():
        j, g = skeleton.forward_kinematics(torch.as_tensor(beta)[None].to(skeleton.mean_offsets), L, tr)
    j, g = j[0].numpy(), g[0].numpy()
    for (s, n, ref) in pieces:
        sl = slice(s, s + n)
        dz = ref - _ground_ref(j[sl])
        R = _rz(float(rng.uniform(0.0, 2.0 * math.pi)))
        centre = j[sl, 0, :2].mean(axis=0)
        dest = cam.area_xy + rng.normal(0.0, ranges.clip_offset_frac * cam.halfwidth_m, size=2)
        shift = np.array([centre[0], centre[1], 0.0], np.float32)
        j[sl] = (j[sl] - shift) @ R.T + np.array([dest[0], dest[1], dz], np.float32)
        g[sl] = R @ g[sl]
    with torch.no_grad():
        lm = blazepose_from_skeleton(torch.as_tensor(j), torch.as_tensor(g), DEFAULT_HEIGHT_M).numpy()
    T = j.shape[0]
    T_wc = cam.T_world_camera
    uv, p_cam, front = project_to_camera(lm.reshape(-1, 3), T_wc[:3, :3], T_wc[:3, 3], cam.K)
    uv, p_cam, front = uv.reshape(T, NUM_BLAZEPOSE, 2), p_cam.reshape(T, NUM_BLAZEPOSE, 3), front.reshape(T, -1)
    det = SimulatedDetector(noise or NoiseParams(), seed=int(rng.integers(DETECTOR_SEED_RANGE)))
    kp = np.zeros((T, NUM_BLAZEPOSE, 2), np.float32)
    conf = np.zeros((T, NUM_BLAZEPOSE), np.float32)
    detected = np.zeros(T, bool)
    for t in range(T):
        d = det.detect(uv[t], p_cam[t], t, image_size=(cam.width, cam.height), in_front=front[t])
        if d.person_detected:
            kp[t, :, 0], kp[t, :, 1], conf[t] = d.u, d.v, d.conf
            detected[t] = True
    return SyntheticSequence(kp, conf, detected, j.astype(np.float32), lm.astype(np.float32), cam, beta, names)


def make_sequences(clips: Sequence[MotionClip], count: int, seed: int, min_frames: int = int(EVAL_SEQUENCE_S * FPS),
                   ranges: CameraRanges = CameraRanges(), skeleton: SkeletonModel | None = None,
                   progress: bool = False) -> list[SyntheticSequence]:
    """``count`` sequences of at least ``min_frames`` frames, reproducible from ``seed``."""
    from tqdm import tqdm
    rng = np.random.default_rng(seed)
    sk = skeleton or SkeletonModel()
    cycle = ClipCycle(clips, rng)
    return [synthesize_sequence(cycle, rng, min_frames, sk, ranges)
            for _ in tqdm(range(count), desc="synthesize", unit="seq", disable=not progress, leave=False)]


# ------------------------------------------------------------------------- compact training form
@dataclass
class PackedSequence:
    """What training needs of a sequence, as tensors.

    x (T, 33, 3): keypoints normalised by the image height about the image centre and the
    confidence, ((u - W/2) / H, (v - H/2) / H, c), zeros where not detected; aspect = W / H;
    detected (T,) bool; target (T, 79) = [joints - pelvis (72) m, pelvis (3) m, view (4)] in G
    (view = pitch deg, roll deg, camera height m, vertical FoV deg, the same in every frame).
    """

    x: torch.Tensor
    aspect: float
    detected: torch.Tensor
    target: torch.Tensor

    @property
    def num_frames(self) -> int:
        return int(self.x.shape[0])


def normalise_keypoints(keypoints_px: np.ndarray, confidence: np.ndarray, width: int, height: int) -> np.ndarray:
    """(T, 33, 2) px + (T, 33) -> (T, 33, 3) ((u - W/2) / H, (v - H/2) / H, c); zero where c = 0."""
    kp = np.asarray(keypoints_px, np.float64)
    c = np.asarray(confidence, np.float64)
    x = np.stack([(kp[..., 0] - 0.5 * width) / height, (kp[..., 1] - 0.5 * height) / height, c], -1)
    x[c <= 0] = 0.0
    return x.astype(np.float32)


def pack(seq: SyntheticSequence) -> PackedSequence:
    T = seq.num_frames
    rel = seq.joints - seq.joints[:, :1]
    target = np.concatenate([rel.reshape(T, NUM_JOINTS * 3), seq.joints[:, 0],
                             np.broadcast_to(seq.view, (T, 4))], axis=1).astype(np.float32)
    x = normalise_keypoints(seq.keypoints_px, seq.confidence, seq.camera.width, seq.camera.height)
    return PackedSequence(torch.as_tensor(x), seq.camera.width / seq.camera.height,
                          torch.as_tensor(seq.detected), torch.as_tensor(target))


__all__ = ["FPS", "IMAGE_SIZES", "CameraRanges", "MotionClip", "Camera", "SyntheticSequence", "PackedSequence",
           "ClipCycle", "clip_from_motion", "load_motion_clips", "sample_camera", "synthesize_sequence",
           "make_sequences", "normalise_keypoints", "pack"]
