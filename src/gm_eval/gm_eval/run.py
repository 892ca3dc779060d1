"""`gm-run`: run the gm graph on a bag and record every output topic.

    gm-run --bag IN --out OUT [--variant complete] [--detector auto|simulated|blazepose] [--set PARAM=VALUE]
           [--causal-focal]
    gm-run --bag IN --out OUT --mode static_unknown [--set update_frames=30] ...
    gm-run --bag IN --out OUT --mode static_known [--set camera_pose=[x,y,z,qx,qy,qz,qw] --set focal_px=F] ...

Unless ROS_DOMAIN_ID is set, the run uses a private DDS domain (1..100, from the process id).

Starts (as child processes, through gm-graph's runner) a recorder for the outputs, the detector
(the simulated one for PFST-style bags that carry /gt/body -- it says so in its output's `detector`
field -- or BlazePose for camera bags), the odometry node (variants that use it), the estimator
node, and the player, paced so no node is flooded. When the bag has played, gm-run waits until the
estimator has published a final estimate for every frame (or stalls), stops the nodes in order and
the recorder closes OUT. A summary of what flowed is printed, and with ground truth in the bag the
scores of thesis 5.6.1 (gm_eval.score).

Before the graph starts, variants with odometry get the focal prior of the whole bag: one odometry pass over
all of its images self-calibrates the focal length (``gm_eval.offline.whole_bag_focal``), which the estimator
node takes as its ``focal_prior_px`` (and the summary reports as ``focal_prior``); the node then ignores the
running estimates on /odometry/focal. ``--causal-focal`` skips the pass: the estimator takes the running
estimates as they come, as on a live stream.

Variants (thesis table 5.1): `fixed_ground` (no z-traversal), `cvae` (z-traversal), `cvae_spe`
(+ step planes), `cvae_ransac` (+ biased RANSAC), `complete` (all), and `odometry` (SIFT + RANSAC
alone, camera path only: no estimator).

`--mode static_unknown` (thesis chapter 4): the estimator runs the one-shot static-camera regressor
instead of the cVAE (`gm_estimator.estimator.static_node`). No odometry node is started: the camera
is static by assumption and the regressor reads only the 2D keypoints, so odometry would cost a SIFT
pass per frame for deltas nobody reads. `--variant` does not apply; `--set` takes that mode's
parameters (e.g. update_frames, max_sequence_frames, static_weights).

`--mode static_known` (thesis chapter 3): the same graph with the known-camera generator; the camera is
*given* to the estimator as its `camera_pose` (T_world_camera, world z up, ground at z = 0) and `focal_px`
parameters. For a PFST-style bag gm-run takes them from the bag: the first /gt/camera_pose and K[0] of
the first /camera/camera_info (gm-run reads them; the estimator node still reads no /gt/ topic), and
warns when the bag's camera moves. `--set camera_pose=[...]` and `--set focal_px=F` override them; for
bags without /gt/camera_pose both are required (or `--set known_intrinsics=true` instead of focal_px,
when the bag's CameraInfo is a real calibration: the node then reads it). The summary says where the
camera came from (`camera: given`, `camera_given`).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np
import yaml

from gm_detect.bag import BagError, BagReader
from gm_eval.graph import GraphRunner, GraphSpec, NodeSpec, images_are_read, with_downstream_wait
from gm_estimator.estimator.config import VARIANTS as ESTIMATOR_VARIANTS
from gm_estimator.geometry import quat_to_matrix

VARIANTS = ("odometry",) + tuple(ESTIMATOR_VARIANTS)
MODES = ("cvae", "static_unknown", "static_known")
DEFAULT_VARIANT = "complete"
IMAGE_TOPIC = "/camera/image/compressed"
GT_BODY_TOPIC = "/gt/body"
GT_CAMERA_TOPIC = "/gt/camera_pose"
CAMERA_INFO_TOPIC = "/camera/camera_info"
STATIC_CAMERA_TOLERANCE = (0.01, 0.5)
"""static_known: a bag camera that moves more than this (m, deg) from its first pose is reported as moving."""
ESTIMATE_TOPIC = "/estimator/global"
ODOMETRY_TOPIC = "/odometry/delta"
OUTPUT_TOPICS = {
    "/detections/keypoints2d": "gm_msgs/msg/Keypoints2D",
    "/detections/pose3d": "gm_msgs/msg/LocalPose3D",
    ODOMETRY_TOPIC: "gm_msgs/msg/CameraDelta",
}
ESTIMATOR_TOPICS = {
    ESTIMATE_TOPIC: "gm_msgs/msg/GlobalEstimate",
    "/estimator/bias_target": "gm_msgs/msg/BiasTarget",
    "/odometry/biased": "gm_msgs/msg/CameraDeltaArray",
}
PACE_MAX_AHEAD = 8  # frames the player may run ahead of the odometry
PACE_MARGIN = 8     # frames beyond one estimator window (+ stride) the player may run ahead of the estimates
ODOMETRY_QUEUE_DEPTH = 400  # images the odometry may queue (the player never runs further ahead)
SIMULATED_DETECTOR_MODULE = "gm_detect.simulated_detector_node"
PLAYER_WAIT_S = 60.0  # the player starts anyway when its subscribers are not up by then (beyond the
# detector's and odometry's own wait_for_downstream_s, 30 s)
REPLAY_ESTIMATOR = {"delta_wait_s": 30.0, "flush_idle_s": 5.0}
"""Estimator settings for a replayed bag (``--set`` wins): the player paces on the odometry, so every frame's
delta comes, and a frame must not go on without it because the odometry started slowly (the node's 2 s
defaults are for live streams, where waiting costs latency); a pause at the start must not end the stream."""
PACE_STALL_S = 300.0  # the player gives up (exit code 1) when no pace topic advanced for this long
SETTLE_STALL_S = 90.0  # give up waiting for the estimator when no final estimate arrived for this long
SETTLE_TIMEOUT_S = 7200.0
PRIVATE_DOMAIN_FIRST, PRIVATE_DOMAIN_COUNT = 1, 100  # ROS_DOMAIN_ID 1..100 (the portable range)
MODEL_NAMES = {0: "invalid", 1: "fundamental", 2: "homography", 3: "static"}


class RunError(RuntimeError):
    pass


def _parse_sets(sets) -> dict:
    out = {}
    for item in sets or ():
        if "=" not in item:
            raise RunError(f"--set {item!r}: expected PARAM=VALUE")
        k, v = item.split("=", 1)
        out[k.strip()] = yaml.safe_load(v)
    return out


def build_graph(bag: str, out: str, variant: str, detector: str, estimator_params: dict | None = None,
                mode: str = "cvae") -> GraphSpec:
    if mode not in MODES:
        raise RunError(f"unknown mode {mode!r} (available: {', '.join(MODES)})")
    if mode != "cvae":
        return _build_static_graph(bag, out, mode, detector, estimator_params or {})
    if variant not in VARIANTS:
        raise RunError(f"unknown variant {variant!r} (available: {', '.join(VARIANTS)})")
    det, played = _detector(bag, detector)
    uses_estimator = variant != "odometry"
    uses_odometry = variant == "odometry" or ESTIMATOR_VARIANTS[variant]["use_odometry"]
    recorded = dict(OUTPUT_TOPICS)
    if uses_estimator:
        recorded.update(ESTIMATOR_TOPICS)
    if uses_odometry:
        recorded["/odometry/focal"] = "gm_msgs/msg/FocalEstimate"
        recorded["/odometry/ground_plane"] = "gm_msgs/msg/GroundPlane"
    if not uses_odometry:
        recorded.pop(ODOMETRY_TOPIC)
        recorded.pop("/odometry/biased", None)
    recorder = NodeSpec("gm_recorder", "gm_eval.recorder", {
        "bag": out, "topics": list(recorded), "types": [f"{t}={m}" for t, m in recorded.items()]})
    # Per-frame streams each go to the recorder and, where there is one, the estimator. The odometry's
    # deltas also pace the player: its subscription counts too, or the odometry could start once the
    # player and estimator matched and deltas sent before the recorder matched would be missing from OUT.
    listeners = 1 + int(uses_estimator)
    nodes = [recorder, with_downstream_wait(det, listeners)]
    odometry = NodeSpec("gm_odometry", "gm_odometry.node", {"compressed_topic": IMAGE_TOPIC,
                                                            "image_queue_depth": ODOMETRY_QUEUE_DEPTH})
    prior_px = float((estimator_params or {}).get("focal_prior_px") or 0.0)
    if prior_px > 0:  # E and R-from-H need the focal from the first pair on, not only the estimator
        odometry.params["focal_px"] = prior_px
    if uses_odometry:
        nodes.append(odometry)
    pace = {"pace_topics": [ODOMETRY_TOPIC], "max_ahead": PACE_MAX_AHEAD}
    if uses_estimator:
        from gm_estimator.estimator.config import EstimatorConfig

        params = {"variant": variant, **REPLAY_ESTIMATOR, **(estimator_params or {})}
        try:
            cfg = EstimatorConfig.for_variant(variant, **{k: v for k, v in params.items()
                                                          if k in EstimatorConfig.__dataclass_fields__ and k != "variant"})
        except (TypeError, ValueError) as exc:
            raise RunError(f"estimator parameters: {exc}") from exc
        if cfg.fixed_ground:  # fail now, not after the graph has started
            from gm_estimator.cvae.rollout import load_pretrained

            try:
                trained = load_pretrained(params.get("weights") or None, fixed_ground=True).config.fixed_ground
            except FileNotFoundError as exc:
                raise RunError(f"variant {variant!r}: {exc}") from exc
            if not trained:
                raise RunError(f"variant {variant!r} needs cVAE weights trained with `gm-train-cvae --fixed-ground`; "
                               f"{params.get('weights')} uses z-traversal")
        nodes.append(NodeSpec("gm_estimator", "gm_estimator.estimator.node", params))
        # a cold window may wait cold_focal_wait_frames beyond a full window for the focal self-calibration
        ahead = cfg.window_frames + max(cfg.stride_frames, cfg.cold_focal_wait_frames) + PACE_MARGIN
        if ahead > ODOMETRY_QUEUE_DEPTH:
            raise RunError(f"window_frames + max(stride_frames, cold_focal_wait_frames) = {ahead - PACE_MARGIN} "
                           f"exceeds what gm-run queues ({ODOMETRY_QUEUE_DEPTH - PACE_MARGIN})")
        pace = {"pace_topics": [ESTIMATE_TOPIC] + ([ODOMETRY_TOPIC] if uses_odometry else []), "max_ahead": ahead}
    played, pace_source = _played_and_pace_source(det, played, uses_odometry)
    player = NodeSpec("gm_player", "gm_eval.player", {
        "bag": bag, "topics": played, "rate": 0.0, "wait_for_subscribers_s": PLAYER_WAIT_S,
        "pace_stall_s": PACE_STALL_S, "pace_source": pace_source, **pace})
    nodes.append(player)
    with_downstream_wait(odometry, listeners + int(ODOMETRY_TOPIC in pace["pace_topics"]))
    return GraphSpec(nodes, exit_when=["gm_player"], stop_delay_s=3.0)


def _played_and_pace_source(det: NodeSpec, played: list[str], odometry: bool) -> tuple[list[str], str]:
    """The topics the player plays and the per-frame one it paces. Where no node reads the images
    (`images_are_read`), the player would wait its whole PLAYER_WAIT_S for an image subscriber (60 s of a 74-s
    static run): then they are not played, and the ground-truth body (one per frame) paces the player."""
    if not images_are_read(det.module == SIMULATED_DETECTOR_MODULE, odometry):
        return [t for t in played if t != IMAGE_TOPIC], GT_BODY_TOPIC
    return played, IMAGE_TOPIC


def _detector(bag: str, detector: str) -> tuple[NodeSpec, list[str]]:
    """The detector node for `bag` (auto: simulated when it has ground truth) and the topics to play."""
    with BagReader(bag) as r:
        topics = r.topics()
    if IMAGE_TOPIC not in topics:
        raise RunError(f"{bag}: no {IMAGE_TOPIC} topic (bag has {', '.join(sorted(topics))})")
    if detector == "auto":
        detector = "simulated" if GT_BODY_TOPIC in topics else "blazepose"
    if detector == "simulated" and GT_BODY_TOPIC not in topics:
        raise RunError(f"{bag}: the simulated detector needs {GT_BODY_TOPIC} (ground truth); use --detector blazepose")
    if detector == "simulated":
        return (NodeSpec("gm_simulated_detector", SIMULATED_DETECTOR_MODULE, {}),
                [IMAGE_TOPIC, GT_BODY_TOPIC, GT_CAMERA_TOPIC, CAMERA_INFO_TOPIC])
    return (NodeSpec("gm_pose_detector", "gm_detect.pose_detector_node", {"mode": "bag", "compressed_topic": IMAGE_TOPIC}),
            [IMAGE_TOPIC])


def _build_static_graph(bag: str, out: str, mode: str, detector: str, estimator_params: dict) -> GraphSpec:
    """recorder, detector, estimator (static mode), player; no odometry (module docstring)."""
    from gm_estimator.estimator.static_node import MODE_PARAMETERS
    from gm_estimator.static_camera.streaming import StaticModeConfig

    det, played = _detector(bag, detector)
    played, pace_source = _played_and_pace_source(det, played, odometry=False)
    allowed = MODE_PARAMETERS[mode]
    unknown = sorted(k for k in estimator_params if k not in allowed or k == "mode")
    if unknown:
        raise RunError(f"--set {', '.join(unknown)}: not a parameter of mode {mode} (its parameters: "
                       f"{', '.join(p for p in allowed if p != 'mode')})")
    if mode == "static_known":
        if "camera_pose" not in estimator_params:
            raise RunError("mode static_known needs camera_pose (see known_camera_params)")
        reads_info = estimator_params.get("known_intrinsics") is True and not estimator_params.get("focal_px", 0) > 0
        if reads_info and CAMERA_INFO_TOPIC not in played:
            played = played + [CAMERA_INFO_TOPIC]
    try:
        cfg = StaticModeConfig(**{k: v for k, v in estimator_params.items() if k in StaticModeConfig.__dataclass_fields__})
    except (TypeError, ValueError) as exc:
        raise RunError(f"estimator parameters: {exc}") from exc
    recorded = {t: m for t, m in OUTPUT_TOPICS.items() if t != ODOMETRY_TOPIC}
    recorded[ESTIMATE_TOPIC] = ESTIMATOR_TOPICS[ESTIMATE_TOPIC]
    recorder = NodeSpec("gm_recorder", "gm_eval.recorder", {
        "bag": out, "topics": list(recorded), "types": [f"{t}={m}" for t, m in recorded.items()]})
    estimator = NodeSpec("gm_estimator", "gm_estimator.estimator.node", {"mode": mode, **estimator_params})
    # The estimator publishes a run's provisional estimates every update_frames frames: the player may run
    # that far ahead of them, plus a margin for the detector's latency.
    player = NodeSpec("gm_player", "gm_eval.player", {
        "bag": bag, "topics": played, "rate": 0.0, "wait_for_subscribers_s": PLAYER_WAIT_S,
        "pace_stall_s": PACE_STALL_S, "pace_source": pace_source,
        "pace_topics": [ESTIMATE_TOPIC], "max_ahead": int(cfg.update_frames) + PACE_MARGIN})
    # keypoints: recorder and estimator; pose3d: the recorder only (static modes read 2D landmarks)
    return GraphSpec([recorder, with_downstream_wait(det, 2, 1), estimator, player], exit_when=["gm_player"],
                     stop_delay_s=3.0)


def uses_focal_prior(variant: str | None, params: dict) -> bool:
    """Whether the estimator of this graph takes odometry's focal self-calibration as a prior: a cVAE variant
    with odometry, not known intrinsics, and no focal prior or focal length set by the user."""
    return (variant in ESTIMATOR_VARIANTS and bool(ESTIMATOR_VARIANTS[variant]["use_odometry"])
            and not params.get("known_intrinsics") and not params.get("focal_prior_px")
            and not params.get("focal_px"))


def whole_bag_focal_params(bag: str, params: dict) -> tuple[dict, dict | None]:
    """The estimator parameters with odometry's focal self-calibration over the whole bag filled in
    (``focal_prior_*``, see the estimator node), and what gm-run reports about it (None: no usable estimate,
    or a bag that cannot be read to its end, which is warned about; the estimator then takes the running ones)."""
    from gm_eval.offline import focal_prior_summary, whole_bag_focal

    t0 = time.monotonic()
    try:
        fe = whole_bag_focal(bag, progress=False)
    except BagError as exc:  # the graph still plays what it can read; nothing is lost by going on
        print(f"gm-run: warning: the focal pass over the bag stopped ({exc}); the estimator takes odometry's "
              f"running self-calibrations", file=sys.stderr)
        return params, None
    if fe is None:
        return params, None
    p = dict(params, focal_prior_px=float(fe.focal_px), focal_prior_rel_std=float(fe.rel_std),
             focal_prior_pairs=int(fe.pairs_used))
    summary = focal_prior_summary(fe)
    return p, {"focal_px": round(summary["focal_px"], 2), "rel_std": round(summary["rel_std"], 4),
               "pairs": summary["pairs"], "seconds": round(time.monotonic() - t0, 2)}


def known_camera_params(bag: str, params: dict) -> tuple[dict, dict]:
    """Mode static_known: the estimator parameters with the given camera filled in, and what gm-run reports
    about it (module docstring). ``--set`` values win; a PFST-style bag (one with /gt/camera_pose) gives
    the first /gt/camera_pose and K[0] of its first CameraInfo; other bags must have them set."""
    from gm_estimator.known_camera.data import canonical_camera

    p = dict(params)
    topics = _topics(bag)
    has_gt = GT_CAMERA_TOPIC in topics
    need = ("give --set camera_pose=[x,y,z,qx,qy,qz,qw] (T_world_camera, world z up, metres, ground at z = 0) "
            "and --set focal_px=F (px)")
    info: dict = {}
    if "camera_pose" in p:
        try:
            pose = [float(v) for v in p["camera_pose"]]
        except (TypeError, ValueError):
            raise RunError(f"--set camera_pose={p['camera_pose']!r}: expected 7 numbers [x,y,z,qx,qy,qz,qw]") from None
        info["pose_source"] = "--set camera_pose"
    elif has_gt:
        with BagReader(bag) as r:
            poses = [m.pose for _, _, m in r.messages([GT_CAMERA_TOPIC])]
        q0 = poses[0].orientation
        pose = [poses[0].position.x, poses[0].position.y, poses[0].position.z, q0.x, q0.y, q0.z, q0.w]
        info["pose_source"] = f"the bag's first {GT_CAMERA_TOPIC}"
        R0 = quat_to_matrix(pose[3:])
        moved_m = max(float(np.linalg.norm(np.array([q.position.x, q.position.y, q.position.z]) - pose[:3]))
                      for q in poses)
        moved_deg = max(math.degrees(math.acos(np.clip((np.trace(R0.T @ quat_to_matrix(
            [q.orientation.x, q.orientation.y, q.orientation.z, q.orientation.w])) - 1) / 2, -1.0, 1.0))) for q in poses)
        info["bag_camera_moves_m"], info["bag_camera_moves_deg"] = round(moved_m, 4), round(moved_deg, 3)
        if moved_m > STATIC_CAMERA_TOLERANCE[0] or moved_deg > STATIC_CAMERA_TOLERANCE[1]:
            print(f"gm-run: warning: the bag's camera moves (up to {moved_m:.3f} m and {moved_deg:.2f} deg from its "
                  "first pose); mode static_known assumes a static camera and uses the first pose", file=sys.stderr)
    else:
        raise RunError(f"mode static_known needs the camera, and {bag} has no {GT_CAMERA_TOPIC}: {need}")
    if len(pose) != 7 or not all(math.isfinite(v) for v in pose):
        raise RunError(f"camera_pose {pose}: expected 7 finite numbers [x,y,z,qx,qy,qz,qw]")
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = quat_to_matrix(pose[3:]), pose[:3]
    try:
        canonical_camera(T, 1.0, 1, 1)
    except ValueError as exc:
        raise RunError(f"camera_pose {pose}: {exc}") from None
    p["camera_pose"] = pose
    focal = p.get("focal_px", 0.0)
    if not isinstance(focal, (int, float)) or isinstance(focal, bool) or not math.isfinite(focal) or focal < 0:
        raise RunError(f"--set focal_px={focal!r}: expected a focal length in px (> 0)")
    if focal > 0:
        p["focal_px"] = float(focal)
        info["focal_source"] = "--set focal_px"
    elif p.get("known_intrinsics") is True:
        if CAMERA_INFO_TOPIC not in topics:
            raise RunError(f"--set known_intrinsics=true: {bag} has no {CAMERA_INFO_TOPIC}")
        info["focal_source"] = f"the node reads {CAMERA_INFO_TOPIC} (known_intrinsics)"
    elif has_gt and CAMERA_INFO_TOPIC in topics:
        with BagReader(bag) as r:
            k = next(m.k for _, _, m in r.messages([CAMERA_INFO_TOPIC]))
        p["focal_px"] = float(k[0])
        info["focal_source"] = f"K[0] of the bag's first {CAMERA_INFO_TOPIC}"
    else:
        raise RunError(f"mode static_known needs the focal length, and {bag} is not a PFST-style bag (no "
                       f"{GT_CAMERA_TOPIC}) whose CameraInfo could be trusted: give --set focal_px=F (px) or "
                       "--set known_intrinsics=true")
    info["camera_pose"] = pose
    info["focal_px"] = p.get("focal_px") if p.get("focal_px", 0) > 0 else None
    return p, info


class EstimateMonitor:
    """Counts final GlobalEstimates on the graph (a small rclpy node in gm-run's own process), so gm-run
    can wait for a slow estimator instead of guessing a delay."""

    def __init__(self, expected: int):
        from gm_msgs.msg import GlobalEstimate
        from rclpy.qos import QoSProfile

        from gm_eval.spinning import SpinningNode

        self.expected = int(expected)
        self.frames: set[int] = set()
        self.last_progress = time.monotonic()
        self._spinning = SpinningNode("gm_run_monitor", start=False)
        self.node = self._spinning.node
        self.node.create_subscription(GlobalEstimate, ESTIMATE_TOPIC, self._on, QoSProfile(depth=500))
        self._spinning.start()

    def _on(self, msg):
        if msg.final and msg.frame_index not in self.frames:
            self.frames.add(int(msg.frame_index))
            self.last_progress = time.monotonic()

    def settled(self) -> bool:
        return len(self.frames) >= self.expected or time.monotonic() - self.last_progress > SETTLE_STALL_S

    def close(self):
        self._spinning.close()


def odometry_path(deltas) -> tuple[np.ndarray, np.ndarray]:
    """Chain CameraDeltas (p_b = R_ba p_a + t_ba, unit t) into camera centres, frame 0 at the origin.

    Returns frame indices (N,) and centres (N, 3) in the first camera's frame, unit step length:
    the scale is unknown to odometry alone (the evaluation fits one global scale). Pairs without
    a known translation contribute a rotation only.
    """
    deltas = sorted(deltas, key=lambda d: d.frame_index_b)
    if not deltas:
        return np.zeros(0, int), np.zeros((0, 3))
    R = np.eye(3)
    c = np.zeros(3)
    idx, centres = [int(deltas[0].frame_index_a)], [c.copy()]
    for d in deltas:
        if d.valid:
            q = d.rotation
            R_ba = quat_to_matrix([q.x, q.y, q.z, q.w])
            R = R @ R_ba.T
            if d.translation_known:
                t = np.array([d.translation.x, d.translation.y, d.translation.z])
                c = c - R @ t
        idx.append(int(d.frame_index_b))
        centres.append(c.copy())
    return np.array(idx), np.array(centres)


def _estimates(out: str):
    with BagReader(out) as r:
        if ESTIMATE_TOPIC not in r.topics():
            return []
        return [(t, m) for _, t, m in r.messages([ESTIMATE_TOPIC])]


def summarize(bag: str, out: str) -> dict:
    """What flowed, read back from OUT (and the camera path error when IN has ground truth)."""
    summary: dict = {"bag": bag, "out": out}
    deltas, kps = [], []
    with BagReader(out) as r:
        for topic, _, msg in r.messages():
            if topic == ODOMETRY_TOPIC:
                deltas.append(msg)
            elif topic == "/detections/keypoints2d":
                kps.append(msg)
    summary["frames_with_detection"] = int(sum(bool(k.person_detected) for k in kps))
    summary["detection_messages"] = len(kps)
    summary["detector"] = kps[0].detector if kps else ""
    models = [MODEL_NAMES.get(int(d.model), "?") if d.valid else "invalid" for d in deltas]
    summary["odometry_pairs"] = {m: models.count(m) for m in MODEL_NAMES.values()}
    est = [m for t, m in _estimates(out)]
    if est:
        final = {m.frame_index: m for m in est if m.final}
        summary["estimates_final"] = len(final)
        summary["estimates_with_body"] = int(sum(len(m.joints) > 0 for m in final.values()))
        summary["windows"] = int(max(m.window_id for m in est))
        summary["converged_frames"] = int(sum(m.converged for m in final.values()))
        v = [m.vfov_deg for m in final.values() if math.isfinite(m.vfov_deg)]
        summary["estimated_vfov_deg"] = float(np.median(v)) if v else None
    with BagReader(bag) as r:
        has_gt = GT_CAMERA_TOPIC in r.topics()
        gt = {}
        if has_gt:
            for k, (_, _, msg) in enumerate(r.messages([GT_CAMERA_TOPIC])):
                p = msg.pose.position
                gt[k] = np.array([p.x, p.y, p.z])
    if has_gt and len(deltas) > 2:
        from gm_eval.metrics import camera_path_error

        idx, centres = odometry_path(deltas)
        keep = [i for i, f in enumerate(idx) if int(f) in gt]
        try:
            res = camera_path_error(centres[keep], np.array([gt[int(idx[i])] for i in keep]))
            summary["odometry_camera_path_error_mm"] = float(res.error_mm)
        except ValueError as exc:  # e.g. a static or rotation-only path has no spread to align
            summary["odometry_camera_path_error_mm"] = None
            summary["odometry_camera_path_note"] = str(exc)
    if GT_BODY_TOPIC in _topics(bag):
        from gm_eval.score import ScoreError, load_estimate, load_ground_truth, score_run

        try:
            res = score_run(load_ground_truth(bag), load_estimate(out))
            summary["scores"] = {k: (None if not math.isfinite(v) else float(v)) for k, v in res.metric_values().items()}
            summary["score_notes"] = list(res.notes)
        except ScoreError as exc:
            summary["score_notes"] = [str(exc)]
    return summary


def _topics(bag: str) -> dict:
    with BagReader(bag) as r:
        return r.topics()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="gm-run", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--bag", required=True, help="input bag (PFST-style or gm-video2bag output)")
    ap.add_argument("--out", required=True, help="output bag folder (must not exist)")
    ap.add_argument("--mode", choices=MODES, default="cvae",
                    help="estimator mode: cvae (moving camera, default), static_unknown (thesis chapter 4) or "
                    "static_known (chapter 3: the camera is given; from the bag or --set camera_pose / focal_px)")
    ap.add_argument("--variant", default=None, help=f"mode cvae: one of {', '.join(VARIANTS)} (default "
                    f"{DEFAULT_VARIANT})")
    ap.add_argument("--detector", choices=("auto", "simulated", "blazepose"), default="auto")
    ap.add_argument("--set", action="append", default=[], metavar="PARAM=VALUE",
                    help="estimator node parameter (repeatable), e.g. --set iterations=40")
    ap.add_argument("--causal-focal", action="store_true",
                    help="variants with odometry: the estimator takes odometry's focal self-calibrations as they "
                         "are made, as on a live stream (default: one self-calibration over the whole bag, made "
                         "before the graph starts, from the first window on)")
    ap.add_argument("--log-dir", help="node logs (default: OUT.logs)")
    ap.add_argument("--json", help="also write the summary here")
    args = ap.parse_args(argv)
    if "ROS_DOMAIN_ID" not in os.environ:
        # A private DDS domain per run: two graphs on one machine (or a live camera in domain 0) must
        # not exchange images or estimates. An explicit ROS_DOMAIN_ID is respected.
        os.environ["ROS_DOMAIN_ID"] = str(PRIVATE_DOMAIN_FIRST + os.getpid() % PRIVATE_DOMAIN_COUNT)
    monitor = None
    try:
        if Path(args.out).exists():
            raise RunError(f"{args.out}: exists already")
        if args.mode != "cvae" and args.variant is not None:
            raise RunError(f"--variant applies to mode cvae only, not to --mode {args.mode}")
        variant = (args.variant or DEFAULT_VARIANT) if args.mode == "cvae" else None
        params, camera = _parse_sets(args.set), None
        if args.mode == "static_known":
            params, camera = known_camera_params(args.bag, params)
        t0 = time.monotonic()
        focal_prior = None
        if not args.causal_focal and uses_focal_prior(variant, params):
            params, focal_prior = whole_bag_focal_params(args.bag, params)
        spec = build_graph(args.bag, args.out, variant, args.detector, params, mode=args.mode)
        settled = None
        if variant != "odometry":
            monitor = EstimateMonitor(_topics(args.bag)[IMAGE_TOPIC].count)
            settled = monitor.settled
        log_dir = args.log_dir or args.out.rstrip("/") + ".logs"
        code = GraphRunner(spec, log_dir=log_dir, settled=settled, settle_timeout_s=SETTLE_TIMEOUT_S).run()
        wall = time.monotonic() - t0
        if code != 0:
            raise RunError(f"a node failed; see {log_dir}")
        summary = summarize(args.bag, args.out)
        summary["mode"] = args.mode
        summary["variant"] = variant
        summary["focal_prior"] = focal_prior
        if camera is not None:  # static_known: say that the camera was given, and from where
            summary["camera"] = "given"
            summary["camera_given"] = camera
            summary["given_vfov_deg"] = summary.pop("estimated_vfov_deg", None)
        summary["wall_s"] = round(wall, 2)
    except (RunError, BagError) as exc:
        print(f"gm-run: error: {exc}", file=sys.stderr)
        return 2
    finally:
        if monitor is not None:
            monitor.close()
    print(json.dumps(summary, indent=2, default=lambda x: None if isinstance(x, float) and math.isnan(x) else x))
    if args.json:
        Path(args.json).write_text(json.dumps(summary, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
