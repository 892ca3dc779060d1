"""A small live graph of real node processes for fault tests: camera sim (the sample bag, looped,
with ground truth) -> simulated detector -> odometry -> estimator, each a child process that a test
can kill and restart, and an in-test observer of /estimator/global and /diagnostics."""
from __future__ import annotations

import signal
import threading
import time

from ..rosproc import SpinningNode, start_node, stop, wait_for

SAMPLE_BAG = "bags/sample"
FPS = 30.0
# Small estimator settings (tests must be quick) with the live switches of gm-live on. converge 0 deg:
# a window never converges early, so with max_refinements 1 every window asks odometry once and its
# frames carry iteration 1 exactly when odometry answered.
FAST_LIVE_ESTIMATOR = {
    "variant": "complete", "window_frames": 12, "stride_frames": 6, "iterations": 3, "refine_iterations": 1,
    "max_refinements": 1, "converge_rotation_deg": 0.0, "odometry_timeout_s": 1.0, "delta_wait_s": 0.2,
    "flush_idle_s": 1.0, "provisional_estimates": True, "first_pass_estimates": True, "max_lag_s": 2.0,
    "max_gap_frames": 4, "diagnostics_period_s": 0.5, "status_log_period_s": 2.0, "cold_focal_wait_frames": 0,
}
NODES = {
    "estimator": ("gm_estimator.estimator.node", FAST_LIVE_ESTIMATOR),
    "odometry": ("gm_odometry.node", {"image_topic": "/camera/image_unused", "frame_index_source": "epoch",
                                      "nominal_fps": FPS, "image_reliability": "best_effort",
                                      "image_queue_depth": 2, "diagnostics_period_s": 0.5}),
    "detector": ("gm_detect.simulated_detector_node", {"diagnostics_period_s": 0.5}),
    "camera": ("gm_eval.camera_sim", {"bag": SAMPLE_BAG, "fps": FPS, "loop": True, "output": "compressed",
                                      "ground_truth": True, "start_delay_s": 0.5, "wait_for_subscribers_s": 120.0,
                                      "wait_for_publishers": ["/estimator/global"], "diagnostics_period_s": 0.5}),
}
START_ORDER = ("estimator", "odometry", "detector", "camera")
DIAG_NAMES = {"estimator": "gm_estimator", "odometry": "gm_odometry", "detector": "simulated_detector",
              "camera": "gm_camera_sim"}


class Observer:
    """Collects (arrival time, GlobalEstimate) and the latest diagnostics key/values per node."""

    def __init__(self, sn: SpinningNode):
        from diagnostic_msgs.msg import DiagnosticArray
        from gm_msgs.msg import GlobalEstimate
        from rclpy.qos import QoSProfile, ReliabilityPolicy

        self.lock = threading.Lock()
        self.estimates: list = []
        self.diag: dict[str, dict] = {}
        sn.node.create_subscription(GlobalEstimate, "/estimator/global", self._on_est,
                                    QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
        sn.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, 100)

    def _on_est(self, m):
        with self.lock:
            self.estimates.append((time.monotonic(), m))

    def _on_diag(self, arr):
        from gm_estimator.diagnostics import status_values

        with self.lock:
            for st in arr.status:
                self.diag[st.name] = status_values(st)

    def finals(self, since: float = 0.0) -> list:
        with self.lock:
            return [m for t, m in self.estimates if m.final and t >= since]

    def since(self, t0: float) -> list:
        with self.lock:
            return [m for t, m in self.estimates if t >= t0]

    def value(self, node: str, key: str, default=0):
        with self.lock:
            v = self.diag.get(node, {}).get(key, default)
        try:
            return int(v)
        except (TypeError, ValueError):
            return v


class LiveGraph:
    def __init__(self, tmp_path, overrides: dict | None = None):
        self.tmp = tmp_path
        self.procs: dict = {}
        self.starts: dict[str, int] = {}
        self.overrides = overrides or {}

    def log(self, name: str, n: int | None = None):
        n = self.starts.get(name, 1) if n is None else n
        return self.tmp / f"{name}_{n}.log"

    def logs_text(self, name: str) -> str:
        return "".join(self.log(name, i).read_text() for i in range(1, self.starts.get(name, 0) + 1)
                       if self.log(name, i).exists())

    def start(self, name: str, **params):
        module, base = NODES[name]
        self.starts[name] = self.starts.get(name, 0) + 1
        self.procs[name] = start_node(module, {**base, **self.overrides.get(name, {}), **params},
                                      log_path=self.log(name))
        return self.procs[name]

    def kill(self, name: str, sig=signal.SIGKILL):
        return stop(self.procs[name], sig)

    def alive(self, name: str) -> bool:
        return self.procs[name].poll() is None

    def start_all(self):
        for n in START_ORDER:
            self.start(n)

    def close(self):
        for n in reversed(START_ORDER):
            if n in self.procs:
                stop(self.procs[n])


def wait_or_fail(predicate, timeout, graph: LiveGraph, what: str, node: str = "estimator"):
    if not wait_for(predicate, timeout, period=0.2):
        raise AssertionError(f"{what} within {timeout} s; {node} log tail:\n{graph.logs_text(node)[-3000:]}")
