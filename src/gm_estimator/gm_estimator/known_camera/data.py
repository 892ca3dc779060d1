"""Inputs of the known-camera generator and the unpaired training data (thesis 3.3.1, 3.3.5-3.3.7).

Three things live here:

1. **The known camera in the ground-camera frame** (:class:`KnownCamera`, :func:`canonical_camera`).
   Any ``T_world_camera`` of a world with z up and the ground at z = 0 is split into the camera's yaw
   and ground position (which only move the result around) and the ground-camera frame ``G`` of
   :mod:`gm_estimator.static_camera.view` (camera at (0, 0, h), optical axis projected on the ground
   along +y, pitch > 0 looks down). The generator works in ``G``; results are mapped back.
2. **Input normalisation with K** (:func:`sequence_inputs`): every keypoint becomes its unit viewing ray
   in ``G``, ``d = R_Gc K^-1 (u, v, 1) / |.|``. The generator therefore sees the scene's geometry, not
   the image: one model serves any focal length, image size, pitch and roll.
3. **Unpaired training data.**
   * :class:`InputPool`: 2D detections of synthetic target-camera sequences (the 2D side of chapter 3:
     "videos" of the known cameras). One corpus clip per sequence, re-posed on a random body, filmed by
     a random static camera and passed through the simulated detector, exactly as
     :func:`gm_estimator.static_camera.data.synthesize_sequence` makes them. The packed training form
     (:class:`PackedInput`) keeps **no 3D ground truth**: the generator cannot be trained on pairs.
   * :class:`RealMotionPool`: real motion for the discriminators (the 3D side, thesis: AMASS): corpus
     clips re-posed on random bodies and re-grounded the same way, sampled independently of the inputs.

Frames and units: ``G`` is right-handed, metres at the 1.72 m body scale (thesis 4.3.1), z up, ground
z = 0; camera = OpenCV optical frame; keypoints (T, 33, 2) px (u right, v down), BlazePose order;
joints (T, 24, 3) SMPL order. 30 fps.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np
import torch
from scipy.ndimage import median_filter

from ..body.skeleton import SkeletonModel
from ..body.topology import NUM_BLAZEPOSE
from ..static_camera.data import (BETA_CLIP, FPS, CameraRanges, ClipCycle, MotionClip, SyntheticSequence,
                                  _ground_ref, synthesize_sequence)
from ..static_camera.inference import MIN_LANDMARKS, NoDetectionsError
from ..static_camera.view import rotation_from_view, view_from_rotation

WINDOW = 64
"""Frames per generator window (2.1 s at 30 fps). The thesis uses 128 frames at 10 fps; 107 of the 129
training clips are at least 64 frames long at 30 fps, only 56 reach 128, and the motion discriminator
needs windows of real, uninterrupted motion."""
MIN_DETECTED_FRACTION = 0.5
"""A training window is drawn only where at least this fraction of its frames has a detection."""
SPREAD_BODY_M = 0.52
"""Effective RMS distance [m] of the 33 landmarks from their centre for a 1.72 m body: with it,
``SPREAD_BODY_M / angular spread`` (the pinhole distance guess the generator's log distance starts from,
:func:`sequence_inputs`) has a median ratio of ~1.0 to the true camera-pelvis distance (measured on 30
synthetic training sequences: 0.81 with 0.42, 10-90 % 0.77-0.98). The network corrects it per frame."""
BASE_MEDIAN_FRAMES = 31
"""The pinhole log distance of the root base is median-filtered over this many frames (1 s): a single
frame's spread jumps with the detector's noise and outliers, the person's distance changes slowly. Measured on
29 synthetic training sequences: mean frame-to-frame change of the base distance 225 mm unfiltered, 29 mm
filtered, 19 mm for the true distance (median ratio to the truth 1.00 either way)."""
MIN_SPREAD = 1e-4
"""Lower bound of the angular spread [rad] before its log is taken (a degenerate, single-point person)."""
MAX_VERTICAL_AXIS = 0.999
"""|z| of the optical axis above which the camera's yaw (and so G) is undefined: looking straight up/down."""
FEATURE_DIM = NUM_BLAZEPOSE * 3 + NUM_BLAZEPOSE * 3 + NUM_BLAZEPOSE + 3 + 1 + 1 + 1
"""Per-frame generator input (:func:`frame_features`): rays (99), rays about their centre / spread (99),
confidences (33), interpolated centre ray (3), interpolated log spread (1), detected flag (1), camera
height [m] (1)."""
BASE_DIM = 4
"""Per-frame base of the root: interpolated unit centre ray (3) in G and the pinhole log distance (1)."""


# --------------------------------------------------------------------------------------------- camera
@dataclass
class KnownCamera:
    """A calibrated static camera, split into the ground-camera frame G and the world placement.

    focal_px, width, height: intrinsics (square pixels, principal point at the image centre);
    pitch_deg (> 0 looks down), roll_deg, height_m: the view in G (camera centre (0, 0, height_m));
    yaw_rad, ground_xy (2,) m: where G sits in the caller's world (``p_world = Rz(yaw) p_G + (x, y, 0)``).
    """

    focal_px: float
    width: int
    height: int
    pitch_deg: float
    roll_deg: float
    height_m: float
    yaw_rad: float = 0.0
    ground_xy: np.ndarray | None = None

    @property
    def R_Gc(self) -> np.ndarray:
        """(3, 3) camera-to-G rotation."""
        return rotation_from_view(self.pitch_deg, self.roll_deg)

    @property
    def f_unit(self) -> float:
        """Unit focal length f_px / H (docs/CONVENTIONS.md)."""
        return self.focal_px / self.height

    @property
    def world_from_G(self) -> np.ndarray:
        """(4, 4) transform G -> the caller's world."""
        T = np.eye(4)
        c, s = math.cos(self.yaw_rad), math.sin(self.yaw_rad)
        T[:2, :2] = [[c, -s], [s, c]]
        if self.ground_xy is not None:
            T[:2, 3] = self.ground_xy
        return T

    @property
    def T_world_camera(self) -> np.ndarray:
        """(4, 4) the camera pose in the caller's world."""
        T = np.eye(4)
        T[:3, :3] = self.R_Gc
        T[2, 3] = self.height_m
        return self.world_from_G @ T


def canonical_camera(T_world_camera: np.ndarray, focal_px: float, width: int, height: int) -> KnownCamera:
    """A camera pose in any world with z up and the ground at z = 0 -> :class:`KnownCamera`.

    The yaw is that of the optical axis projected on the ground; the pose must then equal
    ``Rz(yaw) @ rotation_from_view(pitch, roll)`` at centre (x, y, h) (always true for a rotation; checked).
    Raises ValueError for a camera looking straight up or down (yaw undefined), a camera centre below
    the ground, or a non-positive focal length / image size.
    """
    T = np.asarray(T_world_camera, np.float64)
    if T.shape != (4, 4) or not np.isfinite(T).all():
        raise ValueError(f"T_world_camera must be a finite (4, 4) matrix, got {T.shape}")
    if focal_px <= 0 or width <= 0 or height <= 0:
        raise ValueError(f"focal {focal_px} px and image size {width} x {height} must be positive")
    R = T[:3, :3]
    if not np.allclose(R.T @ R, np.eye(3), atol=1e-5) or np.linalg.det(R) < 0:
        raise ValueError("T_world_camera's rotation is not a rotation matrix")
    axis = R[:, 2]
    if abs(axis[2]) > MAX_VERTICAL_AXIS:
        raise ValueError("the camera looks straight up or down: its yaw, and so the ground-camera frame, is undefined")
    if T[2, 3] <= 0:
        raise ValueError(f"camera centre at z = {T[2, 3]:.3f} m: it must be above the ground (z = 0)")
    yaw = math.atan2(-axis[0], axis[1])  # the ground-projected axis of rotation_from_view is +y
    c, s = math.cos(-yaw), math.sin(-yaw)
    R_G = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ R
    pitch, roll = view_from_rotation(R_G)
    if not np.allclose(rotation_from_view(pitch, roll), R_G, atol=1e-6):
        raise ValueError("T_world_camera does not decompose into yaw, pitch and roll (internal error)")
    return KnownCamera(float(focal_px), int(width), int(height), pitch, roll, float(T[2, 3]), yaw,
                       np.array(T[:2, 3], np.float64))


def camera_of_sequence(seq: SyntheticSequence) -> KnownCamera:
    """The (already canonical) camera of a synthetic sequence of :mod:`gm_estimator.static_camera.data`."""
    c = seq.camera
    return KnownCamera(c.focal_px, c.width, c.height, c.pitch_deg, c.roll_deg, c.height_m)


# ----------------------------------------------------------------------------------------- features
def valid_frames(confidence: np.ndarray) -> np.ndarray:
    """(T, 33) -> (T,) bool: frames with at least MIN_LANDMARKS confident landmarks (as static_camera)."""
    return (np.asarray(confidence) > 0).sum(-1) >= MIN_LANDMARKS


def _interpolate_rows(values: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """(T, D), (T,) bool -> invalid rows linearly interpolated between valid ones (held at the ends)."""
    t = np.arange(values.shape[0])
    out = values.copy()
    for d in range(values.shape[1]):
        out[~valid, d] = np.interp(t[~valid], t[valid], values[valid, d])
    return out


@dataclass
class SequenceInputs:
    """What the generator and the reprojection loss need of one sequence (no 3D ground truth).

    features (T, FEATURE_DIM) float32 (:data:`FEATURE_DIM`); base (T, 4): interpolated unit centre ray in
    G and the pinhole log distance [log m] (median-filtered, :data:`BASE_MEDIAN_FRAMES`); obs (T, 33, 2):
    the detections in normalised camera coordinates ((u - cx) / f, (v - cy) / f); conf (T, 33) in [0, 1]
    (0 = missing or frame invalid); valid (T,) bool; camera: the :class:`KnownCamera`.
    """

    features: np.ndarray
    base: np.ndarray
    obs: np.ndarray
    conf: np.ndarray
    valid: np.ndarray
    camera: KnownCamera

    @property
    def num_frames(self) -> int:
        return int(self.features.shape[0])


def sequence_inputs(keypoints_px: np.ndarray, confidence: np.ndarray, camera: KnownCamera) -> SequenceInputs:
    """Normalise one sequence's detections with the known camera (module docstring, point 2).

    keypoints_px (T, 33, 2) px, confidence (T, 33) in [0, 1]; non-finite coordinates count as missing.
    Raises ValueError (shapes) and :class:`gm_estimator.static_camera.NoDetectionsError` (no valid frame).
    """
    kp = np.asarray(keypoints_px, np.float64)
    conf = np.asarray(confidence, np.float64).copy()
    if kp.ndim != 3 or kp.shape[1:] != (NUM_BLAZEPOSE, 2) or conf.shape != kp.shape[:2]:
        raise ValueError(f"expected keypoints (T, 33, 2) and confidence (T, 33), got {kp.shape}, {conf.shape}")
    finite = np.isfinite(kp).all(-1) & np.isfinite(conf)
    conf = np.where(finite, np.clip(conf, 0.0, 1.0), 0.0)
    kp = np.where(finite[..., None], kp, 0.0)
    valid = valid_frames(conf)
    if not valid.any():
        raise NoDetectionsError(f"no frame of {kp.shape[0]} has {MIN_LANDMARKS} or more confident landmarks")
    conf[~valid] = 0.0
    T = kp.shape[0]
    obs = np.stack([(kp[..., 0] - 0.5 * camera.width) / camera.focal_px,
                    (kp[..., 1] - 0.5 * camera.height) / camera.focal_px], -1)
    rays = np.concatenate([obs, np.ones((T, NUM_BLAZEPOSE, 1))], -1) @ camera.R_Gc.T
    rays /= np.linalg.norm(rays, axis=-1, keepdims=True)
    m = (conf > 0).astype(np.float64)
    w = conf / np.maximum(conf.sum(-1, keepdims=True), 1e-12)
    centre = (w[..., None] * rays).sum(-2)
    d = rays - centre[:, None]
    spread = np.sqrt((w * (d ** 2).sum(-1)).sum(-1)).clip(min=MIN_SPREAD)
    centre_i = _interpolate_rows(centre, valid)
    centre_i /= np.linalg.norm(centre_i, axis=-1, keepdims=True)
    logs_i = _interpolate_rows(np.log(spread)[:, None], valid)[:, 0]
    logs_s = median_filter(logs_i, size=BASE_MEDIAN_FRAMES, mode="nearest")
    rel = d / spread[:, None, None] * m[..., None]
    det = valid.astype(np.float64)
    feat = np.concatenate([(rays * m[..., None]).reshape(T, -1) * det[:, None],
                           rel.reshape(T, -1) * det[:, None], conf, centre_i, logs_i[:, None], det[:, None],
                           np.full((T, 1), camera.height_m)], -1)
    base = np.concatenate([centre_i, (math.log(SPREAD_BODY_M) - logs_s)[:, None]], -1)
    obs = np.where(conf[..., None] > 0, obs, 0.0)
    return SequenceInputs(feat.astype(np.float32), base.astype(np.float32), obs.astype(np.float32),
                          conf.astype(np.float32), valid, camera)


# -------------------------------------------------------------------------------- unpaired data
def clips_for_windows(clips: Sequence[MotionClip], window: int = WINDOW) -> list[MotionClip]:
    """The clips at least ``window`` frames long (shorter ones cannot give an uninterrupted window)."""
    out = [c for c in clips if c.num_frames >= window]
    if not out:
        raise ValueError(f"no clip has {window} or more frames")
    return out


def single_clip_sequence(cycle: ClipCycle, rng: np.random.Generator, skeleton: SkeletonModel,
                         ranges: CameraRanges = CameraRanges()) -> SyntheticSequence:
    """One synthetic target-camera sequence of exactly one clip (a crop of <= 20 s), no clip seams.

    :func:`gm_estimator.static_camera.data.synthesize_sequence` with ``min_frames = 1``: it takes one
    clip, so the motion is uninterrupted (concatenated clips jump from place to place between clips).
    """
    return synthesize_sequence(cycle, rng, 1, skeleton, ranges)


@dataclass
class PackedInput:
    """The training form of one target-camera sequence: tensors of :class:`SequenceInputs`, **no 3D**.

    features (T, FEATURE_DIM), base (T, 4), obs (T, 33, 2), conf (T, 33), starts (S,) long: the window
    starts with at least MIN_DETECTED_FRACTION detected frames; R_Gc (3, 3); height_m; f_unit.
    """

    features: torch.Tensor
    base: torch.Tensor
    obs: torch.Tensor
    conf: torch.Tensor
    starts: torch.Tensor
    R_Gc: torch.Tensor
    height_m: float
    f_unit: float


def pack_inputs(inp: SequenceInputs, window: int = WINDOW) -> PackedInput | None:
    """-> :class:`PackedInput`, or None when no window of the sequence has enough detected frames."""
    if inp.num_frames < window:
        return None
    det = np.concatenate([[0], np.cumsum(inp.valid)])
    counts = det[window:] - det[:-window]
    starts = np.nonzero(counts >= MIN_DETECTED_FRACTION * window)[0]
    if len(starts) == 0:
        return None
    c = inp.camera
    return PackedInput(torch.from_numpy(inp.features), torch.from_numpy(inp.base), torch.from_numpy(inp.obs),
                       torch.from_numpy(inp.conf), torch.from_numpy(starts), torch.tensor(c.R_Gc, dtype=torch.float32),
                       c.height_m, c.f_unit)


@dataclass
class InputBatch:
    """B windows of target-camera inputs: features (B, W, F), base (B, W, 4), obs (B, W, 33, 2),
    conf (B, W, 33), R_Gc (B, 3, 3), height_m (B,), f_unit (B,)."""

    features: torch.Tensor
    base: torch.Tensor
    obs: torch.Tensor
    conf: torch.Tensor
    R_Gc: torch.Tensor
    height_m: torch.Tensor
    f_unit: torch.Tensor


def stack_windows(items: Sequence[tuple[PackedInput, int]], window: int = WINDOW) -> InputBatch:
    """(packed sequence, window start) pairs -> :class:`InputBatch`."""
    sl = [slice(s, s + window) for _, s in items]
    return InputBatch(torch.stack([p.features[s] for (p, _), s in zip(items, sl)]),
                      torch.stack([p.base[s] for (p, _), s in zip(items, sl)]),
                      torch.stack([p.obs[s] for (p, _), s in zip(items, sl)]),
                      torch.stack([p.conf[s] for (p, _), s in zip(items, sl)]),
                      torch.stack([p.R_Gc for p, _ in items]),
                      torch.tensor([p.height_m for p, _ in items], dtype=torch.float32),
                      torch.tensor([p.f_unit for p, _ in items], dtype=torch.float32))


class InputPool:
    """A refreshing pool of packed target-camera sequences (module docstring, 3.), training subjects only.

    Holds ``size`` sequences; :meth:`refresh` replaces some with new ones (new body, camera, noise).
    """

    def __init__(self, clips: Sequence[MotionClip], size: int, rng: np.random.Generator, skeleton: SkeletonModel,
                 ranges: CameraRanges = CameraRanges(), window: int = WINDOW, progress: bool = False):
        from tqdm import tqdm
        self.rng, self.sk, self.ranges, self.window = rng, skeleton, ranges, window
        self.cycle = ClipCycle(clips_for_windows(clips, window), rng)
        self.items: list[PackedInput] = [self._new() for _ in tqdm(range(size), desc="input pool", unit="seq",
                                                                    disable=not progress, leave=False)]

    def _new(self) -> PackedInput:
        while True:
            seq = single_clip_sequence(self.cycle, self.rng, self.sk, self.ranges)
            if not seq.detected.any():
                continue
            p = pack_inputs(sequence_inputs(seq.keypoints_px, seq.confidence, camera_of_sequence(seq)), self.window)
            if p is not None:
                return p  # seq (and its 3D truth) is dropped here: training never sees it

    def refresh(self, n: int) -> None:
        for _ in range(n):
            self.items[int(self.rng.integers(len(self.items)))] = self._new()

    def features(self) -> torch.Tensor:
        """(N, FEATURE_DIM) every frame's features (for the input normalisation statistics)."""
        return torch.cat([p.features for p in self.items])

    def batch(self, batch: int) -> InputBatch:
        idx = self.rng.integers(len(self.items), size=batch)
        items = []
        for i in idx:
            p = self.items[int(i)]
            items.append((p, int(p.starts[int(self.rng.integers(len(p.starts)))])))
        return stack_windows(items, self.window)


@dataclass
class RealMotion:
    """Real motion windows in G-like world frames (z up, ground z = 0; yaw and position arbitrary).

    local_rot (B, W, 24, 3, 3) ([.., 0] = pelvis orientation in world), root (B, W, 3) m,
    joints (B, W, 24, 3) m.
    """

    local_rot: torch.Tensor
    root: torch.Tensor
    joints: torch.Tensor


def repose_clip(clip: MotionClip, beta: np.ndarray, skeleton: SkeletonModel) -> RealMotion:
    """A clip on the body ``beta`` (K,), re-grounded as :func:`~gm_estimator.static_camera.data.synthesize_sequence`
    does (the clip's low-percentile foot height is kept). Returns a RealMotion with B = 1, W = clip length."""
    L = torch.as_tensor(clip.local_rot)[None]
    tr = torch.as_tensor(clip.root_trans)[None]
    with torch.no_grad():
        j, _ = skeleton.forward_kinematics(torch.as_tensor(beta)[None].to(skeleton.mean_offsets), L, tr)
    dz = clip.ground_ref - _ground_ref(j[0].numpy())
    shift = torch.tensor([0.0, 0.0, dz], dtype=j.dtype)
    return RealMotion(L, tr + shift, j + shift)


class RealMotionPool:
    """Real motion for the discriminators (module docstring, 3.): every clip of ``clips`` that is at least
    one window long, each on its own random body (beta ~ N(0, I) truncated at +-BETA_CLIP); :meth:`refresh`
    gives some clips new bodies. :meth:`batch` draws windows uniformly over clips and start frames."""

    def __init__(self, clips: Sequence[MotionClip], rng: np.random.Generator, skeleton: SkeletonModel,
                 window: int = WINDOW):
        self.rng, self.sk, self.window = rng, skeleton, window
        self.clips = clips_for_windows(clips, window)
        self.items = [self._repose(c) for c in self.clips]

    def _repose(self, clip: MotionClip) -> RealMotion:
        beta = np.clip(self.rng.standard_normal(self.sk.num_betas), -BETA_CLIP, BETA_CLIP).astype(np.float32)
        return repose_clip(clip, beta, self.sk)

    def refresh(self, n: int) -> None:
        for _ in range(n):
            i = int(self.rng.integers(len(self.clips)))
            self.items[i] = self._repose(self.clips[i])

    def batch(self, batch: int) -> RealMotion:
        W = self.window
        rot, root, joints = [], [], []
        for i in self.rng.integers(len(self.items), size=batch):
            m = self.items[int(i)]
            s = int(self.rng.integers(m.root.shape[1] - W + 1))
            rot.append(m.local_rot[0, s:s + W])
            root.append(m.root[0, s:s + W])
            joints.append(m.joints[0, s:s + W])
        return RealMotion(torch.stack(rot), torch.stack(root), torch.stack(joints))


__all__ = ["WINDOW", "FEATURE_DIM", "BASE_DIM", "KnownCamera", "canonical_camera", "camera_of_sequence",
           "SequenceInputs", "sequence_inputs", "valid_frames", "single_clip_sequence", "PackedInput", "pack_inputs",
           "InputBatch", "stack_windows", "InputPool", "RealMotion", "repose_clip", "RealMotionPool",
           "clips_for_windows", "FPS"]
