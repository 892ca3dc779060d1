"""Static modes of the ``gm-estimator`` node: the chapter 4 regressor (``static_unknown``, thesis 4.4) and the
chapter 3 generator for a known, calibrated camera (``static_known``), on the stream.

``EstimatorNode`` hands itself to :class:`StaticModeRunner` when ``mode`` is a static mode; the runner
declares this mode's parameters on the node, subscribes and publishes, and the node's moving-camera
(cVAE) machinery is not built. The maths is :class:`gm_estimator.static_camera.streaming.StaticCameraSequence`
(buffer, runs every ``update_frames`` frames, horizon ``max_sequence_frames``, frames without a person:
see its module docstring); this module only converts messages and picks the predictor.

Topics: keypoints_topic (gm_msgs/Keypoints2D, /detections/keypoints2d) in -- the regressors need only the
2D landmarks, so neither /detections/pose3d nor odometry is read (the camera is static by assumption);
global_topic (gm_msgs/GlobalEstimate, /estimator/global) out: each frame once provisional (``final`` false)
when a run first covers it and once final; markers_topic (visualization_msgs/MarkerArray) for both.
Messages carry ``mode`` (the mode's name), ``variant`` = the model's weights stem ("static_camera" or
"known_camera" for the shipped models), ``window_id`` = run number, ``iteration`` 0, ``converged`` false,
empty ``foot_contact`` values (NaN). Frames that arrive late or twice are dropped and counted, as in mode
cvae. When no frame arrived for ``flush_idle_s`` the sequence is finished (every buffered frame published
final); SIGINT/SIGTERM do the same before exit.

**static_unknown** estimates the camera view and the focal length (messages: ``known_intrinsics`` false; the
world is the regressor's ground-camera frame), so ``known_intrinsics:=true`` is refused.

**static_known** (thesis chapter 3) takes the camera as given, with the cvae path's parameter names and
meanings:

* ``camera_pose`` = [x, y, z, qx, qy, qz, qw], T_world_camera in the caller's world (z up, metres, **ground
  at z = 0**). Required. Its default in this mode is seven NaN, which means *unset*: the node refuses to
  start without a finite pose (one-line error). It also refuses the identity (the cvae path's default, a
  camera at the ground origin looking straight up) and any pose the generator cannot use (looking straight
  up or down, centre below the ground).
* The focal length: ``focal_px`` > 0, or with ``known_intrinsics:=true`` K[0] (fx) of the first
  sensor_msgs/CameraInfo on ``camera_info_topic`` (read only then; ``focal_px`` > 0 wins). One of the two
  is required. Square pixels and the principal point at the image centre are assumed; a CameraInfo that
  disagrees is logged. Until the first CameraInfo arrives frames are held (logged, with its K, when it
  comes), at most ``max_sequence_frames`` of them (older ones are published final without a body, counted
  as ``degraded.no_camera_info``); a stream that ends before any CameraInfo is published final without a
  body, logged as an error.
* ``fixed_camera`` (the cvae path's switch) is declared and must stay true.
* Results are in the caller's world. The published camera pose and focal are the given ones,
  ``known_intrinsics`` is true, and ``mode`` "static_known" tells a reader that the camera was given, not
  estimated. A camera outside the generator's training ranges (pitch, roll, height, horizontal FoV) is
  logged once per image size (the results are extrapolated).

Neither mode subscribes to a ground-truth (/gt/) topic.
"""
from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
import torch
from gm_msgs.msg import GlobalEstimate, Keypoints2D
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

from ..body.topology import NUM_JOINTS
from ..diagnostics import Diagnostics
from ..ros_runtime import declare
from ..static_camera import streaming
from ..static_camera.streaming import RunReport, StaticCameraSequence, StaticModeConfig
from .observations import FrameObservation
from .ros_messages import checked_frame, global_estimate_msg, markers_msg, stamp_ns
from .sliding import FrameEstimate

STATIC_MODES = ("static_unknown", "static_known")
QUEUE_DEPTH = 200
"""Subscription / publisher history, frames (as in mode cvae)."""
STATUS_PERIOD_S = 5.0
DEFAULT_FLUSH_IDLE_S = 2.0
"""As mode cvae: a bag's end (or a stalled stream) is declared after 2 s without a frame."""
IDLE_CHECK_S = 0.25
"""How often the node checks whether the stream went idle (``flush_idle_s``)."""

PARAMETERS = ("mode", "update_frames", "max_sequence_frames", "static_weights", "torch_threads", "flush_idle_s",
              "known_intrinsics", "keypoints_topic", "global_topic", "markers_topic", "diagnostics_period_s",
              "status_log_period_s")
"""Every parameter the node declares in mode static_unknown (gm-run checks ``--set`` against it)."""
KNOWN_CAMERA_PARAMETERS = ("fixed_camera", "camera_pose", "focal_px", "camera_info_topic")
"""The parameters mode static_known declares on top of :data:`PARAMETERS`."""
MODE_PARAMETERS = {"static_unknown": PARAMETERS, "static_known": PARAMETERS + KNOWN_CAMERA_PARAMETERS}
UNSET_POSE = [float("nan")] * 7
"""Default of ``camera_pose`` in mode static_known: NaN = not given (the node refuses to start)."""
IDENTITY_POSE = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0)
"""The cvae path's default ``camera_pose``; refused as a placeholder in mode static_known."""
MAX_FOCAL_PX = 1e6
"""Upper end of the ``focal_px`` range."""


class StaticModeRunner:
    """Modes ``static_unknown`` and ``static_known`` on an rclpy node (module docstring). Everything runs in
    the executor thread: a run over the full 1800-frame horizon takes ~0.1 s (static_unknown) or ~0.2 s
    (static_known) on one core, so the subscription queue (200 frames) never fills behind it."""

    def __init__(self, node, mode: str):
        if mode not in STATIC_MODES:
            raise ValueError(f"mode {mode!r} is not a static mode in this build (available: {', '.join(STATIC_MODES)})")
        self.node, self.mode = node, mode
        cfg = {k: declare(node, k, getattr(StaticModeConfig, k), streaming.DESCRIPTIONS[k],
                          low=streaming.RANGES[k][0], high=streaming.RANGES[k][1]) for k in streaming.PARAMETERS}
        self.config = StaticModeConfig(**cfg)
        weights = declare(node, "static_weights", "", "regressor weights file ('' = the shipped "
                          "static_camera/weights/static_camera.pt in mode static_unknown, "
                          "known_camera/weights/known_camera.pt in mode static_known)")
        threads = declare(node, "torch_threads", 1, "CPU threads for the regressor", low=1, high=64)
        info_topic = ""
        self.focal_px: float | None = None
        if mode == "static_unknown":
            known = declare(node, "known_intrinsics", False, "static_unknown estimates the focal length: must be "
                            "false (a known static camera is mode static_known)")
            if known:
                raise ValueError("mode static_unknown estimates the focal length; known_intrinsics:=true needs mode "
                                 "static_known")
        else:
            known = declare(node, "known_intrinsics", False, "static_known: take the focal length from the first "
                            "CameraInfo (K[0]) when focal_px is 0; frames wait for it")
            self.T_world_camera, self.focal_px, info_topic = self._declare_known_camera(node, known)
        self.flush_idle_s = declare(node, "flush_idle_s", DEFAULT_FLUSH_IDLE_S, "finish the sequence (publish every buffered frame "
                                    "final) when no frame arrived for this long, s (end of a stream)",
                                    low=0.1, high=3600.0)
        # No shutdown_timeout_s parameter: drain() does not wait (its last run takes ~0.1 s). The node's
        # main() reads the attribute.
        self.shutdown_timeout_s = 0.0
        topics = {k: declare(node, k, v, d) for k, v, d in (
            ("keypoints_topic", "/detections/keypoints2d", "gm_msgs/Keypoints2D input"),
            ("global_topic", "/estimator/global", "gm_msgs/GlobalEstimate output"),
            ("markers_topic", "/estimator/markers", "visualization_msgs/MarkerArray output ('' disables)"))}
        torch.set_num_threads(int(threads))
        self.held: list[FrameObservation] = []  # static_known: frames waiting for the first CameraInfo
        self.checked_sizes: set[tuple[int, int]] = set()
        self.told_info_change = False
        if mode == "static_unknown":
            predictor, self.variant = streaming.static_unknown_predictor(weights or None)
        else:
            from ..known_camera import load_known_camera_regressor

            self.known_model = load_known_camera_regressor(weights or None)
            self.variant = Path(weights).stem if weights else "known_camera"
            self.known_predictor = None
            if self.focal_px is not None:
                self._set_focal(self.focal_px)
            predictor = self._predict_known
        self.diag = Diagnostics.declare(node, "gm_estimator", log_period_s=STATUS_PERIOD_S, status_keys=(
            "frames_in_hz", "estimates_out_hz", "frames_in", "estimates_out", "finals_out", "runs", "buffered",
            "vfov_deg", "run_seconds", "errors"))
        unused = _unused_overrides(node)
        if unused:
            node.get_logger().warning(f"parameters not used by mode {mode}, ignored: {', '.join(unused)}")
        self.core = StaticCameraSequence(predictor, self.config, self._emit, self._on_run)
        self.core.warm_up()
        self.detector = ""
        self.last_index: int | None = None
        self.last_frame_time: float | None = None
        self.published = self.finals = self.errors = 0
        self.diag.gauge("buffered", lambda: self.core.buffered_frames)
        self.diag.gauge("runs", lambda: self.core.run_id)
        self.diag.gauge("errors", lambda: self.errors)
        qos = QoSProfile(depth=QUEUE_DEPTH, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)
        node.create_subscription(Keypoints2D, topics["keypoints_topic"], self._on_keypoints, qos)
        if info_topic:
            from sensor_msgs.msg import CameraInfo

            self.diag.gauge("held_for_camera_info", lambda: len(self.held))
            node.create_subscription(CameraInfo, info_topic, self._on_camera_info, 10)
        # Publishers last: a player pacing on global_topic starts once it sees this publisher.
        self.pub_global = node.create_publisher(GlobalEstimate, topics["global_topic"], qos)
        self.pub_markers = None
        if topics["markers_topic"]:
            from visualization_msgs.msg import MarkerArray
            self.pub_markers = node.create_publisher(MarkerArray, topics["markers_topic"], 10)
        node.create_timer(IDLE_CHECK_S, self._check_idle)
        node.get_logger().info(f"mode {mode} ({self.variant}), update every {self.config.update_frames} frames, "
                               f"horizon {self.config.max_sequence_frames} frames; pose3d and odometry not used")
        if mode == "static_known":
            p = ", ".join(f"{v:g}" for v in self.camera_pose)
            f = (f"focal {self.focal_px:.2f} px (focal_px)" if self.focal_px is not None else
                 f"focal from the first CameraInfo on {info_topic} (frames wait for it)")
            node.get_logger().info(f"known camera given: camera_pose [{p}] (T_world_camera: x y z qx qy qz qw), {f}")

    # ---------------------------------------------------------------- static_known: the given camera
    def _declare_known_camera(self, node, known_intrinsics: bool):
        """Declare and check fixed_camera, camera_pose, focal_px, camera_info_topic (module docstring) ->
        (T_world_camera (4, 4), focal_px or None when it comes from CameraInfo, the CameraInfo topic or '')."""
        from ..geometry import quat_to_matrix
        from ..known_camera.data import canonical_camera

        fixed = declare(node, "fixed_camera", True, "static_known: the camera is fixed and given (the mode's "
                        "premise); must be true")
        pose = declare(node, "camera_pose", UNSET_POSE, "static_known (required): T_world_camera as x, y, z, "
                       "qx, qy, qz, qw (world z up, metres, ground at z = 0); NaN = not given")
        focal = declare(node, "focal_px", 0.0, "static_known: known focal length in px (square pixels, principal "
                        "point at the image centre); 0 = take it from CameraInfo (known_intrinsics:=true)",
                        low=0.0, high=MAX_FOCAL_PX)
        topic = declare(node, "camera_info_topic", "/camera/camera_info", "static_known: sensor_msgs/CameraInfo "
                        "input, read only with known_intrinsics and focal_px 0")
        if not fixed:
            raise ValueError("mode static_known is a fixed, given camera: fixed_camera:=false contradicts it (a "
                             "moving camera is mode cvae, an unknown static one mode static_unknown)")
        pose = tuple(float(v) for v in pose)
        how = ("give camera_pose:=[x,y,z,qx,qy,qz,qw] (T_world_camera, world z up, metres, ground at z = 0; "
               "chapter 3 assumes a calibrated camera)")
        if len(pose) != 7:
            raise ValueError(f"mode static_known: camera_pose needs 7 numbers, got {len(pose)}: {how}")
        if not all(math.isfinite(v) for v in pose):
            raise ValueError(f"mode static_known needs the camera's pose, and camera_pose is not set: {how}")
        if pose == IDENTITY_POSE:
            raise ValueError("mode static_known: camera_pose is the identity (the cvae path's unset default, a "
                             f"camera at the ground origin looking straight up): {how}")
        if np.linalg.norm(pose[3:]) < 1e-9:
            raise ValueError(f"mode static_known: camera_pose has a zero quaternion: {how}")
        T = np.eye(4)
        T[:3, :3] = quat_to_matrix(pose[3:])
        T[:3, 3] = pose[:3]
        try:
            canonical_camera(T, 1.0, 1, 1)
        except ValueError as exc:
            raise ValueError(f"mode static_known: camera_pose is not usable: {exc}") from None
        self.camera_pose = pose
        if focal > 0:
            if known_intrinsics:
                node.get_logger().warning(f"focal_px {focal:g} given: CameraInfo on {topic} is not read "
                                          "(focal_px wins over known_intrinsics)")
            return T, float(focal), ""
        if not known_intrinsics:
            raise ValueError("mode static_known needs the focal length: give focal_px:=F (px) or "
                             "known_intrinsics:=true (read from CameraInfo)")
        return T, None, topic

    def _set_focal(self, f: float) -> None:
        from ..known_camera import known_camera_predictor

        self.focal_px = float(f)
        self.known_predictor, _ = known_camera_predictor(self.T_world_camera, self.focal_px, model=self.known_model)

    def _predict_known(self, keypoints_px, confidence, image_width, image_height):
        return self.known_predictor(keypoints_px, confidence, image_width, image_height)

    def _on_camera_info(self, msg):
        fx, fy, cx, cy = (float(msg.k[i]) for i in (0, 4, 2, 5))
        log = self.node.get_logger()
        if self.focal_px is not None:
            if abs(fx - self.focal_px) > 1e-3 * self.focal_px and not self.told_info_change:
                self.told_info_change = True
                log.warning(f"CameraInfo focal changed to {fx:.1f} px; the first one ({self.focal_px:.1f} px) is kept "
                            "(the camera is static and calibrated)")
            return
        if not (math.isfinite(fx) and 0 < fx <= MAX_FOCAL_PX):
            self.diag.degrade("bad_camera_info", f"CameraInfo with K[0] = {fx}: ignored, frames still wait")
            return
        w, h = int(msg.width), int(msg.height)
        if math.isfinite(fy) and abs(fx - fy) > 0.01 * fx:
            log.warning(f"CameraInfo fx {fx:.1f} != fy {fy:.1f} px: square pixels are assumed, fx is used")
        if w > 0 and h > 0 and (abs(cx - w / 2) > 0.02 * w or abs(cy - h / 2) > 0.02 * h):
            log.warning(f"CameraInfo principal point ({cx:.1f}, {cy:.1f}) px is not the centre of {w} x {h}: "
                        "it is taken at the centre")
        self._set_focal(fx)
        log.info(f"known intrinsics from CameraInfo: fx {fx:.2f} fy {fy:.2f} cx {cx:.2f} cy {cy:.2f} px, {w} x {h}; "
                 f"predicting the {len(self.held)} frames that waited for it")
        held, self.held = self.held, []
        for f in held:
            self._guarded(lambda f=f: self._add(f))

    def _add(self, f: FrameObservation) -> None:
        """A frame into the core (static_known: once the focal is known; the camera's training ranges are
        checked once per image size)."""
        size = (int(f.image_size[0]), int(f.image_size[1]))
        if self.mode == "static_known" and size not in self.checked_sizes:
            from ..known_camera.data import canonical_camera
            from ..known_camera.inference import training_range_violations

            self.checked_sizes.add(size)
            bad = training_range_violations(canonical_camera(self.T_world_camera, self.focal_px, *size))
            if bad:
                self.node.get_logger().warning(f"known camera at {size[0]} x {size[1]} px: {'; '.join(bad)}: the "
                                               "generator extrapolates")
        self.core.add_frame(f)

    def _hold(self, f: FrameObservation) -> None:
        """static_known before the first CameraInfo: keep the frame (at most max_sequence_frames frames)."""
        if not self.held:
            self.node.get_logger().info("waiting for the first CameraInfo: frames are held until it arrives")
        self.held.append(f)
        if len(self.held) > self.config.max_sequence_frames:
            self.diag.degrade("no_camera_info", f"{len(self.held) - 1} frames waited for CameraInfo "
                              f"(max_sequence_frames {self.config.max_sequence_frames}): the oldest is published "
                              "final without a body")
            self._emit(self._without_body(self.held.pop(0)))

    def _release_held_without_body(self, why: str) -> None:
        if self.held:
            self.node.get_logger().error(f"no CameraInfo received ({why}): {len(self.held)} frames published final "
                                         "without a body")
            held, self.held = self.held, []
            for f in held:
                self._emit(self._without_body(f))

    def _without_body(self, f: FrameObservation) -> FrameEstimate:
        """A final estimate of a frame that could not be predicted (no focal): the given camera, no body."""
        nan = float("nan")
        return FrameEstimate(f.frame_index, f.stamp_ns, self.core.run_id, 0, False, True, f.person_detected, False,
                             np.full((NUM_JOINTS, 3), nan), np.full((NUM_JOINTS, 3, 3), nan), np.full(3, nan),
                             np.full(0, nan), self.T_world_camera[:3, :3].copy(), self.T_world_camera[:3, 3].copy(),
                             nan, f.image_size, np.full(2, nan), nan)

    # ---------------------------------------------------------------- input
    def _on_keypoints(self, msg):
        self.detector = msg.detector
        i = int(msg.frame_index)
        if self.last_index is not None and i <= self.last_index:
            kind = "duplicate" if i == self.last_index else "late"
            self.diag.degrade(f"{kind}_frame", f"keypoints of frame {i} arrived {kind} (the frame stream must "
                              "increase): dropped")
            return
        self.last_index = i
        self.diag.tick("frames_in")
        f = self._frame(msg)
        if self.mode == "static_known" and self.focal_px is None:
            self._hold(f)
        else:
            self._guarded(lambda: self._add(f))
        # after the (possibly running) regression: its time must not count as an idle stream
        self.last_frame_time = time.monotonic()

    def _frame(self, kp) -> FrameObservation:
        """Keypoints2D -> FrameObservation; malformed or empty detections become frames without a person."""
        return checked_frame(kp, None, self.diag)

    def _check_idle(self):
        if self.last_frame_time is not None and time.monotonic() - self.last_frame_time >= self.flush_idle_s:
            self.last_frame_time = None
            self._release_held_without_body(f"the stream went idle for {self.flush_idle_s:g} s")
            self._guarded(self.core.finish)

    def _guarded(self, fn):
        try:
            fn()
        except Exception as exc:  # a bad sequence must not take the node down: log, count, publish, go on
            self.errors += 1
            self.diag.degrade("estimation_error", f"{type(exc).__name__}: {exc}")
            self.node.get_logger().error(f"static-camera estimation failed ({type(exc).__name__}: {exc}); the "
                                         "buffered frames are published without a body and the sequence restarts")
            self.core.finish_without_estimate()

    # ---------------------------------------------------------------- output
    def _emit(self, e: FrameEstimate):
        m = global_estimate_msg(e, mode=self.mode, variant=self.variant, detector=self.detector,
                                known_intrinsics=self.mode == "static_known")
        self.pub_global.publish(m)
        if self.pub_markers is not None:
            self.pub_markers.publish(markers_msg(e, m.header.stamp))
        self.published += 1
        self.diag.tick("estimates_out")
        if e.final:
            self.finals += 1
            self.diag.tick("finals_out")

    def _on_run(self, r: RunReport):
        self.diag.set("run_seconds", round(r.seconds, 4))
        self.diag.set("vfov_deg", round(r.vfov_deg, 2) if math.isfinite(r.vfov_deg) else None)
        if r.error:
            self.diag.degrade("no_person_in_sequence", f"run {r.run_id}: {r.error}; frames published without a body")
        if r.reason != "update" or r.finalised:
            self.node.get_logger().info(
                f"run {r.run_id} ({r.reason}): {r.frames} frames ({r.detected_frames} with a person), {r.finalised} "
                f"final, {r.provisional} provisional, vFoV {r.vfov_deg:.1f} deg, focal {r.focal_px:.1f} px, "
                f"pitch {r.pitch_deg:.1f} deg, camera height {r.camera_height_m:.2f} m, {r.seconds * 1e3:.0f} ms")

    # ---------------------------------------------------------------- shutdown
    def drain(self, timeout_s: float) -> bool:
        """Finish the sequence now (every buffered frame published final); ``timeout_s`` is not needed: the
        last run takes ~0.1 s (publishing up to 1800 messages more)."""
        self._release_held_without_body("shutdown")
        self._guarded(self.core.finish)
        self.node.get_logger().info(f"published {self.published} estimates ({self.finals} final) in "
                                    f"{self.core.run_id} runs")
        return True


def _unused_overrides(node) -> list[str]:
    """Parameters given to the node (``--ros-args -p``, params files) that this mode does not declare.
    rclpy has no public accessor for the overrides: without ``_parameter_overrides`` nothing is reported."""
    given = getattr(node, "_parameter_overrides", {}) or {}
    return sorted(k for k in given if not node.has_parameter(k))


__all__ = ["StaticModeRunner", "STATIC_MODES", "PARAMETERS", "MODE_PARAMETERS", "KNOWN_CAMERA_PARAMETERS"]
