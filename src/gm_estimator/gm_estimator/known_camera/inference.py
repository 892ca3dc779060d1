"""Inference API of the known-camera regressor (for the estimator node's known static camera mode).

``load_known_camera_regressor(path=None)`` -> the shipped generator (CPU, float32, eval);
``predict_known(model, keypoints_px, confidence, width, height, focal_px, T_world_camera)`` ->
:class:`gm_estimator.static_camera.StaticCameraEstimate` (the chapter-4 regressor's result type, so the
node can use either model).

Frames: ``T_world_camera`` is the camera pose in the caller's world (z up, metres, **the ground is
z = 0**; camera = OpenCV optical frame, docs/CONVENTIONS.md). The returned joints and root are in that
same world. The generator itself works in the ground-camera frame G (:mod:`.data`); the camera's yaw
and ground position only move its result. Lengths are at the 1.72 m body scale (every body is
height-normalised; thesis 4.3.1): for a person of another height the depth is off by about
height / 1.72 (limitation, MODEL_CARD.md).

Long sequences run in overlapping windows of the training length (``config.window`` frames, every
:data:`WINDOW_STRIDE`), blended with weights that vanish towards a window's borders, then one forward
kinematics: the generator only ever sees windows like those it was trained on.
"""
from __future__ import annotations

import functools
import math
import warnings
from pathlib import Path

import numpy as np
import torch

from ..body.skeleton import SkeletonModel
from ..body.topology import NUM_BLAZEPOSE
from ..static_camera.data import CameraRanges
from ..static_camera.inference import StaticCameraEstimate, _interpolate
from ..static_camera.view import fov_from_focal_px
from .data import KnownCamera, SequenceInputs, canonical_camera, sequence_inputs
from .model import BodyDecoder, BodyParams, UNetGenerator, blend_params, decode_output, unblend_params

WEIGHTS_DIR = Path(__file__).with_name("weights")
DEFAULT_WEIGHTS = WEIGHTS_DIR / "known_camera.pt"
WINDOW_STRIDE = 16
"""Frames between window starts at inference (4 windows cover each frame of a 64-frame window)."""
BLEND_FLOOR = 1e-3
"""Added to the sin^2 window weights so that the first and last frames of a sequence keep a weight."""
RANGE_WARNING_PREFIX = "known-camera regressor:"
"""Start of :func:`predict_known`'s training-range warnings (:func:`known_camera_predictor` silences them)."""


def load_known_camera_regressor(path: str | Path | None = None) -> UNetGenerator:
    """The shipped weights (``known_camera/weights/known_camera.pt``) or ``path``, CPU, float32, eval."""
    p = Path(path) if path is not None else DEFAULT_WEIGHTS
    if not p.exists():
        raise FileNotFoundError(f"{p} missing: train with `python -m gm_estimator.known_camera.train "
                                f"--data <corpus.npz> --out <dir>`")
    return UNetGenerator.load(p)


@functools.lru_cache(maxsize=1)
def _decoder() -> BodyDecoder:
    return BodyDecoder(SkeletonModel()).eval()


def training_range_violations(camera: KnownCamera, ranges: CameraRanges = CameraRanges()) -> list[str]:
    """Which of the camera's pitch, roll, height and horizontal FoV lie outside the training ranges."""
    out = []
    hfov = fov_from_focal_px(camera.focal_px, camera.width)
    for name, v, (lo, hi) in (("pitch_deg", camera.pitch_deg, ranges.pitch_deg),
                              ("roll_deg", camera.roll_deg, ranges.roll_deg),
                              ("height_m", camera.height_m, ranges.height_m), ("hfov_deg", hfov, ranges.hfov_deg)):
        if not lo <= v <= hi:
            out.append(f"{name} = {v:.2f} outside the training range [{lo:g}, {hi:g}]")
    return out


def window_weights(window: int) -> torch.Tensor:
    """(window,) blending weights: sin^2 over the window + BLEND_FLOOR."""
    i = torch.arange(window, dtype=torch.float64)
    return torch.sin(math.pi * (i + 0.5) / window) ** 2 + BLEND_FLOOR


@torch.no_grad()
def generate_params(model: UNetGenerator, inp: SequenceInputs, stride: int = WINDOW_STRIDE) -> BodyParams:
    """Run G over a whole sequence in blended windows -> BodyParams (1, T, ...) in G (float32).

    ``inp.num_frames`` must be >= ``model.config.window`` (:func:`predict_known` pads shorter ones)."""
    W, T = model.config.window, inp.num_frames
    if T < W:
        raise ValueError(f"sequence of {T} frames is shorter than the window ({W}); pad it")
    starts = list(range(0, T - W + 1, stride))
    if starts[-1] != T - W:
        starts.append(T - W)
    feat = torch.as_tensor(inp.features)
    base = torch.as_tensor(inp.base)
    f = torch.stack([feat[s:s + W] for s in starts])
    b = torch.stack([base[s:s + W] for s in starts])
    h = torch.full((len(starts),), inp.camera.height_m, dtype=torch.float32)
    p = decode_output(model(f), b, h, model.rot6_init)
    x = blend_params(p).double()
    w = window_weights(W)
    acc = torch.zeros(T, x.shape[-1], dtype=torch.float64)
    wsum = torch.zeros(T, 1, dtype=torch.float64)
    for k, s in enumerate(starts):
        acc[s:s + W] += w[:, None] * x[k]
        wsum[s:s + W] += w[:, None]
    return unblend_params((acc / wsum).float()[None])


def predict_known(model: UNetGenerator, keypoints_px: np.ndarray, confidence: np.ndarray, width: int, height: int,
                  focal_px: float, T_world_camera: np.ndarray) -> StaticCameraEstimate:
    """Global 3D motion of a person filmed by a known, calibrated, static camera (thesis chapter 3).

    keypoints_px (T, 33, 2): BlazePose landmarks [px] (u right, v down, origin top-left corner);
    confidence (T, 33) in [0, 1] (0 = missing; a frame with fewer than 8 confident landmarks or only
    non-finite coordinates is a missing frame); width, height [px]; focal_px: square pixels, principal
    point at the image centre; T_world_camera (4, 4): camera-to-world, world z up, ground z = 0.
    Any T >= 1.

    Returns a StaticCameraEstimate in the caller's world: joints (T, 24, 3) and root (T, 3) [m];
    T_world_camera, focal_px as given; pitch/roll/camera height/FoVs of the given camera; view_per_frame
    = that view on valid frames, NaN elsewhere; valid (T,) = frames with a detection; interpolated = ~valid:
    those frames' joints and root are linearly interpolated between the nearest valid frames (held at the
    ends), as the chapter-4 regressor does. Warns (UserWarning) when the camera lies outside the training
    ranges; raises ValueError for bad shapes / cameras and NoDetectionsError when no frame is valid.
    Deterministic.
    """
    cam = canonical_camera(T_world_camera, focal_px, width, height)
    for msg in training_range_violations(cam):
        warnings.warn(f"{RANGE_WARNING_PREFIX} {msg}; results are extrapolated", stacklevel=2)
    kp = np.asarray(keypoints_px, np.float64)
    conf = np.asarray(confidence, np.float64)
    if kp.ndim != 3 or kp.shape[1:] != (NUM_BLAZEPOSE, 2) or conf.shape != kp.shape[:2]:
        raise ValueError(f"expected keypoints (T, 33, 2) and confidence (T, 33), got {kp.shape}, {conf.shape}")
    T, W = kp.shape[0], model.config.window
    if T < W:  # pad with missing frames (what the generator sees for undetected frames)
        kp = np.concatenate([kp, np.zeros((W - T, NUM_BLAZEPOSE, 2))])
        conf = np.concatenate([conf, np.zeros((W - T, NUM_BLAZEPOSE))])
    inp = sequence_inputs(kp, conf, cam)
    p = generate_params(model, inp)
    with torch.no_grad():
        joints, _, _ = _decoder()(p)
    valid = inp.valid[:T]
    joints = joints[0, :T].double().numpy()
    root = _interpolate(joints[:, 0], valid)
    rel = _interpolate((joints - joints[:, :1]).reshape(T, -1), valid).reshape(T, -1, 3)
    M = cam.world_from_G
    root_w = root @ M[:3, :3].T + M[:3, 3]
    joints_w = (root[:, None] + rel) @ M[:3, :3].T + M[:3, 3]
    vfov = fov_from_focal_px(cam.focal_px, cam.height)
    view = np.tile([cam.pitch_deg, cam.roll_deg, cam.height_m, vfov], (T, 1))
    view[~valid] = np.nan
    return StaticCameraEstimate(
        joints=joints_w, root=root_w, T_world_camera=np.array(T_world_camera, np.float64), pitch_deg=cam.pitch_deg,
        roll_deg=cam.roll_deg, camera_height_m=cam.height_m, vfov_deg=vfov,
        hfov_deg=fov_from_focal_px(cam.focal_px, cam.width), focal_px=float(focal_px), valid=valid,
        interpolated=~valid, view_per_frame=view, image_width=int(width), image_height=int(height))


def known_camera_predictor(T_world_camera: np.ndarray, focal_px: float, weights: str | Path | None = None, *,
                           model: UNetGenerator | None = None):
    """The chapter 3 generator with one known camera as a streaming predictor (the estimator node's mode
    ``static_known``): ``(keypoints_px, confidence, width, height) -> StaticCameraEstimate``, the signature
    :class:`gm_estimator.static_camera.streaming.StaticCameraSequence` runs; and a label for it (the weights
    file's stem, ``known_camera`` for the shipped weights; it becomes the messages' ``variant``).

    ``T_world_camera`` (4, 4) and ``focal_px`` as :func:`predict_known` takes them; they are checked now
    (ValueError: not a rotation, looking straight up or down, centre below the ground, focal <= 0).
    ``model``: an already loaded generator (else ``weights``, None = the shipped ones). The training-range
    UserWarning is not raised at every run: callers check :func:`training_range_violations` once per image
    size (it depends on the width through the horizontal FoV).
    """
    T = np.array(T_world_camera, np.float64)
    canonical_camera(T, float(focal_px), 1, 1)  # validates the pose and the focal (the image size comes later)
    if model is None:
        model = load_known_camera_regressor(weights)
    label = Path(weights).stem if weights else "known_camera"
    f = float(focal_px)

    def run(keypoints_px, confidence, image_width, image_height):
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message=RANGE_WARNING_PREFIX, category=UserWarning)
            return predict_known(model, keypoints_px, confidence, image_width, image_height, f, T)

    return run, label


__all__ = ["load_known_camera_regressor", "predict_known", "known_camera_predictor", "generate_params",
           "training_range_violations", "DEFAULT_WEIGHTS", "WINDOW_STRIDE"]
