"""What the estimator sees of one frame and of one window, and odometry deltas, as plain arrays.

Frames: keypoints in pixels (u right, v down, origin top-left); the local pose in metres with
camera optical axes (x right, y down, z forward), centred on the mid-hip point (gm_msgs/LocalPose3D).
Bad values (NaN/inf) are never passed on: such landmarks get confidence 0 and value 0, and the
number of repaired values is counted so adapters can log it.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np

from ..body.topology import NUM_BLAZEPOSE

MIN_DIRECTION_NORM = 1e-6
"""Shorter vectors carry no direction (unit_or_none)."""


@dataclass
class FrameObservation:
    """One frame's detections. keypoints_px (33, 2); keypoint_conf (33,); local3d (33, 3) m;
    local3d_conf (33,); image_size (width, height) px."""

    frame_index: int
    stamp_ns: int
    person_detected: bool
    image_size: tuple[int, int]
    keypoints_px: np.ndarray
    keypoint_conf: np.ndarray
    local3d: np.ndarray
    local3d_conf: np.ndarray
    repaired_values: int = 0

    @classmethod
    def make(cls, frame_index: int, stamp_ns: int, image_size: tuple[int, int],
             keypoints_px=None, keypoint_conf=None, local3d=None, local3d_conf=None) -> "FrameObservation":
        """Validate and sanitise. Missing arrays or a wrong landmark count -> no person in this frame."""
        kp = _as(keypoints_px, (NUM_BLAZEPOSE, 2))
        kc = _as(keypoint_conf, (NUM_BLAZEPOSE,))
        l3 = _as(local3d, (NUM_BLAZEPOSE, 3))
        lc = _as(local3d_conf, (NUM_BLAZEPOSE,))
        if kp is None or kc is None:
            return cls.empty(frame_index, stamp_ns, image_size)
        bad_kp = ~np.isfinite(kp).all(1) | ~np.isfinite(kc)
        kc = np.where(bad_kp, 0.0, np.clip(kc, 0.0, 1.0))
        kp = np.where(bad_kp[:, None], 0.0, kp)
        repaired = int(bad_kp.sum())
        if l3 is None or lc is None:
            l3, lc = np.zeros((NUM_BLAZEPOSE, 3)), np.zeros(NUM_BLAZEPOSE)
        else:
            bad3 = ~np.isfinite(l3).all(1) | ~np.isfinite(lc)
            lc = np.where(bad3, 0.0, np.clip(lc, 0.0, 1.0))
            l3 = np.where(bad3[:, None], 0.0, l3)
            repaired += int(bad3.sum())
        detected = bool((kc > 0).sum() >= MIN_CONFIDENT_LANDMARKS)
        return cls(int(frame_index), int(stamp_ns), detected, (int(image_size[0]), int(image_size[1])),
                   kp, kc, l3, lc, repaired)

    @classmethod
    def empty(cls, frame_index: int, stamp_ns: int, image_size: tuple[int, int]) -> "FrameObservation":
        z2, z1, z3 = np.zeros((NUM_BLAZEPOSE, 2)), np.zeros(NUM_BLAZEPOSE), np.zeros((NUM_BLAZEPOSE, 3))
        return cls(int(frame_index), int(stamp_ns), False, (int(image_size[0]), int(image_size[1])),
                   z2, z1, z3, z1.copy())


MIN_CONFIDENT_LANDMARKS = 6
"""Fewer landmarks with confidence > 0 than this: the frame counts as without a person."""


def _as(x, shape) -> Optional[np.ndarray]:
    if x is None:
        return None
    a = np.asarray(x, dtype=np.float64)
    if a.size != int(np.prod(shape)):
        return None
    return a.reshape(shape)


MODEL_HOMOGRAPHY = 2
"""gm_msgs/CameraDelta.MODEL_HOMOGRAPHY: the pair was explained by a homography (rotation-dominant, or a
planar scene): R known, translation not."""
MODEL_STATIC = 3
"""gm_msgs/CameraDelta.MODEL_STATIC: odometry found no camera motion between the two frames (R = I, t = 0)."""


@dataclass
class OdometryDelta:
    """One camera delta between frames a < b: p_b = R_ba p_a + t_ba (gm_msgs/CameraDelta).

    rotation (3, 3); translation (3,) unit when ``translation_known``; model as in CameraDelta."""

    frame_a: int
    frame_b: int
    rotation: np.ndarray
    translation: np.ndarray
    valid: bool
    translation_known: bool
    model: int = 0

    @property
    def static(self) -> bool:
        return bool(self.valid) and int(self.model) == MODEL_STATIC

    @property
    def rotation_only(self) -> bool:
        return bool(self.valid) and int(self.model) == MODEL_HOMOGRAPHY


@dataclass
class WindowObservations:
    """T consecutive frames stacked: keypoints (T, 33, 2) px, keypoint_conf (T, 33), local3d (T, 33, 3) m,
    local3d_conf (T, 33), detected (T,) bool, frame_indices (T,), stamps_ns (T,)."""

    frame_indices: np.ndarray
    stamps_ns: np.ndarray
    image_size: tuple[int, int]
    keypoints: np.ndarray
    keypoint_conf: np.ndarray
    local3d: np.ndarray
    local3d_conf: np.ndarray
    detected: np.ndarray

    @property
    def num_frames(self) -> int:
        return int(self.frame_indices.shape[0])

    @classmethod
    def stack(cls, frames: Sequence[FrameObservation]) -> "WindowObservations":
        if not frames:
            raise ValueError("a window needs at least one frame")
        sizes = {f.image_size for f in frames}
        if len(sizes) != 1:
            raise ValueError(f"image size changes inside a window: {sorted(sizes)}")
        g = lambda name: np.stack([getattr(f, name) for f in frames])  # noqa: E731
        return cls(np.array([f.frame_index for f in frames], np.int64), np.array([f.stamp_ns for f in frames], np.int64),
                   frames[0].image_size, g("keypoints_px"), g("keypoint_conf"), g("local3d"), g("local3d_conf"),
                   np.array([f.person_detected for f in frames], bool))

    def slice(self, start: int, stop: int) -> "WindowObservations":
        s = slice(start, stop)
        return WindowObservations(self.frame_indices[s], self.stamps_ns[s], self.image_size, self.keypoints[s],
                                  self.keypoint_conf[s], self.local3d[s], self.local3d_conf[s], self.detected[s])


def unit_or_none(v) -> Optional[np.ndarray]:
    """v (3,) scaled to unit length, or None when it is not finite or too short to be a direction."""
    u = np.asarray(v, dtype=np.float64).reshape(3)
    n = float(np.linalg.norm(u)) if np.isfinite(u).all() else 0.0
    return u / n if n > MIN_DIRECTION_NORM else None
