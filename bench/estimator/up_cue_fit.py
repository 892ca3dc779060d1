"""How far off the first window's world up is, as a function of the estimator's ``up_lean_deg``.

    python bench/estimator/up_cue_fit.py --root DIR [--root DIR2 ...] [--leans 0,1,2,2.5,3,4,5] [--out FILE.md]

Each DIR is a ``dev_set.py`` folder (DIR/bags/NAME with its recorded detections NAME.run). For every bag the
script takes the detections of the first window (``EstimatorConfig.window_frames``), computes the up cue
of ``estimator.initialisation.up_in_camera`` at each lean, and compares it with the true world up in the
camera's axes at frame 0 (``/gt/camera_pose``): the pitch error (elevation of the optical axis, deg) and the
roll error. No optimisation runs, so a grid over many bags takes seconds.

Why it matters: the cold window's camera starts from this cue, and the optimisation hardly turns the tilt
gauge afterwards (nineteenth session: on the mocap bags m1-m14 the estimate's camera pitch error at frame 0
follows the cue's). A tilted world makes a level walk climb or sink in the estimate. The torso and legs of
real walking people lean forward (the ankles sit behind the hips); gm-synth's procedural walker does not.

Choose the lean on the mocap_dev bags (training subjects), never on m1-m14. Ground truth is read here, in a
benchmark; the estimator itself never sees it.
"""
from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

from gm_estimator.estimator import initialisation as init
from gm_estimator.estimator.config import EstimatorConfig
from gm_eval.offline import load_detections

sys.path.insert(0, str(Path(__file__).resolve().parent))
from error_split import true_camera_rotations  # noqa: E402

WORLD_UP = np.array([0.0, 0.0, 1.0])


def first_window(bag: Path, frames: int):
    """(local3d (T, 33, 3), local3d_conf (T, 33), detected (T,), true up (3,) in camera axes at frame 0)."""
    obs, _ = load_detections(str(bag) + ".run")
    obs = [f for f in obs if f.frame_index < frames]
    if not obs:
        raise SystemExit(f"{bag}: no detections in the first {frames} frames")
    rot = true_camera_rotations(bag)
    if not rot:
        raise SystemExit(f"{bag}: no /gt/camera_pose matched to /gt/body frames")
    up_cam = rot[min(rot)].T @ WORLD_UP
    return (np.stack([f.local3d for f in obs]), np.stack([f.local3d_conf for f in obs]),
            np.array([f.person_detected for f in obs]), up_cam)


def cue_errors(up: np.ndarray, up_true: np.ndarray) -> tuple[float, float]:
    """(pitch, roll) error of an up vector in camera axes (x right, y down, z forward), deg: the difference
    of the optical axis' elevation and of the x axis' elevation under the two ups."""
    pitch = math.degrees(math.asin(np.clip(up[2], -1, 1)) - math.asin(np.clip(up_true[2], -1, 1)))
    roll = math.degrees(math.asin(np.clip(up[0], -1, 1)) - math.asin(np.clip(up_true[0], -1, 1)))
    return pitch, roll


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--root", action="append", required=True, help="dev_set.py folder (repeatable)")
    ap.add_argument("--leans", default="0,1,2,2.5,3,4,5", help="up_lean_deg values, comma-separated")
    ap.add_argument("--out", help="also write the table here (Markdown)")
    a = ap.parse_args(argv)
    leans = [float(x) for x in a.leans.split(",")]
    frames = EstimatorConfig().window_frames
    data = []
    for root in a.root:
        bags = sorted(p for p in (Path(root) / "bags").iterdir() if not p.name.endswith(".run"))
        data += [first_window(b, frames) for b in bags if Path(str(b) + ".run").exists()]
    if not data:
        raise SystemExit("no bags with recorded detections under " + ", ".join(a.root))
    lines = [f"bags: {len(data)} ({', '.join(a.root)}); first {frames} frames", "",
             "| up_lean_deg | mean abs pitch error deg | mean abs roll error deg | mean pitch error deg |",
             "|---|---|---|---|"]
    for lean in leans:
        e = np.array([cue_errors(init.up_in_camera(l3, lc, det, lean), ut) for l3, lc, det, ut in data])
        lines.append(f"| {lean:g} | {np.abs(e[:, 0]).mean():.2f} | {np.abs(e[:, 1]).mean():.2f} | {e[:, 0].mean():+.2f} |")
    table = "\n".join(lines) + "\n"
    print(table)
    if a.out:
        with open(a.out, "w") as fh:
            fh.write(f"`python bench/estimator/up_cue_fit.py {' '.join(argv if argv is not None else sys.argv[1:])}`"
                     f"\n\n{table}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
