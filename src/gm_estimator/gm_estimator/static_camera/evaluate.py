"""``python -m gm_estimator.static_camera.evaluate``: the regressor on synthetic held-out sequences.

Builds ``--sequences`` synthetic sequences (60 s each, data.make_sequences) from the corpus'
validation subjects (07, 36; never trained on) and, for the train column of table 4.2, ``--train-sequences``
from the training subjects, with body shapes and cameras drawn afresh from ``--seed``. Every model runs
one shot through the public API (``inference.predict``). Per sequence:

* translation error [mm]: mean over valid frames of |pelvis_est - pelvis_true| in G (non-procrustes);
* MPJPE [mm]: mean over valid frames and joints 1..23 of the pelvis-relative joint error in G
  (the body's orientation in the world included, like the default Human3.6M MPJPE);
* FoV error [deg] (vertical FoV; horizontal in the JSON), pitch and roll errors [deg], camera height
  error [mm];

then means over sequences. Writes ``results.json`` and ``results.md`` under ``--out`` and prints the
Markdown table, followed by the full model's held-out errors by the subject's distance from the camera
(:data:`DISTANCE_BINS_M`; the median over valid frames of the pelvis' true horizontal distance): the
translation error grows with the distance, since the depth comes from the person's size in the image.
"""
from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path
from typing import Sequence

import numpy as np
import torch

from .data import CameraRanges, SyntheticSequence, load_motion_clips, make_sequences
from .inference import (DEFAULT_WEIGHTS, NO_POOL_WEIGHTS, ONLY_FC_WEIGHTS, StaticCameraEstimate,
                        load_static_camera_regressor, predict)
from .model import StaticCameraNet

EVAL_SEED = 20240914
"""Seed of the evaluation sequences (the training's validation set uses another one)."""
DEFAULT_SEQUENCES = 64
DEFAULT_TRAIN_SEQUENCES = 32
M_TO_MM = 1000.0
TARGETS = {"translation_mm": 531.0, "fov_deg": 3.9, "pitch_deg": 3.0, "camera_height_mm": 35.0}
"""Table 4.3 / 4.2 levels this issue aims for (translation: below the CP only-FC 531 mm)."""
DISTANCE_BINS_M = (0.0, 4.0, 6.0, 8.0, math.inf)
"""Edges of the by-distance table [m, 1.72 m body scale]."""
COLUMNS = (("translation_mm", "translation (mm)"), ("fov_deg", "FoV (deg)"), ("pitch_deg", "pitch (deg)"),
           ("roll_deg", "roll (deg)"), ("camera_height_mm", "camera height (mm)"), ("mpjpe_mm", "MPJPE (mm)"))


def sequence_errors(est: StaticCameraEstimate, seq: SyntheticSequence) -> dict:
    """Errors of one estimate against its synthetic truth (module docstring)."""
    v = est.valid
    cam = seq.camera
    rel_e = est.joints - est.root[:, None]
    rel_t = seq.joints - seq.joints[:, :1]
    return {
        "translation_mm": float(np.linalg.norm(est.root[v] - seq.joints[v, 0], axis=-1).mean() * M_TO_MM),
        "mpjpe_mm": float(np.linalg.norm(rel_e[v, 1:] - rel_t[v, 1:], axis=-1).mean() * M_TO_MM),
        "fov_deg": abs(est.vfov_deg - cam.vfov_deg),
        "hfov_deg": abs(est.hfov_deg - cam.hfov_deg),
        "pitch_deg": abs(est.pitch_deg - cam.pitch_deg),
        "roll_deg": abs(est.roll_deg - cam.roll_deg),
        "camera_height_mm": abs(est.camera_height_m - cam.height_m) * M_TO_MM,
        "valid_fraction": float(v.mean()),
        "distance_m": float(np.median(np.linalg.norm(seq.joints[v, 0, :2], axis=-1))),
    }


def sequence_rows(model: StaticCameraNet, seqs: Sequence[SyntheticSequence]) -> tuple[list[dict], float]:
    """:func:`sequence_errors` of every sequence, one shot through ``predict``; + seconds per sequence."""
    rows, t0 = [], time.time()
    for s in seqs:
        est = predict(model, s.keypoints_px, s.confidence, s.camera.width, s.camera.height)
        rows.append(sequence_errors(est, s))
    return rows, (time.time() - t0) / len(rows)


def summarise(rows: Sequence[dict], seconds_per_sequence: float) -> dict:
    """Means (and medians, ``*_median``) over sequences of :func:`sequence_errors` rows; + their count and timing."""
    out = {k: float(np.mean([r[k] for r in rows])) for k in rows[0]}
    out.update({f"{k}_median": float(np.median([r[k] for r in rows])) for k in rows[0] if k != "valid_fraction"})
    out["sequences"] = len(rows)
    out["seconds_per_sequence"] = seconds_per_sequence
    return out


def evaluate_model(model: StaticCameraNet, seqs: Sequence[SyntheticSequence]) -> dict:
    """:func:`summarise` of :func:`sequence_rows` (the training's validation)."""
    return summarise(*sequence_rows(model, seqs))


def _cell(key: str, value: float) -> str:
    """A table cell: lengths [mm] to 0.1, angles [deg] to 0.01."""
    return f"{value:.1f}" if key.endswith("mm") else f"{value:.2f}"


def distance_table(rows: Sequence[dict], bins: Sequence[float] = DISTANCE_BINS_M) -> str:
    """Markdown table of mean errors of the sequences (:func:`sequence_errors` rows) in each distance bin."""
    head = "| subject distance (m) | sequences | " + " | ".join(c for _, c in COLUMNS) + " |"
    lines = [head, "|" + "---|" * (len(COLUMNS) + 2)]
    for lo, hi in zip(bins[:-1], bins[1:]):
        sel = [r for r in rows if lo <= r["distance_m"] < hi]
        label = f"{lo:g}-{hi:g}" if math.isfinite(hi) else f">= {lo:g}"
        cells = [_cell(k, np.mean([r[k] for r in sel])) for k, _ in COLUMNS] if sel else ["–"] * len(COLUMNS)
        lines.append(f"| {label} | {len(sel)} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def markdown_table(results: dict) -> str:
    """results: {row label: metrics} -> Markdown table (means over sequences)."""
    head = "| model | data | " + " | ".join(c for _, c in COLUMNS) + " |"
    lines = [head, "|" + "---|" * (len(COLUMNS) + 2)]
    for label, r in results.items():
        model, data = label.split(" @ ")
        lines.append(f"| {model} | {data} | " + " | ".join(_cell(k, r[k]) for k, _ in COLUMNS) + " |")
    lines.append("| target (table 4.3 / 4.2 level) | | " + " | ".join(
        (f"< {TARGETS[k]:g}" if k == "translation_mm" else f"<= {TARGETS[k]:g}") if k in TARGETS else ""
        for k, _ in COLUMNS) + " |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="gm-eval-static-camera", description=__doc__.split("\n")[0])
    ap.add_argument("--data", required=True, help="gm-data corpus npz (its val split = held-out subjects)")
    ap.add_argument("--weights", default=str(DEFAULT_WEIGHTS), help="full model (TCNN + global pooling)")
    ap.add_argument("--only-fc-weights", default=str(ONLY_FC_WEIGHTS),
                    help="the only-FC ablation; skipped when the file does not exist")
    ap.add_argument("--no-pool-weights", default=str(NO_POOL_WEIGHTS),
                    help="the TCNN-without-pooling ablation; skipped when the file does not exist")
    ap.add_argument("--out", default=None, help="folder for results.json / results.md")
    ap.add_argument("--sequences", type=int, default=DEFAULT_SEQUENCES, help="held-out-subject sequences")
    ap.add_argument("--train-sequences", type=int, default=DEFAULT_TRAIN_SEQUENCES,
                    help="training-subject sequences (new shapes and cameras); 0 = skip")
    ap.add_argument("--square", action="store_true", help="only 1000 x 1000 images (as the thesis); default: "
                                                          "the training mix of square, portrait, landscape")
    ap.add_argument("--seed", type=int, default=EVAL_SEED)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--quiet", action="store_true", help="no progress bars")
    a = ap.parse_args(argv)
    torch.set_num_threads(a.threads)
    ranges = CameraRanges(image_sizes=((1000, 1000),)) if a.square else CameraRanges()
    t0 = time.time()
    data = {"held-out subjects 07+36": make_sequences(load_motion_clips(a.data, "val"), a.sequences, a.seed,
                                                      ranges=ranges, progress=not a.quiet)}
    if a.train_sequences > 0:
        data["training subjects"] = make_sequences(load_motion_clips(a.data, "train"), a.train_sequences,
                                                   a.seed + 1, ranges=ranges, progress=not a.quiet)
    print(f"synthesised {sum(len(v) for v in data.values())} sequences in {time.time() - t0:.0f} s")
    models = {}
    for path in (a.weights, a.only_fc_weights, a.no_pool_weights):
        if path and Path(path).exists():
            m = load_static_camera_regressor(path)
            models[f"{m.config.name} ({Path(path).name})"] = m
        elif path == a.weights:
            raise SystemExit(f"{path} missing")
    results = {}
    for mname, m in models.items():
        for dname, seqs in data.items():
            rows, seconds = sequence_rows(m, seqs)
            results[f"{mname} @ {dname}"] = summarise(rows, seconds) | {"per_sequence": rows}
    table = markdown_table(results)
    first = next(iter(results))  # the full model on the held-out subjects
    table += f"\n\nBy subject distance ({first.replace(' @ ', ', ')}):\n\n" + distance_table(results[first]["per_sequence"])
    print(table)
    info = {"command": "python -m gm_estimator.static_camera.evaluate " + " ".join(argv if argv is not None else
                                                                                 __import__("sys").argv[1:]),
            "seed": a.seed, "square_only": a.square, "sequence_seconds_min": 60, "targets": TARGETS,
            "results": results}
    if a.out:
        out = Path(a.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "results.json").write_text(json.dumps(info, indent=1))
        (out / "results.md").write_text(table + "\n")
        print(f"wrote {out / 'results.json'} and {out / 'results.md'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
