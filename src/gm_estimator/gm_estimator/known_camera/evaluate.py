"""``python -m gm_estimator.known_camera.evaluate``: the known-camera regressor on held-out subjects (tables 3.1 / 3.2).

Builds ``--cameras`` synthetic sequences per clip of the corpus' validation subjects (07, 36; never
trained on): one clip per sequence (uninterrupted motion), a random body, a random static camera of
the training ranges (:class:`gm_estimator.static_camera.data.CameraRanges`) and the simulated
detector's noise (:func:`.data.single_clip_sequence`); a camera that sees the person in fewer than
:data:`MIN_DETECTED_FRACTION` of the frames is drawn again. With ``--train-cameras`` > 0 the same for
the training subjects (new bodies and cameras), as a generalisation check. Every model runs through
its public API: the known-camera model(s) through :func:`.inference.predict_known` with the true camera,
and, for comparison, the chapter-4 unknown-camera regressor (``--static-camera``) through
:func:`gm_estimator.static_camera.predict`, which is **not** given the camera.

Metrics, over the valid (detected) frames of every sequence (frame-weighted means: the thesis' "mean
... per frame"; per-sequence medians in the JSON):

* translation [mm] (table 3.1): |pelvis_est - pelvis_true| in the world frame, no alignment (the camera
  is known, so the world is);
* MPJPE [mm] (table 3.2): joints 1..23 after subtracting each one's pelvis, no rotation or scale
  alignment (Human3.6M protocol 1);
* acceleration error [mm / frame^2]: |second difference of est - of true| over the 24 world joints, at
  frames whose neighbours are valid too (as HMMR / VIBE report it);
* reprojection [px]: the 12 BlazePose landmarks that are skeleton joints (shoulders ... ankles), projected
  with the estimate's camera, against the detections (``reproj_px``, confidence > 0) and against the
  noise-free projections of the true landmarks (``reproj_true_px``).

Writes ``results.json`` and ``results.md`` under ``--out`` and prints the Markdown table.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Callable, Sequence

import numpy as np
import torch

from ..body.keypoints import BLAZEPOSE_JOINT_PAIRS
from ..body.skeleton import SkeletonModel
from ..static_camera.data import CameraRanges, ClipCycle, MotionClip, SyntheticSequence, load_motion_clips
from ..static_camera.inference import StaticCameraEstimate
from .data import clips_for_windows, single_clip_sequence
from .inference import DEFAULT_WEIGHTS, load_known_camera_regressor, predict_known

EVAL_SEED = 20240915
"""Seed of the evaluation sequences (training validation uses :data:`.train.VAL_SEED`)."""
DEFAULT_CAMERAS = 8
"""Cameras (= sequences) per held-out clip: 14 clips x 8 = 112 sequences, 14 640 frames."""
MIN_DETECTED_FRACTION = 0.5
"""An evaluation camera must see the person in at least this fraction of the clip's frames."""
MAX_CAMERA_DRAWS = 50
"""Cameras drawn per sequence before giving up (a clip the cameras of the ranges cannot see)."""
M_TO_MM = 1000.0
THESIS = {"translation_mm": {"supervised baseline": 120.1, "only L_rep": 901.1, "without D_Motion": 718.3,
                             "ours (L_rep + D_Motion + D_Pose)": 259.3},
          "mpjpe_mm": {"supervised baseline": 72.2, "only L_rep": 246.6, "without D_Motion": 189.2,
                       "ours (L_rep + D_Motion + D_Pose)": 118.2}}
"""Tables 3.1 / 3.2 (Human3.6M subjects 9, 11, OpenPose, SMPL): for the model card's comparison."""
COLUMNS = (("translation_mm", "translation (mm)"), ("mpjpe_mm", "MPJPE (mm)"), ("accel_mm", "accel (mm/frame²)"),
           ("reproj_px", "reproj. vs detections (px)"), ("reproj_true_px", "reproj. vs truth (px)"))
_LM, _JT = (list(x) for x in zip(*BLAZEPOSE_JOINT_PAIRS))


def make_eval_sequences(clips: Sequence[MotionClip], cameras: int, seed: int, skeleton: SkeletonModel | None = None,
                        ranges: CameraRanges = CameraRanges(), progress: bool = False) -> list[SyntheticSequence]:
    """``cameras`` single-clip sequences per clip (module docstring), reproducible from ``seed``."""
    from tqdm import tqdm
    sk = skeleton or SkeletonModel()
    rng = np.random.default_rng(seed)
    out = []
    for clip in tqdm(clips_for_windows(clips), desc="sequences", unit="clip", disable=not progress, leave=False):
        for _ in range(cameras):
            for _ in range(MAX_CAMERA_DRAWS):
                s = single_clip_sequence(ClipCycle([clip], rng), rng, sk, ranges)
                if s.detected.mean() >= MIN_DETECTED_FRACTION:
                    out.append(s)
                    break
            else:
                raise RuntimeError(f"no camera of {MAX_CAMERA_DRAWS} sees clip {clip.name} in "
                                   f"{MIN_DETECTED_FRACTION:.0%} of its frames")
    return out


def _project(points: np.ndarray, T_wc: np.ndarray, K: np.ndarray) -> np.ndarray:
    p = (points - T_wc[:3, 3]) @ T_wc[:3, :3]
    return (p @ K.T)[..., :2] / np.maximum(p[..., 2:3], 1e-6)


def sequence_errors(est: StaticCameraEstimate, seq: SyntheticSequence) -> dict:
    """Errors of one estimate against its synthetic truth (module docstring); sums and counts, so that
    :func:`evaluate` can weight by frames."""
    v = est.valid
    rel_e = est.joints - est.root[:, None]
    rel_t = seq.joints - seq.joints[:, :1]
    tr = np.linalg.norm(est.root[v] - seq.joints[v, 0], axis=-1) * M_TO_MM
    mp = np.linalg.norm(rel_e[v, 1:] - rel_t[v, 1:], axis=-1).mean(-1) * M_TO_MM
    acc_ok = v[1:-1] & v[:-2] & v[2:]
    ae = lambda j: j[2:] - 2.0 * j[1:-1] + j[:-2]  # noqa: E731
    acc = np.linalg.norm(ae(est.joints) - ae(seq.joints), axis=-1).mean(-1)[acc_ok] * M_TO_MM
    uv_e = _project(est.joints[:, _JT], est.T_world_camera, est.K)
    uv_t = _project(seq.landmarks[:, _LM], seq.camera.T_world_camera, seq.camera.K)
    c = seq.confidence[:, _LM] > 0
    c &= v[:, None]
    rp = np.linalg.norm(uv_e - seq.keypoints_px[:, _LM], axis=-1)[c]
    rt = np.linalg.norm(uv_e - uv_t, axis=-1)[v]
    return {"translation_mm": (tr.sum(), tr.size), "mpjpe_mm": (mp.sum(), mp.size), "accel_mm": (acc.sum(), acc.size),
            "reproj_px": (rp.sum(), rp.size), "reproj_true_px": (rt.sum(), rt.size),
            "per_sequence": {"translation_mm": float(tr.mean()), "mpjpe_mm": float(mp.mean())}}


def evaluate(predict_fn: Callable[[SyntheticSequence], StaticCameraEstimate], seqs: Sequence[SyntheticSequence]) -> dict:
    """Frame-weighted means of :func:`sequence_errors` over ``seqs``, per-sequence medians, timing."""
    rows, t0 = [], time.time()
    for s in seqs:
        rows.append(sequence_errors(predict_fn(s), s))
    out = {}
    for k, _ in COLUMNS:
        out[k] = float(sum(r[k][0] for r in rows) / max(sum(r[k][1] for r in rows), 1))
    for k in ("translation_mm", "mpjpe_mm"):
        out[f"{k}_sequence_median"] = float(np.median([r["per_sequence"][k] for r in rows]))
    out["sequences"] = len(rows)
    out["valid_frames"] = int(sum(r["translation_mm"][1] for r in rows))
    out["seconds_per_sequence"] = (time.time() - t0) / max(len(rows), 1)
    return out


def known_predictor(model) -> Callable[[SyntheticSequence], StaticCameraEstimate]:
    """A sequence -> :func:`predict_known` with its true camera."""
    def run(s: SyntheticSequence) -> StaticCameraEstimate:
        c = s.camera
        return predict_known(model, s.keypoints_px, s.confidence, c.width, c.height, c.focal_px, c.T_world_camera)
    return run


def evaluate_model(model, seqs: Sequence[SyntheticSequence]) -> dict:
    """:func:`evaluate` of a known-camera generator (used by training's validation)."""
    return evaluate(known_predictor(model), seqs)


def markdown_table(results: dict) -> str:
    """results: {"model @ data": metrics} -> Markdown table."""
    lines = ["| model | data | " + " | ".join(c for _, c in COLUMNS) + " | sequences |",
             "|" + "---|" * (len(COLUMNS) + 3)]
    for label, r in results.items():
        model, data = label.split(" @ ")
        lines.append(f"| {model} | {data} | " + " | ".join(f"{r[k]:.1f}" for k, _ in COLUMNS) + f" | {r['sequences']} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="gm-eval-known-camera", description=__doc__.split("\n")[0])
    ap.add_argument("--data", required=True, help="gm-data corpus npz (its val split = held-out subjects)")
    ap.add_argument("--weights", default=str(DEFAULT_WEIGHTS), help="the known-camera generator")
    ap.add_argument("--extra", action="append", default=[], metavar="NAME=PATH",
                    help="more known-camera weights to evaluate on the same sequences (ablations)")
    ap.add_argument("--static-camera", action="store_true",
                    help="also run the chapter-4 unknown-camera regressor (shipped weights), without the camera")
    ap.add_argument("--cameras", type=int, default=DEFAULT_CAMERAS, help="sequences per held-out clip")
    ap.add_argument("--train-cameras", type=int, default=0, help="sequences per training clip (0 = skip)")
    ap.add_argument("--out", default=None, help="folder for results.json / results.md")
    ap.add_argument("--seed", type=int, default=EVAL_SEED)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--quiet", action="store_true")
    a = ap.parse_args(argv)
    torch.set_num_threads(a.threads)
    t0 = time.time()
    sk = SkeletonModel()
    data = {"held-out subjects 07+36": make_eval_sequences(load_motion_clips(a.data, "val"), a.cameras, a.seed, sk,
                                                           progress=not a.quiet)}
    if a.train_cameras > 0:
        data["training subjects"] = make_eval_sequences(load_motion_clips(a.data, "train"), a.train_cameras,
                                                        a.seed + 1, sk, progress=not a.quiet)
    print(f"synthesised {sum(len(v) for v in data.values())} sequences in {time.time() - t0:.0f} s", flush=True)
    predictors = {f"known camera ({Path(a.weights).name})": known_predictor(load_known_camera_regressor(a.weights))}
    for spec in a.extra:
        name, _, path = spec.partition("=")
        if not path:
            raise SystemExit(f"--extra expects NAME=PATH, got {spec!r}")
        predictors[f"{name} ({Path(path).name})"] = known_predictor(load_known_camera_regressor(path))
    if a.static_camera:
        from ..static_camera import load_static_camera_regressor, predict
        sc = load_static_camera_regressor()
        predictors["chapter 4, camera unknown (static_camera.pt)"] = (
            lambda s: predict(sc, s.keypoints_px, s.confidence, s.camera.width, s.camera.height))
    results = {}
    for mname, fn in predictors.items():
        for dname, seqs in data.items():
            results[f"{mname} @ {dname}"] = evaluate(fn, seqs)
    table = markdown_table(results)
    print(table)
    info = {"command": "python -m gm_estimator.known_camera.evaluate " + " ".join(sys.argv[1:] if argv is None else argv),
            "seed": a.seed, "cameras_per_clip": a.cameras, "thesis_tables_3_1_3_2": THESIS, "results": results}
    if a.out:
        out = Path(a.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "results.json").write_text(json.dumps(info, indent=1))
        (out / "results.md").write_text(table + "\n")
        print(f"wrote {out / 'results.json'} and {out / 'results.md'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
