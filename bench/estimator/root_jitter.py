"""Diagnostic: how much the estimated pelvis shakes, against the truth.

    python bench/estimator/root_jitter.py --root DIR --tags TAG[,TAG...] [--variant complete] [--out FILE.md]

DIR is a ``dev_set.py`` folder (DIR/bags/NAME, DIR/runs/NAME.VARIANT.TAG). For each run the aligned pelvis path
(thesis 5.6.1 alignment, as gm-score; via ``error_split.run_row``) and the true one are compared on:

* acceleration: the mean norm of the second difference of the path, mm/frame^2;
* high-frequency motion: the mean distance of the path from its own moving average over ``--window`` frames
  (15 = 0.5 s at 30 fps, about one step), mm;
* high-frequency error: the same moving-average residual of the error (estimate minus truth), mm.

It answers "is the estimate's pelvis smoother or shakier than the real one, and how much of the subject error
is shake?". Twenty-third session: with ``w_root_smooth`` 0 the mocap_dev pelvis had twice the truth's
acceleration, which motivated ``w_root_smooth``.
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from scipy.ndimage import uniform_filter1d

from error_split import emit, run_row, table, tagged_runs

M_TO_MM = 1000.0
DEFAULT_WINDOW_FRAMES = 15


def acceleration_mm(path: np.ndarray) -> float:
    """(T, 3) metres -> mean |p[t+1] - 2 p[t] + p[t-1]|, mm/frame^2."""
    if len(path) < 3:
        return float("nan")
    return float(np.linalg.norm(path[2:] - 2 * path[1:-1] + path[:-2], axis=1).mean() * M_TO_MM)


def high_frequency_mm(path: np.ndarray, window: int) -> float:
    """(T, 3) metres -> mean distance from its centred moving average over ``window`` frames, mm."""
    smooth = uniform_filter1d(path, window, axis=0, mode="nearest")
    return float(np.linalg.norm(path - smooth, axis=1).mean() * M_TO_MM)


def jitter_row(bag: Path, run: Path, window: int) -> dict:
    row = run_row(bag, run)
    est, gt = row["frames"]["aligned"], row["frames"]["gt"]
    return {"subject_mm": row["subject_mm"], "acc_est": acceleration_mm(est), "acc_gt": acceleration_mm(gt),
            "hf_est": high_frequency_mm(est, window), "hf_gt": high_frequency_mm(gt, window),
            "hf_error": high_frequency_mm(est - gt, window)}


COLUMNS = (("subject_mm", "subject mm"), ("acc_est", "pelvis acc. mm/frame²"), ("acc_gt", "true acc. mm/frame²"),
           ("hf_est", "pelvis HF mm"), ("hf_gt", "true HF mm"), ("hf_error", "HF error mm"))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--root", required=True, help="dev_set.py folder (bags/ and runs/)")
    ap.add_argument("--tags", required=True, help="comma-separated run tags (dev_set.py --tag)")
    ap.add_argument("--variant", default="complete")
    ap.add_argument("--window", type=int, default=DEFAULT_WINDOW_FRAMES,
                    help="moving-average length for the high-frequency parts, frames")
    ap.add_argument("--out", default=None, help="also write the tables to this Markdown file")
    a = ap.parse_args(argv)
    if a.window < 2:
        ap.error("--window must be >= 2")
    root = Path(a.root)
    lines = [f"`python bench/estimator/root_jitter.py --root {a.root} --tags {a.tags} --window {a.window}`", ""]
    for tag in a.tags.split(","):
        rows = {name: jitter_row(bag, run, a.window) for name, (bag, run) in tagged_runs(root, a.variant, tag).items()}
        lines += [f"tag {tag}:", "", table(rows, COLUMNS), ""]
    emit("\n".join(lines), a.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
