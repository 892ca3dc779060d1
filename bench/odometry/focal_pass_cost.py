#!/usr/bin/env python3
"""The whole-bag focal pass (``gm_eval.offline.whole_bag_focal``: only the frames of the 8-frame
self-calibration pairs are decoded, described and paired) against the full odometry pass it replaced in the
eighteenth session (consecutive and wide pairs over every frame): the estimate of each and its CPU seconds.

    .venv/bin/python bench/odometry/focal_pass_cost.py --bag BAG [--bag BAG ...] [--out FILE.md]

Prints a Markdown table; with --out writes it there.
"""
import argparse
import time
from pathlib import Path

from gm_eval.offline import OfflineOdometry, bag_images, usable_focal, whole_bag_focal
from gm_odometry.image_decode import decode_compressed


def full_odometry_focal(bag: str):
    """The seventeenth session's pass: the whole odometry over every frame, then the tracker's estimate."""
    odo = OfflineOdometry()
    for k, stamp_ns, msg in bag_images(bag, False, ""):
        odo.process(k, stamp_ns, decode_compressed(msg))
    fe = odo.focal.estimate_now()
    return fe if usable_focal(fe) else None


def _cell(fe) -> str:
    return "none" if fe is None else f"{fe.focal_px:.3f} px ({fe.pairs_used} pairs)"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--bag", action="append", required=True, help="bag with /camera/image/compressed")
    ap.add_argument("--out", default=None, help="write the table here")
    a = ap.parse_args(argv)
    lines = ["| bag | full odometry: estimate | CPU s | focal-only pass: estimate | CPU s |", "|---|---|---|---|---|"]
    for bag in a.bag:
        t0 = time.process_time()
        full = full_odometry_focal(bag)
        t1 = time.process_time()
        fast = whole_bag_focal(bag, progress=False)
        t2 = time.process_time()
        lines.append(f"| {Path(bag).name} | {_cell(full)} | {t1 - t0:.1f} | {_cell(fast)} | {t2 - t1:.1f} |")
        print(lines[-1], flush=True)
    table = "\n".join(lines)
    print(table)
    if a.out:
        Path(a.out).parent.mkdir(parents=True, exist_ok=True)
        Path(a.out).write_text(f"`python bench/odometry/focal_pass_cost.py {' '.join('--bag ' + b for b in a.bag)}`\n\n"
                               f"{table}\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
