#!/usr/bin/env python3
"""Rotation bias and drift of the odometry on PFST-style bags, split by the model each pair got (F / H).

The median per-pair error of ``bench_odometry.py`` hides a bias: on a camera that translates (handheld,
followed walker) the pairs explained by a homography read part of the camera's translation as rotation.
This runs ``VisualOdometry`` (unbiased, as the odometry node does) over each bag's images and compares
every consecutive pair's rotation with the bag's ``/gt/camera_pose``:

* per model: pairs, the mean signed error as a rotation vector about the camera's x (pitch), y (yaw) and
  z (roll) axes in deg/frame, the median error, and the correlation of the x error with the camera's
  vertical step (camera y, down) in that pair;
* the chained rotation's error after the whole bag (consecutive pairs multiplied up; invalid and static
  pairs count as no rotation).

The odometry runs at the bag's true focal (its CameraInfo), so a focal error does not mix in.

    .venv/bin/python bench/odometry/rotation_drift.py --bag BAG [--bag BAG ...] [--out FILE.md]

Prints a Markdown table and, with --out, writes it and a JSON of the same numbers beside it.
"""
import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import json  # noqa: E402
from pathlib import Path  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from gm_detect.bag import BagReader  # noqa: E402
from gm_estimator.geometry import pose_to_matrix  # noqa: E402
from gm_eval.offline import IMAGE_TOPIC  # noqa: E402
from gm_eval.score import CAMERA_INFO_TOPIC, GT_CAMERA_TOPIC  # noqa: E402
from gm_odometry.image_decode import decode_compressed  # noqa: E402
from gm_odometry.model_selection import MODEL_FUNDAMENTAL, MODEL_HOMOGRAPHY, MODEL_NAMES  # noqa: E402
from gm_odometry.biased_ransac import RansacParams  # noqa: E402
from gm_odometry.features import DEFAULT_MIN_CONTRAST_RANGE, FeatureParams  # noqa: E402
from gm_odometry.odometry import OdometryParams, VisualOdometry  # noqa: E402
from gm_odometry.wide_rotation import DEFAULT_ROTATION_SPAN, DEFAULT_WIDE_MODEL, WIDE_MODELS  # noqa: E402

MODELS = (MODEL_FUNDAMENTAL, MODEL_HOMOGRAPHY)
MIN_PAIRS_FOR_CORRELATION = 5


def ground_truth_poses(bag: str) -> tuple[np.ndarray, np.ndarray]:
    """(T, 3, 3) R_wc and (T, 3) camera centres [m] of /gt/camera_pose, in message order (one per frame)."""
    with BagReader(bag) as r:
        r.require([GT_CAMERA_TOPIC])
        T = np.array([pose_to_matrix(m.pose) for _, _, m in r.messages([GT_CAMERA_TOPIC])])
    return T[:, :3, :3], T[:, :3, 3]


def true_focal_px(bag: str) -> float:
    """fy of the bag's first CameraInfo: the odometry runs at the true focal, so the errors below are the
    models' own and not a focal error's."""
    with BagReader(bag) as r:
        r.require([CAMERA_INFO_TOPIC])
        for _, _, m in r.messages([CAMERA_INFO_TOPIC]):
            return float(m.k[4])
    raise ValueError(f"{bag}: no {CAMERA_INFO_TOPIC} message")


def rotation_vector_deg(R: np.ndarray) -> np.ndarray:
    """(3, 3) rotation -> (3,) axis * angle [deg]."""
    rv, _ = cv2.Rodrigues(np.asarray(R, dtype=np.float64))
    return np.degrees(rv.ravel())


def bag_rotation_errors(bag: str, rotation_span: int = DEFAULT_ROTATION_SPAN,
                        wide_model: str = DEFAULT_WIDE_MODEL, planar_homography: bool = False,
                        min_contrast_range: float = DEFAULT_MIN_CONTRAST_RANGE) -> dict:
    """Per-pair rotation errors of the unbiased odometry on one bag (module docstring); rotation_span and
    wide_model as OdometryParams (span 1: consecutive pairs only, the odometry before the twelfth session),
    planar_homography as RansacParams, min_contrast_range as FeatureParams."""
    R_wc, centres = ground_truth_poses(bag)
    vo = VisualOdometry(OdometryParams(rotation_span=rotation_span, wide_model=wide_model,
                                       ransac=RansacParams(planar_homography=planar_homography),
                                       features=FeatureParams(min_contrast_range=min_contrast_range)))
    vo.set_focal(true_focal_px(bag))
    pairs = []
    with BagReader(bag) as r:
        r.require([IMAGE_TOPIC])
        for k, (_, _, msg) in enumerate(r.messages([IMAGE_TOPIC])):
            d = vo.process(k, k, decode_compressed(msg))
            if d is not None and d.frame_index_b == d.frame_index_a + 1 and d.frame_index_b < len(R_wc):
                pairs.append(d)
    chained = np.eye(3)
    rows = []
    for d in pairs:
        a, b = d.frame_index_a, d.frame_index_b
        R_true = R_wc[b].T @ R_wc[a]  # R_ba: p_b = R_ba p_a
        rotates = d.valid and d.model in MODELS
        R_odo = np.asarray(d.R) if rotates else np.eye(3)
        chained = R_odo @ chained
        if rotates:
            err = rotation_vector_deg(R_odo @ R_true.T)
            step_cam = R_wc[a].T @ (centres[b] - centres[a])  # camera a's axes: x right, y down, z forward
            rows.append((d.model, err, step_cam))
    # the chain runs from frame 0 to the last pair's second frame (a frame without a delta adds no rotation)
    last = pairs[-1].frame_index_b if pairs else 0
    drift = float(np.linalg.norm(rotation_vector_deg(chained @ (R_wc[last].T @ R_wc[0]).T))) if pairs else float("nan")
    out = {"bag": bag, "pairs": len(pairs), "frames": last + 1, "chained_error_deg": drift, "models": {}}
    for model in MODELS:
        sel = [(e, s) for m, e, s in rows if m == model]
        if not sel:
            continue
        E = np.array([e for e, _ in sel])
        S = np.array([s for _, s in sel])
        corr = (float(np.corrcoef(E[:, 0], S[:, 1])[0, 1])
                if len(sel) >= MIN_PAIRS_FOR_CORRELATION and S[:, 1].std() > 0 and E[:, 0].std() > 0 else float("nan"))
        out["models"][MODEL_NAMES[model]] = {
            "pairs": len(sel), "mean_error_deg_per_frame": E.mean(0).tolist(),
            "median_error_deg": float(np.median(np.linalg.norm(E, axis=1))),
            "corr_pitch_error_vertical_step": corr}
    return out


def markdown(results: list[dict]) -> str:
    lines = ["| bag | frames | model | pairs | mean error x / y / z (deg/frame) | median error (deg) | "
             "corr(x error, vertical step) | chained error over the bag (deg) |",
             "|---|---|---|---|---|---|---|---|"]
    for res in results:
        name = Path(res["bag"]).name
        for model, s in res["models"].items():
            mean = " / ".join(f"{v:+.3f}" for v in s["mean_error_deg_per_frame"])
            lines.append(f"| {name} | {res['frames']} | {model} | {s['pairs']} | {mean} | {s['median_error_deg']:.3f} | "
                         f"{s['corr_pitch_error_vertical_step']:+.2f} | {res['chained_error_deg']:.1f} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--bag", action="append", required=True, help="PFST-style bag with images and /gt/camera_pose")
    ap.add_argument("--out", default=None, help="write the table here (and FILE.json)")
    ap.add_argument("--rotation-span", type=int, default=DEFAULT_ROTATION_SPAN,
                    help="frames between the frames of the wide pair blended into each rotation (1 = off)")
    ap.add_argument("--wide-model", default=DEFAULT_WIDE_MODEL, choices=WIDE_MODELS,
                    help="which model of the wide pair gives its rotation (gm_odometry.wide_rotation)")
    ap.add_argument("--planar-homography", action="store_true",
                    help="read homographies that are not rotations as the floor seen by a translating camera")
    ap.add_argument("--min-contrast-range", type=float, default=DEFAULT_MIN_CONTRAST_RANGE,
                    help="gain frames whose intensity range is below this (DN) before SIFT (0 = off)")
    a = ap.parse_args(argv)
    cv2.setNumThreads(1)
    results = [bag_rotation_errors(b, a.rotation_span, a.wide_model, a.planar_homography, a.min_contrast_range)
               for b in a.bag]
    table = markdown(results)
    print(table)
    if a.out:
        out = Path(a.out)
        out.parent.mkdir(parents=True, exist_ok=True)
        cmd = (f"python bench/odometry/rotation_drift.py --rotation-span {a.rotation_span} --wide-model {a.wide_model} "
               + ("--planar-homography " if a.planar_homography else "")
               + f"--min-contrast-range {a.min_contrast_range:g} " + " ".join(f"--bag {b}" for b in a.bag))
        out.write_text(f"`{cmd}`\n\n{table}\n")
        out.with_suffix(".json").write_text(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
