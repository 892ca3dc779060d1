"""Motion corpus: retarget a folder of BVH clips into one training file + manifest.

``gm-data build --bvh DIR --out FILE.npz [--val-subjects 07 36]`` writes FILE.npz (all clips
concatenated; see :func:`write_corpus`) and FILE.json (manifest: clips, subjects, frames,
split, retargeting error, support levels). ``gm-data shape-space --bvh DIR`` rebuilds the
body model's shape space. Broken clips are skipped with the reason; the build never crashes
on one clip.

Default validation subjects: CMU 07 (cmu-mb rig, 12 walk / slow / brisk walk clips, a real
performer's own skeleton) and 36 (cmu-daz rig, 36_01 and 36_28 "walk on uneven terrain").
That holds out walking and terrain while leaving the larger terrain sets (01 playground,
03 uneven terrain) for training.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from ..body.bvh import BvhError, read_bvh
from ..body.motion import Motion
from ..body.retarget import DEFAULT_FPS, build_shape_space, retarget_bvh
from ..body.skeleton import DEFAULT_HEIGHT_M, SHAPE_SPACE_FILE, SkeletonModel
from ..body.topology import ANKLE_JOINTS, FOOT_JOINTS

DEFAULT_VAL_SUBJECTS = ("07", "36")

# Support-level heuristic (feet standing on more than one height = step-ups / obstacles).
CONTACT_SPEED_M_S = 0.2     # a foot point slower than this is taken to be in contact
LEVEL_GAP_M = 0.10          # contact heights differing by more than this are different levels
LEVEL_MIN_FRAMES = 15       # a level needs this many contact frames (0.5 s at 30 fps) to count
CONTACT_MAX_ABOVE_MIN_M = 1.2  # ignore "contacts" far above the clip's lowest foot (hanging, sitting high)


@dataclass
class ClipResult:
    file: str
    motion: Motion | None
    reason: str = ""
    mean_error_mm: float = float("nan")
    max_error_mm: float = float("nan")


def support_levels(motion: Motion) -> list[float]:
    """Heights [m, performer scale] of distinct ground levels the feet stand on in a clip.

    A foot (lowest of its ankle and ball joints) is in contact while slower than
    CONTACT_SPEED_M_S and not more than LEVEL_GAP_M above the other foot; contact heights are clustered with gap LEVEL_GAP_M; clusters with at
    least LEVEL_MIN_FRAMES frames are levels. More than one level = the feet left one level.
    """
    scale = motion.height_m / DEFAULT_HEIGHT_M
    j = motion.joints.astype(np.float64) * scale
    heights = []
    z_feet = [j[:, [a, f], 2].min(axis=1) for a, f in zip(ANKLE_JOINTS, FOOT_JOINTS)]
    for side, (a, f) in enumerate(zip(ANKLE_JOINTS, FOOT_JOINTS)):
        pts = j[:, [a, f]]  # (T, 2, 3)
        z, z_other = z_feet[side], z_feet[1 - side]
        v = np.linalg.norm(np.diff(pts, axis=0), axis=-1).max(axis=1) * motion.fps
        # Support foot only: a still foot held clearly above the other one (dance, sitting
        # with a raised leg) is not standing on a higher level.
        ok = (v < CONTACT_SPEED_M_S) & (z[1:] <= z_other[1:] + LEVEL_GAP_M)
        heights.append(z[1:][ok])
    h = np.sort(np.concatenate(heights))
    if h.size == 0:
        return []
    h = h[h < h[0] + CONTACT_MAX_ABOVE_MIN_M]
    levels, start = [], 0
    for i in range(1, h.size + 1):
        if i == h.size or h[i] - h[i - 1] > LEVEL_GAP_M:
            if i - start >= LEVEL_MIN_FRAMES:
                levels.append(float(np.median(h[start:i])))
            start = i
    return levels


def _read_descriptions(bvh_dir: Path) -> dict[str, dict]:
    man = bvh_dir / "MANIFEST.tsv"
    if not man.exists():
        return {}
    with open(man, newline="") as f:
        return {r["file"]: r for r in csv.DictReader(f, delimiter="\t")}


def retarget_folder(bvh_dir: Path, model: SkeletonModel, fps: float = DEFAULT_FPS, progress: bool = True):
    """Retarget every ``*.bvh`` under bvh_dir (sorted). Yields ClipResult; never raises per clip."""
    files = sorted(bvh_dir.rglob("*.bvh"))
    for f in tqdm(files, desc="retarget", unit="clip", disable=not progress):
        try:
            motion, rep = retarget_bvh(f, model, fps=fps)
        except (BvhError, ValueError, KeyError, IndexError, np.linalg.LinAlgError, RuntimeError) as e:
            yield ClipResult(str(f.relative_to(bvh_dir)), None, f"{type(e).__name__}: {e}")
            continue
        if motion.num_frames < 2:
            yield ClipResult(str(f.relative_to(bvh_dir)), None, "fewer than 2 frames at the target rate")
            continue
        if not np.isfinite(motion.joints).all():
            yield ClipResult(str(f.relative_to(bvh_dir)), None, "non-finite joints after retargeting")
            continue
        yield ClipResult(str(f.relative_to(bvh_dir)), motion, "", rep.mean_error_mm, rep.max_error_mm)


def write_corpus(path: Path, motions: list[Motion], splits: list[str]) -> None:
    """One compressed npz: per-frame arrays concatenated over clips, per-clip arrays indexed by clip.

    Frames: local_rot (N, 24, 3, 3), root_trans (N, 3), joints (N, 24, 3) float32 [m, 1.72 m scale].
    Clips: clip_start (C,), clip_len (C,), beta (C, K), height_m (C,), name, subject, kind, split (C,) str; fps.
    """
    lens = np.array([m.num_frames for m in motions], dtype=np.int64)
    np.savez_compressed(
        path, fps=np.float64(motions[0].fps),
        local_rot=np.concatenate([m.local_rot for m in motions]).astype(np.float32),
        root_trans=np.concatenate([m.root_trans for m in motions]).astype(np.float32),
        joints=np.concatenate([m.joints for m in motions]).astype(np.float32),
        clip_start=np.concatenate([[0], np.cumsum(lens)[:-1]]), clip_len=lens,
        beta=np.stack([m.beta for m in motions]).astype(np.float32),
        height_m=np.array([m.height_m for m in motions]),
        name=np.array([m.name for m in motions]), subject=np.array([m.subject for m in motions]),
        kind=np.array([m.meta.get("kind", "") for m in motions]), split=np.array(splits))


def load_corpus(path: str | Path, split: str | None = None) -> list[Motion]:
    """Read a corpus npz back into Motion objects (optionally only 'train' or 'val')."""
    with np.load(path, allow_pickle=False) as z:
        out = []
        for c in range(len(z["clip_len"])):
            if split is not None and str(z["split"][c]) != split:
                continue
            s = slice(int(z["clip_start"][c]), int(z["clip_start"][c] + z["clip_len"][c]))
            out.append(Motion(float(z["fps"]), z["beta"][c], z["local_rot"][s], z["root_trans"][s], z["joints"][s],
                              str(z["name"][c]), str(z["subject"][c]), float(z["height_m"][c]),
                              {"kind": str(z["kind"][c]), "split": str(z["split"][c])}))
        return out


def build_corpus(bvh_dir: str | Path, out: str | Path, val_subjects=DEFAULT_VAL_SUBJECTS, fps: float = DEFAULT_FPS,
                 progress: bool = True, log=print) -> dict:
    """Retarget a folder into ``out`` (npz) + ``out`` with suffix .json (manifest). Returns the manifest."""
    bvh_dir, out = Path(bvh_dir), Path(out)
    model = SkeletonModel()
    desc = _read_descriptions(bvh_dir)
    val = {str(s) for s in val_subjects}
    motions, splits, clips, skipped = [], [], [], []
    for r in retarget_folder(bvh_dir, model, fps, progress):
        if r.motion is None:
            skipped.append({"file": r.file, "reason": r.reason})
            continue
        m = r.motion
        split = "val" if m.subject in val else "train"
        levels = support_levels(m)
        row = desc.get(r.file.replace("\\", "/"), {})
        clips.append({"file": r.file, "name": m.name, "subject": m.subject, "kind": m.meta["kind"], "split": split,
                      "frames": m.num_frames, "seconds": round(m.duration_s, 2), "height_m": round(m.height_m, 4),
                      "retarget_mean_mm": round(r.mean_error_mm, 2), "retarget_max_mm": round(r.max_error_mm, 2),
                      "support_levels_m": [round(x, 3) for x in levels], "multi_level": len(levels) > 1,
                      "description": row.get("description_if_known", ""), "category": row.get("category", "")})
        motions.append(m)
        splits.append(split)
    if not motions:
        raise SystemExit(f"no usable BVH clips under {bvh_dir} ({len(skipped)} skipped)")
    out.parent.mkdir(parents=True, exist_ok=True)
    write_corpus(out, motions, splits)

    def _summ(sel):
        fr = sum(c["frames"] for c in sel)
        return {"clips": len(sel), "subjects": sorted({c["subject"] for c in sel}), "frames": fr,
                "hours": round(fr / fps / 3600, 4), "multi_level_clips": sum(c["multi_level"] for c in sel)}

    by_kind = {}
    for c in clips:
        by_kind.setdefault(c["kind"], []).append(c["retarget_mean_mm"])
    manifest = {
        "source_dir": str(bvh_dir), "file": out.name, "fps": fps, "height_normalised_m": DEFAULT_HEIGHT_M,
        "val_subjects": sorted(val), "all": _summ(clips),
        "train": _summ([c for c in clips if c["split"] == "train"]),
        "val": _summ([c for c in clips if c["split"] == "val"]),
        "retarget_mean_mm_by_kind": {k: round(float(np.mean(v)), 2) for k, v in by_kind.items()},
        "skipped": skipped, "clips": clips,
        "acknowledgement": "The data used in this project was obtained from mocap.cs.cmu.edu. "
                           "The database was created with funding from NSF EIA-0196217.",
    }
    out.with_suffix(".json").write_text(json.dumps(manifest, indent=1))
    a = manifest["all"]
    log(f"corpus: {a['clips']} clips, {len(a['subjects'])} subjects, {a['frames']} frames = "
        f"{a['hours']:.3f} h at {fps:g} fps; train {manifest['train']['clips']} clips / "
        f"val {manifest['val']['clips']} clips (subjects {', '.join(sorted(val))})")
    log(f"retargeting mean joint error by rig: {manifest['retarget_mean_mm_by_kind']} mm")
    log(f"clips whose feet stand on more than one level (step-ups/obstacles): {a['multi_level_clips']}")
    log(f"skipped {len(skipped)} clip(s)" + "".join(f"\n  {s['file']}: {s['reason']}" for s in skipped))
    log(f"wrote {out} and {out.with_suffix('.json')}")
    return manifest


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="gm-data", description="Build training data from BVH motion capture.")
    sub = p.add_subparsers(dest="cmd", required=True)
    b = sub.add_parser("build", help="retarget a BVH folder into one corpus file + manifest")
    b.add_argument("--bvh", required=True, type=Path, help="folder searched recursively for *.bvh")
    b.add_argument("--out", required=True, type=Path, help="output .npz (manifest goes next to it as .json)")
    b.add_argument("--val-subjects", nargs="*", default=list(DEFAULT_VAL_SUBJECTS),
                   help=f"subject ids held out for validation (default: {' '.join(DEFAULT_VAL_SUBJECTS)})")
    b.add_argument("--fps", type=float, default=DEFAULT_FPS)
    b.add_argument("--no-progress", action="store_true")
    s = sub.add_parser("shape-space", help="rebuild the skeleton's bone-length shape space from BVH skeletons")
    s.add_argument("--bvh", required=True, type=Path)
    s.add_argument("--out", type=Path, default=SHAPE_SPACE_FILE)
    a = p.parse_args(argv)
    if a.cmd == "build":
        build_corpus(a.bvh, a.out, a.val_subjects, a.fps, progress=not a.no_progress)
    else:
        files = sorted(a.bvh.rglob("*.bvh"))
        d = build_shape_space(files, progress=lambda x: tqdm(x, desc="skeletons", unit="clip"))
        a.out.write_text(json.dumps(d, indent=1))
        print(f"wrote {a.out}: {len(d['components'])} components from samples {', '.join(d['samples'])}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
