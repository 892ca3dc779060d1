"""Unknown static camera: one-shot regression of global motion, camera view and FoV (thesis chapter 4).

A TCNN over 32-tap neighbourhoods with repeated global max-pooling (thesis 4.4.1) maps a sequence of
33 BlazePose keypoints to, per frame, the body's joint positions, its pelvis translation and the
static camera's view {pitch, roll, height, FoV}. It is trained on synthetic sequences made from the
motion corpus (thesis 4.3.2; the simulated detector stands in for DensePose).

**Frames (stated once for this subpackage).**

* World = the ground-camera frame ``G``: right-handed, metres, z up, the ground is z = 0 (docs/CONVENTIONS.md
  world); the camera's yaw is not observable, so it fixes the world's: the camera centre is at
  (0, 0, camera height) and its optical axis, projected onto the ground, points along +y; x is the camera's
  right.
* Camera: OpenCV optical frame (x right, y down, z forward); pose ``T_world_camera`` with
  ``R_wc = R_LEVEL @ Rx(-pitch) @ Rz(roll)`` (:mod:`.view`); pitch > 0 looks down.
* Intrinsics: square pixels, principal point at the image centre; ``focal_px = H / (2 tan(vfov / 2))``.
* Scale: height-normalised (thesis 4.3.1): every person is 1.72 m tall, so translations and the camera
  height are at that scale (multiply by real_height / 1.72 for a person of known height).
* Joints: (T, 24, 3) in SMPL order (docs/CONVENTIONS.md); keypoints: (T, 33, 2) px, BlazePose order.

API (``from gm_estimator.static_camera import ...``): :func:`load_static_camera_regressor`,
:func:`predict` -> :class:`StaticCameraEstimate`. On a frame stream (the estimator node's mode
``static_unknown``): :class:`.streaming.StaticCameraSequence`. Commands: ``gm-train-static-camera``
(``python -m gm_estimator.static_camera.train``), ``gm-eval-static-camera``
(``python -m gm_estimator.static_camera.evaluate``). Weights and model card: ``static_camera/weights/``.
"""
from .inference import (DEFAULT_WEIGHTS, MIN_LANDMARKS, NO_POOL_WEIGHTS, ONLY_FC_WEIGHTS, NoDetectionsError,
                        StaticCameraEstimate, load_static_camera_regressor, predict)

__all__ = ["load_static_camera_regressor", "predict", "StaticCameraEstimate", "NoDetectionsError",
           "DEFAULT_WEIGHTS", "ONLY_FC_WEIGHTS", "NO_POOL_WEIGHTS", "MIN_LANDMARKS"]
