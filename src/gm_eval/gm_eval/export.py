"""`gm-export`: take the result away. The run's body motion as a BVH file (Blender, Maya, ...).

    gm-export --run OUT --bvh FILE [--units m|cm] [--fps F]

Reads the run's `/estimator/global` stream (per frame the `final` message, else the highest
iteration, else the last received; the same selection as gm-report) and writes its
`local_rotations`, `root_pose` position and `beta` with
`gm_estimator.body.bvh_export.write_bvh` (axes and channels are documented there: y up, the
body faces +Z; Blender imports it with File > Import > Motion Capture).

* The BVH has one fixed skeleton: rest offsets of `SkeletonModel` for the mean beta over the
  frames with a person, scaled to the stature that matches the published joints' bone lengths.
* Frames without a pose (no estimate, or a message without rotations) hold the nearest earlier
  pose (the first ones the nearest later pose), so the timeline keeps the video's timing.
* The frame rate is the run's (from the image stamps), or --fps.

After writing, the BVH's forward kinematics is compared with the published joints and the
largest difference is printed. Errors a user can cause print one line and exit 2.
"""
from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gm_detect.bag import BagError
from gm_estimator.body.bvh_export import UNIT_SCALE, BvhExportError, offsets_from_beta, write_bvh
from gm_estimator.body.procedural import forward_kinematics_np
from gm_estimator.body.skeleton import DEFAULT_HEIGHT_M
from gm_estimator.body.topology import NUM_JOINTS, PARENTS
from gm_eval.report import ReportError, RunEstimates, load_run

PROG = "gm-export"
M_TO_MM = 1000.0
HEIGHT_REL_TOL = 1e-3
"""Published bone lengths within this relative difference of the model's at 1.72 m: keep 1.72 m."""


@dataclass(frozen=True)
class ExportResult:
    """path written; frames; fps [Hz]; units; frames_filled (held from a neighbour); height_m of
    the skeleton; max_joint_error_mm: largest |BVH FK - published joint| over frames that had a
    pose (NaN if none had joints)."""

    path: Path
    frames: int
    fps: float
    units: str
    frames_filled: int
    height_m: float
    max_joint_error_mm: float


def _fill_nearest(valid: np.ndarray) -> np.ndarray:
    """(N,) bool -> (N,) index of the row each row takes its pose from: itself when valid, else the
    nearest earlier valid row, else the nearest later one."""
    idx = np.where(valid, np.arange(len(valid)), -1)
    idx = np.maximum.accumulate(idx)
    first = int(np.argmax(valid))
    idx[idx < 0] = first
    return idx


def _fit_height(run: RunEstimates, offsets_172: np.ndarray) -> float:
    """Stature [m] whose rest bone lengths match the published joints' (median ratio over
    frames with a person); the default 1.72 m when they agree within HEIGHT_REL_TOL."""
    rows = run.person & np.isfinite(run.joints).all(axis=(1, 2))
    if not rows.any():
        return DEFAULT_HEIGHT_M
    child = np.arange(1, NUM_JOINTS)
    parent = np.asarray(PARENTS[1:])
    published = np.linalg.norm(run.joints[rows][:, child] - run.joints[rows][:, parent], axis=-1).sum(axis=1)
    model = float(np.linalg.norm(offsets_172[1:], axis=-1).sum())
    ratio = float(np.median(published)) / model
    return DEFAULT_HEIGHT_M if abs(ratio - 1.0) < HEIGHT_REL_TOL else DEFAULT_HEIGHT_M * ratio


def export_run(run_path, bvh_path, units: str = "m", fps: float | None = None) -> ExportResult:
    """Write the run's motion as BVH. Raises BagError, ReportError or BvhExportError."""
    if units not in UNIT_SCALE:
        raise BvhExportError(f"units must be one of {', '.join(UNIT_SCALE)}, got {units!r}")
    run = load_run(run_path)
    has_pose = run.present & np.isfinite(run.local_rot).all(axis=(1, 2, 3)) & np.isfinite(run.root).all(axis=1)
    if not has_pose.any():
        raise ReportError(f"{run_path}: no /estimator/global message carries local_rotations and a root pose")
    src = _fill_nearest(has_pose)
    betas = run.beta[has_pose & run.person] if (has_pose & run.person).any() else run.beta[has_pose]
    betas = betas[np.isfinite(betas).all(axis=1)] if betas.shape[1] else betas
    if betas.shape[1] == 0 or len(betas) == 0:
        raise ReportError(f"{run_path}: the estimates carry no beta (body shape); cannot build the skeleton")
    beta = betas.mean(axis=0)
    height = _fit_height(run, offsets_from_beta(beta))
    offsets = offsets_from_beta(beta, height)
    local_rot, root = run.local_rot[src], run.root[src]
    rate = float(fps) if fps is not None else run.fps
    path = write_bvh(bvh_path, local_rot, root, offsets, fps=rate, units=units)
    joints, _ = forward_kinematics_np(offsets, local_rot, root)
    check = has_pose & np.isfinite(run.joints).all(axis=(1, 2))
    err = float(np.linalg.norm(joints[check] - run.joints[check], axis=-1).max() * M_TO_MM) if check.any() \
        else float("nan")
    return ExportResult(path=Path(path), frames=run.num_frames, fps=rate, units=units,
                        frames_filled=int((~has_pose).sum()), height_m=float(height), max_joint_error_mm=err)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog=PROG, description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--run", required=True, help="output bag of gm-run (holds /estimator/global)")
    ap.add_argument("--bvh", required=True, help="BVH file to write")
    ap.add_argument("--units", choices=tuple(UNIT_SCALE), default="m", help="length unit of the file (default m)")
    ap.add_argument("--fps", type=float, help="frame rate to write (default: the run's, from its stamps)")
    args = ap.parse_args(argv)
    if args.fps is not None and not args.fps > 0:
        print(f"{PROG}: error: --fps must be positive, got {args.fps}", file=sys.stderr)
        return 2
    try:
        res = export_run(args.run, args.bvh, args.units, args.fps)
    except (BagError, ReportError, BvhExportError, OSError) as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return 2
    filled = f", {res.frames_filled} frame(s) without a pose held from a neighbour" if res.frames_filled else ""
    print(f"{PROG}: wrote {res.path}: {res.frames} frames at {res.fps:.3f} fps, units {res.units}, "
          f"stature {res.height_m:.3f} m{filled}; BVH joints within {res.max_joint_error_mm:.3f} mm "
          "of the published joints")
    return 0


if __name__ == "__main__":
    sys.exit(main())
