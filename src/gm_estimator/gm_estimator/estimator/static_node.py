"""Mode ``static_unknown`` of the ``gm-estimator`` node: the chapter 4 regressor (thesis 4.4) on the stream.

``EstimatorNode`` hands itself to :class:`StaticModeRunner` when ``mode`` is a static mode; the runner
declares this mode's parameters on the node, subscribes and publishes, and the node's moving-camera
(cVAE) machinery is not built. The maths is :class:`gm_estimator.static_camera.streaming.StaticCameraSequence`
(buffer, runs every ``update_frames`` frames, horizon ``max_sequence_frames``, frames without a person,
world frame: see its module docstring); this module only converts messages.

Topics: keypoints_topic (gm_msgs/Keypoints2D, /detections/keypoints2d) in -- the regressor needs only the
2D landmarks, so neither /detections/pose3d nor odometry is read (the camera is static by assumption);
global_topic (gm_msgs/GlobalEstimate, /estimator/global) out: each frame once provisional (``final`` false)
when a run first covers it and once final; markers_topic (visualization_msgs/MarkerArray) for both.
Messages carry ``mode`` "static_unknown", ``variant`` = the regressor's weights stem ("static_camera" for
the shipped model), ``window_id`` = run number, ``iteration`` 0, ``converged`` false, ``known_intrinsics``
false, empty ``foot_contact`` values (NaN). The focal length is estimated, so ``known_intrinsics:=true`` is
refused (a known camera is mode static_known, not in this build). Frames that arrive late or twice are
dropped and counted, as in mode cvae. When no frame arrived for ``flush_idle_s`` the sequence is finished
(every buffered frame published final); SIGINT/SIGTERM do the same before exit.
"""
from __future__ import annotations

import math
import time

import torch
from gm_msgs.msg import GlobalEstimate, Keypoints2D
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

from ..body.topology import NUM_BLAZEPOSE
from ..diagnostics import Diagnostics
from ..ros_runtime import declare
from ..static_camera import streaming
from ..static_camera.streaming import RunReport, StaticCameraSequence, StaticModeConfig
from .observations import FrameObservation
from .ros_messages import frame_from_msgs, global_estimate_msg, markers_msg, stamp_ns
from .sliding import FrameEstimate

STATIC_MODES = ("static_unknown",)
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
"""Every parameter the node declares in a static mode (gm-run checks ``--set`` against it)."""


class StaticModeRunner:
    """Mode ``static_unknown`` on an rclpy node (module docstring). Everything runs in the executor thread:
    a run over the full 1800-frame horizon takes ~0.1 s on one core, so the subscription queue (200 frames)
    never fills behind it."""

    def __init__(self, node, mode: str):
        if mode not in STATIC_MODES:
            raise ValueError(f"mode {mode!r} is not a static mode in this build (available: {', '.join(STATIC_MODES)})")
        self.node, self.mode = node, mode
        cfg = {k: declare(node, k, getattr(StaticModeConfig, k), streaming.DESCRIPTIONS[k],
                          low=streaming.RANGES[k][0], high=streaming.RANGES[k][1]) for k in streaming.PARAMETERS}
        self.config = StaticModeConfig(**cfg)
        weights = declare(node, "static_weights", "", "static_unknown: regressor weights file ('' = the shipped "
                          "static_camera/weights/static_camera.pt)")
        threads = declare(node, "torch_threads", 1, "CPU threads for the regressor", low=1, high=64)
        known = declare(node, "known_intrinsics", False, "static_unknown estimates the focal length: must be false "
                        "(a known static camera is mode static_known)")
        if known:
            raise ValueError("mode static_unknown estimates the focal length; known_intrinsics:=true needs mode "
                             "static_known, which is not in this build")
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
        predictor, self.variant = streaming.static_unknown_predictor(weights or None)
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
        # Publishers last: a player pacing on global_topic starts once it sees this publisher.
        self.pub_global = node.create_publisher(GlobalEstimate, topics["global_topic"], qos)
        self.pub_markers = None
        if topics["markers_topic"]:
            from visualization_msgs.msg import MarkerArray
            self.pub_markers = node.create_publisher(MarkerArray, topics["markers_topic"], 10)
        node.create_timer(IDLE_CHECK_S, self._check_idle)
        node.get_logger().info(f"mode {mode} ({self.variant}), update every {self.config.update_frames} frames, "
                               f"horizon {self.config.max_sequence_frames} frames; pose3d and odometry not used")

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
        self._guarded(lambda: self.core.add_frame(self._frame(msg)))
        # after the (possibly running) regression: its time must not count as an idle stream
        self.last_frame_time = time.monotonic()

    def _frame(self, kp) -> FrameObservation:
        """Keypoints2D -> FrameObservation; malformed or empty detections become frames without a person."""
        size = (int(kp.image_width), int(kp.image_height))
        if kp.person_detected and len(kp.u) and not (len(kp.u) == len(kp.v) == len(kp.confidence) == NUM_BLAZEPOSE):
            self.diag.degrade("malformed_detection", f"frame {kp.frame_index}: {len(kp.u)}/{len(kp.v)}/"
                              f"{len(kp.confidence)} u/v/confidence values, expected {NUM_BLAZEPOSE}: used as a "
                              "frame without a person")
            return FrameObservation.empty(kp.frame_index, stamp_ns(kp.header.stamp), size)
        if kp.person_detected and not len(kp.u):
            self.diag.degrade("empty_detection", f"frame {kp.frame_index}: person_detected with no landmarks: used "
                              "as a frame without a person")
        f = frame_from_msgs(kp, None)
        if f.repaired_values:
            self.diag.degrade("non_finite_values", f"frame {f.frame_index}: {f.repaired_values} landmarks with "
                              "NaN/inf values were given confidence 0", n=f.repaired_values)
        if not f.person_detected:
            self.diag.count("frames_without_person")
        return f

    def _check_idle(self):
        if self.last_frame_time is not None and time.monotonic() - self.last_frame_time >= self.flush_idle_s:
            self.last_frame_time = None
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
                                known_intrinsics=False)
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
        self._guarded(self.core.finish)
        self.node.get_logger().info(f"published {self.published} estimates ({self.finals} final) in "
                                    f"{self.core.run_id} runs")
        return True


def _unused_overrides(node) -> list[str]:
    """Parameters given to the node (``--ros-args -p``, params files) that this mode does not declare.
    rclpy has no public accessor for the overrides: without ``_parameter_overrides`` nothing is reported."""
    given = getattr(node, "_parameter_overrides", {}) or {}
    return sorted(k for k in given if not node.has_parameter(k))


__all__ = ["StaticModeRunner", "STATIC_MODES", "PARAMETERS"]
