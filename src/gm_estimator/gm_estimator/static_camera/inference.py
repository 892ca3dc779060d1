"""Inference API of the static-camera regressor (for the estimator node's mode ``static_unknown``).

``load_static_camera_regressor(path=None)`` -> the shipped network (CPU, float32, eval);
``predict(model, keypoints_px, confidence, image_width, image_height)`` -> :class:`StaticCameraEstimate`.

Frames (stated in :mod:`gm_estimator.static_camera`): world = the ground-camera frame G, z up, metres,
ground z = 0, camera centre at (0, 0, camera_height_m) looking along +y; the camera is the OpenCV optical
frame and its pose is ``T_world_camera``. All lengths are at the 1.72 m body scale (multiply by
real_height / 1.72 for a person of known height).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from ..body.topology import NUM_BLAZEPOSE, NUM_JOINTS
from ..geometry import intrinsics
from .data import normalise_keypoints
from .model import RAW_VIEW, SL_POSE, SL_ROOT, VFOV_CLAMP_DEG, StaticCameraNet, decode, frame_features
from .view import camera_pose, focal_px_from_fov, fov_from_focal_px

WEIGHTS_DIR = Path(__file__).with_name("weights")
DEFAULT_WEIGHTS = WEIGHTS_DIR / "static_camera.pt"
ONLY_FC_WEIGHTS = WEIGHTS_DIR / "static_camera_only_fc.pt"
NO_POOL_WEIGHTS = WEIGHTS_DIR / "static_camera_no_pool.pt"
"""Ablation: the TCNN without global pooling (table 4.2's "only FC" as its text describes it, 4.5.4)."""
MIN_LANDMARKS = 8
"""A frame counts as detected when at least this many landmarks have confidence > 0 (the simulated
detector's ``min_joints_in_image`` default, so the training data never held sparser frames)."""


class NoDetectionsError(ValueError):
    """predict() got a sequence in which no frame has a detected person."""


@dataclass
class StaticCameraEstimate:
    """Result of :func:`predict` for a T-frame sequence (frames: module docstring).

    joints (T, 24, 3) world joints [m]; root (T, 3) pelvis [m]; T_world_camera (4, 4);
    pitch_deg (> 0 looks down), roll_deg, camera_height_m, vfov_deg, hfov_deg, focal_px (square pixels,
    principal point at the image centre); valid (T,) bool: frames with a detection, whose values come
    from the network; interpolated (T,) bool = ~valid: frames whose joints/root are linearly
    interpolated between the nearest valid frames (held constant before the first / after the last);
    view_per_frame (T, 4): the network's per-frame (pitch, roll, height, vFoV) (NaN where not valid),
    whose median over valid frames is the estimate; image_width, image_height [px] as given.
    """

    joints: np.ndarray
    root: np.ndarray
    T_world_camera: np.ndarray
    pitch_deg: float
    roll_deg: float
    camera_height_m: float
    vfov_deg: float
    hfov_deg: float
    focal_px: float
    valid: np.ndarray
    interpolated: np.ndarray
    view_per_frame: np.ndarray
    image_width: int
    image_height: int

    @property
    def K(self) -> np.ndarray:
        """(3, 3) intrinsics (square pixels, principal point at the image centre)."""
        return intrinsics(self.focal_px, self.image_width, self.image_height)


def load_static_camera_regressor(path: str | Path | None = None) -> StaticCameraNet:
    """The shipped weights (``static_camera/weights/static_camera.pt``) or ``path``, CPU, float32, eval."""
    p = Path(path) if path is not None else DEFAULT_WEIGHTS
    if not p.exists():
        raise FileNotFoundError(f"{p} missing: train with `python -m gm_estimator.static_camera.train "
                                f"--data <corpus.npz> --out <dir>`")
    return StaticCameraNet.load(p)


def _interpolate(values: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """(T, D) values, valid (T,) -> values with invalid rows linearly interpolated (held at the ends)."""
    t = np.arange(values.shape[0])
    out = values.copy()
    tv = t[valid]
    for d in range(values.shape[1]):
        out[~valid, d] = np.interp(t[~valid], tv, values[valid, d])
    return out


@torch.no_grad()
def raw_outputs(model: StaticCameraNet, x: np.ndarray, aspect: float, valid: np.ndarray) -> np.ndarray:
    """One-shot raw network outputs (T, OUT_DIM) (model.decode) for normalised keypoints x (T, 33, 3)
    (data.normalise_keypoints), image aspect W / H and the valid frames (T,) bool that pool."""
    xt = torch.as_tensor(x, dtype=torch.float32)
    f = frame_features(xt, aspect)[None]
    return model.forward_sequence(f, torch.as_tensor(valid)[None])[0].double().numpy()


def predict(model: StaticCameraNet, keypoints_px: np.ndarray, confidence: np.ndarray, image_width: int,
            image_height: int) -> StaticCameraEstimate:
    """Global motion, camera pose and focal length of a static camera from one sequence, in one shot.

    keypoints_px (T, 33, 2): BlazePose landmarks [px] (u right, v down, origin top-left corner);
    confidence (T, 33) in [0, 1] (0 = missing; a frame with fewer than MIN_LANDMARKS confident
    landmarks, or with non-finite coordinates only, is a missing frame); image size [px]. Any T >= 1.
    Every frame's pose and pelvis are decoded with the sequence's camera view (the median of the
    per-frame views), so they agree with the returned camera. Missing frames are interpolated and
    flagged (:class:`StaticCameraEstimate`). Raises
    :class:`NoDetectionsError` when no frame is valid. Deterministic.
    """
    kp = np.asarray(keypoints_px, dtype=np.float64)
    conf = np.asarray(confidence, dtype=np.float64).copy()
    if kp.ndim != 3 or kp.shape[1:] != (NUM_BLAZEPOSE, 2) or conf.shape != kp.shape[:2]:
        raise ValueError(f"expected keypoints (T, 33, 2) and confidence (T, 33), got {kp.shape}, {conf.shape}")
    if image_width <= 0 or image_height <= 0:
        raise ValueError(f"image size must be positive, got {image_width} x {image_height}")
    finite = np.isfinite(kp).all(-1) & np.isfinite(conf)
    conf = np.where(finite, np.clip(conf, 0.0, 1.0), 0.0)
    kp = np.where(finite[..., None], kp, 0.0)
    valid = (conf > 0).sum(1) >= MIN_LANDMARKS
    if not valid.any():
        raise NoDetectionsError(f"no frame of {kp.shape[0]} has {MIN_LANDMARKS} or more confident landmarks")
    conf[~valid] = 0.0
    x = normalise_keypoints(kp, conf, image_width, image_height)
    out = raw_outputs(model, x, image_width / image_height, valid)
    T = kp.shape[0]
    view = out[:, RAW_VIEW].copy()
    view[~valid] = np.nan
    agg = np.nanmedian(view, axis=0)
    agg[3] = np.clip(agg[3], *VFOV_CLAMP_DEG)  # the range decode() works in
    pitch, roll, height, vfov = (float(v) for v in agg)
    g = decode(torch.as_tensor(out), torch.as_tensor(agg)).numpy()  # every frame with the sequence's view
    rel = g[:, SL_POSE].reshape(T, NUM_JOINTS, 3)
    rel[:, 0] = 0.0
    root = _interpolate(g[:, SL_ROOT], valid)
    rel = _interpolate(rel.reshape(T, -1), valid).reshape(T, NUM_JOINTS, 3)
    focal = focal_px_from_fov(vfov, image_height)
    return StaticCameraEstimate(
        joints=root[:, None] + rel, root=root, T_world_camera=camera_pose(pitch, roll, height),
        pitch_deg=pitch, roll_deg=roll, camera_height_m=height, vfov_deg=vfov,
        hfov_deg=fov_from_focal_px(focal, image_width), focal_px=focal, valid=valid, interpolated=~valid,
        view_per_frame=view, image_width=int(image_width), image_height=int(image_height))


__all__ = ["load_static_camera_regressor", "predict", "StaticCameraEstimate", "NoDetectionsError", "raw_outputs",
           "DEFAULT_WEIGHTS", "ONLY_FC_WEIGHTS", "NO_POOL_WEIGHTS", "MIN_LANDMARKS"]
