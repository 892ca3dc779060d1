"""Diagnostic: how far the subject and the camera travel in each window, guessed and optimised, against the truth.

    python bench/estimator/window_speed.py --bag BAG --detections RUN [--variant complete] [--set PARAM=VALUE ...]
        [--out FILE.md]

BAG is a PFST-style bag (gm-synth) and RUN the recorded detections of that bag (``gm-run --variant odometry``
output, as gm-estimate takes). The estimator runs offline as in ``gm-estimate``; each window's initial guess
(``WindowOptimizer.initialise``) and each optimisation pass (``WindowOptimizer.optimise``: the first pass and
every refinement after an odometry answer) are recorded by wrapping those two methods. Per window it prints the
horizontal displacement [m] over the window's *new* frames (from the last kept frame to the end) of the subject's
root and of the camera centre: the truth, the guess, and every pass, plus the pass's focal length [px].

It answers "does the optimisation correct the walking speed of the guess?". On the dev bags of the sixth
session it did not: the optimised displacement stayed within a few per cent of the guess, window after window,
because the 2D terms cannot see the subject and the camera translating together (README, *Measured numbers*).
"""
from __future__ import annotations

import numpy as np

from window_recording import estimate_with_hooks, parse_args, report


def horizontal_displacement(path: np.ndarray) -> float:
    """(N, 3) positions [m] -> |p_last - p_first| in the ground plane (x, y) [m]."""
    return float(np.linalg.norm(path[-1, :2] - path[0, :2]))


def main(argv=None) -> int:
    a = parse_args(__doc__, argv)
    from gm_eval.score import load_ground_truth

    windows = []

    def recording_initialise(initialise, self, obs, odometry=None, prev=None, prev_offset=0):
        s = initialise(self, obs, odometry, prev, prev_offset)
        n_keep = 0 if prev is None else min(prev.joints.shape[0] - prev_offset, obs.num_frames)
        windows.append({"frames": obs.frame_indices.copy(), "n_keep": n_keep,
                        "guess_root": s.guess_joints[:, 0].numpy().copy(), "guess_centre": s.centre.detach().numpy().copy(),
                        "passes": []})
        return s

    def recording_optimise(optimise, self, s, iterations, odometry=None, b_ransac=0.0):
        r = optimise(self, s, iterations, odometry, b_ransac)
        windows[-1]["passes"].append((r.joints[:, 0].numpy().copy(), r.centre.numpy().copy(), r.focal_px))
        return r

    estimate_with_hooks(a, initialise=recording_initialise, optimise=recording_optimise)

    gt = load_ground_truth(a.bag)
    row_of = {int(f): k for k, f in enumerate(gt.frame_index)}
    lines = ["| window | kept | subject truth | subject guess | subject passes | camera truth | camera guess | "
             "camera passes | focal px per pass |", "|---|---|---|---|---|---|---|---|---|"]
    for w in windows:
        rows = [row_of[int(f)] for f in w["frames"]]
        k = max(w["n_keep"] - 1, 0)
        truth_root, truth_centre = gt.root[rows][k:], gt.camera_centres[rows][k:]
        passes = w["passes"]
        lines.append(
            f"| {w['frames'][0]}-{w['frames'][-1]} | {w['n_keep']} | {horizontal_displacement(truth_root):.2f} | "
            f"{horizontal_displacement(w['guess_root'][k:]):.2f} | "
            + " / ".join(f"{horizontal_displacement(p[0][k:]):.2f}" for p in passes)
            + f" | {horizontal_displacement(truth_centre):.2f} | {horizontal_displacement(w['guess_centre'][k:]):.2f} | "
            + " / ".join(f"{horizontal_displacement(p[1][k:]):.2f}" for p in passes)
            + " | " + " / ".join(f"{p[2]:.0f}" for p in passes) + " |")
    report("window_speed.py", f"horizontal displacement [m] over each window's new frames ({a.bag}, variant {a.variant})",
           "\n".join(lines), a.out, argv)
    return 0

if __name__ == "__main__":
    raise SystemExit(main())
