"""The development bags on which the estimator's defaults are chosen, and one command to score a setting on them.

    python bench/estimator/dev_set.py --out DIR --tag TAG [--variant complete] [--set PARAM=VALUE ...]
        [--jobs 2] [--bags d1,d2,...]

Ten PFST-style bags (``DEV_BAGS``: every path type, flat / single-step / double-step terrain, the four
PFST field-of-views, 4.5 s, seeds 11-20) are built once into DIR/bags with gm-synth, and
``gm-run --variant odometry`` records their simulated detections and odometry once. Then gm-estimate
runs the variant with the given overrides on each bag (``--jobs`` at a time; the estimator is
deterministic, so a setting needs one run), and the script prints a per-bag table with the means and
writes DIR/TAG.json and DIR/TAG.md. Runs are cached by tag, so a repeated command only re-prints.

The held-out bags of ``bench_variants.py`` (seeds 100-101) are disjoint from these: choose a setting
here, then confirm it there. Before the tenth session the dev bags lived only in /tmp and were lost;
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


def build(out: Path, names: list[str], jobs: int = 2) -> dict[str, Path]:
    """gm-synth + the odometry run of each named dev bag (cached), ``jobs`` at a time."""
    for d in ("bags", "runs", "logs"):
        (out / d).mkdir(parents=True, exist_ok=True)

    def one(n: str) -> Path:
        terrain, path, vfov, seed = DEV_BAGS[n]
        return make_bag(out, terrain, path, vfov, seed, DEV_DURATION_S)

    with ThreadPoolExecutor(max_workers=max(1, jobs)) as pool:
        return dict(zip(names, pool.map(one, names)))


def _cells(scores: dict | None) -> list[str]:
    if not scores:
        return ["-"] * len(METRICS)
    return ["-" if scores.get(m) is None else f"{scores[m]:.1f}" for m in METRICS]


def report(tag: str, variant: str, sets: list[str], results: dict[str, dict]) -> str:
    lines = [f"# Dev bags, variant {variant}, tag {tag}, overrides {sets or 'none'}", "",
             "| bag | terrain | path | vFoV | " + " | ".join(SHORT) + " | optimiser s |",
             "|---" * (len(SHORT) + 5) + "|"]
    for n, r in results.items():
        terrain, path, vfov, _ = DEV_BAGS[n]
        opt = r.get("optimiser_s")
        lines.append(f"| {n} | {terrain} | {path} | {vfov:g} | " + " | ".join(_cells(r.get("scores")))
                     + f" | {'-' if opt is None else f'{opt:.0f}'} |")
    means = []
    for m in METRICS:
        v = [r["scores"][m] for r in results.values() if r.get("scores") and r["scores"].get(m) is not None]
        means.append(f"**{np.mean(v):.1f}**" if v else "-")
    lines.append(f"| mean | | | | " + " | ".join(means) + " | |")
    failed = [n for n, r in results.items() if not r.get("scores")]
    if failed:
        lines += ["", f"failed: {', '.join(failed)} (see the logs folder)"]
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", required=True, help="folder for the dev bags, runs and results")
    ap.add_argument("--tag", default="", help="names this setting's runs and result files (required with --set)")
    ap.add_argument("--variant", default="complete")
    ap.add_argument("--set", action="append", default=[], help="estimator override PARAM=VALUE")
    ap.add_argument("--weights", default=None, help="cVAE weights (default: the shipped ones)")
    ap.add_argument("--bags", default=",".join(DEV_BAGS), help="subset, e.g. d1,d4")
    ap.add_argument("--jobs", type=int, default=2, help="gm-estimate processes at a time")
    a = ap.parse_args(argv)
    if a.set and not a.tag:
        ap.error("--set needs a --tag, so that runs of different settings are not mixed in the cache")
    names = [n for n in a.bags.split(",") if n]
    unknown = [n for n in names if n not in DEV_BAGS]
    if unknown:
        ap.error(f"unknown dev bags {unknown}; known: {', '.join(DEV_BAGS)}")
    out = Path(a.out)
    t0 = time.time()
    bags = build(out, names, a.jobs)
    print(f"dev bags ready in {out / 'bags'} ({time.time() - t0:.0f} s)", flush=True)
    tag = f".{a.tag}" if a.tag else ""

    def one(n: str) -> dict:
        r = run_variant(out, bags[n], a.variant, a.set, tag=tag, weights=a.weights)
        print(f"{n}: {r.get('scores') or r.get('error')}", flush=True)
        return r

    with ThreadPoolExecutor(max_workers=max(1, a.jobs)) as pool:
        results = dict(zip(names, pool.map(one, names)))
    text = report(a.tag or "default", a.variant, a.set, results)
    print(text)
    stem = f"{a.variant}{tag}"
    (out / f"{stem}.md").write_text(text + f"\n\ntotal {time.time() - t0:.0f} s\n")
    (out / f"{stem}.json").write_text(json.dumps({"args": vars(a), "results": results}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
