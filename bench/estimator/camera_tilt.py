"""Diagnostic: how far the estimated camera is tilted from the true one, window by window.

    python bench/estimator/camera_tilt.py --root DIR --tags TAG[,TAG...] [--variant complete] [--windows]
        [--out FILE.md]

DIR is a ``dev_set.py`` folder (DIR/bags/NAME, DIR/runs/NAME.VARIANT.TAG). For each run, on every frame that has
both a true camera pose and a final estimate:

* pitch error: elevation of the optical axis above the horizontal, estimate minus truth, degrees (positive: the
  estimate looks more upward than the real camera did);
* roll error: elevation of the camera's x axis, estimate minus truth, degrees;
* pelvis-above-camera error: (pelvis z - camera z), estimate minus truth, mm. The subject's image position fixes
  the pelvis ray in the camera, so at distance d a pitch error e moves the pelvis by about d * e vertically; this
  is how a tilted camera shows in the subject's height.

* body lean along the view, truth and estimate, degrees: the lean of the ankles' midpoint -> neck line towards the
  camera's horizontal viewing direction (positive: leaning away from the camera). Tilting camera and body together
  changes no observation, so a posture prior sets this gauge (``w_upright``); where the estimate's lean differs
  from the truth's, the camera's pitch error follows.

No alignment is needed: the angles are against world z, which the estimate and the truth share (z up).
``--windows`` adds one row per estimator window (the ``window_id`` of the estimates) for each run.

Twenty-fourth session: on mocap_dev the worst bags were tilted by 2-4 deg (md14, 03_03: +2.5 deg over the whole
run; md6, 12_02: +0.6 and +1.0 deg in windows 1-2, then +2.9 to +3.5 deg from window 3 on), against 0.3 deg on
md1 (mean |pitch error|). Twenty-fifth session: over the mocap_dev runs the pitch error correlates with this body-lean error
at r = -0.92 (``upright_axis`` trunk) and -0.96 (``ankles_neck``); the line under each table gives r.
"""
from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

from error_split import _rotation, emit, final_estimates, table, tagged_runs, true_camera_rotations
from gm_estimator.body.topology import JOINT_INDEX
from gm_eval.score import load_estimate, load_ground_truth

M_TO_MM = 1000.0
OPTICAL_AXIS = np.array([0.0, 0.0, 1.0])
"""The camera's optical axis in its own (OpenCV) frame."""
CAMERA_X_AXIS = np.array([1.0, 0.0, 0.0])
"""The camera's x axis (image right) in its own frame: its elevation is the roll."""
ANKLES = (JOINT_INDEX["left_ankle"], JOINT_INDEX["right_ankle"])
NECK = JOINT_INDEX["neck"]


def elevation_deg(R_wc: np.ndarray, axis: np.ndarray) -> float:
    """Elevation (deg) above the world's horizontal plane (z up) of a camera ``axis`` under orientation R_wc."""
    v = R_wc @ axis
    return math.degrees(math.asin(float(np.clip(v[2], -1.0, 1.0))))


def lean_along_view_deg(R_wc: np.ndarray, joints: np.ndarray) -> float:
    """Lean (deg) of the ankles' midpoint -> neck line of ``joints`` (24, 3) towards the horizontal viewing
    direction of a camera with orientation R_wc (3, 3); positive: away from the camera."""
    view = R_wc @ OPTICAL_AXIS
    view = np.array([view[0], view[1], 0.0]) / max(float(np.hypot(view[0], view[1])), 1e-9)
    axis = joints[NECK] - joints[list(ANKLES)].mean(0)
    return math.degrees(math.atan2(float(axis @ view), float(axis[2])))


def estimated_camera_rotations(run: Path) -> dict[int, tuple[np.ndarray, int]]:
    """frame index -> (R_wc (3, 3), window id) of each frame's final estimate."""
    return final_estimates(run, lambda msg: (_rotation(msg.camera_pose.orientation), int(msg.window_id)))


def tilt_frames(bag: Path, run: Path) -> dict[str, np.ndarray]:
    """Per-frame arrays over the frames both have: index, window, pitch_err / roll_err (deg), height_err (mm)."""
    truth, est = true_camera_rotations(bag), estimated_camera_rotations(run)
    gt, e = load_ground_truth(bag), load_estimate(run)
    gt_row = {int(f): i for i, f in enumerate(gt.frame_index)}
    e_row = {int(f): i for i, f in enumerate(e.frame_index)}
    frames = sorted(set(truth) & set(est) & set(gt_row) & set(e_row))
    if not frames:
        raise SystemExit(f"{run}: no frame with both a true camera pose and an estimate")
    pitch = [elevation_deg(est[k][0], OPTICAL_AXIS) - elevation_deg(truth[k], OPTICAL_AXIS) for k in frames]
    roll = [elevation_deg(est[k][0], CAMERA_X_AXIS) - elevation_deg(truth[k], CAMERA_X_AXIS) for k in frames]
    g, i = [gt_row[k] for k in frames], [e_row[k] for k in frames]
    height = ((e.root[i, 2] - e.camera_centres[i, 2]) - (gt.root[g, 2] - gt.camera_centres[g, 2])) * M_TO_MM
    lean_true = [lean_along_view_deg(truth[k], gt.joints[gt_row[k]]) for k in frames]
    lean_est = [lean_along_view_deg(est[k][0], e.joints[e_row[k]]) for k in frames]
    return {"index": np.array(frames), "window": np.array([est[k][1] for k in frames]),
            "pitch_err": np.array(pitch), "roll_err": np.array(roll), "height_err": height,
            "lean_true": np.array(lean_true), "lean_est": np.array(lean_est)}


def summary(f: dict[str, np.ndarray]) -> dict[str, float]:
    """Means of one run's (or one window's) tilt_frames."""
    return {"frames": float(len(f["index"])), "pitch": float(f["pitch_err"].mean()),
            "pitch_abs": float(np.abs(f["pitch_err"]).mean()), "roll_abs": float(np.abs(f["roll_err"]).mean()),
            "height": float(np.nanmean(f["height_err"])), "height_abs": float(np.nanmean(np.abs(f["height_err"]))),
            "lean_true": float(f["lean_true"].mean()), "lean_est": float(f["lean_est"].mean())}


COLUMNS = (("frames", "frames"), ("pitch", "pitch err deg"), ("pitch_abs", "|pitch err| deg"),
           ("roll_abs", "|roll err| deg"), ("height", "pelvis-above-camera err mm"),
           ("height_abs", "|pelvis-above-camera err| mm"), ("lean_true", "true lean deg"),
           ("lean_est", "est lean deg"))


def pitch_lean_correlation(runs: dict[str, dict[str, float]]) -> float:
    """Correlation over runs (summary() rows) of the mean pitch error with the mean lean error (est - true);
    NaN for fewer than 3 runs."""
    if len(runs) < 3:
        return float("nan")
    pitch = [r["pitch"] for r in runs.values()]
    lean = [r["lean_est"] - r["lean_true"] for r in runs.values()]
    return float(np.corrcoef(pitch, lean)[0, 1])


def per_window(f: dict[str, np.ndarray]) -> dict[str, dict[str, float]]:
    """summary() of each window's frames, keyed "window N"."""
    out = {}
    for w in sorted(set(f["window"].tolist())):
        m = f["window"] == w
        out[f"window {w}"] = summary({k: v[m] for k, v in f.items()})
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--root", required=True, help="dev_set.py folder (bags/ and runs/)")
    ap.add_argument("--tags", required=True, help="comma-separated run tags (dev_set.py --tag)")
    ap.add_argument("--variant", default="complete")
    ap.add_argument("--windows", action="store_true", help="also one table per run, one row per window")
    ap.add_argument("--out", default=None, help="also write the tables to this Markdown file")
    a = ap.parse_args(argv)
    root = Path(a.root)
    lines = [f"`python bench/estimator/camera_tilt.py --root {a.root} --tags {a.tags} --variant {a.variant}"
             + (" --windows" if a.windows else "") + "`", ""]
    for tag in a.tags.split(","):
        frames = {name: tilt_frames(bag, run) for name, (bag, run) in tagged_runs(root, a.variant, tag).items()}
        runs = {n: summary(f) for n, f in frames.items()}
        lines += [f"tag {tag}:", "", table(runs, COLUMNS, digits=2), "",
                  f"correlation of pitch error with lean error (est - true) over runs: "
                  f"{pitch_lean_correlation(runs):.2f}", ""]
        if a.windows:
            for name, f in frames.items():
                lines += [f"{name} ({tag}), per window:", "", table(per_window(f), COLUMNS, digits=2), ""]
    emit("\n".join(lines), a.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
