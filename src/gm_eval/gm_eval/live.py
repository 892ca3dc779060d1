"""`gm-live`: run detector, odometry and estimator on a live camera stream.

    gm-live [--image-topic /camera/image_raw] [--compressed] [--camera-info-topic TOPIC]
            [--detector blazepose|simulated] [--camera-sim BAG [--loop] [--sim-output raw|compressed]]
            [--variant complete] [--record OUT] [--duration S] [--set NODE.PARAM=VALUE] [--log-dir DIR]
            [--dump-graph FILE] [--monitor]

The graph (child processes, gm-graph's runner; Ctrl-C stops the nodes in reverse order):
  gm_camera_sim (only with --camera-sim: a bag played as a 30 Hz camera, see gm_eval.camera_sim),
  the detector (BlazePose in live mode: newest frame only, stale frames dropped; or, with
  --detector simulated and a camera sim with ground truth, the simulated detector),
  gm_odometry (best-effort images, a queue of LIVE_IMAGE_QUEUE frames: it processes the newest it can),
  gm_estimator with the live settings below, and with --record a recorder of the outputs.
Every node counts frames by the epoch frame index round(stamp * 30), so indices agree across
nodes, late starters and restarts (docs/CONVENTIONS.md: frame_index first, stamp second).

Live estimator settings (LIVE_ESTIMATOR; each can be changed with --set gm_estimator.PARAM=VALUE):
windows of 24 frames with stride 20 and 6 + 2 iterations (one odometry round trip) instead of
45 / 30 and 240 + 3 x 80 (offline a cold window's first pass is doubled and any first pass goes on while it
still converges, live neither), a provisional per-frame estimate on arrival (non-final, window_id 0),
non-final estimates after each window's first pass, frames older than 1 s dropped when the
optimisation is behind (counted), gaps of up to 4 frames filled, longer ones restart the chain.
What they cost in accuracy is measured in the issue-10 report (bench/soak/README.md).

--monitor prints, every STATUS_PERIOD_S, the latency from image stamp to the first estimate of
each frame and the estimator's counters (LatencyMonitor: also used by tests and the soak bench).
`--dump-graph FILE` writes the graph as gm-graph YAML (run it later with `gm-graph FILE`).
"""
from __future__ import annotations

import argparse
import sys
import threading
import time
from dataclasses import dataclass, field

import numpy as np
import yaml

from gm_estimator.stamps import ns_from_stamp
from gm_eval.graph import (GraphError, GraphRunner, GraphSpec, NodeSpec, images_are_read, load_graph,
                           with_downstream_wait)

DETECTORS = ("blazepose", "simulated")
ESTIMATE_TOPIC = "/estimator/global"
DIAGNOSTICS_TOPIC = "/diagnostics"
FPS = 30.0
LIVE_IMAGE_QUEUE = 2
STATUS_PERIOD_S = 5.0
POLL_S = 0.2
LIVE_ESTIMATOR = {
    "window_frames": 24, "stride_frames": 20, "iterations": 6, "refine_iterations": 2, "max_refinements": 1,
    # A doubled first pass after every chain restart made the live chain fall further behind (1-min soak:
    # optimised p50 1.94 s and 49 % of frames with factor 2, 1.56 s and 64 % with 1).
    "cold_start_factor": 1.0,
    # Nor may a first pass grow while it converges (the offline extend_tolerance): fixed 6 steps, fixed latency.
    "extend_tolerance": 0.0,
    # Live output must not wait a second for the focal self-calibration (replays do: gm-run).
    "cold_focal_wait_frames": 0,
    "odometry_timeout_s": 1.0, "delta_wait_s": 0.3, "flush_idle_s": 1.0, "shutdown_timeout_s": 30.0,
    "provisional_estimates": True, "first_pass_estimates": True, "max_lag_s": 1.0, "max_gap_frames": 4,
}
RECORDED = {
    ESTIMATE_TOPIC: "gm_msgs/msg/GlobalEstimate",
    "/detections/keypoints2d": "gm_msgs/msg/Keypoints2D",
    "/odometry/delta": "gm_msgs/msg/CameraDelta",
    DIAGNOSTICS_TOPIC: "diagnostic_msgs/msg/DiagnosticArray",
}
RECORDED_GT = {
    "/gt/body": "gm_msgs/msg/GroundTruthBody",
    "/gt/camera_pose": "geometry_msgs/msg/PoseStamped",
    "/camera/camera_info": "sensor_msgs/msg/CameraInfo",
}


class LiveError(RuntimeError):
    pass


def build_live_graph(*, image_topic: str = "/camera/image_raw", compressed: bool = False,
                     camera_info_topic: str = "", detector: str = "blazepose", camera_sim: str | None = None,
                     loop: bool = False, sim_output: str = "raw", variant: str = "complete",
                     record: str | None = None, use_odometry: bool = True, estimator_params: dict | None = None,
                     sim_params: dict | None = None) -> GraphSpec:
    """The live graph as a GraphSpec (see the module docstring)."""
    if detector not in DETECTORS:
        raise LiveError(f"unknown detector {detector!r} (one of {', '.join(DETECTORS)})")
    if detector == "simulated" and not camera_sim:
        raise LiveError("--detector simulated reads ground truth: it needs --camera-sim BAG (a PFST-style bag)")
    nodes: list[NodeSpec] = []
    if camera_sim:
        compressed = sim_output == "compressed"
        image_topic = "/camera/image/compressed" if compressed else "/camera/image_raw"
    raw_topic, cmp_topic = ("", image_topic) if compressed else (image_topic, "")
    if record:
        rec = dict(RECORDED)
        if detector == "simulated":
            rec.update(RECORDED_GT)
        if not use_odometry:
            rec.pop("/odometry/delta")
        nodes.append(NodeSpec("gm_recorder", "gm_eval.recorder", {
            "bag": record, "topics": list(rec), "types": [f"{t}={m}" for t, m in rec.items()]}))
    # The simulated camera waits for its subscribers: let the detector and odometry subscribe only once the
    # estimator hears them, so the stream's first frames are not lost at start (a real camera does not wait).
    listeners = 1 if camera_sim else 0
    if detector == "simulated":
        nodes.append(with_downstream_wait(NodeSpec("simulated_detector", "gm_detect.simulated_detector_node", {}),
                                          listeners))
    else:
        nodes.append(with_downstream_wait(NodeSpec("pose_detector", "gm_detect.pose_detector_node", {
            "mode": "live", "image_topic": raw_topic, "compressed_topic": cmp_topic,
            "frame_index_source": "epoch", "nominal_fps": FPS}), listeners))
    if use_odometry:
        nodes.append(with_downstream_wait(NodeSpec("gm_odometry", "gm_odometry.node", {
            "image_topic": raw_topic or "/camera/image_unused", "compressed_topic": cmp_topic,
            "frame_index_source": "epoch", "nominal_fps": FPS, "image_reliability": "best_effort",
            "image_queue_depth": LIVE_IMAGE_QUEUE}), listeners))
    est = {"variant": variant, **LIVE_ESTIMATOR, **(estimator_params or {})}
    nodes.append(NodeSpec("gm_estimator", "gm_estimator.estimator.node", est))
    if camera_sim:
        sim = {"bag": camera_sim, "fps": FPS, "loop": bool(loop), "output": sim_output,
               "ground_truth": detector == "simulated", "start_delay_s": 1.0, "wait_for_subscribers_s": 120.0,
               "wait_for_publishers": [ESTIMATE_TOPIC],
               # ground truth is volatile: the recorder must hear it from the first frame, as the detector does
               "wait_for_subscriptions": ground_truth_listeners(detector, record),
               "wait_for_image_subscriber": images_are_read(detector == "simulated", use_odometry),
               **(sim_params or {})}
        if camera_info_topic:
            sim["camera_info_topic"] = camera_info_topic
        nodes.append(NodeSpec("gm_camera_sim", "gm_eval.camera_sim", sim))
    exit_when = ["gm_camera_sim"] if camera_sim and (not loop or (sim_params or {}).get("max_frames")) else []
    return GraphSpec(nodes, exit_when=exit_when, stop_delay_s=LIVE_ESTIMATOR["flush_idle_s"] + 2.0)


def ground_truth_listeners(detector: str, record: str | None) -> list[str]:
    """'TOPIC=N' for the camera sim's ground-truth topics: how many nodes of the live graph subscribe to each
    (the simulated detector, and the recorder when there is one)."""
    if detector != "simulated":
        return []
    return [f"{t}={1 + bool(record)}" for t in RECORDED_GT if t.startswith("/gt/")]


BENCH_DOMAIN_BASE = 200
BENCH_DOMAINS = 30


def isolate_domain() -> int:
    """Give a benchmark run its own DDS domain (ROS_DOMAIN_ID = 200 + pid % 30) unless one is set, so its
    camera stream and estimates neither reach nor receive other graphs on the machine (children inherit it)."""
    import os

    if not os.environ.get("ROS_DOMAIN_ID"):
        os.environ["ROS_DOMAIN_ID"] = str(BENCH_DOMAIN_BASE + os.getpid() % BENCH_DOMAINS)
    return int(os.environ["ROS_DOMAIN_ID"])


def graph_yaml(spec: GraphSpec) -> str:
    return yaml.safe_dump({"nodes": {n.name: {"module": n.module, "params": n.params} for n in spec.nodes},
                           "exit_when": spec.exit_when, "stop_delay_s": spec.stop_delay_s}, sort_keys=False)


# ---------------------------------------------------------------------------------------------- monitor

@dataclass
class FrameTimes:
    """Wall-clock arrival times (ns) of the estimates of one frame; 0 = none yet."""

    stamp_ns: int
    first_ns: int = 0          # any GlobalEstimate
    first_body_ns: int = 0     # the first one with a body
    first_window_ns: int = 0   # the first from an optimised window (window_id > 0)
    final_ns: int = 0
    final_has_body: bool = False


@dataclass
class LatencyMonitor:
    """A small rclpy node in its own context (spun in a thread) that timestamps every GlobalEstimate
    on arrival and keeps the latest DiagnosticStatus of each node. Latency = arrival wall time -
    header stamp (the camera's capture time), so it includes detection, odometry and estimation."""

    estimate_topic: str = ESTIMATE_TOPIC
    frames: dict = field(default_factory=dict)
    diagnostics: dict = field(default_factory=dict)
    messages: int = 0

    def __post_init__(self):
        from diagnostic_msgs.msg import DiagnosticArray
        from gm_msgs.msg import GlobalEstimate
        from rclpy.qos import QoSProfile, ReliabilityPolicy

        from gm_eval.spinning import SpinningNode

        self._lock = threading.Lock()
        self._spinning = SpinningNode("gm_latency_monitor", start=False)
        self.node = self._spinning.node
        self.node.create_subscription(GlobalEstimate, self.estimate_topic, self._on_estimate,
                                      QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
        self.node.create_subscription(DiagnosticArray, DIAGNOSTICS_TOPIC, self._on_diag, 50)
        self._spinning.start()

    def _on_estimate(self, msg):
        now = time.time_ns()
        stamp = ns_from_stamp(msg.header.stamp)
        k = int(msg.frame_index)
        with self._lock:
            self.messages += 1
            ft = self.frames.get(k)
            if ft is None:
                ft = self.frames[k] = FrameTimes(stamp)
            if not ft.first_ns:
                ft.first_ns = now
            body = len(msg.joints) > 0
            if body and not ft.first_body_ns:
                ft.first_body_ns = now
            if msg.window_id > 0 and not ft.first_window_ns:
                ft.first_window_ns = now
            if msg.final and not ft.final_ns:
                ft.final_ns, ft.final_has_body = now, body

    def _on_diag(self, msg):
        from gm_estimator.diagnostics import level_int, status_values

        with self._lock:
            for st in msg.status:
                self.diagnostics[st.name] = {"level": level_int(st.level), "message": st.message,
                                             **status_values(st)}

    def latencies_s(self, kind: str = "first", since_ns: int = 0) -> np.ndarray:
        """Latencies (s) of frames stamped at or after ``since_ns``; kind: first, first_body, first_window, final."""
        attr = {"first": "first_ns", "first_body": "first_body_ns", "first_window": "first_window_ns",
                "final": "final_ns"}[kind]
        with self._lock:
            vals = [(getattr(f, attr) - f.stamp_ns) / 1e9 for f in self.frames.values()
                    if getattr(f, attr) and f.stamp_ns >= since_ns]
        return np.asarray(vals, dtype=float)

    def summary(self, since_ns: int = 0) -> dict:
        out = {}
        with self._lock:
            n = sum(1 for f in self.frames.values() if f.stamp_ns >= since_ns)
            finals = sum(1 for f in self.frames.values() if f.stamp_ns >= since_ns and f.final_ns)
        out["frames_with_estimate"] = n
        out["frames_with_final"] = finals
        for kind in ("first", "first_body", "first_window", "final"):
            lat = self.latencies_s(kind, since_ns)
            out[kind] = percentiles(lat)
        return out

    def close(self):
        self._spinning.close()


def percentiles(values) -> dict:
    v = np.asarray(values, dtype=float)
    if not len(v):
        return {"n": 0, "p50": None, "p95": None, "p99": None, "max": None}
    p = np.percentile(v, [50, 95, 99])
    return {"n": int(len(v)), "p50": round(float(p[0]), 3), "p95": round(float(p[1]), 3),
            "p99": round(float(p[2]), 3), "max": round(float(v.max()), 3)}


def monitor_line(mon: LatencyMonitor, since_ns: int = 0) -> str:
    s = mon.summary(since_ns)
    f, w = s["first"], s["final"]
    est = mon.diagnostics.get("gm_estimator", {})
    fmt = lambda d: "-" if d["n"] == 0 else f"p50 {d['p50']:.2f} p95 {d['p95']:.2f} s"  # noqa: E731
    return (f"gm-live: {s['frames_with_estimate']} frames estimated ({s['frames_with_final']} final); "
            f"first estimate {fmt(f)}; final {fmt(w)}; estimator dropped "
            f"{est.get('degraded.dropped_behind', 0)}, odometry {est.get('odometry', '?')}")


# ---------------------------------------------------------------------------------------------- running

def run_graph(spec: GraphSpec, *, duration_s: float = 0.0, log_dir: str | None = None, grace_s: float = 15.0,
              on_poll=None, poll_s: float = POLL_S) -> int:
    """Run a live graph until Ctrl-C/SIGTERM, ``duration_s`` (0 = no limit), or its exit_when nodes exit.
    A node that fails does not stop the others (the estimator degrades without a partner and says so).
    ``on_poll(runner)`` is called every ``poll_s`` (monitoring). Returns gm-graph's exit code."""
    return GraphRunner(spec, log_dir=log_dir, grace_s=grace_s).run(
        duration_s=duration_s, on_poll=on_poll, poll_s=poll_s, stop_on_failure=False, label="gm-live")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="gm-live", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--image-topic", default="/camera/image_raw", help="camera image topic (sensor_msgs/Image)")
    ap.add_argument("--compressed", action="store_true", help="the image topic is sensor_msgs/CompressedImage")
    ap.add_argument("--camera-info-topic", default="", help="CameraInfo topic of the camera sim (simulated "
                    "detector); the estimator estimates the focal length and does not read it")
    ap.add_argument("--detector", choices=DETECTORS, default="blazepose")
    ap.add_argument("--camera-sim", metavar="BAG", help="also start gm-camera-sim playing BAG as the camera")
    ap.add_argument("--loop", action="store_true", help="with --camera-sim: play the bag again and again")
    ap.add_argument("--sim-output", choices=("raw", "compressed"), default="raw",
                    help="with --camera-sim: publish sensor_msgs/Image (raw) or the bag's JPEGs")
    ap.add_argument("--variant", default="complete", help="estimator variant (default complete)")
    ap.add_argument("--no-odometry", action="store_true", help="run without the odometry node (cVAE only)")
    ap.add_argument("--record", metavar="OUT", help="record the outputs (and diagnostics) to this bag")
    ap.add_argument("--duration", type=float, default=0.0, help="stop after this many seconds (0 = Ctrl-C)")
    ap.add_argument("--set", action="append", default=[], metavar="NODE.PARAM=VALUE",
                    help="override a node parameter (repeatable), e.g. gm_estimator.window_frames=30")
    ap.add_argument("--log-dir", help="write each node's output to LOG_DIR/NAME.log")
    ap.add_argument("--dump-graph", metavar="FILE", help="write the graph as gm-graph YAML and exit")
    ap.add_argument("--monitor", action="store_true", help="print latency and drop figures every few seconds")
    args = ap.parse_args(argv)
    try:
        spec = build_live_graph(image_topic=args.image_topic, compressed=args.compressed,
                                camera_info_topic=args.camera_info_topic, detector=args.detector,
                                camera_sim=args.camera_sim, loop=args.loop, sim_output=args.sim_output,
                                variant=args.variant, record=args.record, use_odometry=not args.no_odometry)
        data = yaml.safe_load(graph_yaml(spec))
        spec = load_graph(data, args.set)
        if args.dump_graph:
            with open(args.dump_graph, "w") as f:
                f.write(graph_yaml(spec))
            return 0
        if args.camera_sim:
            from gm_detect.bag import BagError, BagReader

            try:
                BagReader(args.camera_sim).close()
            except BagError as exc:
                raise LiveError(str(exc)) from None
    except (LiveError, GraphError) as exc:
        print(f"gm-live: error: {exc}", file=sys.stderr)
        return 2
    mon = LatencyMonitor() if args.monitor else None
    last = [time.monotonic()]

    def poll(_runner):
        if mon is not None and time.monotonic() - last[0] >= STATUS_PERIOD_S:
            last[0] = time.monotonic()
            print(monitor_line(mon), flush=True)

    try:
        return run_graph(spec, duration_s=args.duration, log_dir=args.log_dir, on_poll=poll)
    finally:
        if mon is not None:
            print(monitor_line(mon), flush=True)
            mon.close()


if __name__ == "__main__":
    sys.exit(main())
