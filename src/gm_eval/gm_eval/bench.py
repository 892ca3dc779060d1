"""`gm-bench`: the thesis' accuracy tables (5.1, 5.3) on generated PFST-style bags.

    gm-bench --out DIR [--variants odometry,complete,...] [--terrains flat,single-step]
             [--paths lateral90,radial,...] [--vfovs 90,71] [--seeds 0,1] [--duration S] [--quick]

For every (terrain, camera path, vertical FoV, seed) a PFST-style bag is generated with
gm-synth's procedural motion into DIR/bags (a bag already there is reused). For every
(bag, variant) `gm-run` runs as a child process into DIR/runs/BAG/VARIANT, and its output is
scored against the bag's ground truth with gm_eval.score.score_run. A variant gm-run refuses
(the cVAE variants while the estimator is not built) or a run that fails is recorded as an
error entry carrying gm-run's message; the bench goes on with the next run.

Written: DIR/results.json (config and one record per bag x variant: terrain, path, vfov, seed,
variant, the four metrics of 5.6.1, wall time, frames; null where a metric does not apply) and
DIR/results.md (means per variant split flat / obstacle, as table 5.1, and per camera path
type, as table 5.3, plus the errors), both rewritten after every run. The tables are printed too.

--quick is a smoke run: short bags of small images (the --quick defaults of --duration, --width
and --height below) and, unless given explicitly, one terrain, one path and one FoV (QUICK_GRID:
flat, lateral90, 90 deg).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import pathlib
import shutil
import subprocess
import sys
import time
from dataclasses import asdict, dataclass

import numpy as np

from gm_detect.bag import BagError
from gm_eval import run as gm_run
from gm_eval import score
from gm_eval.synth import camera_paths
from gm_eval.synth import terrain as terrain_mod
from gm_eval.synth.render import DEFAULT_HEIGHT, DEFAULT_WIDTH
from gm_eval.synth_cli import PFST_VFOVS

ALL_VARIANTS = gm_run.VARIANTS
"""Variants of thesis table 5.1, in table order (odometry alone first)."""

DEFAULT_TERRAINS = terrain_mod.TERRAIN_KINDS
DEFAULT_PATHS = camera_paths.PATH_KINDS
DEFAULT_VFOVS = PFST_VFOVS
DEFAULT_SEEDS = (0,)
DEFAULT_DURATION_S = 8.0
DEFAULT_RUN_TIMEOUT_S = 1800.0

QUICK_DURATION_S = 1.5
QUICK_WIDTH = 180
QUICK_HEIGHT = 320
QUICK_GRID = {"terrains": ("flat",), "paths": ("lateral90",), "vfovs": (90.0,)}
"""--quick defaults for the grid axes not given on the command line."""

FLAT_TERRAIN = "flat"
TERRAIN_CLASSES = ("flat", "obstacle")
"""Table 5.1 splits flat ground from obstacles (single- and double-step)."""

RESULTS_JSON = "results.json"
RESULTS_MD = "results.md"
BAGS_DIR = "bags"
RUNS_DIR = "runs"
PARTIAL_SUFFIX = ".partial"
BAG_MARKER = "metadata.yaml"
"""A bag folder is complete once its rosbag2 metadata exists (BagWriter writes it on close)."""


class BenchError(ValueError):
    """Bad bench arguments (one line)."""


@dataclass(frozen=True)
class BagSpec:
    """One generated bag: terrain kind, PFST path type, vertical FoV (deg), seed, seconds, pixels."""

    terrain: str
    path: str
    vfov_deg: float
    seed: int
    duration_s: float
    width: int
    height: int

    @property
    def name(self) -> str:
        return (f"{self.terrain}_{self.path}_v{self.vfov_deg:g}_s{self.seed}_d{self.duration_s:g}"
                f"_{self.width}x{self.height}")


def terrain_class(terrain: str) -> str:
    """'flat' or 'obstacle' (the split of thesis table 5.1)."""
    return FLAT_TERRAIN if terrain == FLAT_TERRAIN else TERRAIN_CLASSES[1]


def ensure_bag(spec: BagSpec, bags_dir: pathlib.Path) -> pathlib.Path:
    """The bag of `spec` in bags_dir, generated (procedural motion, gm-synth) unless complete already.

    Generation writes NAME.partial and renames it when closed, so an interrupted bench never
    leaves a half bag under the final name. Raises synth_cli.SynthError / BagError.
    """
    from gm_eval import synth_cli

    final = bags_dir / spec.name
    if (final / BAG_MARKER).exists():
        return final
    if final.exists():
        raise BenchError(f"{final}: exists but is not a complete bag; remove it")
    partial = bags_dir / (spec.name + PARTIAL_SUFFIX)
    if partial.exists():
        shutil.rmtree(partial)
    motion = synth_cli.procedural_motion(spec.terrain, spec.duration_s, spec.seed, synth_cli.DEFAULT_FPS)
    synth_cli.synthesize(str(partial), motion, spec.path, spec.vfov_deg, spec.seed,
                         width=spec.width, height=spec.height, progress=False)
    os.replace(partial, final)
    return final


def run_variant(bag: pathlib.Path, variant: str, out: pathlib.Path, timeout_s: float) -> tuple[str | None, float]:
    """gm-run on `bag` with `variant` into `out` (replaced if present) as a child process.

    Returns (error, wall seconds): error is None on success, else gm-run's one-line message
    (or the exit status / timeout when it printed none).
    """
    for stale in (out, out.with_name(out.name + ".logs")):
        if stale.exists():
            shutil.rmtree(stale)
    out.parent.mkdir(parents=True, exist_ok=True)
    cmd = [sys.executable, "-m", "gm_eval.run", "--bag", str(bag), "--out", str(out), "--variant", variant,
           "--log-dir", str(out.with_name(out.name + ".logs"))]
    t0 = time.monotonic()
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s)
    except subprocess.TimeoutExpired:
        return f"gm-run: timed out after {timeout_s:g} s", time.monotonic() - t0
    wall = time.monotonic() - t0
    if proc.returncode != 0:
        lines = [ln.strip() for ln in proc.stderr.splitlines() if ln.strip()]
        return (lines[-1] if lines else f"gm-run: exit status {proc.returncode}"), wall
    return None, wall


def _null(x) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def make_record(spec: BagSpec, variant: str, *, terrain: str | None = None, result: score.ScoreResult | None = None,
                error: str | None = None, wall_s: float | None = None, frames: int | None = None) -> dict:
    """One results.json record. With `error`, the metrics are null and status is 'error'."""
    terrain = terrain or spec.terrain
    rec = {"bag": spec.name, "terrain": terrain, "terrain_class": terrain_class(terrain), "path": spec.path,
           "vfov_deg": spec.vfov_deg, "seed": spec.seed, "duration_s": spec.duration_s, "variant": variant,
           "status": "error" if error else "ok", "error": error,
           "wall_s": None if wall_s is None else round(float(wall_s), 3), "frames": frames}
    if result is not None:
        rec.update({k: _null(v) for k, v in result.metric_values().items()})
        rec.update({"frames_scored": result.frames_scored, "frames_without_estimate": result.frames_without_estimate,
                    "notes": list(result.notes)})
    else:
        rec.update({k: None for k in score.METRIC_KEYS})
        rec.update({"frames_scored": 0, "frames_without_estimate": frames, "notes": []})
    return rec


# --- tables ----------------------------------------------------------------------------------

METRIC_SHORT = {"subject_mean_position_error_mm": "subject (mm)", "camera_path_position_error_mm": "camera (mm)",
                "fov_error_deg": "FoV (deg)", "root_relative_mpjpe_mm": "MPJPE (mm)"}


def _mean(records: list[dict], key: str) -> float:
    vals = [r[key] for r in records if r["status"] == "ok" and r.get(key) is not None]
    return float(np.mean(vals)) if vals else math.nan


def _cell(x: float) -> str:
    return f"{x:.1f}" if math.isfinite(x) else "n/a"


def _runs(records: list[dict]) -> str:
    ok = sum(r["status"] == "ok" for r in records)
    return f"{ok}/{len(records)}"


def _ordered(values, order) -> list:
    present = list(dict.fromkeys(values))
    return [v for v in order if v in present] + [v for v in present if v not in order]


def format_tables(records: list[dict]) -> str:
    """Markdown: means per variant split flat / obstacle (table 5.1) and per path type (table 5.3).

    Means run over the runs that were scored ('ok') and have the metric; 'runs' is scored/total.
    """
    variants = _ordered([r["variant"] for r in records], ALL_VARIANTS)
    paths = _ordered([r["path"] for r in records], camera_paths.ALL_PATH_KINDS)
    classes = [c for c in TERRAIN_CLASSES if any(r["terrain_class"] == c for r in records)]
    out = ["## Means per variant, flat and obstacle terrain (as thesis table 5.1)", ""]
    head = ["variant"] + [f"{c} {METRIC_SHORT[k]}" for c in classes for k in score.METRIC_KEYS] + \
           [f"{c} runs" for c in classes]
    out += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for v in variants:
        cells = [v]
        by_class = {c: [r for r in records if r["variant"] == v and r["terrain_class"] == c] for c in classes}
        cells += [_cell(_mean(by_class[c], k)) for c in classes for k in score.METRIC_KEYS]
        cells += [_runs(by_class[c]) for c in classes]
        out.append("| " + " | ".join(cells) + " |")
    out += ["", "## Means per camera path type (as thesis table 5.3)", ""]
    head = ["path", "variant"] + [METRIC_SHORT[k] for k in score.METRIC_KEYS] + ["runs"]
    out += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for p in paths:
        for v in variants:
            sel = [r for r in records if r["variant"] == v and r["path"] == p]
            if sel:
                out.append("| " + " | ".join([p, v] + [_cell(_mean(sel, k)) for k in score.METRIC_KEYS]
                                             + [_runs(sel)]) + " |")
    errors: dict[tuple[str, str], int] = {}
    for r in records:
        if r["status"] == "error":
            errors[(r["variant"], r["error"])] = errors.get((r["variant"], r["error"]), 0) + 1
    if errors:
        out += ["", "## Errors (runs not scored)", ""]
        out += [f"- `{v}` x{n}: {msg}" for (v, msg), n in errors.items()]
    return "\n".join(out) + "\n"


def write_results(out_dir: pathlib.Path, config: dict, records: list[dict]) -> None:
    (out_dir / RESULTS_JSON).write_text(json.dumps({"config": config, "records": records}, indent=2) + "\n")
    (out_dir / RESULTS_MD).write_text("# gm-bench results\n\n" + format_tables(records))


# --- main ------------------------------------------------------------------------------------

def _list(text: str, kind, name: str, allowed=None) -> tuple:
    try:
        values = tuple(kind(x.strip()) for x in text.split(",") if x.strip())
    except ValueError:
        raise BenchError(f"--{name}: cannot parse {text!r} as a comma-separated list of {kind.__name__}") from None
    if not values:
        raise BenchError(f"--{name}: empty list")
    if allowed is not None:
        bad = [v for v in values if v not in allowed]
        if bad:
            raise BenchError(f"--{name}: unknown {', '.join(map(str, bad))} (known: {', '.join(allowed)})")
    return values


def bag_specs(terrains, paths, vfovs, seeds, duration_s, width, height) -> list[BagSpec]:
    """The grid, terrain-major (the order of the runs and of results.json)."""
    return [BagSpec(t, p, float(v), int(s), float(duration_s), int(width), int(height))
            for t in terrains for p in paths for v in vfovs for s in seeds]


def run_bench(out_dir: pathlib.Path, specs: list[BagSpec], variants: tuple[str, ...], *,
              run_timeout_s: float = DEFAULT_RUN_TIMEOUT_S, config: dict | None = None) -> list[dict]:
    """Generate, run and score every (bag, variant); returns the records (also written to out_dir)."""
    from tqdm import tqdm

    bags_dir, runs_dir = out_dir / BAGS_DIR, out_dir / RUNS_DIR
    bags_dir.mkdir(parents=True, exist_ok=True)
    config = config or {}
    records: list[dict] = []
    with tqdm(total=len(specs) * len(variants), desc="gm-bench", unit="run") as bar:
        for spec in specs:
            bar.set_postfix_str(f"{spec.name}: generating")
            gt, gen_error = None, None
            try:
                gt = score.load_ground_truth(ensure_bag(spec, bags_dir))
            except (ValueError, BagError, OSError) as exc:  # SynthError is a ValueError
                gen_error = f"bag generation failed: {exc}"
            for variant in variants:
                bar.set_postfix_str(f"{spec.name} / {variant}")
                if gt is None:
                    rec = make_record(spec, variant, error=gen_error)
                else:
                    terrain = str(gt.scene.get("terrain", spec.terrain))
                    frames = len(gt.frame_index)
                    err, wall = run_variant(bags_dir / spec.name, variant, runs_dir / spec.name / variant,
                                            run_timeout_s)
                    if err is None:
                        try:
                            result = score.score_run(gt, score.load_estimate(runs_dir / spec.name / variant))
                            rec = make_record(spec, variant, terrain=terrain, result=result, wall_s=wall,
                                              frames=frames)
                        except (score.ScoreError, BagError) as exc:
                            err = f"gm-score: {exc}"
                    if err is not None:
                        rec = make_record(spec, variant, terrain=terrain, error=err, wall_s=wall, frames=frames)
                records.append(rec)
                write_results(out_dir, config, records)
                bar.update(1)
    return records


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="gm-bench", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", required=True, help="output folder (bags/, runs/, results.json, results.md)")
    ap.add_argument("--variants", default=",".join(ALL_VARIANTS), help="comma-separated variants of table 5.1")
    ap.add_argument("--terrains", help=f"comma-separated, of {', '.join(terrain_mod.TERRAIN_KINDS)} (default: all)")
    ap.add_argument("--paths", help=f"comma-separated, of {', '.join(camera_paths.ALL_PATH_KINDS)} "
                                    "(default: the five PFST types)")
    ap.add_argument("--vfovs", help=f"comma-separated vertical FoVs, deg (default: {','.join(map(str, PFST_VFOVS))})")
    ap.add_argument("--seeds", default=",".join(map(str, DEFAULT_SEEDS)), help="comma-separated seeds")
    ap.add_argument("--duration", type=float, help=f"seconds of motion per bag (default {DEFAULT_DURATION_S:g}, "
                                                   f"--quick {QUICK_DURATION_S:g})")
    ap.add_argument("--width", type=int, help=f"image width, px (default {DEFAULT_WIDTH}, --quick {QUICK_WIDTH})")
    ap.add_argument("--height", type=int, help=f"image height, px (default {DEFAULT_HEIGHT}, --quick {QUICK_HEIGHT})")
    ap.add_argument("--run-timeout", type=float, default=DEFAULT_RUN_TIMEOUT_S, help="seconds per gm-run")
    ap.add_argument("--quick", action="store_true", help="smoke run: a tiny grid of short, small bags")
    args = ap.parse_args(argv)
    try:
        variants = _list(args.variants, str, "variants", ALL_VARIANTS)
        grid = QUICK_GRID if args.quick else {"terrains": DEFAULT_TERRAINS, "paths": DEFAULT_PATHS,
                                             "vfovs": DEFAULT_VFOVS}
        terrains = _list(args.terrains, str, "terrains", terrain_mod.TERRAIN_KINDS) if args.terrains \
            else grid["terrains"]
        paths = _list(args.paths, str, "paths", camera_paths.ALL_PATH_KINDS) if args.paths else grid["paths"]
        vfovs = _list(args.vfovs, float, "vfovs") if args.vfovs else grid["vfovs"]
        seeds = _list(args.seeds, int, "seeds")
        duration = args.duration if args.duration is not None else (QUICK_DURATION_S if args.quick
                                                                     else DEFAULT_DURATION_S)
        width = args.width or (QUICK_WIDTH if args.quick else DEFAULT_WIDTH)
        height = args.height or (QUICK_HEIGHT if args.quick else DEFAULT_HEIGHT)
        if not duration > 0 or width <= 0 or height <= 0 or not args.run_timeout > 0:
            raise BenchError("--duration, --width, --height and --run-timeout must be positive")
        bad_fov = [v for v in vfovs if not 0 < v < 180]
        if bad_fov:
            raise BenchError(f"--vfovs: {bad_fov} outside (0, 180) deg")
        out_dir = pathlib.Path(args.out)
        out_dir.mkdir(parents=True, exist_ok=True)
        specs = bag_specs(terrains, paths, vfovs, seeds, duration, width, height)
        config = {"variants": list(variants), "terrains": list(terrains), "paths": list(paths),
                  "vfovs": list(vfovs), "seeds": list(seeds), "duration_s": duration, "width": width,
                  "height": height, "quick": args.quick, "bags": [asdict(s) | {"name": s.name} for s in specs]}
        records = run_bench(out_dir, specs, variants, run_timeout_s=args.run_timeout, config=config)
    except BenchError as exc:
        print(f"gm-bench: error: {exc}", file=sys.stderr)
        return 2
    print(format_tables(records), end="")
    n_err = sum(r["status"] == "error" for r in records)
    print(f"gm-bench: {len(records)} runs, {len(records) - n_err} scored, {n_err} errors; "
          f"wrote {out_dir / RESULTS_JSON} and {out_dir / RESULTS_MD}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
