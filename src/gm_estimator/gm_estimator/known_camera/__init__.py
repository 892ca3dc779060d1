"""Known static camera: global 3D motion from 2D keypoints, learned unpaired (thesis chapter 3).

A temporal U-Net generator (thesis 3.3.2) maps a window of 33 BlazePose keypoints, normalised with the
camera's known intrinsics and extrinsics into viewing rays, to the skeleton's parameters per frame
(root position, joint rotations, shape) and by forward kinematics to world joints. It is trained
without any paired 3D ground truth (3.3.4-3.3.7): a confidence-weighted reprojection loss through the
known camera, and two WGAN-GP critics that compare the generated motion with real motion capture: a
temporal one on egocentrized motion windows (3.3.3, 3.3.5) and a per-frame one on local poses (3.3.6).

**Frames (stated once for this subpackage).**

* World: any frame with z up, metres, **the ground at z = 0** (docs/CONVENTIONS.md). Internally the
  ground-camera frame ``G`` of :mod:`gm_estimator.static_camera.view`: camera centre at (0, 0, h), its
  optical axis projected on the ground along +y, x the camera's right; results are mapped back to the
  caller's world with the camera's yaw and ground position (:class:`.data.KnownCamera`).
* Camera: OpenCV optical frame (x right, y down, z forward); pose ``T_world_camera`` (camera-to-world).
* Intrinsics: square pixels, principal point at the image centre, ``focal_px``.
* Scale: every body is height-normalised to 1.72 m (thesis 4.3.1), the camera height is metric.
* Joints (T, 24, 3) in SMPL order; keypoints (T, 33, 2) px in BlazePose order; 30 fps.

API (``from gm_estimator.known_camera import ...``): :func:`load_known_camera_regressor`,
:func:`predict_known` -> :class:`gm_estimator.static_camera.StaticCameraEstimate` (the chapter-4
regressor's result type); :func:`known_camera_predictor` (one known camera as the streaming predictor of the
estimator node's mode ``static_known``). Commands: ``python -m gm_estimator.known_camera.train``,
``python -m gm_estimator.known_camera.evaluate``. Weights and model card: ``known_camera/weights/``.
"""
from ..static_camera.inference import NoDetectionsError, StaticCameraEstimate
from .inference import DEFAULT_WEIGHTS, known_camera_predictor, load_known_camera_regressor, predict_known

__all__ = ["load_known_camera_regressor", "predict_known", "known_camera_predictor", "StaticCameraEstimate",
           "NoDetectionsError", "DEFAULT_WEIGHTS"]
