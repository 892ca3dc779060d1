"""`gm-run`: run the gm graph on a bag and record every output topic.

    gm-run --bag IN --out OUT [--variant odometry] [--detector auto|simulated|blazepose]

Starts (as child processes, through gm-graph's runner) a recorder for the outputs, the
detector (the simulated one for PFST-style bags that carry /gt/body — it says so in its
output's `detector` field — or BlazePose for camera bags), the odometry node, and the player,
paced so no node is flooded. When the bag has played, the nodes are stopped in order and the
recorder closes OUT. A summary of what flowed is printed (and, with ground truth in the bag,
the camera path error of the odometry path, thesis 5.6.1).

Variants (thesis table 5.1): `odometry` (SIFT + RANSAC alone, camera path only). The cVAE
variants `fixed_ground`, `cvae`, `cvae_spe`, `cvae_ransac`, `complete` need the estimator node,
which is not in this build yet: asking for them is an error, never a silent substitute.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

from gm_detect.bag import BagError, BagReader
from gm_eval.graph import GraphRunner, GraphSpec, NodeSpec
from gm_estimator.geometry import quat_to_matrix

VARIANTS_AVAILABLE = ("odometry",)
VARIANTS_PLANNED = ("fixed_ground", "cvae", "cvae_spe", "cvae_ransac", "complete")
IMAGE_TOPIC = "/camera/image/compressed"
GT_BODY_TOPIC = "/gt/body"
GT_CAMERA_TOPIC = "/gt/camera_pose"
OUTPUT_TOPICS = {
    "/detections/keypoints2d": "gm_msgs/msg/Keypoints2D",
    "/detections/pose3d": "gm_msgs/msg/LocalPose3D",
    "/odometry/delta": "gm_msgs/msg/CameraDelta",
}
PACE_MAX_AHEAD = 8  # frames the player may run ahead of the odometry
MODEL_NAMES = {0: "invalid", 1: "fundamental", 2: "homography", 3: "static"}


class RunError(RuntimeError):
    pass


def build_graph(bag: str, out: str, variant: str, detector: str) -> GraphSpec:
    if variant in VARIANTS_PLANNED:
        raise RunError(f"variant {variant!r} needs the estimator node, which this build does not have yet "
                       f"(available: {', '.join(VARIANTS_AVAILABLE)})")
    if variant not in VARIANTS_AVAILABLE:
        raise RunError(f"unknown variant {variant!r} (available: {', '.join(VARIANTS_AVAILABLE)})")
    with BagReader(bag) as r:
        topics = r.topics()
    if IMAGE_TOPIC not in topics:
        raise RunError(f"{bag}: no {IMAGE_TOPIC} topic (bag has {', '.join(sorted(topics))})")
    if detector == "auto":
        detector = "simulated" if GT_BODY_TOPIC in topics else "blazepose"
    if detector == "simulated" and GT_BODY_TOPIC not in topics:
        raise RunError(f"{bag}: the simulated detector needs {GT_BODY_TOPIC} (ground truth); use --detector blazepose")
    if detector == "simulated":
        det = NodeSpec("gm_simulated_detector", "gm_detect.simulated_detector_node", {})
        played = [IMAGE_TOPIC, GT_BODY_TOPIC, GT_CAMERA_TOPIC, "/camera/camera_info"]
    else:
        det = NodeSpec("gm_pose_detector", "gm_detect.pose_detector_node",
                       {"mode": "bag", "compressed_topic": IMAGE_TOPIC})
        played = [IMAGE_TOPIC]
    recorder = NodeSpec("gm_recorder", "gm_eval.recorder", {
        "bag": out, "topics": list(OUTPUT_TOPICS),
        "types": [f"{t}={m}" for t, m in OUTPUT_TOPICS.items()]})
    odometry = NodeSpec("gm_odometry", "gm_odometry.node", {"compressed_topic": IMAGE_TOPIC})
    player = NodeSpec("gm_player", "gm_eval.player", {
        "bag": bag, "topics": played, "rate": 0.0, "wait_for_subscribers_s": 30.0,
        "pace_topics": ["/odometry/delta"], "pace_source": IMAGE_TOPIC, "max_ahead": PACE_MAX_AHEAD})
    return GraphSpec([recorder, det, odometry, player], exit_when=["gm_player"], stop_delay_s=3.0)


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


def summarize(bag: str, out: str) -> dict:
    """What flowed, read back from OUT (and the camera path error when IN has ground truth)."""
    summary: dict = {"bag": bag, "out": out}
    deltas, kps = [], []
    with BagReader(out) as r:
        for topic, _, msg in r.messages():
            if topic == "/odometry/delta":
                deltas.append(msg)
            elif topic == "/detections/keypoints2d":
                kps.append(msg)
    summary["frames_with_detection"] = int(sum(bool(k.person_detected) for k in kps))
    summary["detection_messages"] = len(kps)
    summary["detector"] = kps[0].detector if kps else ""
    models = [MODEL_NAMES.get(int(d.model), "?") if d.valid else "invalid" for d in deltas]
    summary["odometry_pairs"] = {m: models.count(m) for m in MODEL_NAMES.values()}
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
    return summary


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="gm-run", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--bag", required=True, help="input bag (PFST-style or gm-video2bag output)")
    ap.add_argument("--out", required=True, help="output bag folder (must not exist)")
    ap.add_argument("--variant", default="odometry",
                    help=f"one of {', '.join(VARIANTS_AVAILABLE + VARIANTS_PLANNED)}")
    ap.add_argument("--detector", choices=("auto", "simulated", "blazepose"), default="auto")
    ap.add_argument("--log-dir", help="node logs (default: OUT.logs)")
    ap.add_argument("--json", help="also write the summary here")
    args = ap.parse_args(argv)
    try:
        if Path(args.out).exists():
            raise RunError(f"{args.out}: exists already")
        spec = build_graph(args.bag, args.out, args.variant, args.detector)
        code = GraphRunner(spec, log_dir=args.log_dir or args.out.rstrip("/") + ".logs").run()
        if code != 0:
            raise RunError(f"a node failed; see {args.log_dir or args.out.rstrip('/') + '.logs'}")
        summary = summarize(args.bag, args.out)
    except (RunError, BagError) as exc:
        print(f"gm-run: error: {exc}", file=sys.stderr)
        return 2
    print(json.dumps(summary, indent=2, default=lambda x: None if isinstance(x, float) and math.isnan(x) else x))
    if args.json:
        Path(args.json).write_text(json.dumps(summary, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
