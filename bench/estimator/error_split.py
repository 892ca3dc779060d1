"""Diagnostic: where the subject error of scored runs lies with respect to the true camera.

    python bench/estimator/error_split.py --root DIR --tag TAG [--variant complete] [--out FILE.md]
        [--plot FILE.png]

DIR is a ``dev_set.py`` folder (DIR/bags/NAME, DIR/runs/NAME.VARIANT.TAG). For each run the subject's aligned
root error (thesis 5.6.1 alignment, as gm-score) is split with ``gm_eval.metrics.split_by_view`` into

* depth: along the true line of sight (the subject's size in the image, the focal length, the body's scale),
* lateral: horizontal and across it (where the camera points),
* vertical: world z (steps, a sinking or pitching camera),

and printed with the camera's heading error (the optical axis' azimuth, estimate minus truth, its mean over the
run removed, as the subject alignment removes one yaw) and the spread of the estimated vertical FoV over the
run (a focal that changes from window to window changes the subject's depth with it). ``--plot`` draws each
run's top view (truth and aligned estimate) and its per-frame depth / lateral / vertical error.
"""
from __future__ import annotations

import argparse
import glob
import math
from pathlib import Path
from typing import Callable, Optional

import numpy as np

from gm_detect.bag import BagReader
from gm_estimator.geometry import quat_to_matrix
from gm_eval.metrics import split_by_view
from gm_eval.score import (ESTIMATE_TOPIC, GT_BODY_TOPIC, GT_CAMERA_TOPIC, estimate_rank, load_estimate,
                           load_ground_truth, ns_from_stamp, score_run)

PLOT_COLUMNS = 5
"""Runs per row of the --plot figure."""
PLOT_DPI = 55
"""Resolution of the --plot figure (14 runs: ~0.45 MB)."""
OPTICAL_AXIS = np.array([0.0, 0.0, 1.0])
"""The camera's optical axis in its own (OpenCV) frame; T_world_camera rotates it into the world."""


def _rotation(q) -> np.ndarray:
    """(3, 3) R_wc of an orientation quaternion message."""
    return quat_to_matrix([q.x, q.y, q.z, q.w])


def _azimuth_deg(R_wc: np.ndarray) -> float:
    """Azimuth (deg, about world z) of the optical axis of a camera with orientation R_wc (3, 3)."""
    axis = R_wc @ OPTICAL_AXIS
    return math.degrees(math.atan2(axis[1], axis[0]))


def true_camera_rotations(bag: Path) -> dict[int, np.ndarray]:
    """frame index -> true R_wc (3, 3) of a PFST-style bag: each /gt/camera_pose belongs to the /gt/body
    frame with the same stamp (poses without one are left out)."""
    frame_of_stamp, rotation = {}, {}
    with BagReader(bag) as r:
        for topic, _, msg in r.messages([GT_BODY_TOPIC, GT_CAMERA_TOPIC]):
            if topic == GT_BODY_TOPIC:
                frame_of_stamp[ns_from_stamp(msg.header.stamp)] = int(msg.frame_index)
            else:
                rotation[ns_from_stamp(msg.header.stamp)] = _rotation(msg.pose.orientation)
    return {frame_of_stamp[s]: R for s, R in rotation.items() if s in frame_of_stamp}


def final_estimates(run: Path, value: Callable) -> dict[int, object]:
    """frame index -> ``value(msg)`` of that frame's final estimate in a recorded run (``estimate_rank``)."""
    best: dict[int, tuple] = {}
    with BagReader(run) as r:
        for arrival, (_, _, msg) in enumerate(r.messages([ESTIMATE_TOPIC])):
            k = int(msg.frame_index)
            key = estimate_rank(msg, arrival)
            if k not in best or best[k][0] < key:
                best[k] = (key, value(msg))
    return {k: v for k, (_, v) in best.items()}


def heading_errors(bag: Path, run: Path) -> dict[int, float]:
    """frame index -> estimated minus true optical-axis azimuth (deg, unwrapped, mean not removed)."""
    truth = {k: _azimuth_deg(R) for k, R in true_camera_rotations(bag).items()}
    est = final_estimates(run, lambda msg: _azimuth_deg(_rotation(msg.camera_pose.orientation)))
    frames = sorted(set(truth) & set(est))
    if not frames:
        return {}
    d = np.unwrap(np.radians([est[k] - truth[k] for k in frames]))
    return dict(zip(frames, np.degrees(d)))


def tagged_runs(root: Path, variant: str, tag: str) -> dict[str, tuple[Path, Path]]:
    """The recorded runs of one ``dev_set.py`` tag: bag name -> (DIR/bags/NAME, DIR/runs/NAME.VARIANT.TAG), or
    DIR/runs/NAME.VARIANT for the empty tag (the defaults). Exits with a message when there is none."""
    pattern = f"*.{variant}" + (f".{tag}" if tag else "")
    runs = sorted(Path(r) for r in glob.glob(str(root / "runs" / pattern)))
    if not runs:
        raise SystemExit(f"no runs {pattern} under {root / 'runs'}")
    return {r.name.split(".")[0]: (root / "bags" / r.name.split(".")[0], r) for r in runs}


def emit(text: str, out: Optional[str]) -> None:
    """Print a report and, with ``out``, also write it to that Markdown file."""
    print(text)
    if out:
        Path(out).parent.mkdir(parents=True, exist_ok=True)
        Path(out).write_text(text + "\n")


def run_row(bag: Path, run: Path) -> dict:
    """Scores and error split of one run (module docstring); per-frame arrays under ``frames``."""
    gt, est = load_ground_truth(bag), load_estimate(run)
    r = score_run(gt, est)
    if r.subject is None:
        raise SystemExit(f"{run}: no subject error ({'; '.join(r.notes)})")
    split = split_by_view(r.subject.aligned, r.gt_root, r.gt_camera)
    heading = heading_errors(bag, run)
    h = np.array([heading.get(int(k), np.nan) for k in r.frame_index])
    h = h - np.nanmean(h)
    vfov = est.vfov_deg[np.isfinite(est.vfov_deg)]
    return {
        "subject_mm": r.subject_mean_position_error_mm, "camera_mm": r.camera_path_position_error_mm,
        "depth_mm": float(np.nanmean(np.abs(split.depth_mm))), "lateral_mm": float(np.nanmean(np.abs(split.lateral_mm))),
        "vertical_mm": float(np.nanmean(np.abs(split.vertical_mm))), "distance_m": float(np.nanmean(split.distance_m)),
        "heading_deg": float(np.nanmean(np.abs(h))), "heading_max_deg": float(np.nanmax(np.abs(h))),
        "vfov_spread_deg": float(vfov.max() - vfov.min()) if len(vfov) else float("nan"),
        "frames": {"index": r.frame_index, "depth": split.depth_mm, "lateral": split.lateral_mm,
                   "vertical": split.vertical_mm, "heading": h, "aligned": r.subject.aligned, "gt": r.gt_root},
    }


COLUMNS = (("subject_mm", "subject mm"), ("depth_mm", "depth mm (mean abs)"), ("lateral_mm", "lateral mm (mean abs)"),
           ("vertical_mm", "vertical mm (mean abs)"), ("distance_m", "distance m"), ("heading_deg", "heading err deg"),
           ("heading_max_deg", "max heading err deg"), ("vfov_spread_deg", "vFoV spread deg"),
           ("camera_mm", "camera mm"))


def table(rows: dict[str, dict], columns=COLUMNS, digits: int = 1) -> str:
    """Markdown table of per-run results (one row per run, then the means); ``columns`` are (key, header)
    pairs, :func:`run_row`'s by default."""
    lines = ["| run | " + " | ".join(c for _, c in columns) + " |", "|" + "---|" * (len(columns) + 1)]
    for name, row in rows.items():
        lines.append(f"| {name} | " + " | ".join(f"{row[k]:.{digits}f}" for k, _ in columns) + " |")
    lines.append("| mean | " + " | ".join(f"{np.nanmean([r[k] for r in rows.values()]):.{digits}f}" for k, _ in columns)
                 + " |")
    return "\n".join(lines)


def plot(rows: dict[str, dict], path: Path) -> None:
    """Top view and per-frame error parts of each run, one column per run."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    cols = min(len(rows), PLOT_COLUMNS)
    grid_rows = 2 * math.ceil(len(rows) / cols)
    fig, axes = plt.subplots(grid_rows, cols, figsize=(4.5 * cols, 4 * grid_rows), squeeze=False)
    for ax in axes.flat:
        ax.set_visible(False)
    for i, (name, row) in enumerate(rows.items()):
        f = row["frames"]
        top, col = 2 * (i // cols), i % cols
        axes[top, col].set_visible(True)
        axes[top + 1, col].set_visible(True)
        ax = axes[top, col]
        ax.plot(f["gt"][:, 0], f["gt"][:, 1], "k-", label="truth")
        ax.plot(f["aligned"][:, 0], f["aligned"][:, 1], "r-", label="estimate (aligned)")
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_title(f"{name}\nsubject {row['subject_mm']:.0f} mm", fontsize=9)
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.legend(fontsize=7)
        ax = axes[top + 1, col]
        for key in ("depth", "lateral", "vertical"):
            ax.plot(f["index"], f[key], label=f"{key} (mm)")
        ax.plot(f["index"], 50.0 * f["heading"], "k:", label="heading err x 50 (deg)")
        ax.set_xlabel("frame")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=PLOT_DPI)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--root", required=True, help="dev_set.py folder (bags/ and runs/)")
    ap.add_argument("--tag", default="", help="the runs' tag (dev_set.py --tag; none for the defaults)")
    ap.add_argument("--variant", default="complete")
    ap.add_argument("--bags", default=None, help="comma-separated bag names (default: every run of the tag)")
    ap.add_argument("--out", default=None, help="also write the table to this Markdown file")
    ap.add_argument("--plot", default=None, help="write the per-run plots to this PNG")
    a = ap.parse_args(argv)
    root = Path(a.root)
    runs = tagged_runs(root, a.variant, a.tag)
    if a.bags:
        wanted = set(a.bags.split(","))
        runs = {name: paths for name, paths in runs.items() if name in wanted}
        if not runs:
            raise SystemExit(f"none of the bags {a.bags} has a run *.{a.variant}.{a.tag} under {root / 'runs'}")
    rows = {name: run_row(bag, run) for name, (bag, run) in runs.items()}
    emit(f"`python bench/estimator/error_split.py --root {a.root} --tag {a.tag} --variant {a.variant}`\n\n" + table(rows),
         a.out)
    if a.plot:
        plot(rows, Path(a.plot))
        print(f"wrote {a.plot}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
