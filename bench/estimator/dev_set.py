"""The development bags on which the estimator's defaults are chosen, and one command to score a setting on them.

    python bench/estimator/dev_set.py --out DIR --tag TAG [--split dev|heldout] [--variant complete]
        [--set PARAM=VALUE ...] [--jobs 2] [--bags d1,d2,...]

Ten PFST-style bags (``DEV_BAGS``: every path type, flat / single-step / double-step terrain, the four
PFST field-of-views, 4.5 s, seeds 11-20) are built once into DIR/bags with gm-synth, and
``gm-run --variant odometry`` records their simulated detections and odometry once. Then gm-estimate
runs the variant with the given overrides on each bag (``--jobs`` at a time; the estimator is
deterministic, so a setting needs one run), and the script prints a per-bag table with the means and
writes DIR/TAG.json and DIR/TAG.md. Runs are cached by tag, so a repeated command only re-prints.

``--split mocap`` builds fourteen bags from real motion capture instead (``MOCAP_BAGS``, m1-m14): every clip of
the cVAE's validation subjects 07 (walks, flat) and 36 (walks on uneven terrain, obstacle), up to 10 s each, with
path types and FoVs cycled over the clips (``--mocap``: the clip folder, default ../shared/data/mocap). These
are the bags issue 8's targets are defined on; the dev and held-out bags use gm-synth's procedural walks.
``--split mocap_obstacle`` (mo1-mo15) films the held-out obstacle walks (36_01, and 36_28 in two 10-s halves)
under every path type, for an obstacle mean that m14 alone does not decide.
``--split mocap_dev`` (md1-md14) does the same with walks and uneven-terrain walks of the cVAE's *training*
subjects: real motion to choose settings on (the prior has seen these clips).

``--split heldout`` builds the same ten kinds of bag from seeds 111-120 (``HELDOUT_BAGS``, h1-h10),
which no default was chosen on: choose a setting on dev, then confirm it there. The four held-out bags
of ``bench_variants.py`` (seeds 100-101, lateral90 and follow-fast at 90 deg only) are disjoint from
both. Before the tenth session the dev bags lived only in /tmp and were lost;
these are their successors (same seeds, terrains and paths where they were recorded), so dev numbers
from before the tenth session are not comparable with these.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Sequence

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_variants import METRICS, SHORT, make_bag, run_variant  # noqa: E402

DEV_DURATION_S = 4.5
DEV_BAGS = {
    # name: (terrain, path, vertical FoV deg, seed)
    "d1": ("flat", "lateral45", 90.0, 11),
    "d2": ("single-step", "radial", 103.0, 12),
    "d3": ("double-step", "follow-slow-fade", 115.0, 13),
    "d4": ("flat", "follow-fast", 71.0, 14),
    "d5": ("single-step", "lateral45", 90.0, 15),
    "d6": ("flat", "radial", 103.0, 16),
    "d7": ("double-step", "follow-fast", 115.0, 17),
    "d8": ("single-step", "follow-fast", 90.0, 18),
    "d9": ("flat", "lateral90", 103.0, 19),
    "d10": ("single-step", "lateral90", 71.0, 20),
}
HELDOUT_SEED_OFFSET = 100
HELDOUT_BAGS = {f"h{n[1:]}": (terrain, path, vfov, seed + HELDOUT_SEED_OFFSET)
                for n, (terrain, path, vfov, seed) in DEV_BAGS.items()}
MOCAP_PATHS = ("lateral90", "lateral45", "radial", "follow-fast", "follow-slow-fade")
MOCAP_VFOVS = (71.0, 90.0, 103.0, 115.0)
MOCAP_DURATION_S = 10.0
"""Longest stretch of a clip a mocap bag holds (the 07 clips are 2.2-4.3 s, 36_01 4.7 s, 36_28 19.9 s)."""


def mocap_split(prefix: str, clips: Sequence[str], obstacle_clips: Sequence[str], seed_offset: int) -> tuple[dict, dict]:
    """Bags of real clips: ({name: (terrain, path, vertical FoV deg, seed)}, {name: clip}), names prefix1...
    Each clip gets one path type and FoV, cycling through both; the terrain is the clip's own (gm-synth puts
    boxes where its feet step up), labelled obstacle for ``obstacle_clips`` and flat otherwise."""
    names = {f"{prefix}{i + 1}": clip for i, clip in enumerate(clips)}
    bags = {n: ("obstacle" if clip in obstacle_clips else "flat", MOCAP_PATHS[i % len(MOCAP_PATHS)],
                MOCAP_VFOVS[i % len(MOCAP_VFOVS)], seed_offset + i + 1) for i, (n, clip) in enumerate(names.items())}
    return bags, names


MOCAP_BAGS, MOCAP_CLIPS = mocap_split("m", [f"07_{k:02d}" for k in range(1, 13)] + ["36_01", "36_28"],
                                      ("36_01", "36_28"), 200)
"""The real mocap clips of the cVAE's validation subjects (gm_estimator.data.corpus.DEFAULT_VAL_SUBJECTS: 07 walks,
36 walks on uneven terrain), never trained on: the issue's "clips of subjects not in the cVAE's training set"."""
MOCAP_DEV_BAGS, MOCAP_DEV_CLIPS = mocap_split(
    "md", ["02_01", "05_01", "06_01", "10_04", "12_01", "12_02", "12_03", "35_01", "35_05", "35_29", "35_30",
           "03_01", "03_02", "03_03"], ("03_01", "03_02", "03_03"), 300)
"""Walks (flat) and walks on uneven terrain (03) of the cVAE's *training* subjects: real motion to choose settings
on without touching the held-out subjects. The prior has seen these clips (yet, in the sixteenth session, they
scored worse than the held-out ones: MPJPE 41.5 against 32.1 mm on flat bags)."""
MOCAP_OBSTACLE_STRETCHES = ("36_01", "36_28", "36_28@10")
"""The held-out uneven-terrain walks as 10-s stretches ("clip@start_s"): 36_01 (4.7 s) whole, 36_28 (19.9 s)
in two halves."""
MOCAP_OBSTACLE_BAGS = {f"mo{i * len(MOCAP_PATHS) + k + 1}": ("obstacle", path, MOCAP_VFOVS[(i + k) % len(MOCAP_VFOVS)],
                                                            400 + i * len(MOCAP_PATHS) + k + 1)
                       for i in range(len(MOCAP_OBSTACLE_STRETCHES)) for k, path in enumerate(MOCAP_PATHS)}
"""Every held-out obstacle stretch under every path type (mo1-mo15; FoVs cycled, seeds 401-415): the mocap split
has only two obstacle bags (m13, m14), too few for a terrain mean that one bag cannot carry."""
MOCAP_OBSTACLE_CLIPS = {n: MOCAP_OBSTACLE_STRETCHES[(int(n[2:]) - 1) // len(MOCAP_PATHS)] for n in MOCAP_OBSTACLE_BAGS}
DEFAULT_MOCAP_DIR = Path(__file__).resolve().parents[3] / "shared" / "data" / "mocap"
SPLITS = {"dev": DEV_BAGS, "heldout": HELDOUT_BAGS, "mocap": MOCAP_BAGS, "mocap_dev": MOCAP_DEV_BAGS,
          "mocap_obstacle": MOCAP_OBSTACLE_BAGS}
CLIP_OF_BAG = {**MOCAP_CLIPS, **MOCAP_DEV_CLIPS, **MOCAP_OBSTACLE_CLIPS}
"""The BVH clip of every mocap bag, "clip" or "clip@start_s" (names are unique across splits: m1..., md1..., mo1...)."""


def clip_stretch(spec: str) -> tuple[str, float]:
    """("36_28", 10.0) from "36_28@10"; a bare clip name starts at 0 s."""
    clip, _, start = spec.partition("@")
    return clip, float(start) if start else 0.0


def find_clip(mocap_dir: Path, clip: str) -> Path:
    """The BVH file of a clip name (e.g. 07_01) under ``mocap_dir``, searched recursively."""
    hits = sorted(mocap_dir.rglob(f"{clip}.bvh"))
    if not hits:
        raise SystemExit(f"--mocap {mocap_dir}: no {clip}.bvh under it (the mocap splits need the real CMU clips "
                         f"they list)")
    return hits[0]


def build(out: Path, names: list[str], jobs: int = 2, split: dict = DEV_BAGS,
          mocap_dir: Path = DEFAULT_MOCAP_DIR) -> dict[str, Path]:
    """gm-synth + the odometry run of each named bag of ``split`` (cached), ``jobs`` at a time."""
    for d in ("bags", "runs", "logs"):
        (out / d).mkdir(parents=True, exist_ok=True)

    def one(n: str) -> Path:
        terrain, path, vfov, seed = split[n]
        if n in CLIP_OF_BAG:
            clip, start = clip_stretch(CLIP_OF_BAG[n])
            # gm-synth takes any obstacle kind for a clip and builds the clip's own boxes
            return make_bag(out, "flat" if terrain == "flat" else "single-step", path, vfov, seed,
                            MOCAP_DURATION_S, motion=find_clip(mocap_dir, clip), start=start)
        return make_bag(out, terrain, path, vfov, seed, DEV_DURATION_S)

    with ThreadPoolExecutor(max_workers=max(1, jobs)) as pool:
        return dict(zip(names, pool.map(one, names)))


def _cells(scores: dict | None) -> list[str]:
    if not scores:
        return ["-"] * len(METRICS)
    return ["-" if scores.get(m) is None else f"{scores[m]:.1f}" for m in METRICS]


def report(tag: str, variant: str, sets: list[str], results: dict[str, dict], split: str = "dev") -> str:
    bags = SPLITS[split]
    lines = [f"# {split} bags, variant {variant}, tag {tag}, overrides {sets or 'none'}", "",
             "| bag | terrain | path | vFoV | " + " | ".join(SHORT) + " | optimiser s |",
             "|---" * (len(SHORT) + 5) + "|"]
    for n, r in results.items():
        terrain, path, vfov, _ = bags[n]
        opt = r.get("optimiser_s")
        lines.append(f"| {n} | {terrain} | {path} | {vfov:g} | " + " | ".join(_cells(r.get("scores")))
                     + f" | {'-' if opt is None else f'{opt:.0f}'} |")
    means = []
    for m in METRICS:
        v = [r["scores"][m] for r in results.values() if r.get("scores") and r["scores"].get(m) is not None]
        means.append(f"**{np.mean(v):.1f}**" if v else "-")
    lines.append(f"| mean | | | | " + " | ".join(means) + " | |")
    groupings = (("terrain", "by terrain (table 5.1)", lambda n: "flat" if bags[n][0] == "flat" else "obstacle"),
                 ("path", "by camera path (table 5.3)", lambda n: bags[n][1]))
    for col, label, group_of in groupings:
        lines += ["", f"{label}:", "", f"| {col} | " + " | ".join(SHORT) + " | bags |", "|---" * (len(SHORT) + 2) + "|"]
        for grp in sorted({group_of(n) for n in results}):
            members = [r for n, r in results.items() if group_of(n) == grp]
            cells = []
            for m in METRICS:
                v = [r["scores"][m] for r in members if r.get("scores") and r["scores"].get(m) is not None]
                cells.append(f"{np.mean(v):.1f}" if v else "-")
            lines.append(f"| {grp} | " + " | ".join(cells) + f" | {len(members)} |")
    failed = [n for n, r in results.items() if not r.get("scores")]
    if failed:
        lines += ["", f"failed: {', '.join(failed)} (see the logs folder)"]
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", required=True, help="folder for the dev bags, runs and results")
    ap.add_argument("--tag", default="", help="names this setting's runs and result files (required with --set)")
    ap.add_argument("--variant", default="complete")
    ap.add_argument("--set", action="append", default=[], help="estimator override PARAM=VALUE; "
                    "odometry.PARAM=VALUE overrides the odometry (gm-estimate --odometry-set)")
    ap.add_argument("--weights", default=None, help="cVAE weights (default: the shipped ones)")
    ap.add_argument("--split", choices=sorted(SPLITS), default="dev",
                    help="dev (d1-d10), heldout (h1-h10), mocap (m1-m14: real clips of held-out subjects) or "
                         "mocap_dev (md1-md14: real clips of training subjects) or mocap_obstacle (mo1-mo15: the held-out "
                         "obstacle walks under every path type)")
    ap.add_argument("--mocap", default=str(DEFAULT_MOCAP_DIR), help="folder of the BVH clips (the mocap splits)")
    ap.add_argument("--bags", default="", help="subset, e.g. d1,d4 (default: all of the split)")
    ap.add_argument("--jobs", type=int, default=2, help="gm-estimate processes at a time")
    a = ap.parse_args(argv)
    if a.set and not a.tag:
        ap.error("--set needs a --tag, so that runs of different settings are not mixed in the cache")
    split = SPLITS[a.split]
    names = [n for n in a.bags.split(",") if n] or list(split)
    unknown = [n for n in names if n not in split]
    if unknown:
        ap.error(f"unknown {a.split} bags {unknown}; known: {', '.join(split)}")
    out = Path(a.out)
    t0 = time.time()
    bags = build(out, names, a.jobs, split, Path(a.mocap))
    print(f"{a.split} bags ready in {out / 'bags'} ({time.time() - t0:.0f} s)", flush=True)
    tag = f".{a.tag}" if a.tag else ""

    def one(n: str) -> dict:
        r = run_variant(out, bags[n], a.variant, a.set, tag=tag, weights=a.weights)
        print(f"{n}: {r.get('scores') or r.get('error')}", flush=True)
        return r

    with ThreadPoolExecutor(max_workers=max(1, a.jobs)) as pool:
        results = dict(zip(names, pool.map(one, names)))
    text = report(a.tag or "default", a.variant, a.set, results, a.split)
    print(text)
    stem = f"{a.split}.{a.variant}{tag}"
    (out / f"{stem}.md").write_text(text + f"\n\ntotal {time.time() - t0:.0f} s\n")
    (out / f"{stem}.json").write_text(json.dumps({"args": vars(a), "results": results}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
