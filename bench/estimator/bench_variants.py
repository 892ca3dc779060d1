"""Table 5.1 on held-out PFST-style bags: every estimator variant, deterministic (gm-estimate).

    python bench/estimator/bench_variants.py --out DIR [--variants cvae,cvae_spe,cvae_ransac,complete]
        [--terrains flat,single-step] [--paths lateral90,radial,follow-fast] [--vfov 90] [--seed 100]
        [--duration 4] [--set PARAM=VALUE ...] [--schedules zero,constant,linear] [--weights CVAE.pt]

Per bag (generated once with gm-synth into DIR/bags, seeds disjoint from anything used while the
defaults were chosen): `gm-run --variant odometry` records the simulated detections and the
odometry-alone path (its camera score is the `odometry` row), then `gm-estimate` runs each variant on
the same detections, so the variants differ only in the estimator. Prints a table of means per
variant, split flat / obstacle (like thesis table 5.1) and per path type (table 5.3), and writes
DIR/results.json and DIR/results.md. gm-bench (gm_eval.bench) does the same through the ROS graph.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

METRICS = ("subject_mean_position_error_mm", "camera_path_position_error_mm", "fov_error_deg",
           "root_relative_mpjpe_mm")
SHORT = ("subject mm", "camera mm", "FoV deg", "MPJPE mm")
BIN = Path(sys.executable).parent


def _run(cmd: list[str], log: Path) -> int:
    with open(log, "w") as f:
        return subprocess.call(cmd, stdout=f, stderr=subprocess.STDOUT)


def make_bag(out: Path, terrain: str, path: str, vfov: float, seed: int, duration: float,
             motion: Path | None = None, start: float = 0.0) -> Path:
    """gm-synth bag DIR/bags/NAME (procedural motion, or the BVH clip ``motion`` from ``start`` seconds on,
    whose name, with ``s<start>`` after it when the cut is not at 0, then leads NAME) and its recorded
    detections and odometry NAME.run (``gm-run --variant odometry``); both cached."""
    lead = terrain if motion is None else motion.stem + (f"s{start:g}" if start else "")
    bag = out / "bags" / f"{lead}_{path}_{int(vfov)}_{seed}"
    if not bag.exists():
        tmp = bag.with_name(bag.name + ".partial")
        subprocess.run(["rm", "-rf", str(tmp)])
        extra = ["--motion", str(motion), "--start", f"{start:g}"] if motion is not None else []
        code = _run([str(BIN / "gm-synth"), "--terrain", terrain, "--path", path, "--vfov", str(vfov), "--seed",
                     str(seed), "--duration", str(duration), "--out", str(tmp)] + extra,
                    out / "logs" / f"{bag.name}.synth.log")
        if code != 0:
            raise RuntimeError(f"gm-synth failed for {bag.name}")
        tmp.rename(bag)
    run = bag.with_name(bag.name + ".run")
    if not run.exists():
        code = _run([str(BIN / "gm-run"), "--bag", str(bag), "--out", str(run), "--variant", "odometry",
                     "--log-dir", str(out / "logs" / f"{bag.name}.run.logs")], out / "logs" / f"{bag.name}.run.log")
        if code != 0:
            raise RuntimeError(f"gm-run (odometry) failed for {bag.name}")
    return bag


def score_odometry(bag: Path) -> dict:
    from gm_eval.score import load_estimate, load_ground_truth, score_run
    r = score_run(load_ground_truth(bag), load_estimate(bag.with_name(bag.name + ".run")))
    return {k: (None if not np.isfinite(v) else float(v)) for k, v in r.metric_values().items()}


ODOMETRY_PREFIX = "odometry."


def run_variant(out: Path, bag: Path, variant: str, sets: list[str], tag: str = "", weights: str | None = None) -> dict:
    """gm-estimate of one variant on one bag (cached in DIR/runs by bag, variant, tag and weights file name)."""
    est = out / "runs" / (f"{bag.name}.{variant}{tag}" + (f".{Path(weights).stem}" if weights else ""))
    js = est.parent / (est.name + ".json")
    if not js.exists():
        subprocess.run(["rm", "-rf", str(est)])
        args = [str(BIN / "gm-estimate"), "--bag", str(bag), "--detections", str(bag.with_name(bag.name + ".run")),
                "--out", str(est), "--variant", variant, "--json", str(js), "--no-progress"]
        for s in sets:  # odometry.PARAM=VALUE goes to the odometry (gm-estimate --odometry-set)
            args += ["--odometry-set", s[len(ODOMETRY_PREFIX):]] if s.startswith(ODOMETRY_PREFIX) else ["--set", s]
        if weights:
            args += ["--weights", weights]
        log = out / "logs" / f"{est.name}.log"
        if _run(args, log) != 0:
            return {"error": log.read_text()[-400:]}
    return json.loads(js.read_text())


def _metric_cells(rs: list[dict]) -> list[str]:
    """Means of METRICS over the records' scores (None = not applicable), formatted; "-" where none."""
    means = [np.nanmean([np.nan if r["scores"][m] is None else r["scores"][m] for r in rs]) for m in METRICS]
    return ["-" if not np.isfinite(x) else f"{x:.1f}" for x in means]


def table(records: list[dict], key: str, values: list[str], variants: list[str]) -> str:
    lines = [f"| variant | {key} | " + " | ".join(SHORT) + " | runs |", "|---" * (len(SHORT) + 3) + "|"]
    for v in variants:
        for val in values:
            rs = [r for r in records if r["variant"] == v and r[key] == val and r.get("scores")]
            if not rs:
                continue
            lines.append(f"| {v} | {val} | " + " | ".join(_metric_cells(rs)) + f" | {len(rs)} |")
    return "\n".join(lines)


REFINEMENT = ("refinements_per_window", "converged_fraction", "seconds_per_window")


def schedule_table(records: list[dict], schedules: list[str]) -> str:
    """Table 5.2: the complete method per bias schedule, with the refinement loop's round trips."""
    lines = ["| schedule | " + " | ".join(SHORT) + " | refinements / window | converged windows | s / window | runs |",
             "|---" * (len(SHORT) + 5) + "|"]
    for sch in schedules:
        rs = [r for r in records if r.get("schedule") == sch and r.get("scores")]
        if not rs:
            continue
        extra = [np.nanmean([np.nan if r.get(k) is None else r[k] for r in rs]) for k in REFINEMENT]
        cells = _metric_cells(rs) + [f"{extra[0]:.2f}", f"{100 * extra[1]:.0f} %", f"{extra[2]:.2f}"]
        lines.append(f"| {sch} | " + " | ".join(cells) + f" | {len(rs)} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", required=True)
    ap.add_argument("--variants", default="cvae,cvae_spe,cvae_ransac,complete")
    ap.add_argument("--terrains", default="flat,single-step")
    ap.add_argument("--paths", default="lateral90,radial,follow-fast")
    ap.add_argument("--vfov", type=float, default=90.0)
    ap.add_argument("--seed", type=int, default=100)
    ap.add_argument("--duration", type=float, default=4.0)
    ap.add_argument("--set", action="append", default=[])
    ap.add_argument("--weights", default=None, help="cVAE weights for every variant (default: the shipped ones)")
    ap.add_argument("--schedules", default="", help="also run `complete` with each bias schedule (table 5.2), "
                    "e.g. zero,constant,linear")
    a = ap.parse_args(argv)
    schedules = [x for x in a.schedules.split(",") if x]
    out = Path(a.out)
    for d in ("bags", "runs", "logs"):
        (out / d).mkdir(parents=True, exist_ok=True)
    variants = [x for x in a.variants.split(",") if x]  # empty: only the schedules
    records = []
    t0 = time.time()
    for terrain in a.terrains.split(","):
        for k, path in enumerate(a.paths.split(",")):
            bag = make_bag(out, terrain, path, a.vfov, a.seed + k, a.duration)
            kind = "flat" if terrain == "flat" else "obstacle"
            records.append({"bag": bag.name, "terrain": kind, "path": path, "variant": "odometry",
                            "scores": score_odometry(bag)})
            for v in variants:
                r = run_variant(out, bag, v, a.set, weights=a.weights)
                records.append({"bag": bag.name, "terrain": kind, "path": path, "variant": v,
                                "scores": r.get("scores"), "error": r.get("error"), "wall_s": r.get("wall_s"),
                                "optimiser_s": r.get("optimiser_s"), "frames": r.get("frames")})
                print(f"{bag.name} {v}: {r.get('scores') or r.get('error')}", flush=True)
            for sch in schedules:
                r = run_variant(out, bag, "complete", a.set + [f"schedule={sch}"], tag=f".schedule_{sch}",
                                weights=a.weights)
                records.append({"bag": bag.name, "terrain": kind, "path": path, "variant": f"complete/{sch}",
                                "schedule": sch, "scores": r.get("scores"), "error": r.get("error"),
                                **{k: r.get(k) for k in REFINEMENT}})
                print(f"{bag.name} complete schedule {sch}: {r.get('scores') or r.get('error')}", flush=True)
    allv = ["odometry"] + variants
    md = ["# Estimator variants on held-out PFST-style bags (bench/estimator/bench_variants.py)", "",
          f"bags: terrains {a.terrains}, paths {a.paths}, vfov {a.vfov:g}, seeds from {a.seed}, {a.duration:g} s; "
          f"estimator overrides: {a.set or 'none'}; cVAE weights: {a.weights or 'shipped'}; total {time.time() - t0:.0f} s", "",
          "## By terrain (table 5.1)", "", table(records, "terrain", ["flat", "obstacle"], allv), "",
          "## By camera path (table 5.3)", "", table(records, "path", a.paths.split(","), allv), ""]
    if schedules:
        md += ["## Bias schedules (table 5.2, complete)", "", schedule_table(records, schedules), ""]
    text = "\n".join(md)
    print(text)
    (out / "results.md").write_text(text)
    (out / "results.json").write_text(json.dumps({"args": vars(a), "records": records}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
