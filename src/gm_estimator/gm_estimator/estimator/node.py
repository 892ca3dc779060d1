"""ROS 2 node ``gm-estimator``: detections + odometry in, global motion, camera and focal out.

Topics (parameters):
  keypoints_topic (gm_msgs/Keypoints2D, /detections/keypoints2d), pose_topic (gm_msgs/LocalPose3D,
  /detections/pose3d), delta_topic (gm_msgs/CameraDelta, /odometry/delta: the unbiased stream),
  biased_topic (gm_msgs/CameraDeltaArray, /odometry/biased), ground_topic (gm_msgs/GroundPlane,
  /odometry/ground_plane: the scene's up in each camera, for the ground-plane tilt term) in;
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

Live mode (issue 10; every switch is off by default, ``gm-live`` turns them on):
  ``provisional_estimates``: on arrival, each frame gets a quick non-final estimate (``window_id`` 0,
  ``final`` false): the camera of the newest optimised frame moved on by the odometry rotations received
  since and its last velocity, the body of that frame moved to the mid-hip lifted from this frame's
  keypoints (``initialisation.lift_translation``); no optimisation, so it is out within milliseconds;
  ``first_pass_estimates``: after a window's first optimisation pass (before odometry refinement) its
  frames are published non-final (``window_id`` > 0, ``final`` false); the final ones follow;
  ``max_lag_s``: a frame whose stamp is older than this when the worker reaches it is dropped (it keeps
  its provisional estimate only) and counted (``degraded.dropped_behind``), so the backlog is bounded;
  ``max_gap_frames``: missing frames up to this many are filled with empty observations (the cVAE
  carries the body through), a longer gap ends the window chain and a new one starts.
Diagnostics (gm_estimator.diagnostics) on /diagnostics: rates in and out, queue depth, dropped and
repaired inputs, the last window's iterations and seconds, whether odometry answers.
"""
from __future__ import annotations

import queue
import sys
import threading
import time
from dataclasses import fields

import numpy as np
import torch
from gm_msgs.msg import (BiasTarget, CameraDelta, CameraDeltaArray, FocalEstimate, GlobalEstimate, GroundPlane, Keypoints2D,
                         LocalPose3D)
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

from ..cvae.rollout import load_pretrained
from ..diagnostics import Diagnostics
from ..ros_runtime import declare, run_main
from .config import (DESCRIPTIONS, GROUND_MEMORY_KERNEL_CHOICES, GROUND_MEMORY_MOVES_CHOICES, GROUND_PLANE_AXES_CHOICES,
                     MAX_UP_LEAN_DEG, SCHEDULES, STANCE_RULE_CHOICES, STEP_PLANE_LABEL_CHOICES, UPRIGHT_AXIS_CHOICES, VARIANTS,
                     EstimatorConfig)
from .observations import FrameObservation
from .pairing import FramePairer
from .ros_messages import (bias_target_msg, checked_frame, delta_from_msg, global_estimate_msg, ground_up_from_msg,
                           markers_msg, stamp_ns)
from .sliding import FOCAL_PRIOR_MIN_PAIRS, focal_usable_as_prior
from .sliding import BiasRequest, FrameEstimate, SlidingWindowEstimator, WindowReport
from .static_node import STATIC_MODES, StaticModeRunner

MODES = ("cvae",) + STATIC_MODES  # static modes: estimator/static_node.py (thesis chapters 4 and 3)
PLANNED_MODES = ()
_RANGES = {  # (low, high) for numeric parameters
    "window_frames": (4, 600), "stride_frames": (1, 599), "fps": (1.0, 240.0), "initial_vfov_deg": (1.0, 170.0),
    "up_lean_deg": (-MAX_UP_LEAN_DEG, MAX_UP_LEAN_DEG),
    "upright_lean_deg": (-MAX_UP_LEAN_DEG, MAX_UP_LEAN_DEG),
    "iterations": (0, 10000), "refine_iterations": (0, 10000), "cold_start_factor": (1.0, 100.0),
    "lost_guess_m": (0.0, 100.0), "extend_tolerance": (0.0, 1.0), "extend_max_factor": (1.0, 100.0),
    "observed_contact_margin_mps": (0.0, 10.0),
    "max_refinements": (0, 100), "lr_decay_fraction": (0.0, 1.0), "lr_final_factor": (1e-3, 1.0),
    "adam_beta2": (0.5, 0.9999),
    "cold_focal_wait_frames": (0, 600),
    "odometry_timeout_s": (0.0, 600.0),
    "ground_memory_s": (0.1, 3600.0), "ground_plane_robust": (1e-3, 1.0), "ground_memory_robust_m": (0.001, 1.0),
    "ground_memory_start_iteration": (0, 10000), "root_smooth_vertical_factor": (0.0, 1.0),
    "root_smooth_vertical_robust_m": (0.0, 1.0), "upright_warm_factor": (0.0, 1.0),
    "shape_bound": (0.0, 100.0), "lifted_depth_robust": (1e-3, 10.0),
}
QUEUE_DEPTH = 200
STATUS_PERIOD_S = 5.0
WALL_CLOCK_STAMP_S = 3600.0
"""A stamp within this many seconds of the wall clock is taken as a capture time (live); older stamps
(bags, simulated time) are aged by their arrival time instead."""
RECENT_DELTAS = 600
"""Odometry rotations kept for the provisional estimates (frames)."""


class EstimatorNode(Node):
    def __init__(self):
        super().__init__("gm_estimator")
        self.mode = declare(self, "mode", "cvae", "estimation mode (moving camera cVAE optimisation, or the "
                            "static-camera regressors)", choices=MODES + PLANNED_MODES)
        if self.mode in PLANNED_MODES:
            raise ValueError(f"mode {self.mode!r} is not in this build yet (available: {', '.join(MODES)})")
        self.static = None
        if self.mode in STATIC_MODES:  # the static modes build nothing of the cVAE path below
            self.static = StaticModeRunner(self, self.mode)
            self.shutdown_timeout_s = self.static.shutdown_timeout_s
            return
        variant = declare(self, "variant", "complete", DESCRIPTIONS["variant"], choices=tuple(VARIANTS))
        base = EstimatorConfig.for_variant(variant)
        kw = {}
        for f in fields(EstimatorConfig):
            if f.name in ("variant", "fixed_ground", "use_step_planes", "use_odometry"):
                continue
            lo, hi = _RANGES.get(f.name, (None, None))
            default = getattr(base, f.name)
            default = list(default) if isinstance(default, tuple) else default
            kw[f.name] = declare(self, f.name, default, DESCRIPTIONS[f.name], low=lo, high=hi,
                                 choices={"schedule": SCHEDULES, "stance_rule": STANCE_RULE_CHOICES,
                                          "step_plane_labels": STEP_PLANE_LABEL_CHOICES,
                                          "ground_memory_kernel": GROUND_MEMORY_KERNEL_CHOICES,
                                          "ground_memory_moves": GROUND_MEMORY_MOVES_CHOICES,
                                          "ground_plane_axes": GROUND_PLANE_AXES_CHOICES,
                                          "upright_axis": UPRIGHT_AXIS_CHOICES}.get(f.name))
        kw["camera_pose"] = tuple(float(v) for v in kw["camera_pose"])
        self.config = base.with_(**kw)
        EstimatorConfig.__post_init__(self.config)
        weights = declare(self, "weights", "", "cVAE weights file ('' = the shipped cvae/weights/cvae.pt, or "
                          "cvae_fixed_ground.pt for the fixed_ground variant)")
        threads = declare(self, "torch_threads", 1, "CPU threads for the optimisation", low=1, high=64)
        focal_topic = declare(self, "focal_topic", "/odometry/focal", "gm_msgs/FocalEstimate input: odometry's "
                              "focal self-calibration, used as a prior by variants with odometry")
        prior_px = declare(self, "focal_prior_px", 0.0, "a focal self-calibration made beforehand over the whole "
                           "recording (gm-run's pass over a bag), px: every window starts from it and the running "
                           "estimates on focal_topic are not used (0 = none: use those)", low=0.0, high=1e6)
        prior_rel = declare(self, "focal_prior_rel_std", 0.1, "relative std of focal_prior_px", low=1e-4, high=10.0)
        prior_pairs = declare(self, "focal_prior_pairs", FOCAL_PRIOR_MIN_PAIRS, "frame pairs focal_prior_px rests "
                              "on (fewer than 5 make it a weak prior)", low=0, high=1000000)
        self.known_intrinsics = declare(self, "known_intrinsics", False, "take the focal length from CameraInfo "
                                        "(results are labelled so) instead of estimating it; frames wait for it")
        self.camera_info_topic = declare(self, "camera_info_topic", "/camera/camera_info",
                                         "sensor_msgs/CameraInfo input, read only with known_intrinsics")
        self.flush_idle_s = declare(self, "flush_idle_s", 2.0, "optimise and publish pending frames when no "
                                    "frame arrived for this long, s (end of a stream)", low=0.1, high=3600.0)
        self.delta_wait_s = declare(self, "delta_wait_s", 2.0, "how long a frame waits for its unbiased odometry "
                                    "delta before it is used without (variants with odometry), s", low=0.0, high=60.0)
        self.shutdown_timeout_s = declare(self, "shutdown_timeout_s", 120.0, "at shutdown, time allowed to "
                                          "finish pending frames, s", low=0.0, high=3600.0)
        self.provisional = declare(self, "provisional_estimates", False, "live: publish a quick non-final "
                                   "estimate of each frame on arrival (window_id 0; extrapolated, not optimised)")
        self.first_pass = declare(self, "first_pass_estimates", False, "live: publish non-final estimates of "
                                  "a window's frames after its first optimisation pass, before refinement")
        self.max_lag_s = declare(self, "max_lag_s", 0.0, "live: drop a frame older than this (stamp to now) "
                                 "when the optimisation reaches it, s (0 = never drop)", low=0.0, high=3600.0)
        self.max_gap_frames = declare(self, "max_gap_frames", -1, "missing frames up to this many are filled "
                                      "with empty observations; a longer gap restarts the window chain "
                                      "(-1 = frames are used as they come)", low=-1, high=1000)
        topics = {k: declare(self, k, v, d) for k, v, d in (
            ("keypoints_topic", "/detections/keypoints2d", "gm_msgs/Keypoints2D input"),
            ("pose_topic", "/detections/pose3d", "gm_msgs/LocalPose3D input"),
            ("delta_topic", "/odometry/delta", "gm_msgs/CameraDelta input (unbiased odometry)"),
            ("biased_topic", "/odometry/biased", "gm_msgs/CameraDeltaArray input (biased re-runs)"),
            ("ground_topic", "/odometry/ground_plane", "gm_msgs/GroundPlane input (the scene's up per camera; "
             "'' = not used)"),
            ("global_topic", "/estimator/global", "gm_msgs/GlobalEstimate output"),
            ("bias_topic", "/estimator/bias_target", "gm_msgs/BiasTarget output"),
            ("markers_topic", "/estimator/markers", "visualization_msgs/MarkerArray output ('' disables)"))}
        torch.set_num_threads(int(threads))
        model = load_pretrained(weights or None, fixed_ground=self.config.fixed_ground)
        # torch imports its compiler stack (~2 s) when the first optimiser is built: do it now, not in the
        # first window (a live stream would fall behind by that much at its start).
        torch.optim.Adam([torch.zeros(1, requires_grad=True)])
        self.diag = Diagnostics.declare(self, "gm_estimator", log_period_s=STATUS_PERIOD_S, status_keys=(
            "frames_in_hz", "estimates_out_hz", "provisional_out_hz", "frames_in", "estimates_out", "windows",
            "queue_depth", "window_seconds", "window_iterations", "odometry", "lag_s", "errors"))
        self.estimator = SlidingWindowEstimator(model, self.config, self._request_biased, self._emit, self._on_window,
                                                emit_first_pass=self._emit_first_pass if self.first_pass else None)
        self.focal_prior_given = prior_px > 0
        if self.focal_prior_given:
            self.estimator.set_focal_prior(prior_px, prior_rel, prior_pairs)
            self.get_logger().info(f"focal prior {prior_px:.1f} px (rel. std {prior_rel:.3f}, {prior_pairs} pairs) "
                                   f"given; {focal_topic} is not used")
        qos = QoSProfile(depth=QUEUE_DEPTH, reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST)
        self.create_subscription(Keypoints2D, topics["keypoints_topic"], self._on_keypoints, qos)
        self.create_subscription(LocalPose3D, topics["pose_topic"], self._on_pose, qos)
        if self.known_intrinsics:
            from sensor_msgs.msg import CameraInfo
            self.create_subscription(CameraInfo, self.camera_info_topic, self._on_camera_info, 10)
        self.create_subscription(FocalEstimate, focal_topic, self._on_focal, 10)
        self.sub_delta = self.create_subscription(CameraDelta, topics["delta_topic"], self._on_delta, qos)
        self.create_subscription(CameraDeltaArray, topics["biased_topic"], self._on_biased, 10)
        if topics["ground_topic"]:
            self.create_subscription(GroundPlane, topics["ground_topic"], self._on_ground, qos)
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
        # Newest frame_b of an unbiased delta: odometry works in frame order, so a frame at or before it
        # has its delta, or odometry skipped it (live decimation) and waiting would only add latency.
        self.newest_delta_b = -1
        self.first_frame_seen = False  # the first frame of a stream has no delta to wait for
        self.held: list = []  # worker: frames waiting for their unbiased odometry delta
        self.last_added: int | None = None  # worker: the newest frame index in the window chain
        self.snapshot: tuple | None = None  # (newest, previous) FrameEstimate with a body, for provisionals
        self.rotations: dict[int, tuple[int, object]] = {}  # frame_a -> (frame_b, R_ba) of unbiased deltas
        self.odometry_answers = True
        self.diag.gauge("queue_depth", lambda: self.work.qsize() + len(self.held))
        self.diag.gauge("windows", lambda: self.windows)
        self.diag.gauge("errors", lambda: self.errors)
        self.diag.gauge("published", lambda: self.published)
        for k in ("late", "duplicate", "without_pose"):
            self.diag.gauge(f"pairing_{k}", lambda k=k: self.pairer.counts[k])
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
        self.get_logger().info(f"mode {self.mode}, variant {self.config.variant}, window {self.config.window_frames} "
                               f"stride {self.config.stride_frames}, odometry {'on' if self.config.use_odometry else 'off'}")

    # ---------------------------------------------------------------- subscriptions (executor thread)
    def _on_keypoints(self, msg):
        self.detector = msg.detector
        before = dict(self.pairer.counts)
        self._queue_frames(self.pairer.add_keypoints(msg.frame_index, msg))
        for kind in ("late", "duplicate"):
            if self.pairer.counts[kind] > before[kind]:
                self.diag.degrade(f"{kind}_frame", f"keypoints of frame {msg.frame_index} arrived {kind} "
                                  "(the frame stream must increase): dropped")

    def _on_pose(self, msg):
        self._queue_frames(self.pairer.add_pose(msg.frame_index, msg))

    def _queue_frames(self, paired):
        for p in paired:
            try:
                f = self._frame(p)
            except (ValueError, TypeError) as exc:  # e.g. u and v of different lengths: never die
                self.diag.degrade("malformed_detection", f"frame {p.frame_index}: {exc}; used as a frame "
                                  "without a person")
                kp = p.keypoints
                f = FrameObservation.empty(p.frame_index, stamp_ns(kp.header.stamp),
                                           (int(kp.image_width), int(kp.image_height)))
            self.diag.tick("frames_in")
            if self.provisional:
                self._publish_provisional(f)
            self.work.put(("frame", (f, time.monotonic())))
            self.pending += 1
            self.last_frame_time = time.monotonic()

    def _frame(self, p) -> FrameObservation:
        return checked_frame(p.keypoints, p.pose, self.diag)

    def _on_focal(self, msg):
        if self.focal_prior_given:  # the whole recording's self-calibration rests on more pairs than any running one
            return
        if focal_usable_as_prior(msg.focal_px, msg.rel_std, msg.pairs_used):
            self.work.put(("focal", (float(msg.focal_px), float(msg.rel_std), int(msg.pairs_used))))

    def _on_camera_info(self, msg):
        f = float(msg.k[0])
        if f > 0 and self.config.focal_px <= 0:
            self.config = self.config.with_(focal_px=f)
            self.estimator.set_config(self.config)
            self.get_logger().info(f"known intrinsics: focal {f:.1f} px from {self.camera_info_topic}")

    def _on_delta(self, msg):
        d = delta_from_msg(msg)
        if self.provisional and d.valid:
            self.rotations[int(d.frame_a)] = (int(d.frame_b), d.rotation)
            if len(self.rotations) > RECENT_DELTAS:
                self.rotations.pop(min(self.rotations))
        self.work.put(("delta", d))

    def _on_ground(self, msg):
        up = ground_up_from_msg(msg)
        if up is not None:
            self.work.put(("ground", (int(msg.frame_index_b), up, float(msg.focal_px))))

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

    # ---------------------------------------------------------------- live: provisional estimates
    def _publish_provisional(self, f: FrameObservation):
        e = self._provisional(f)
        if e is not None:
            self.pub_global.publish(self._estimate_msg(e))
            self.diag.tick("provisional_out")

    def _provisional(self, f: FrameObservation):
        """Extrapolated estimate of a frame no window has reached (see the module docstring)."""
        from .initialisation import lift_translation

        snap = self.snapshot
        if snap is None or f.frame_index <= snap[0].frame_index:
            return None
        last, before = snap
        steps = f.frame_index - last.frame_index
        R = np.asarray(last.R_wc, np.float64)
        cur = last.frame_index
        while cur < f.frame_index and cur in self.rotations:  # chain the odometry rotations received so far
            b, R_ba = self.rotations[cur]
            if b > f.frame_index:
                break
            R, cur = R @ np.asarray(R_ba).T, b
        vel = np.zeros(3)
        if before is not None and last.frame_index > before.frame_index:
            vel = (np.asarray(last.centre) - np.asarray(before.centre)) / (last.frame_index - before.frame_index)
        c = np.asarray(last.centre, np.float64) + vel * steps
        body = None
        if f.person_detected and last.has_body and np.isfinite(last.focal_px):
            tau, ok = lift_translation(f.keypoints_px[None], f.keypoint_conf[None], f.local3d[None],
                                       f.local3d_conf[None], last.focal_px, f.image_size)
            if ok[0]:
                shift = R @ tau[0] + c - np.asarray(last.joints[0], np.float64)
                body = (np.asarray(last.joints) + shift, np.asarray(last.root_trans) + shift)
        nan = float("nan")
        if body is None:
            return FrameEstimate(f.frame_index, f.stamp_ns, 0, 0, False, False, f.person_detected, False,
                                 np.full((24, 3), nan), np.full((24, 3, 3), nan), np.full(3, nan), np.full(0, nan),
                                 R, c, last.focal_px, f.image_size, np.full(2, nan), nan)
        return FrameEstimate(f.frame_index, f.stamp_ns, 0, 0, False, False, True, True, body[0], last.local_rot,
                             body[1], last.beta, R, c, last.focal_px, f.image_size, last.contact, nan)

    def _remember(self, e: FrameEstimate):
        if not e.has_body:
            return
        snap = self.snapshot
        if snap is None or e.frame_index > snap[0].frame_index:
            self.snapshot = (e, snap[0] if snap is not None else None)
        elif e.frame_index == snap[0].frame_index:
            self.snapshot = (e, snap[1])

    def _lag_s(self, f: FrameObservation, t_arrival: float) -> float:
        lag = (time.time_ns() - int(f.stamp_ns)) / 1e9
        if abs(lag) < WALL_CLOCK_STAMP_S:
            return lag
        return time.monotonic() - t_arrival

    # ---------------------------------------------------------------- worker thread
    def _work(self):
        held = self.held  # frames waiting for their unbiased odometry delta
        while True:
            try:
                kind, item = self.work.get(timeout=0.05)
            except queue.Empty:
                kind, item = "tick", None
            if kind == "stop":
                self._guarded(lambda: [self._add(f) for f, _ in held])
                return
            self.busy = True
            try:
                if kind == "frame":
                    held.append(item)
                elif kind == "focal":
                    self.estimator.set_focal_prior(*item)
                elif kind == "delta":
                    self.newest_delta_b = max(self.newest_delta_b, int(item.frame_b))
                    self._guarded(lambda: self.estimator.add_delta(item))
                elif kind == "ground":
                    self._guarded(lambda: self.estimator.add_ground_up(*item))
                elif kind == "finish":
                    self._guarded(lambda: [self._add(f) for f, _ in held])
                    held.clear()
                    self._guarded(self.estimator.finish)
                    self.last_added = None
                # Release frames in order once their delta is in (or waiting longer makes no sense), so a
                # window never starts before its odometry and results do not depend on message timing.
                while held and not (self.known_intrinsics and self.config.focal_px <= 0):
                    f, t_in = held[0]
                    waiting = (self.config.use_odometry and self.sub_delta.get_publisher_count() > 0
                               and int(f.frame_index) > self.newest_delta_b and self.first_frame_seen
                               and time.monotonic() - t_in < self.delta_wait_s)
                    if waiting:
                        break
                    held.pop(0)
                    self.first_frame_seen = True
                    lag = self._lag_s(f, t_in)
                    self.diag.set("lag_s", round(lag, 3))
                    if self.max_lag_s > 0 and lag > self.max_lag_s:
                        self.diag.degrade("dropped_behind", f"frame {f.frame_index} was {lag:.2f} s old when the "
                                          f"optimisation reached it (max_lag_s {self.max_lag_s:g}): only its "
                                          "provisional estimate stands")
                        self.pending -= 1
                        continue
                    self._guarded(lambda: self._add(f))
                    self.pending -= 1
            finally:
                self.busy = bool(held)

    def _add(self, f: FrameObservation):
        """Add a frame to the window chain; with ``max_gap_frames`` >= 0 fill short gaps, restart at long ones."""
        last = self.last_added
        if self.max_gap_frames >= 0 and last is not None and f.frame_index > last + 1:
            gap = int(f.frame_index - last - 1)
            if gap <= self.max_gap_frames:
                step = (f.stamp_ns - self.last_stamp) / (gap + 1)
                for i in range(1, gap + 1):
                    self.estimator.add_frame(FrameObservation.empty(last + i, int(self.last_stamp + i * step),
                                                                    f.image_size))
                self.diag.count("gap_frames_filled", gap)
            else:
                self.diag.degrade("chain_restart", f"{gap} frames missing before frame {f.frame_index} (more than "
                                  f"max_gap_frames {self.max_gap_frames}): the window chain ends and restarts")
                self.last_added = None
                self.estimator.finish()
        self.estimator.add_frame(f)
        self.last_added, self.last_stamp = int(f.frame_index), int(f.stamp_ns)

    def _guarded(self, fn):
        try:
            fn()
        except Exception as exc:  # a bad window must not take the node down: log, count, go on
            self.errors += 1
            self.diag.degrade("estimation_error", f"{type(exc).__name__}: {exc}")
            self.get_logger().error(f"estimation failed ({type(exc).__name__}: {exc}); restarting the window chain")
            self.last_added = None
            self.estimator.finish_without_estimate()

    def _request_biased(self, req: BiasRequest):
        if self.pub_bias.get_subscription_count() == 0:
            if not self.told_cvae_only:
                self.get_logger().warning("no odometry node subscribed to the bias target: running cVAE-only")
                self.told_cvae_only = True
            self._odometry_state(False, "no odometry subscribed: running cVAE-only")
            return None
        if self.told_cvae_only:
            self.get_logger().info("an odometry node subscribed to the bias target again")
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
                    self._odometry_state(False, "odometry does not answer: running cVAE-only")
                    return None
                self.answer_cv.wait(left)
            self._odometry_state(True, "")
            return self.answers.pop(key)

    def _odometry_state(self, answers: bool, why: str):
        """Track whether biased refinement works; say so once per change (log and /diagnostics)."""
        if answers and not self.odometry_answers:
            self.get_logger().info("odometry answers again: biased refinement (5.5.2) resumed")
        elif not answers and self.odometry_answers:
            self.diag.degrade("odometry_lost", why)
        self.odometry_answers = answers
        self.diag.set_condition("odometry", None if answers else why)
        self.diag.set("odometry", "biased" if answers else "cvae-only")

    def _emit(self, e: FrameEstimate):
        m = global_estimate_msg(e, mode=self.mode, variant=self.config.variant, detector=self.detector,
                                known_intrinsics=self.config.focal_px > 0)
        self.pub_global.publish(m)
        if self.pub_markers is not None:
            self.pub_markers.publish(markers_msg(e, m.header.stamp))
        self.published += 1
        self.diag.tick("estimates_out")
        if self.provisional:
            self._remember(e)

    def _estimate_msg(self, e: FrameEstimate):
        """A non-final (live) estimate, labelled like the final ones."""
        return global_estimate_msg(e, mode=self.mode, variant=self.config.variant, detector=self.detector,
                                   known_intrinsics=self.config.focal_px > 0)

    def _emit_first_pass(self, e: FrameEstimate):
        self.pub_global.publish(self._estimate_msg(e))
        self.diag.tick("first_pass_out")
        if self.provisional:
            self._remember(e)

    def _on_window(self, r: WindowReport):
        self.windows += 1
        self.diag.tick("windows_done")
        self.diag.set("window_seconds", round(r.seconds, 3))
        self.diag.set("window_iterations", r.iterations)
        self.diag.set("window_refinements", r.refinements)
        self.diag.set("window_frames", r.frames)
        self.get_logger().info(f"window {r.window_id}: {r.frames} frames, {r.iterations} iterations in {r.seconds:.1f} s, "
                               f"refinements {r.refinements} (odometry {r.odometry}), converged {r.converged}")

    # ---------------------------------------------------------------- shutdown
    def drain(self, timeout_s: float) -> bool:
        """Finish every pending frame (spinning the executor so odometry answers still arrive)."""
        if self.static is not None:
            return self.static.drain(timeout_s)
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
