"""ROS 2 node ``gm-estimator``: detections + odometry in, global motion, camera and focal out.

Topics (parameters):
  keypoints_topic (gm_msgs/Keypoints2D, /detections/keypoints2d), pose_topic (gm_msgs/LocalPose3D,
  /detections/pose3d), delta_topic (gm_msgs/CameraDelta, /odometry/delta: the unbiased stream),
  biased_topic (gm_msgs/CameraDeltaArray, /odometry/biased) in;
  global_topic (gm_msgs/GlobalEstimate, /estimator/global, one final message per frame),
  bias_topic (gm_msgs/BiasTarget, /estimator/bias_target), markers_topic (visualization_msgs/MarkerArray,
  /estimator/markers; '' disables) out.

The node is a thin adapter over ``SlidingWindowEstimator``: subscriptions pair keypoints with local
poses (``FramePairer``: late and duplicated frames are dropped and counted) and queue them for a worker
thread that runs the optimisation, so the executor keeps receiving while a window is optimised. The
bias-target exchange (5.5.2) publishes a BiasTarget and waits up to ``odometry_timeout_s`` for the
CameraDeltaArray with the same window id and iteration; with no odometry subscribed it does not wait
and runs cVAE-only (logged once). When no frame arrives for ``flush_idle_s`` the pending frames are
optimised and published (end of a stream); on SIGINT/SIGTERM the same happens before exit, bounded by
``shutdown_timeout_s``, so nothing already received is lost.
"""
from __future__ import annotations

import queue
import sys
import threading
import time
from dataclasses import fields

import torch
from gm_msgs.msg import BiasTarget, CameraDelta, CameraDeltaArray, GlobalEstimate, Keypoints2D, LocalPose3D
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

from ..cvae.rollout import load_pretrained
from ..ros_runtime import declare, run_main
from .config import DESCRIPTIONS, SCHEDULES, VARIANTS, EstimatorConfig
from .pairing import FramePairer
from .ros_messages import bias_target_msg, delta_from_msg, frame_from_msgs, global_estimate_msg, markers_msg
from .sliding import BiasRequest, FrameEstimate, SlidingWindowEstimator, WindowReport

MODES = ("cvae",)
PLANNED_MODES = ("static_unknown", "static_known")
_RANGES = {  # (low, high) for numeric parameters
    "window_frames": (4, 600), "stride_frames": (1, 599), "fps": (1.0, 240.0), "initial_vfov_deg": (1.0, 170.0),
    "iterations": (0, 10000), "refine_iterations": (0, 10000), "max_refinements": (0, 100),
    "odometry_timeout_s": (0.0, 600.0),
}
QUEUE_DEPTH = 200
STATUS_PERIOD_S = 5.0


class EstimatorNode(Node):
    def __init__(self):
        super().__init__("gm_estimator")
        self.mode = declare(self, "mode", "cvae", "estimation mode (moving camera cVAE optimisation, or the "
                            "static-camera regressors)", choices=MODES + PLANNED_MODES)
        if self.mode in PLANNED_MODES:
            raise ValueError(f"mode {self.mode!r} is not in this build yet (available: {', '.join(MODES)})")
        variant = declare(self, "variant", "complete", DESCRIPTIONS["variant"], choices=tuple(VARIANTS))
        base = EstimatorConfig.for_variant(variant)
        kw = {}
        for f in fields(EstimatorConfig):
            if f.name in ("variant", "fixed_ground", "use_step_planes", "use_odometry"):
                continue
            lo, hi = _RANGES.get(f.name, (None, None))
            kw[f.name] = declare(self, f.name, getattr(base, f.name), DESCRIPTIONS[f.name], low=lo, high=hi,
                                 choices=SCHEDULES if f.name == "schedule" else None)
        self.config = base.with_(**kw)
        EstimatorConfig.__post_init__(self.config)
        weights = declare(self, "weights", "", "cVAE weights file ('' = the shipped cvae/weights/cvae.pt)")
        threads = declare(self, "torch_threads", 1, "CPU threads for the optimisation", low=1, high=64)
        self.flush_idle_s = declare(self, "flush_idle_s", 2.0, "optimise and publish pending frames when no "
                                    "frame arrived for this long, s (end of a stream)", low=0.1, high=3600.0)
        self.delta_wait_s = declare(self, "delta_wait_s", 2.0, "how long a frame waits for its unbiased odometry "
                                    "delta before it is used without (variants with odometry), s", low=0.0, high=60.0)
        self.shutdown_timeout_s = declare(self, "shutdown_timeout_s", 120.0, "at shutdown, time allowed to "
                                          "finish pending frames, s", low=0.0, high=3600.0)
        topics = {k: declare(self, k, v, d) for k, v, d in (
            ("keypoints_topic", "/detections/keypoints2d", "gm_msgs/Keypoints2D input"),
            ("pose_topic", "/detections/pose3d", "gm_msgs/LocalPose3D input"),
            ("delta_topic", "/odometry/delta", "gm_msgs/CameraDelta input (unbiased odometry)"),
            ("biased_topic", "/odometry/biased", "gm_msgs/CameraDeltaArray input (biased re-runs)"),
            ("global_topic", "/estimator/global", "gm_msgs/GlobalEstimate output"),
            ("bias_topic", "/estimator/bias_target", "gm_msgs/BiasTarget output"),
            ("markers_topic", "/estimator/markers", "visualization_msgs/MarkerArray output ('' disables)"))}
        torch.set_num_threads(int(threads))
        model = load_pretrained(weights or None)
        self.estimator = SlidingWindowEstimator(model, self.config, self._request_biased, self._emit, self._on_window)
        qos = QoSProfile(depth=QUEUE_DEPTH, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)
        self.create_subscription(Keypoints2D, topics["keypoints_topic"], self._on_keypoints, qos)
        self.create_subscription(LocalPose3D, topics["pose_topic"], self._on_pose, qos)
        self.sub_delta = self.create_subscription(CameraDelta, topics["delta_topic"], self._on_delta, qos)
        self.create_subscription(CameraDeltaArray, topics["biased_topic"], self._on_biased, 10)
        self.pairer = FramePairer()
        self.detector = ""
        self.work: "queue.Queue" = queue.Queue()
        self.answers: dict = {}
        self.answer_cv = threading.Condition()
        self.busy = False
        self.pending = 0
        self.last_frame_time = None
        self.published = 0
        self.windows = 0
        self.errors = 0
        self.told_cvae_only = False
        self.seen_deltas: set[int] = set()
        self.first_frame_seen = False  # the first frame of a stream has no delta to wait for
        # Publishers last: a player pacing on global_topic starts once it sees this publisher, and by
        # then the subscriptions above exist.
        self.pub_global = self.create_publisher(GlobalEstimate, topics["global_topic"], qos)
        self.pub_bias = self.create_publisher(BiasTarget, topics["bias_topic"], 10)
        self.pub_markers = None
        if topics["markers_topic"]:
            from visualization_msgs.msg import MarkerArray
            self.pub_markers = self.create_publisher(MarkerArray, topics["markers_topic"], 10)
        self.worker = threading.Thread(target=self._work, name="gm_estimator_worker", daemon=True)
        self.worker.start()
        self.create_timer(0.25, self._check_idle)
        self.create_timer(STATUS_PERIOD_S, self._status)
        self.get_logger().info(f"mode {self.mode}, variant {self.config.variant}, window {self.config.window_frames} "
                               f"stride {self.config.stride_frames}, odometry {'on' if self.config.use_odometry else 'off'}")

    # ---------------------------------------------------------------- subscriptions (executor thread)
    def _on_keypoints(self, msg):
        self.detector = msg.detector
        self._queue_frames(self.pairer.add_keypoints(msg.frame_index, msg))

    def _on_pose(self, msg):
        self._queue_frames(self.pairer.add_pose(msg.frame_index, msg))

    def _queue_frames(self, paired):
        for p in paired:
            self.work.put(("frame", frame_from_msgs(p.keypoints, p.pose)))
            self.pending += 1
            self.last_frame_time = time.monotonic()

    def _on_delta(self, msg):
        self.work.put(("delta", delta_from_msg(msg)))

    def _on_biased(self, msg):
        with self.answer_cv:
            self.answers[(int(msg.window_id), int(msg.iteration))] = [delta_from_msg(d) for d in msg.deltas]
            self.answer_cv.notify_all()

    def _check_idle(self):
        if self.last_frame_time is None or self.busy or not self.work.empty():
            return
        if time.monotonic() - self.last_frame_time >= self.flush_idle_s:
            self._queue_frames(self.pairer.flush())
            self.work.put(("finish", None))
            self.last_frame_time = None

    def _status(self):
        c = self.pairer.counts
        self.get_logger().info(f"published {self.published} frames, {self.windows} windows, queue {self.work.qsize()}, "
                               f"late {c['late']}, duplicate {c['duplicate']}, without pose {c['without_pose']}, "
                               f"errors {self.errors}")

    # ---------------------------------------------------------------- worker thread
    def _work(self):
        held: list = []  # frames waiting for their unbiased odometry delta
        while True:
            try:
                kind, item = self.work.get(timeout=0.05)
            except queue.Empty:
                kind, item = "tick", None
            if kind == "stop":
                self._guarded(lambda: [self.estimator.add_frame(f) for f, _ in held])
                return
            self.busy = True
            try:
                if kind == "frame":
                    held.append((item, time.monotonic()))
                elif kind == "delta":
                    self.seen_deltas.add(int(item.frame_b))
                    self._guarded(lambda: self.estimator.add_delta(item))
                elif kind == "finish":
                    self._guarded(lambda: [self.estimator.add_frame(f) for f, _ in held])
                    held.clear()
                    self._guarded(self.estimator.finish)
                # Release frames in order once their delta is in (or waiting longer makes no sense), so a
                # window never starts before its odometry and results do not depend on message timing.
                while held:
                    f, t_in = held[0]
                    waiting = (self.config.use_odometry and self.sub_delta.get_publisher_count() > 0
                               and int(f.frame_index) not in self.seen_deltas and self.first_frame_seen
                               and time.monotonic() - t_in < self.delta_wait_s)
                    if waiting:
                        break
                    held.pop(0)
                    self.first_frame_seen = True
                    self.seen_deltas.discard(int(f.frame_index) - 1)
                    self._guarded(lambda: self.estimator.add_frame(f))
                    self.pending -= 1
            finally:
                self.busy = bool(held)

    def _guarded(self, fn):
        try:
            fn()
        except Exception as exc:  # a bad window must not take the node down: log, count, go on
            self.errors += 1
            self.get_logger().error(f"estimation failed ({type(exc).__name__}: {exc}); restarting the window chain")
            self.estimator.finish_without_estimate()

    def _request_biased(self, req: BiasRequest):
        if self.pub_bias.get_subscription_count() == 0:
            if not self.told_cvae_only:
                self.get_logger().warning("no odometry node subscribed to the bias target: running cVAE-only")
                self.told_cvae_only = True
            return None
        self.told_cvae_only = False
        key = (int(req.window_id), int(req.iteration))
        self.pub_bias.publish(bias_target_msg(req))
        deadline = time.monotonic() + self.config.odometry_timeout_s
        with self.answer_cv:
            while key not in self.answers:
                left = deadline - time.monotonic()
                if left <= 0:
                    self.get_logger().warning(f"window {key[0]} iteration {key[1]}: odometry did not answer within "
                                              f"{self.config.odometry_timeout_s:g} s; going on cVAE-only")
                    return None
                self.answer_cv.wait(left)
            return self.answers.pop(key)

    def _emit(self, e: FrameEstimate):
        m = global_estimate_msg(e, mode=self.mode, variant=self.config.variant, detector=self.detector)
        self.pub_global.publish(m)
        if self.pub_markers is not None:
            self.pub_markers.publish(markers_msg(e, m.header.stamp))
        self.published += 1

    def _on_window(self, r: WindowReport):
        self.windows += 1
        self.get_logger().info(f"window {r.window_id}: {r.frames} frames, {r.iterations} iterations in {r.seconds:.1f} s, "
                               f"refinements {r.refinements} (odometry {r.odometry}), converged {r.converged}")

    # ---------------------------------------------------------------- shutdown
    def drain(self, timeout_s: float) -> bool:
        """Finish every pending frame (spinning the executor so odometry answers still arrive)."""
        self._queue_frames(self.pairer.flush())
        self.work.put(("finish", None))
        self.work.put(("stop", None))
        deadline = time.monotonic() + timeout_s
        while self.worker.is_alive() and time.monotonic() < deadline:
            if self.executor is not None:
                self.executor.spin_once(timeout_sec=0.05)
            else:
                self.worker.join(0.05)
        done = not self.worker.is_alive()
        if not done:
            self.get_logger().error(f"shutdown: pending frames not finished within {timeout_s:g} s")
        self.get_logger().info(f"published {self.published} frames in {self.windows} windows")
        return done


NODE = EstimatorNode


def main(args=None) -> int:
    return run_main("gm-estimator", EstimatorNode, args, errors=(ValueError, FileNotFoundError),
                    on_shutdown=lambda n: n.drain(n.shutdown_timeout_s))


if __name__ == "__main__":
    sys.exit(main())
