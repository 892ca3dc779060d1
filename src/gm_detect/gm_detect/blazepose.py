"""MediaPipe BlazePose wrapper: one image in, 33 pixel keypoints + 33 local 3D landmarks out.

``mediapipe`` is imported only when a :class:`BlazePoseDetector` is constructed (the import
takes ~1 s), so importing this module is cheap.

Axes. MediaPipe's ``pose_world_landmarks`` are metric (metres), with the origin at the
mid-point of the two hips, and axes aligned with the image: x to the image right, y down
the image, z away from the camera ("smaller z is closer to the camera"). That is the camera
optical frame's orientation (x right, y down, z forward), which is what gm_msgs/LocalPose3D
uses, so the axis change is the identity (:data:`MEDIAPIPE_WORLD_TO_OPTICAL`); it is kept
as an explicit matrix so the assumption is stated and tested in one place. Checked on a
frontal photo: the nose has y < 0 (above the hips), the subject's left shoulder has x > 0
(the image right, since the subject faces the camera), the nose has z < 0 (nearer).

Pixels. MediaPipe's normalised image landmarks (x, y in [0, 1] of width/height) are scaled
by (W, H): u right, v down, origin at the top-left corner (docs/CONVENTIONS.md). Landmarks
may lie outside the image (MediaPipe extrapolates occluded/out-of-frame joints); they keep
their positions and carry a low visibility.

Confidence. Per landmark we report MediaPipe's ``visibility`` clipped to [0, 1] (its
``presence`` is always 0 in the 0.10.14 solutions API). Landmarks with visibility below
``min_confidence`` are reported with confidence 0 ("missing", gm_msgs/Keypoints2D).
"""
from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from gm_estimator.body.topology import BLAZEPOSE_NAMES, NUM_BLAZEPOSE

__all__ = ["BlazePoseDetector", "PoseDetection", "ModelNotAvailable", "MEDIAPIPE_WORLD_TO_OPTICAL",
           "MODEL_FILES", "available_model_complexities", "DETECTOR_NAME"]

DETECTOR_NAME = "blazepose"

MEDIAPIPE_WORLD_TO_OPTICAL = np.eye(3, dtype=np.float64)
"""Rotation taking MediaPipe world-landmark axes to camera-optical axes (identity; see module doc)."""

MODEL_FILES = {0: "pose_landmark_lite.tflite", 1: "pose_landmark_full.tflite",
               2: "pose_landmark_heavy.tflite"}
"""Landmark model per ``model_complexity``. The mediapipe 0.10.14 wheel ships only ``full``;
the others would be downloaded at first use, which cannot work offline."""


class ModelNotAvailable(RuntimeError):
    """The requested model_complexity's model file is not in the installed mediapipe."""


@dataclass(frozen=True)
class PoseDetection:
    """Result for one image.

    person_detected: False -> all arrays have length 0 (as in gm_msgs/Keypoints2D).
    uv: (33, 2) float32 pixels (u right, v down, top-left corner origin).
    confidence: (33,) float32 in [0, 1], 0 = missing.
    xyz: (33, 3) float32 metres, mid-hip origin, camera optical axes (x right, y down, z fwd).
    image_size: (width, height) pixels of the input.
    """
    person_detected: bool
    uv: np.ndarray
    confidence: np.ndarray
    xyz: np.ndarray
    image_size: tuple[int, int]
    names: tuple[str, ...] = BLAZEPOSE_NAMES

    @staticmethod
    def empty(image_size: tuple[int, int]) -> "PoseDetection":
        return PoseDetection(False, np.zeros((0, 2), np.float32), np.zeros((0,), np.float32),
                             np.zeros((0, 3), np.float32), image_size)


def _model_dir() -> str:
    import mediapipe
    return os.path.join(os.path.dirname(mediapipe.__file__), "modules", "pose_landmark")


def available_model_complexities() -> list[int]:
    """model_complexity values whose model ships with the installed mediapipe."""
    d = _model_dir()
    return [c for c, f in MODEL_FILES.items() if os.path.exists(os.path.join(d, f))]


class BlazePoseDetector:
    """MediaPipe Pose (BlazePose GHUM) on single images or a video stream.

    Args:
        model_complexity: 0 lite, 1 full, 2 heavy (only those in MODEL_FILES that ship work).
        static_image_mode: True: detect the person afresh on every image (independent images);
            False: video: track from the previous frame (faster, temporally coherent). Feed
            frames in order; call :meth:`reset` at a cut.
        min_detection_confidence: MediaPipe's person-detector threshold, [0, 1].
        min_tracking_confidence: MediaPipe's landmark-tracking threshold (video mode), [0, 1].
        min_confidence: per-landmark visibility below this -> confidence 0, [0, 1].
        smooth_landmarks: MediaPipe's temporal landmark filter (video mode only).
    """

    def __init__(self, model_complexity: int = 1, static_image_mode: bool = False,
                 min_detection_confidence: float = 0.5, min_tracking_confidence: float = 0.5,
                 min_confidence: float = 0.0, smooth_landmarks: bool = True):
        if model_complexity not in MODEL_FILES:
            raise ValueError(f"model_complexity must be one of {sorted(MODEL_FILES)}, "
                             f"got {model_complexity}")
        for name, val in (("min_detection_confidence", min_detection_confidence),
                          ("min_tracking_confidence", min_tracking_confidence),
                          ("min_confidence", min_confidence)):
            if not 0.0 <= val <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], got {val}")
        import warnings

        import mediapipe as mp  # slow import, deferred to here on purpose

        # mediapipe 0.10.14 calls a protobuf API deprecated in protobuf 4.x on every frame.
        warnings.filterwarnings("ignore", message="SymbolDatabase.GetPrototype", category=UserWarning)

        path = os.path.join(_model_dir(), MODEL_FILES[model_complexity])
        if not os.path.exists(path):
            raise ModelNotAvailable(
                f"model_complexity={model_complexity} needs {path}, which this mediapipe "
                f"({mp.__version__}) does not ship and cannot download offline; available: "
                f"{available_model_complexities()}")
        self.model_complexity = model_complexity
        self.static_image_mode = static_image_mode
        self.min_confidence = float(min_confidence)
        self._kwargs = dict(static_image_mode=static_image_mode, model_complexity=model_complexity,
                            smooth_landmarks=smooth_landmarks, enable_segmentation=False,
                            min_detection_confidence=min_detection_confidence,
                            min_tracking_confidence=min_tracking_confidence)
        self._mp_pose = mp.solutions.pose
        self.mediapipe_version = mp.__version__
        self._pose = self._mp_pose.Pose(**self._kwargs)

    @property
    def name(self) -> str:
        """Short identifier for the ``detector`` message field."""
        return f"{DETECTOR_NAME}:complexity={self.model_complexity}"

    def reset(self) -> None:
        """Forget the tracking state (a new video / a cut)."""
        self._pose.close()
        self._pose = self._mp_pose.Pose(**self._kwargs)

    def close(self) -> None:
        if self._pose is not None:
            self._pose.close()
            self._pose = None

    def __enter__(self) -> "BlazePoseDetector":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def detect(self, image: np.ndarray, color: str = "bgr") -> PoseDetection:
        """Run the detector on one image.

        image: (H, W, 3) uint8 in ``color`` order ("bgr" or "rgb"), or (H, W) uint8 gray.
        """
        import cv2

        if self._pose is None:
            raise RuntimeError("BlazePoseDetector is closed")
        if image.dtype != np.uint8:
            raise ValueError(f"image must be uint8, got {image.dtype}")
        if image.ndim == 2:
            rgb = cv2.cvtColor(image, cv2.COLOR_GRAY2RGB)
        elif image.ndim == 3 and image.shape[2] == 3:
            if color == "bgr":
                rgb = cv2.cvtColor(image, cv2.COLOR_BGR2RGB)
            elif color == "rgb":
                rgb = np.ascontiguousarray(image)
            else:
                raise ValueError(f"color must be 'bgr' or 'rgb', got {color!r}")
        else:
            raise ValueError(f"image must be (H, W) or (H, W, 3), got {image.shape}")
        h, w = rgb.shape[:2]
        res = self._pose.process(rgb)
        if res.pose_landmarks is None or res.pose_world_landmarks is None:
            return PoseDetection.empty((w, h))
        img_lm = res.pose_landmarks.landmark
        wld_lm = res.pose_world_landmarks.landmark
        if len(img_lm) != NUM_BLAZEPOSE or len(wld_lm) != NUM_BLAZEPOSE:
            raise RuntimeError(f"mediapipe returned {len(img_lm)} landmarks, expected {NUM_BLAZEPOSE}")
        a = np.array([(l.x, l.y, l.visibility) for l in img_lm], dtype=np.float64)
        uv = (a[:, :2] * (w, h)).astype(np.float32)
        conf = np.clip(np.nan_to_num(a[:, 2], nan=0.0), 0.0, 1.0)
        conf[conf < self.min_confidence] = 0.0
        xyz_mp = np.array([(l.x, l.y, l.z) for l in wld_lm], dtype=np.float64)
        xyz = (xyz_mp @ MEDIAPIPE_WORLD_TO_OPTICAL.T).astype(np.float32)
        return PoseDetection(True, uv, conf.astype(np.float32), xyz, (w, h))
