"""`gm-estimate`: the whole estimator loop on a bag without ROS (same cores as the nodes).

    gm-estimate --bag IN --detections RUN --out OUT [--variant complete] [--set PARAM=VALUE ...] [--causal-focal]

Reads the images of IN (/camera/image/compressed) and the detections recorded in RUN (a gm-run output
with /detections/keypoints2d and /detections/pose3d; the detectors themselves stay nodes), runs
``VisualOdometry`` (unbiased pass per frame, biased re-runs on request, the estimator's focal adopted
as the odometry node does) and ``SlidingWindowEstimator`` in one process, and writes the estimates as
/estimator/global (gm_msgs/GlobalEstimate) plus /odometry/delta and /odometry/ground_plane into OUT, so gm-score and gm-report
read it like a gm-run output. A recorded bag is there as a whole, so first one odometry pass over all of it
self-calibrates the focal length that every window starts from (``--causal-focal``: the live order
instead). Deterministic for given inputs (no message timing involved), which is
what tuning and regression checks need; gm-run remains the product path.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import fields
from pathlib import Path
from typing import NamedTuple

import numpy as np
import yaml

from gm_detect.bag import BagError, BagReader, BagWriter, ns_from_stamp
from gm_estimator.estimator.config import EstimatorConfig, VARIANTS
from gm_estimator.estimator.observations import FrameObservation, OdometryDelta
from gm_estimator.estimator.sliding import BiasRequest, SlidingWindowEstimator
from gm_estimator.geometry import make_pose

IMAGE_TOPIC = "/camera/image/compressed"
KEYPOINTS_TOPIC = "/detections/keypoints2d"
POSE_TOPIC = "/detections/pose3d"


class OfflineError(RuntimeError):
    pass


def load_detections(run: str) -> tuple[list[FrameObservation], str]:
    """FrameObservations (sorted by frame index) from a run bag, and the detector name."""
    from gm_estimator.estimator.ros_messages import frame_from_msgs

    kp, pose = {}, {}
    with BagReader(run) as r:
        r.require([KEYPOINTS_TOPIC, POSE_TOPIC])
        for topic, _, m in r.messages([KEYPOINTS_TOPIC, POSE_TOPIC]):
            (kp if topic == KEYPOINTS_TOPIC else pose).setdefault(int(m.frame_index), m)
    detector = next(iter(kp.values())).detector if kp else ""
    return [frame_from_msgs(kp[i], pose.get(i)) for i in sorted(kp)], detector


def _core_delta(d) -> OdometryDelta:
    return OdometryDelta(int(d.frame_index_a), int(d.frame_index_b), np.asarray(d.R), np.asarray(d.t), bool(d.valid),
                         bool(d.translation_known), int(d.model))


def refinement_summary(reports) -> dict:
    """Per-window means of the 5.5.2 loop (table 5.2's "iterations to converge"): odometry round trips,
    the share of windows whose paths agreed, Adam iterations and seconds per window; how many windows had the long
    first pass (cold, or a lost guess) and each window's guess miss (m). ``reports``: SlidingWindowEstimator.reports
    (WindowReport)."""
    if not reports:
        return {"refinements_per_window": None, "converged_fraction": None, "iterations_per_window": None,
                "seconds_per_window": None, "long_first_passes": 0, "guess_miss_m": []}
    n = len(reports)
    return {"refinements_per_window": round(sum(r.refinements for r in reports) / n, 2),
            "converged_fraction": round(sum(bool(r.converged) for r in reports) / n, 3),
            "iterations_per_window": round(sum(r.iterations for r in reports) / n, 1),
            "seconds_per_window": round(sum(r.seconds for r in reports) / n, 3),
            "long_first_passes": sum(bool(r.long_first_pass) for r in reports),
            "guess_miss_m": [round(float(r.guess_miss_m), 3) for r in reports]}


def usable_focal(fe) -> bool:
    """Pass a focal self-calibration to the estimator as a prior (its weight is 1 / rel_std^2, so an
    uncertain one pulls little), unless it is no estimate at all."""
    from gm_odometry.focal_tracker import usable_as_prior
    return usable_as_prior(fe)


def stream_odometry(params: dict | None = None):
    """A VisualOdometry set up as the odometry node's: the node's F cache for the self-calibration, then the
    OdometryParams overrides ``params`` (``--odometry-set``)."""
    from gm_odometry.focal_tracker import STREAM_CACHE_FUNDAMENTALS
    from gm_odometry.odometry import OdometryParams, VisualOdometry

    return VisualOdometry(OdometryParams(**{"cache_fundamentals": STREAM_CACHE_FUNDAMENTALS, **(params or {})}))


class OfflineOdometry:
    """VisualOdometry driven like the odometry node: unbiased per frame, biased re-runs on request."""

    def __init__(self, adopt_focal: bool = True, self_calibrate: bool = True, params: dict | None = None):
        """params: OdometryParams fields to override (e.g. rotation_span), as the node's parameters."""
        from gm_odometry.focal_tracker import FocalTracker

        self.vo = stream_odometry(params)
        self.focal = FocalTracker(self.vo) if self_calibrate else None
        self.adopt_focal = adopt_focal
        self.unbiased = []
        self.focal_estimates = []

    def process(self, frame_index: int, stamp_ns: int, image_gray: np.ndarray):
        """Unbiased delta of this frame (or None) and a new focal estimate (or None)."""
        d = self.vo.process(frame_index, stamp_ns, image_gray)
        if d is not None:
            self.unbiased.append(d)
        fe = self.focal.after_frame(frame_index) if self.focal is not None else None
        if fe is not None:
            self.focal_estimates.append((int(frame_index), fe))
        return d, fe

    def request(self, req: BiasRequest):
        """The estimator's bias request answered as the odometry node answers a BiasTarget."""
        from gm_odometry.odometry import answer_bias_target

        poses = np.stack([make_pose(R, c) for R, c in zip(req.R_wc, req.centre)])
        out = answer_bias_target(self.vo, req.frame_indices.tolist(), poses, req.bias_weight, req.focal_px,
                                 req.window_id, req.iteration, adopt_focal=self.adopt_focal,
                                 own_focal_well_posed=self.focal is not None and self.focal.well_posed)
        return [_core_delta(d) for d in out]


def bag_images(bag: str, progress: bool, desc: str):
    """(frame index, stamp ns, CompressedImage) of every IMAGE_TOPIC message of a bag, in bag order, with a
    progress bar named ``desc`` when ``progress``; the bag must have the topic (BagError otherwise)."""
    with BagReader(bag) as r:
        r.require([IMAGE_TOPIC])
        it = r.messages([IMAGE_TOPIC])
        if progress:
            from tqdm import tqdm
            it = tqdm(it, total=r.topics()[IMAGE_TOPIC].count, desc=desc, unit="frame")
        for k, (_, _, msg) in enumerate(it):
            yield k, ns_from_stamp(msg.header.stamp), msg


def whole_bag_focal(bag: str, odometry_params: dict | None = None, progress: bool = True):
    """Odometry's focal self-calibration over every frame of a recorded bag, or None where it gives no usable
    prior. An odometry of its own (its state is not the estimator run's) that decodes, describes and pairs only
    the frames of the self-calibration pairs (``FocalTracker.uses_frame``: every second frame) and makes no
    deltas. The full odometry took ~0.06 s per frame here (8.6 s of a 62 s gm-estimate run on a 151-frame dev
    bag, cProfile, seventeenth session)."""
    from gm_odometry.focal_tracker import FocalTracker
    from gm_odometry.image_decode import decode_compressed

    vo = stream_odometry(odometry_params)
    tracker = FocalTracker(vo)
    for k, stamp_ns, msg in bag_images(bag, progress, "gm-estimate focal pass"):
        if tracker.uses_frame(k):
            vo.add_features(k, stamp_ns, decode_compressed(msg))
        tracker.after_frame(k)
    fe = tracker.estimate_now()  # the last frames after the tracker's last periodic update count too
    return fe if usable_focal(fe) else None


def focal_prior_summary(fe) -> dict:
    """What gm-estimate and gm-run report of a whole-bag focal prior: focal_px, rel_std, pairs."""
    return {"focal_px": float(fe.focal_px), "rel_std": float(fe.rel_std), "pairs": int(fe.pairs_used)}


class OfflineResult(NamedTuple):
    """What :func:`estimate_bag` returns."""

    estimates: list      # FrameEstimate per frame
    reports: list        # WindowReport per window
    deltas: list         # the unbiased odometry Deltas
    detector: str        # the detections' detector name
    focal_prior: dict | None  # the whole-bag self-calibration every window started from (focal_lookahead), or None


def estimate_bag(bag: str, run: str, config: EstimatorConfig, weights: str | None = None, progress: bool = True,
                 odometry_params: dict | None = None, focal_lookahead: bool = True) -> OfflineResult:
    """Run odometry + estimator over a bag. odometry_params: OdometryParams overrides (``--odometry-set``).

    focal_lookahead: a recorded bag is there as a whole, so the estimator's focal prior is odometry's
    self-calibration over all of it from the first window on (short clips otherwise start their first windows
    from a few pairs or from ``initial_vfov_deg``: m8, 3 s at 115 deg, had its first estimate at frame 89 and
    kept a FoV 26.6 deg off). False: the live graph's order, each frame seeing the estimates made so far."""
    import torch
    from gm_estimator.cvae.rollout import load_pretrained
    from gm_odometry.image_decode import decode_compressed

    torch.set_num_threads(1)
    frames, detector = load_detections(run)
    by_index = {f.frame_index: f for f in frames}
    # A known focal (``focal_px``, from CameraInfo) is the odometry's too, and it neither self-calibrates nor
    # needs the whole-bag pass: as the odometry node with known_intrinsics.
    known = config.focal_px > 0
    odo = OfflineOdometry(self_calibrate=not known, params=odometry_params) if config.use_odometry else None
    out = []
    est = SlidingWindowEstimator(load_pretrained(weights, config.fixed_ground), config, odo.request if odo else None, out.append)
    if known and odo is not None:
        odo.vo.set_focal(config.focal_px)
    ahead = (whole_bag_focal(bag, odometry_params, progress)
             if odo is not None and focal_lookahead and not known else None)
    if ahead is not None:
        est.set_focal_prior(ahead.focal_px, ahead.rel_std, ahead.pairs_used)
        odo.vo.set_focal(ahead.focal_px)  # odometry's E and R-from-H need it too, from the first pair on
    for k, stamp_ns, msg in bag_images(bag, progress, "gm-estimate"):
        if odo is not None:
            d, fe = odo.process(k, stamp_ns, decode_compressed(msg))
            if d is not None:
                est.add_delta(_core_delta(d))
                if d.ground is not None and d.ground.valid:
                    est.add_ground_up(d.frame_index_b, d.ground.up, d.focal_px)
            # the whole bag's estimate rests on at least the pairs of any partial one
            if fe is not None and ahead is None and usable_focal(fe):
                est.set_focal_prior(fe.focal_px, fe.rel_std, fe.pairs_used)
        if k in by_index:
            est.add_frame(by_index[k])
    est.finish()
    prior = None if ahead is None else focal_prior_summary(ahead)
    return OfflineResult(out, est.reports, odo.unbiased if odo else [], detector, prior)


def write_estimates(path: str, estimates, deltas, variant: str, detector: str) -> None:
    """rclpy messages (the node's own converters) serialised to CDR, as the recorder stores them."""
    from rclpy.serialization import serialize_message

    from gm_estimator.estimator.ros_messages import global_estimate_msg
    from gm_odometry.node import delta_to_msg, ground_plane_msg

    with BagWriter(path) as w:
        w.add_topic("/estimator/global", "gm_msgs/msg/GlobalEstimate")
        for e in estimates:
            m = global_estimate_msg(e, mode="cvae", variant=variant, detector=detector)
            w.write_raw("/estimator/global", "gm_msgs/msg/GlobalEstimate", serialize_message(m), int(e.stamp_ns))
        if deltas:
            w.add_topic("/odometry/delta", "gm_msgs/msg/CameraDelta")
            for d in deltas:
                w.write_raw("/odometry/delta", "gm_msgs/msg/CameraDelta", serialize_message(delta_to_msg(d, "camera")),
                            int(d.stamp_b))
            grounds = [d for d in deltas if d.ground is not None]
            if grounds:
                w.add_topic("/odometry/ground_plane", "gm_msgs/msg/GroundPlane")
                for d in grounds:
                    w.write_raw("/odometry/ground_plane", "gm_msgs/msg/GroundPlane",
                                serialize_message(ground_plane_msg(d, "camera")), int(d.stamp_b))


def _config(variant: str, sets) -> EstimatorConfig:
    names = {f.name for f in fields(EstimatorConfig)}
    kw = {}
    for item in sets or ():
        if "=" not in item:
            raise OfflineError(f"--set {item!r}: expected PARAM=VALUE")
        k, v = item.split("=", 1)
        if k not in names:
            raise OfflineError(f"--set {k}: not an estimator parameter (one of {', '.join(sorted(names))})")
        kw[k] = yaml.safe_load(v)
    try:
        return EstimatorConfig.for_variant(variant, **kw)
    except (TypeError, ValueError) as exc:
        raise OfflineError(str(exc)) from exc


ODOMETRY_SETTABLE = ("rotation_span", "wide_weight", "max_disagreement_deg", "wide_model", "planar_homography",
                     "min_contrast_range")
"""OdometryParams fields ``--odometry-set`` may override (the odometry node's parameters of the same names;
the fields of ODOMETRY_NESTED live in a sub-parameter of OdometryParams)."""
ODOMETRY_NESTED = {"planar_homography": "ransac", "min_contrast_range": "features"}
"""Settable fields that belong to a sub-parameter of OdometryParams: field -> that sub-parameter's name."""


def _odometry_params(sets) -> dict:
    import dataclasses

    from gm_odometry.odometry import OdometryParams

    kw = {}
    for item in sets or ():
        k, eq, v = item.partition("=")
        if not eq:
            raise OfflineError(f"--odometry-set {item!r}: expected PARAM=VALUE")
        if k not in ODOMETRY_SETTABLE:
            raise OfflineError(f"--odometry-set {k}: not settable (one of {', '.join(ODOMETRY_SETTABLE)})")
        kw[k] = yaml.safe_load(v)
    defaults = OdometryParams()
    try:
        for sub in set(ODOMETRY_NESTED.values()):
            fields = {k: kw.pop(k) for k, owner in ODOMETRY_NESTED.items() if owner == sub and k in kw}
            if fields:
                kw[sub] = dataclasses.replace(getattr(defaults, sub), **fields)
        OdometryParams(**kw)
    except (TypeError, ValueError) as exc:
        raise OfflineError(f"--odometry-set: {exc}") from exc
    return kw


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="gm-estimate", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--bag", required=True, help="input bag with /camera/image/compressed")
    ap.add_argument("--detections", required=True, help="gm-run output bag with the detections of that input")
    ap.add_argument("--out", required=True, help="output bag (must not exist)")
    ap.add_argument("--variant", default="complete", choices=tuple(VARIANTS))
    ap.add_argument("--set", action="append", default=[], metavar="PARAM=VALUE", help="estimator parameter")
    ap.add_argument("--odometry-set", action="append", default=[], metavar="PARAM=VALUE",
                    help=f"odometry parameter, one of {', '.join(ODOMETRY_SETTABLE)} "
                         "(e.g. rotation_span=1: consecutive pairs only)")
    ap.add_argument("--weights", help="cVAE weights (default: shipped)")
    ap.add_argument("--causal-focal", action="store_true",
                    help="hand the estimator odometry's focal self-calibrations as they are made, frame by frame, "
                         "as the live graph does (default: one self-calibration over the whole bag, from the first "
                         "window on)")
    ap.add_argument("--json", help="write a summary (and scores, with ground truth) here")
    ap.add_argument("--no-progress", action="store_true")
    args = ap.parse_args(argv)
    try:
        if Path(args.out).exists():
            raise OfflineError(f"{args.out}: exists already")
        cfg = _config(args.variant, args.set)
        odometry_params = _odometry_params(args.odometry_set)
        t0 = time.perf_counter()
        est, reports, deltas, detector, focal_prior = estimate_bag(
            args.bag, args.detections, cfg, args.weights, not args.no_progress, odometry_params,
            focal_lookahead=not args.causal_focal)
        wall = time.perf_counter() - t0
        write_estimates(args.out, est, deltas, args.variant, detector)
        summary = {"bag": args.bag, "variant": args.variant, "frames": len(est), "windows": len(reports),
                   "wall_s": round(wall, 2), "optimiser_s": round(sum(r.seconds for r in reports), 2),
                   "focal_lookahead": not args.causal_focal, "focal_prior": focal_prior,
                   **refinement_summary(reports)}
        with BagReader(args.bag) as r:
            has_gt = "/gt/body" in r.topics()
        if has_gt:
            from gm_eval.score import load_estimate, load_ground_truth, score_run
            res = score_run(load_ground_truth(args.bag), load_estimate(args.out))
            summary["scores"] = {k: float(v) for k, v in res.metric_values().items()}
    except (OfflineError, BagError, FileNotFoundError) as exc:
        print(f"gm-estimate: error: {exc}", file=sys.stderr)
        return 2
    print(json.dumps(summary, indent=2))
    if args.json:
        Path(args.json).write_text(json.dumps(summary, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
