"""ROS 2 node ``gm-pose-detector``: images in, BlazePose 2D keypoints and local 3D pose out.

Subscribes to a sensor_msgs/Image topic and a sensor_msgs/CompressedImage topic (either may
be disabled with an empty name) and publishes, per processed image, one gm_msgs/Keypoints2D
and one gm_msgs/LocalPose3D carrying the image's header (stamp and frame_id unchanged) and a
``frame_index``.

Modes (parameter ``mode``):

* ``bag`` (default): reliable, keep-all QoS; every frame is processed, in arrival order, in
  the subscription callback. A keep-all reliable reader makes the DDS writer wait instead of
  overwriting unread frames, so no frame is lost however slow the detector is.
* ``live``: sensor-data QoS (best effort, keep last); only the newest frame is kept: a frame
  that arrives while the previous one still waits is dropped (``dropped_superseded``), and a
  frame whose stamp is not newer than the last processed one, or older than ``max_latency_s``
  by the node clock, is dropped as stale (``dropped_stale``). A worker thread runs the
  detector so the executor never blocks on it.

``frame_index`` (parameter ``frame_index_source``): ``arrival`` counts images in arrival order
from 0 (in live mode dropped frames are counted too, so the index stays the stream position);
``stamp`` uses ``round((stamp - first_stamp) * nominal_fps)``, robust to drops; ``epoch`` uses
``round(stamp * nominal_fps)``, the same index in every node of a live graph even after a restart.

If the same stamp arrives on both topics (a bag with raw and compressed copies) the second is
ignored (``duplicates``). A frame without a person publishes ``person_detected = false``. An
unknown encoding, a corrupt/truncated JPEG or a detector error is logged once per kind,
counted, and the frame skipped; the node never dies of its input. Counters, rates and the
detection time are published on ``/diagnostics`` every ``stats_period_s`` (gm_estimator.diagnostics),
a one-line status is logged every ``status_log_period_s``, and the counters at shutdown.
"""
from __future__ import annotations

import sys
import threading
from collections import deque

import time

from rclpy.node import Node
from rclpy.qos import (HistoryPolicy, QoSProfile, ReliabilityPolicy, DurabilityPolicy,
                       qos_profile_sensor_data)
from sensor_msgs.msg import CompressedImage, Image

from gm_estimator.diagnostics import Diagnostics
from gm_estimator.ros_runtime import declare, declare_detector_downstream_wait, run_main, subscribe_when_heard
from gm_estimator.stamps import ns_from_stamp
from gm_msgs.msg import Keypoints2D, LocalPose3D

from .image_codec import CorruptImage, UnsupportedEncoding, compressed_to_bgr, image_to_bgr
from .messages import make_keypoints2d, make_local_pose3d
from .node_util import ProblemCounter, log_final

NODE_NAME = "pose_detector"
MODES = ("live", "bag")
FRAME_INDEX_SOURCES = ("arrival", "stamp", "epoch")
# How many recent stamps to remember for raw/compressed de-duplication.
_DEDUP_WINDOW = 64
# Live mode: history depth of the sensor-data subscription (newest wins anyway).
_LIVE_DEPTH = 2
_NS = 1_000_000_000


class PoseDetectorNode(Node):
    """See module docstring. ``detector``: inject an object with ``detect(bgr) -> PoseDetection``
    and ``name`` (tests); default builds a :class:`~gm_detect.blazepose.BlazePoseDetector`."""

    def __init__(self, detector=None, **node_kwargs):
        super().__init__(NODE_NAME, **node_kwargs)
        p = self._params = {}
        p["mode"] = declare(self, "mode", "bag", "live: sensor-data QoS, newest frame only, stale "
                            "frames dropped and counted; bag: reliable keep-all QoS, every frame "
                            "in order.", choices=MODES)
        p["image_topic"] = declare(self, "image_topic", "/camera/image",
                                   "sensor_msgs/Image input topic ('' disables).")
        p["compressed_topic"] = declare(self, "compressed_topic", "/camera/image/compressed",
                                        "sensor_msgs/CompressedImage input topic ('' disables).")
        p["keypoints_topic"] = declare(self, "keypoints_topic", "/detections/keypoints2d",
                                       "gm_msgs/Keypoints2D output topic.")
        p["pose3d_topic"] = declare(self, "pose3d_topic", "/detections/pose3d",
                                    "gm_msgs/LocalPose3D output topic.")
        p["model_complexity"] = declare(self, "model_complexity", 1, "BlazePose model: 0 lite, "
                                        "1 full, 2 heavy (only models shipped in the mediapipe "
                                        "wheel work offline; 0.10.14 ships 1).", low=0, high=2)
        p["min_confidence"] = declare(self, "min_confidence", 0.0, "Landmarks with visibility "
                                      "below this are published with confidence 0 (missing).",
                                      low=0.0, high=1.0)
        p["min_detection_confidence"] = declare(self, "min_detection_confidence", 0.5,
                                                "MediaPipe person-detection threshold.",
                                                low=0.0, high=1.0)
        p["min_tracking_confidence"] = declare(self, "min_tracking_confidence", 0.5,
                                               "MediaPipe landmark-tracking threshold (video).",
                                               low=0.0, high=1.0)
        p["static_image_mode"] = declare(self, "static_image_mode", False, "true: detect afresh "
                                         "on every image (unrelated images); false: track "
                                         "through the video.")
        p["smooth_landmarks"] = declare(self, "smooth_landmarks", True,
                                        "MediaPipe temporal landmark filter (video mode).")
        p["frame_index_source"] = declare(self, "frame_index_source", "arrival", "arrival: "
                                          "count images from 0 in arrival order; stamp: "
                                          "round((stamp - first stamp) * nominal_fps); epoch: "
                                          "round(stamp * nominal_fps) (live graphs).",
                                          choices=FRAME_INDEX_SOURCES)
        p["nominal_fps"] = declare(self, "nominal_fps", 30.0, "Frame rate for "
                                   "frame_index_source=stamp.", low=0.1, high=1000.0)
        p["max_latency_s"] = declare(self, "max_latency_s", 0.0, "Live mode: drop frames whose "
                                     "stamp is older than this by the node clock (0 = off; needs "
                                     "synchronised clocks or use_sim_time).", low=0.0, high=60.0)
        p["stats_period_s"] = declare(self, "stats_period_s", 5.0, "Period of the /diagnostics "
                                      "counters (0 = off).", low=0.0, high=3600.0)

        if detector is None:
            from .blazepose import BlazePoseDetector  # lazy: mediapipe import is slow
            detector = BlazePoseDetector(
                model_complexity=p["model_complexity"],
                static_image_mode=p["static_image_mode"],
                min_detection_confidence=p["min_detection_confidence"],
                min_tracking_confidence=p["min_tracking_confidence"],
                min_confidence=p["min_confidence"],
                smooth_landmarks=p["smooth_landmarks"])
        self.detector = detector
        self.problems = ProblemCounter(self.get_logger())
        self.diag = Diagnostics.declare(self, "gm_detect", period_param="stats_period_s", status_keys=(
            "frames_in_hz", "frames_out_hz", "received", "processed", "dropped_superseded", "dropped_stale",
            "duplicates", "detect_ms"))
        self.diag.add_source(self.all_counts)
        self._lock = threading.Lock()
        self.stats = dict(received=0, processed=0, published_person=0, published_no_person=0,
                          dropped_superseded=0, dropped_stale=0, duplicates=0)
        self._arrivals = 0
        self._first_stamp_ns: int | None = None
        self._last_processed_ns: int | None = None
        self._recent_stamps: deque[int] = deque(maxlen=_DEDUP_WINDOW)
        self._recent_set: set[int] = set()

        live = p["mode"] == "live"
        if live:
            in_qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=_LIVE_DEPTH,
                                reliability=qos_profile_sensor_data.reliability,
                                durability=DurabilityPolicy.VOLATILE)
        else:
            in_qos = QoSProfile(history=HistoryPolicy.KEEP_ALL,
                                reliability=ReliabilityPolicy.RELIABLE,
                                durability=DurabilityPolicy.VOLATILE)
        # Outputs are reliable in both modes: they are small and the estimator needs them all.
        out_qos = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE)
        self.pub_kp = self.create_publisher(Keypoints2D, p["keypoints_topic"], out_qos)
        self.pub_3d = self.create_publisher(LocalPose3D, p["pose3d_topic"], out_qos)

        self._slot = None  # live mode: (frame_index, msg, kind) of the newest waiting frame
        self._cv = threading.Condition()
        self._stop = False
        self._worker = None
        if live:
            self._worker = threading.Thread(target=self._worker_loop, name="pose_detector",
                                            daemon=True)
            self._worker.start()
        cb_raw = (lambda m: self._on_image(m, "raw"))
        cb_cmp = (lambda m: self._on_image(m, "compressed"))
        self._subs = []

        def subscribe():
            if p["image_topic"]:
                self._subs.append(self.create_subscription(Image, p["image_topic"], cb_raw, in_qos))
            if p["compressed_topic"]:
                self._subs.append(self.create_subscription(CompressedImage, p["compressed_topic"],
                                                           cb_cmp, in_qos))

        subscribe_when_heard(self, (self.pub_kp, self.pub_3d), *declare_detector_downstream_wait(self), subscribe)
        if not (p["image_topic"] or p["compressed_topic"]):
            self.get_logger().warning("both image_topic and compressed_topic are empty: idle")
        self.get_logger().info(
            f"{self.detector.name} in {p['mode']} mode: {p['image_topic'] or '-'} + "
            f"{p['compressed_topic'] or '-'} -> {p['keypoints_topic']}, {p['pose3d_topic']}")

    # ------------------------------------------------------------------ input
    def _frame_index(self, stamp_ns: int) -> int:
        if self._first_stamp_ns is None:
            self._first_stamp_ns = stamp_ns
        if self._params["frame_index_source"] == "stamp":
            dt = (stamp_ns - self._first_stamp_ns) / _NS
            return max(0, int(round(dt * self._params["nominal_fps"])))
        if self._params["frame_index_source"] == "epoch":
            return int(round(stamp_ns / _NS * self._params["nominal_fps"]))
        return self._arrivals

    def _on_image(self, msg, kind: str) -> None:
        stamp_ns = ns_from_stamp(msg.header.stamp)
        with self._lock:
            if stamp_ns in self._recent_set:
                self.stats["duplicates"] += 1
                return
            if len(self._recent_stamps) == self._recent_stamps.maxlen:
                self._recent_set.discard(self._recent_stamps[0])
            self._recent_stamps.append(stamp_ns)
            self._recent_set.add(stamp_ns)
            self.stats["received"] += 1
            self.diag.tick("frames_in")
            index = self._frame_index(stamp_ns)
            self._arrivals += 1
        if self._worker is None:
            self._process(index, msg, kind)
            return
        with self._cv:
            if self._slot is not None:
                with self._lock:
                    self.stats["dropped_superseded"] += 1
                self.diag.degrade("dropped_superseded", "a newer frame arrived while the detector was busy: the "
                                  "older one is dropped (live mode keeps the newest)", log=False)
            self._slot = (index, msg, kind)
            self._cv.notify()

    def _worker_loop(self) -> None:
        while True:
            with self._cv:
                while self._slot is None and not self._stop:
                    self._cv.wait()
                if self._stop:
                    return
                index, msg, kind = self._slot
                self._slot = None
            self._process(index, msg, kind)

    def _is_stale(self, stamp_ns: int) -> bool:
        if self._last_processed_ns is not None and stamp_ns <= self._last_processed_ns:
            return True
        max_lat = self._params["max_latency_s"]
        if max_lat > 0:
            age = (self.get_clock().now().nanoseconds - stamp_ns) / _NS
            return age > max_lat
        return False

    # ------------------------------------------------------------------ processing
    def _process(self, index: int, msg, kind: str) -> None:
        stamp_ns = ns_from_stamp(msg.header.stamp)
        if self._worker is not None and self._is_stale(stamp_ns):
            with self._lock:
                self.stats["dropped_stale"] += 1
            self.diag.degrade("dropped_stale", f"frame stamped {stamp_ns} is not newer than the last processed "
                              "one or older than max_latency_s: dropped")
            return
        try:
            bgr = image_to_bgr(msg) if kind == "raw" else compressed_to_bgr(msg)
        except UnsupportedEncoding as e:
            what = msg.encoding if kind == "raw" else msg.format
            self._problem(f"unsupported_encoding:{what}", str(e))
            return
        except CorruptImage as e:
            what = msg.encoding if kind == "raw" else (msg.format or "compressed")
            self._problem(f"corrupt_image:{what}", str(e))
            return
        except Exception as e:  # noqa: BLE001 -- any decoder failure must not kill the node
            self._problem(f"decode_error:{type(e).__name__}", str(e))
            return
        t0 = time.perf_counter()
        try:
            det = self.detector.detect(bgr)
        except Exception as e:  # noqa: BLE001 -- mediapipe errors skip the frame, not the node
            self._problem(f"detector_error:{type(e).__name__}", str(e))
            return
        self.diag.set("detect_ms", round(1000 * (time.perf_counter() - t0), 1))
        name = self.detector.name
        self.pub_kp.publish(make_keypoints2d(msg.header, index, name, det.person_detected,
                                             det.image_size, det.uv, det.confidence))
        self.pub_3d.publish(make_local_pose3d(msg.header, index, name, det.person_detected,
                                              det.xyz, det.confidence))
        self.diag.tick("frames_out")
        with self._lock:
            self._last_processed_ns = stamp_ns
            self.stats["processed"] += 1
            self.stats["published_person" if det.person_detected else "published_no_person"] += 1

    # ------------------------------------------------------------------ reporting
    def all_counts(self) -> dict[str, int]:
        """Frame counters plus problem counts by kind."""
        with self._lock:
            out = dict(self.stats)
        out.update(self.problems.counts())
        return out

    def _publish_diagnostics(self) -> None:
        self.diag.publish()

    def _problem(self, kind: str, detail: str) -> None:
        """Log once per kind and count (ProblemCounter); on /diagnostics it holds WARN for a while."""
        self.problems.report(kind, detail)
        self.diag.degrade(kind, detail, log=False)

    def destroy_node(self):
        if self._worker is not None:
            with self._cv:
                self._stop = True
                self._cv.notify()
            self._worker.join(timeout=5.0)
        log_final(self, f"counters: {self.all_counts()}")
        close = getattr(self.detector, "close", None)
        if close is not None:
            close()
        return super().destroy_node()


def main(args=None) -> int:
    # Bad parameters or a model the wheel does not ship: one line, exit 1.
    return run_main("gm-pose-detector", PoseDetectorNode, args, error_code=1)


if __name__ == "__main__":
    sys.exit(main())
