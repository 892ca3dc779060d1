"""Does the estimate climb or sink? Per bag of a dev_set.py folder and per tag: after the subject alignment
(yaw, scale, translation of thesis 5.6.1), the rise of the pelvis' and of the lower foot's height error from the
first to the last frames, the mean |pelvis height error| and the pelvis-above-lower-foot error, cm.

    python bench/estimator/vertical_drift.py --root DIR --tags seam,gmh1 [--out FILE.md]

A level walk estimated well has rises near 0; a walk that climbs window after window (docs/ESTIMATOR_LOG.md,
twentieth and twenty-first sessions) has a positive foot rise of several cm.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from gm_estimator.body.topology import FOOT_JOINTS
from gm_eval import metrics
from gm_eval.score import load_estimate, load_ground_truth

EDGE_FRAMES = 15
"""The rise compares the median error of the last and of the first this many frames (at most a quarter of the
bag each)."""
M_TO_CM = 100.0


def drift_row(bag: Path, run: Path) -> dict[str, float]:
    """Vertical drift of one run against its bag's truth, cm."""
    gt = load_ground_truth(bag)
    est = load_estimate(run)
    ie, ig = metrics.match_by_frame_index(est.frame_index, gt.frame_index)
    a = metrics.subject_position_error(est.root[ie], gt.root[ig])
    J = a.scale * est.joints[ie] @ a.rotation.T + a.translation
    G = gt.joints[ig]
    feet = list(FOOT_JOINTS)
    foot_err = J[:, feet, 2].min(1) - G[:, feet, 2].min(1)
    pelvis_err = J[:, 0, 2] - G[:, 0, 2]
    n = max(1, min(EDGE_FRAMES, len(foot_err) // 4))
    rise = lambda x: float(np.nanmedian(x[-n:]) - np.nanmedian(x[:n])) * M_TO_CM  # noqa: E731
    above = (J[:, 0, 2] - J[:, feet, 2].min(1)) - (G[:, 0, 2] - G[:, feet, 2].min(1))
    return {"pelvis_rise": rise(pelvis_err), "foot_rise": rise(foot_err),
            "pelvis_abs": float(np.nanmean(np.abs(pelvis_err))) * M_TO_CM,
            "pelvis_above_foot": float(np.nanmean(above)) * M_TO_CM}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--root", required=True, help="a dev_set.py --out folder (bags/ and runs/)")
    ap.add_argument("--tags", required=True, help="comma-separated run tags, e.g. seam,gmh1")
    ap.add_argument("--variant", default="complete")
    ap.add_argument("--out", default=None, help="also write the table to this Markdown file")
    a = ap.parse_args(argv)
    root, tags = Path(a.root), [t for t in a.tags.split(",") if t]
    bags = sorted(p for p in (root / "bags").iterdir() if p.is_dir() and not p.name.endswith(".run"))
    lines = ["| bag | tag | pelvis rise cm | lower-foot rise cm | mean abs pelvis z error cm | pelvis above foot error cm |",
             "|---|---|---|---|---|---|"]
    totals = {t: [] for t in tags}
    for bag in bags:
        for tag in tags:
            run = root / "runs" / f"{bag.name}.{a.variant}.{tag}"
            if not run.exists():
                continue
            r = drift_row(bag, run)
            totals[tag].append(r)
            lines.append(f"| {bag.name} | {tag} | {r['pelvis_rise']:.1f} | {r['foot_rise']:.1f} | {r['pelvis_abs']:.1f} "
                         f"| {r['pelvis_above_foot']:.1f} |")
    for tag, rows in totals.items():
        if rows:
            m = {k: np.mean([r[k] for r in rows]) for k in rows[0]}
            mabs = np.mean([abs(r["foot_rise"]) for r in rows])
            lines.append(f"| **mean** ({len(rows)} bags; mean abs foot rise {mabs:.1f}) | {tag} | {m['pelvis_rise']:.1f} "
                         f"| {m['foot_rise']:.1f} | {m['pelvis_abs']:.1f} | {m['pelvis_above_foot']:.1f} |")
    table = "\n".join(lines)
    print(table)
    if a.out:
        Path(a.out).write_text(f"# vertical drift, {root}, tags {', '.join(tags)}\n\n" + table + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
