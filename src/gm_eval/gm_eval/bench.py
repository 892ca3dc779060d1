"""`gm-bench`: the thesis' tables 5.1-5.4 on generated PFST-style bags, with a pycolmap reference.

    gm-bench --out DIR [--motion procedural|CLIPS_DIR] [--size small|full] [--variants odometry,complete,...]
             [--schedules zero,constant,linear|none] [--reference pycolmap|none]
             [--terrains ...] [--paths ...] [--vfovs ...] [--seeds 0,1] [--duration S] [--quick]

Bags. For every grid cell (terrain, camera path, vertical FoV, seed) a PFST-style bag is generated
with gm-synth into DIR/bags (a complete bag already there is reused):
  --motion procedural (default): gm-synth's own motion; every terrain kind of the grid.
  --motion DIR: every *.bvh clip under DIR (recursively, any clips), one bag per clip x cell. The
    clip decides its terrain as gm-synth does (boxes where its feet step up): a clip whose feet
    never leave one level gets flat terrain only, a clip that steps up gets its obstacle terrain
    only. A clip gm-synth cannot use is skipped with a warning (listed in records.json's config).
  --size full (default): the five PFST path types x the four PFST FoVs x flat/obstacle terrains;
  --size small: SMALL_GRID (2 paths x 1 FoV x flat/single-step). --terrains/--paths/--vfovs override.

Runs. Per bag: `gm-run` for every variant of --variants (child processes, DIR/runs/BAG/VARIANT);
for table 5.2 the variant `complete` once more per bias schedule of --schedules (gm-run
--set schedule=S, named `complete[schedule=S]`, only when `complete` is among the variants); and
the independent reference (gm_eval.colmap_reference: pycolmap incremental SfM, one shared
SIMPLE_PINHOLE camera, focal refined), scored for camera path and FoV. A run gm-run refuses, a run
that fails and a reference that fails are recorded as failures and counted; the bench goes on.
Every finished item (bag x run) leaves DIR/runs/BAG/RUN.record.json; a second bench on the same
DIR skips those (resumable; --retry-errors redoes the failed ones). --set PARAM=VALUE goes to every
gm-run (the estimator's parameters; the bench's own items are named by variant, so use a fresh DIR
when changing it). A gm-run whose output scores no metric at all counts as a failure.

Written (rewritten after every item):
  DIR/results.json  {variant: {split: {metric: value}}}: variants are the plain variant names plus
                    `pycolmap`; splits `all`, `flat`, `obstacle` and `paths` -> {path type: {...}};
                    metrics the means subject_mm, camera_mm, fov_deg, mpjpe_mm, the counts sequences
                    and failures, and realtime_factor (video seconds / processing seconds, over the
                    scored runs). null where a variant cannot produce a metric or nothing was scored.
  DIR/records.json  config and one record per item.
  DIR/results.md    tables 5.1 (variants x all/obstacle/flat), 5.2 (bias schedules), 5.3 (path
                    types: FoV and subject error), 5.4 (flat motion: complete vs odometry vs
                    pycolmap) and the failures. The tables are printed too.

--quick is a smoke run: short bags of small images (QUICK_DURATION_S, QUICK_WIDTH x QUICK_HEIGHT)
and, unless given explicitly, QUICK_GRID (flat, lateral90, 90 deg).
"""
from __future__ import annotations

import argparse
import contextlib
import io
import json
import math
import os
import pathlib
import re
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
from gm_eval.synth_cli import DEFAULT_FPS, PFST_VFOVS

ALL_VARIANTS = gm_run.VARIANTS
"""Variants of thesis table 5.1, in table order (odometry alone first)."""
REFERENCE = "pycolmap"
REFERENCES = (REFERENCE, "none")
SCHEDULE_VARIANT = "complete"
SCHEDULES = ("zero", "constant", "linear")
"""Bias schedules of thesis table 5.2 (gm_estimator's `schedule` parameter)."""

PROCEDURAL = "procedural"
DEFAULT_TERRAINS = terrain_mod.TERRAIN_KINDS
DEFAULT_PATHS = camera_paths.PATH_KINDS
DEFAULT_VFOVS = PFST_VFOVS
DEFAULT_SEEDS = (0,)
DEFAULT_DURATION_S = 8.0
DEFAULT_RUN_TIMEOUT_S = 1800.0
SIZES = ("small", "full")
FULL_GRID = {"terrains": DEFAULT_TERRAINS, "paths": DEFAULT_PATHS, "vfovs": DEFAULT_VFOVS}
SMALL_GRID = {"terrains": ("flat", "single-step"), "paths": ("lateral90", "radial"), "vfovs": (90.0,)}

QUICK_DURATION_S = 1.5
QUICK_WIDTH = 180
QUICK_HEIGHT = 320
QUICK_GRID = {"terrains": ("flat",), "paths": ("lateral90",), "vfovs": (90.0,)}
"""--quick defaults for the grid axes not given on the command line."""

FLAT_TERRAIN = "flat"
TERRAIN_CLASSES = ("flat", "obstacle")
"""Table 5.1 splits flat ground from obstacles (single- and double-step)."""
SPLITS = ("all",) + TERRAIN_CLASSES

RESULTS_JSON = "results.json"
RECORDS_JSON = "records.json"
RESULTS_MD = "results.md"
BAGS_DIR = "bags"
RUNS_DIR = "runs"
RECORD_SUFFIX = ".record.json"
PARTIAL_SUFFIX = ".partial"
BAG_MARKER = "metadata.yaml"
"""A bag folder is complete once its rosbag2 metadata exists (BagWriter writes it on close)."""

METRICS = {"subject_mm": "subject_mean_position_error_mm", "camera_mm": "camera_path_position_error_mm",
           "fov_deg": "fov_error_deg", "mpjpe_mm": "root_relative_mpjpe_mm"}
"""results.json's metric names -> the record keys (score.METRIC_KEYS)."""
RESULT_KEYS = tuple(METRICS) + ("sequences", "failures", "realtime_factor")
REFERENCE_METRICS = ("camera_mm", "fov_deg")
"""What the pycolmap reference can produce (no body)."""


class BenchError(ValueError):
    """Bad bench arguments (one line)."""


@dataclass(frozen=True)
class BagSpec:
    """One generated bag: terrain kind, PFST path type, vertical FoV (deg), seed, seconds, pixels, motion.

    motion: 'procedural' or the path of a BVH clip; clip: a short name of the clip ('' if procedural).
    """

    terrain: str
    path: str
    vfov_deg: float
    seed: int
    duration_s: float
    width: int
    height: int
    motion: str = PROCEDURAL
    clip: str = ""

    @property
    def name(self) -> str:
        base = (f"{self.terrain}_{self.path}_v{self.vfov_deg:g}_s{self.seed}_d{self.duration_s:g}"
                f"_{self.width}x{self.height}")
        return f"{self.clip}_{base}" if self.clip else base


@dataclass(frozen=True)
class RunSpec:
    """One run per bag: a gm-run variant (with --set parameters) or the pycolmap reference."""

    variant: str
    sets: tuple[tuple[str, str], ...] = ()

    @property
    def name(self) -> str:
        if not self.sets:
            return self.variant
        return self.variant + "[" + ",".join(f"{k}={v}" for k, v in self.sets) + "]"

    @property
    def is_reference(self) -> bool:
        return self.variant == REFERENCE


def terrain_class(terrain: str) -> str:
    """'flat' or 'obstacle' (the split of thesis table 5.1)."""
    return FLAT_TERRAIN if terrain == FLAT_TERRAIN else TERRAIN_CLASSES[1]


# --- bags ------------------------------------------------------------------------------------

def find_clips(folder) -> list[pathlib.Path]:
    """Every *.bvh under folder (recursively, case-insensitive), sorted: the bench's deterministic order."""
    root = pathlib.Path(folder)
    if not root.is_dir():
        raise BenchError(f"--motion {folder}: not a folder (and not 'procedural')")
    clips = sorted(p for p in root.rglob("*") if p.is_file() and p.suffix.lower() == ".bvh")
    if not clips:
        raise BenchError(f"--motion {folder}: no .bvh clips in it")
    return clips


def clip_id(clip: pathlib.Path, root: pathlib.Path) -> str:
    """A file-name-safe, unique name of a clip: its path under root without .bvh."""
    rel = clip.relative_to(root).with_suffix("")
    return re.sub(r"[^A-Za-z0-9_.-]+", "-", "-".join(rel.parts))


def clip_terrain(clip, duration_s: float, fps: float = DEFAULT_FPS) -> str:
    """The terrain kind gm-synth gives this clip: 'flat' when its feet never leave one level, else the
    obstacle kind it found. Raises synth_cli.SynthError for a clip gm-synth cannot use."""
    from gm_eval import synth_cli

    with contextlib.redirect_stderr(io.StringIO()):  # gm-synth's "flat terrain only" remark
        motion = synth_cli.bvh_motion(str(clip), terrain_mod.TERRAIN_KINDS[1], duration_s, fps)
    return motion.terrain.kind if motion.terrain.boxes else FLAT_TERRAIN


def ensure_bag(spec: BagSpec, bags_dir: pathlib.Path) -> pathlib.Path:
    """The bag of `spec` in bags_dir, generated with gm-synth unless complete already.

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
    if spec.motion == PROCEDURAL:
        motion = synth_cli.procedural_motion(spec.terrain, spec.duration_s, spec.seed, DEFAULT_FPS)
    else:
        with contextlib.redirect_stderr(io.StringIO()):
            motion = synth_cli.bvh_motion(spec.motion, spec.terrain, spec.duration_s, DEFAULT_FPS)
    synth_cli.synthesize(str(partial), motion, spec.path, spec.vfov_deg, spec.seed,
                         width=spec.width, height=spec.height, progress=False)
    os.replace(partial, final)
    return final


# --- runs ------------------------------------------------------------------------------------

def run_variant(bag: pathlib.Path, variant: str, out: pathlib.Path, timeout_s: float,
                sets: tuple[tuple[str, str], ...] = ()) -> tuple[str | None, float]:
    """gm-run on `bag` with `variant` (and --set k=v for each of `sets`) into `out` (replaced if present).

    Returns (error, wall seconds): error is None on success, else gm-run's one-line message
    (or the exit status / timeout when it printed none).
    """
    for stale in (out, out.with_name(out.name + ".logs")):
        if stale.exists():
            shutil.rmtree(stale)
    out.parent.mkdir(parents=True, exist_ok=True)
    cmd = [sys.executable, "-m", "gm_eval.run", "--bag", str(bag), "--out", str(out), "--variant", variant,
           "--log-dir", str(out.with_name(out.name + ".logs"))]
    for k, v in sets:
        cmd += ["--set", f"{k}={v}"]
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
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


def make_record(spec: BagSpec, run: RunSpec | str, *, terrain: str | None = None,
                result: score.ScoreResult | None = None, error: str | None = None, wall_s: float | None = None,
                frames: int | None = None, video_s: float | None = None, metrics: dict | None = None,
                extra: dict | None = None) -> dict:
    """One record. With `error`, the metrics are null and status is 'error'.

    `variant` is the run's name (e.g. 'complete[schedule=constant]'), `base_variant` the plain variant.
    Metrics come from `result` (a scored gm-run) or `metrics` (record keys -> value, the reference).
    """
    run = run if isinstance(run, RunSpec) else RunSpec(run)
    terrain = terrain or spec.terrain
    rec = {"bag": spec.name, "motion": spec.clip or PROCEDURAL, "terrain": terrain,
           "terrain_class": terrain_class(terrain), "path": spec.path, "vfov_deg": spec.vfov_deg,
           "seed": spec.seed, "duration_s": spec.duration_s, "variant": run.name, "base_variant": run.variant,
           "set": dict(run.sets), "status": "error" if error else "ok", "error": error,
           "wall_s": None if wall_s is None else round(float(wall_s), 3), "frames": frames,
           "video_s": None if video_s is None else round(float(video_s), 4)}
    rec["realtime_factor"] = (round(rec["video_s"] / wall_s, 4) if not error and video_s and wall_s
                              else None)
    rec.update({k: None for k in score.METRIC_KEYS})
    if result is not None and not error:
        rec.update({k: _null(v) for k, v in result.metric_values().items()})
        rec.update({"frames_scored": result.frames_scored, "frames_without_estimate": result.frames_without_estimate,
                    "notes": list(result.notes)})
    else:
        if metrics and not error:
            rec.update({k: _null(v) for k, v in metrics.items()})
        rec.update({"frames_scored": 0, "frames_without_estimate": frames, "notes": []})
    rec.update(extra or {})
    return rec


def run_reference_child(bag: pathlib.Path, stride: int, timeout_s: float):
    """gm_eval.colmap_reference in a child process (a crash in pycolmap's native code is a counted failure,
    not the end of the bench). Returns a colmap_reference.ReferenceResult."""
    from gm_eval import colmap_reference

    cmd = [sys.executable, "-m", "gm_eval.colmap_reference", str(bag), "--stride", str(int(stride))]
    t0 = time.monotonic()
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s)
    except subprocess.TimeoutExpired:
        return colmap_reference.ReferenceResult("failed", error=f"pycolmap: timed out after {timeout_s:g} s",
                                                wall_s=time.monotonic() - t0)
    try:
        d = json.loads(proc.stdout)
        fields = colmap_reference.ReferenceResult.__dataclass_fields__
        d = {k: (math.nan if v is None and fields[k].type == "float" else v) for k, v in d.items() if k in fields}
        return colmap_reference.ReferenceResult(**d)
    except (ValueError, TypeError):
        lines = [ln.strip() for ln in proc.stderr.splitlines() if ln.strip()]
        return colmap_reference.ReferenceResult(
            "failed", error=f"pycolmap: exit status {proc.returncode}" + (f" ({lines[-1][:200]})" if lines else ""),
            wall_s=time.monotonic() - t0)


def _video_s(gt: score.GroundTruth) -> float:
    return len(gt.frame_index) / (gt.fps or DEFAULT_FPS)


def do_run(spec: BagSpec, run: RunSpec, bag: pathlib.Path, gt: score.GroundTruth, runs_dir: pathlib.Path,
           run_timeout_s: float, reference_stride: int, sets: tuple[tuple[str, str], ...] = ()) -> dict:
    """Run and score one item. A gm-run that scores no metric at all counts as a failure."""
    terrain = str(gt.scene.get("terrain", spec.terrain))
    frames = len(gt.frame_index)
    video_s = _video_s(gt)
    if run.is_reference:
        ref = run_reference_child(bag, reference_stride, run_timeout_s)
        extra = {"reference_status": ref.status, "frames_registered": ref.frames_registered,
                 "frames_used": ref.frames_used, "vfov_estimate_deg": _null(ref.vfov_deg)}
        rec = make_record(spec, run, terrain=terrain, error=ref.error if ref.status != "ok" else None,
                          wall_s=ref.wall_s, frames=frames, video_s=video_s, extra=extra,
                          metrics={METRICS["camera_mm"]: ref.camera_path_position_error_mm,
                                   METRICS["fov_deg"]: ref.fov_error_deg})
        rec["notes"] = list(ref.notes)
        rec["frames_scored"] = ref.frames_registered if ref.status == "ok" else 0
        return rec
    out = runs_dir / spec.name / run.name
    merged = tuple({**dict(sets), **dict(run.sets)}.items())
    err, wall = run_variant(bag, run.variant, out, run_timeout_s, merged)
    if err is None:
        try:
            result = score.score_run(gt, score.load_estimate(out))
            if any(math.isfinite(v) for v in result.metric_values().values()):
                return make_record(spec, run, terrain=terrain, result=result, wall_s=wall, frames=frames,
                                   video_s=video_s)
            err = "nothing scored: " + "; ".join(result.notes)
        except (score.ScoreError, BagError) as exc:
            err = f"gm-score: {exc}"
    return make_record(spec, run, terrain=terrain, error=err, wall_s=wall, frames=frames, video_s=video_s)


# --- aggregation -----------------------------------------------------------------------------

def _mean(records: list[dict], key: str) -> float:
    vals = [r[key] for r in records if r["status"] == "ok" and r.get(key) is not None]
    return float(np.mean(vals)) if vals else math.nan


def aggregate(records: list[dict]) -> dict:
    """{metric: value} of RESULT_KEYS over `records` (one variant, one split)."""
    out = {k: _null(_mean(records, key)) for k, key in METRICS.items()}
    ok = [r for r in records if r["status"] == "ok"]
    out["sequences"] = len(records)
    out["failures"] = len(records) - len(ok)
    video = sum(r.get("video_s") or 0.0 for r in ok)
    wall = sum(r.get("wall_s") or 0.0 for r in ok)
    out["realtime_factor"] = round(video / wall, 4) if ok and video > 0 and wall > 0 else None
    return out


def results_json(records: list[dict], paths=()) -> dict:
    """The documented results.json: {variant: {split: {metric: value}}} for the plain variants + pycolmap."""
    plain = [r for r in records if not r.get("set")]
    variants = _ordered([r["variant"] for r in plain], ALL_VARIANTS + (REFERENCE,))
    paths = _ordered(list(paths) + [r["path"] for r in plain], camera_paths.ALL_PATH_KINDS)
    out: dict = {}
    for v in variants:
        sel = [r for r in plain if r["variant"] == v]
        entry = {"all": aggregate(sel)}
        for c in TERRAIN_CLASSES:
            entry[c] = aggregate([r for r in sel if r["terrain_class"] == c])
        entry["paths"] = {p: aggregate([r for r in sel if r["path"] == p]) for p in paths}
        if v == REFERENCE:  # no body: these are not produced at all
            for split in [entry[s] for s in SPLITS] + list(entry["paths"].values()):
                for k in METRICS:
                    if k not in REFERENCE_METRICS:
                        split[k] = None
        out[v] = entry
    return out


# --- tables ----------------------------------------------------------------------------------

METRIC_SHORT = {"subject_mm": "subject (mm)", "camera_mm": "camera (mm)", "fov_deg": "FoV (deg)",
                "mpjpe_mm": "MPJPE (mm)"}


def _cell(x) -> str:
    return "n/a" if x is None or not math.isfinite(x) else f"{x:.1f}"


def _runs(agg: dict) -> str:
    return f"{agg['sequences'] - agg['failures']}/{agg['sequences']}"


def _ordered(values, order) -> list:
    present = list(dict.fromkeys(values))
    return [v for v in order if v in present] + [v for v in present if v not in order]


def _table(head: list[str], rows: list[list[str]]) -> list[str]:
    return ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)] + ["| " + " | ".join(r) + " |" for r in rows]


def _split_rows(records: list[dict], names: list[str], splits) -> list[list[str]]:
    rows = []
    for v in names:
        sel = [r for r in records if r["variant"] == v]
        aggs = {s: aggregate(sel if s == "all" else [r for r in sel if r["terrain_class"] == s]) for s in splits}
        rows.append([v] + [_cell(aggs[s][k]) for s in splits for k in METRICS] + [_runs(aggs[s]) for s in splits])
    return rows


def format_tables(records: list[dict]) -> str:
    """Markdown tables 5.1-5.4 and the failures. Means run over the scored ('ok') runs that have the
    metric; 'runs' is scored/total; n/a where nothing was scored or the run cannot produce it."""
    all_names = _ordered([r["variant"] for r in records], ALL_VARIANTS + (REFERENCE,))
    plain = [v for v in all_names if "[" not in v]
    sched = [v for v in all_names if v.startswith(SCHEDULE_VARIANT + "[")]
    paths = _ordered([r["path"] for r in records], camera_paths.ALL_PATH_KINDS)
    splits = ("all",) + tuple(c for c in ("obstacle", "flat") if any(r["terrain_class"] == c for r in records))
    head = ["variant"] + [f"{s} {METRIC_SHORT[k]}" for s in splits for k in METRICS] + [f"{s} runs" for s in splits]
    out = ["## Variants, all / obstacle / flat terrain (as thesis table 5.1)", ""]
    out += _table(head, _split_rows(records, plain, splits))
    if sched:
        out += ["", "## Bias schedules of the complete method (as thesis table 5.2)", ""]
        out += _table(head, _split_rows(records, sched, splits))
    out += ["", "## Camera path types: FoV and subject error (as thesis table 5.3)", ""]
    rows = []
    for p in paths:
        for v in plain:
            sel = [r for r in records if r["variant"] == v and r["path"] == p]
            if sel:
                a = aggregate(sel)
                rows.append([p, v, _cell(a["fov_deg"]), _cell(a["subject_mm"]), _cell(a["camera_mm"]), _runs(a)])
    out += _table(["path", "variant", "FoV (deg)", "subject (mm)", "camera (mm)", "runs"], rows)
    flat = [r for r in records if r["terrain_class"] == FLAT_TERRAIN]
    out += ["", "## Flat motion: complete method vs odometry vs pycolmap (as thesis table 5.4)", ""]
    rows = []
    for v in (SCHEDULE_VARIANT, "odometry", REFERENCE):
        sel = [r for r in flat if r["variant"] == v]
        if sel:
            a = aggregate(sel)
            rows.append([v] + [_cell(a[k]) for k in METRICS] + [_cell(a["realtime_factor"]) if a["realtime_factor"]
                                                                 is None else f"{a['realtime_factor']:.2f}", _runs(a)])
    out += _table(["variant"] + [METRIC_SHORT[k] for k in METRICS] + ["realtime factor", "runs"], rows) if rows \
        else ["(no flat-terrain runs of complete, odometry or pycolmap)"]
    errors: dict[tuple[str, str], int] = {}
    for r in records:
        if r["status"] == "error":
            errors[(r["variant"], r["error"])] = errors.get((r["variant"], r["error"]), 0) + 1
    if errors:
        out += ["", "## Failures (runs not scored)", ""]
        out += [f"- `{v}` x{n}: {msg}" for (v, msg), n in errors.items()]
    return "\n".join(out) + "\n"


def write_results(out_dir: pathlib.Path, config: dict, records: list[dict]) -> None:
    def dump(name: str, text: str) -> None:
        tmp = out_dir / (name + ".tmp")
        tmp.write_text(text)
        os.replace(tmp, out_dir / name)

    dump(RECORDS_JSON, json.dumps({"config": config, "records": records}, indent=2) + "\n")
    dump(RESULTS_JSON, json.dumps(results_json(records, config.get("paths", ())), indent=2) + "\n")
    dump(RESULTS_MD, "# gm-bench results\n\n" + format_tables(records))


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


def bag_specs(terrains, paths, vfovs, seeds, duration_s, width, height, clips=()) -> list[BagSpec]:
    """The grid, terrain-major (the order of the runs). With `clips` ((path, id, terrain kind), ...)
    one bag per clip x path x FoV x seed, the terrain the clip's own (only if its class is in terrains)."""
    if not clips:
        return [BagSpec(t, p, float(v), int(s), float(duration_s), int(width), int(height))
                for t in terrains for p in paths for v in vfovs for s in seeds]
    classes = {terrain_class(t) for t in terrains}
    return [BagSpec(kind, p, float(v), int(s), float(duration_s), int(width), int(height), str(path), cid)
            for path, cid, kind in clips if terrain_class(kind) in classes
            for p in paths for v in vfovs for s in seeds]


def run_specs(variants, schedules, reference: str) -> list[RunSpec]:
    runs = [RunSpec(v) for v in variants]
    if SCHEDULE_VARIANT in variants:
        runs += [RunSpec(SCHEDULE_VARIANT, (("schedule", s),)) for s in schedules]
    if reference == REFERENCE:
        runs.append(RunSpec(REFERENCE))
    return runs


def _record_path(runs_dir: pathlib.Path, spec: BagSpec, run: RunSpec) -> pathlib.Path:
    return runs_dir / spec.name / (run.name + RECORD_SUFFIX)


def _load_record(path: pathlib.Path) -> dict | None:
    try:
        rec = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return rec if isinstance(rec, dict) and "status" in rec else None


def run_bench(out_dir: pathlib.Path, specs: list[BagSpec], runs: list[RunSpec] | tuple[str, ...], *,
              run_timeout_s: float = DEFAULT_RUN_TIMEOUT_S, config: dict | None = None,
              retry_errors: bool = False, reference_stride: int | None = None,
              sets: tuple[tuple[str, str], ...] = ()) -> list[dict]:
    """Generate, run and score every (bag, run), skipping items finished before; returns the records
    (also written to out_dir). config['skipped'] gets the number of items resumed from disk."""
    from tqdm import tqdm

    from gm_eval import colmap_reference

    runs = [r if isinstance(r, RunSpec) else RunSpec(r) for r in runs]
    stride = reference_stride or colmap_reference.DEFAULT_STRIDE
    bags_dir, runs_dir = out_dir / BAGS_DIR, out_dir / RUNS_DIR
    bags_dir.mkdir(parents=True, exist_ok=True)
    config = config if config is not None else {}
    config["skipped"] = 0
    records: list[dict] = []
    with tqdm(total=len(specs) * len(runs), desc="gm-bench", unit="run") as bar:
        for spec in specs:
            todo = []
            for run in runs:
                done = _load_record(_record_path(runs_dir, spec, run))
                if done is not None and not (retry_errors and done["status"] == "error"):
                    records.append(done)
                    config["skipped"] += 1
                    bar.update(1)
                else:
                    todo.append(run)
            if not todo:
                continue
            bar.set_postfix_str(f"{spec.name}: generating")
            gt, gen_error = None, None
            try:
                gt = score.load_ground_truth(ensure_bag(spec, bags_dir))
            except (ValueError, BagError, OSError) as exc:  # SynthError is a ValueError
                gen_error = f"bag generation failed: {exc}"
            for run in todo:
                bar.set_postfix_str(f"{spec.name} / {run.name}")
                if gt is None:
                    rec = make_record(spec, run, error=gen_error)
                else:
                    rec = do_run(spec, run, bags_dir / spec.name, gt, runs_dir, run_timeout_s, stride, sets)
                path = _record_path(runs_dir, spec, run)
                path.parent.mkdir(parents=True, exist_ok=True)
                path.write_text(json.dumps(rec, indent=2) + "\n")
                records.append(rec)
                write_results(out_dir, config, records)
                bar.update(1)
    write_results(out_dir, config, records)
    return records


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="gm-bench", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", required=True, help="output folder (bags/, runs/, results.json, records.json, results.md)")
    ap.add_argument("--motion", default=PROCEDURAL, help="'procedural' or a folder of BVH clips")
    ap.add_argument("--size", choices=SIZES, default="full", help="grid: small (2 paths x 1 FoV x flat/obstacle) or "
                                                                  "full (5 paths x 4 FoVs x all terrains)")
    ap.add_argument("--variants", default=",".join(ALL_VARIANTS), help="comma-separated variants of table 5.1")
    ap.add_argument("--schedules", default=",".join(SCHEDULES),
                    help="bias schedules for table 5.2 (runs of `complete`), or 'none'")
    ap.add_argument("--set", action="append", default=[], metavar="PARAM=VALUE",
                    help="estimator parameter for every gm-run (repeatable; table 5.2's runs override schedule)")
    ap.add_argument("--reference", choices=REFERENCES, default=REFERENCE, help="independent SfM reference")
    ap.add_argument("--reference-stride", type=int, help="pycolmap uses every N-th frame (default 3)")
    ap.add_argument("--terrains", help=f"comma-separated, of {', '.join(terrain_mod.TERRAIN_KINDS)}")
    ap.add_argument("--paths", help=f"comma-separated, of {', '.join(camera_paths.ALL_PATH_KINDS)}")
    ap.add_argument("--vfovs", help=f"comma-separated vertical FoVs, deg (PFST: {','.join(map(str, PFST_VFOVS))})")
    ap.add_argument("--seeds", default=",".join(map(str, DEFAULT_SEEDS)), help="comma-separated seeds")
    ap.add_argument("--duration", type=float, help=f"seconds of motion per bag (default {DEFAULT_DURATION_S:g}, "
                                                   f"--quick {QUICK_DURATION_S:g})")
    ap.add_argument("--width", type=int, help=f"image width, px (default {DEFAULT_WIDTH}, --quick {QUICK_WIDTH})")
    ap.add_argument("--height", type=int, help=f"image height, px (default {DEFAULT_HEIGHT}, --quick {QUICK_HEIGHT})")
    ap.add_argument("--run-timeout", type=float, default=DEFAULT_RUN_TIMEOUT_S, help="seconds per gm-run")
    ap.add_argument("--retry-errors", action="store_true", help="redo finished items that failed")
    ap.add_argument("--quick", action="store_true", help="smoke run: a tiny grid of short, small bags")
    args = ap.parse_args(argv)
    try:
        variants = _list(args.variants, str, "variants", ALL_VARIANTS)
        schedules = () if args.schedules.strip() == "none" else _list(args.schedules, str, "schedules", SCHEDULES)
        grid = QUICK_GRID if args.quick else (SMALL_GRID if args.size == "small" else FULL_GRID)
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
        sets = []
        for item in args.set:
            if "=" not in item or not item.split("=", 1)[0].strip():
                raise BenchError(f"--set {item!r}: expected PARAM=VALUE")
            k, v = item.split("=", 1)
            sets.append((k.strip(), v.strip()))
        sets = tuple(sets)
        if args.reference_stride is not None and args.reference_stride < 1:
            raise BenchError("--reference-stride must be at least 1")
        bad_fov = [v for v in vfovs if not 0 < v < 180]
        if bad_fov:
            raise BenchError(f"--vfovs: {bad_fov} outside (0, 180) deg")
        clips, skipped_clips = [], []
        if args.motion != PROCEDURAL:
            root = pathlib.Path(args.motion)
            for clip in find_clips(root):
                try:
                    clips.append((clip.resolve(), clip_id(clip, root), clip_terrain(clip, duration)))
                except ValueError as exc:  # SynthError: gm-synth cannot use this clip
                    skipped_clips.append(str(exc))
                    print(f"gm-bench: skipping clip: {exc}", file=sys.stderr)
            if not clips:
                raise BenchError(f"--motion {args.motion}: no usable clip ({len(skipped_clips)} skipped)")
        out_dir = pathlib.Path(args.out)
        out_dir.mkdir(parents=True, exist_ok=True)
        specs = bag_specs(terrains, paths, vfovs, seeds, duration, width, height, clips)
        runs = run_specs(variants, schedules, args.reference)
        config = {"motion": args.motion, "size": args.size, "variants": list(variants),
                  "runs": [r.name for r in runs], "terrains": list(terrains), "paths": list(paths),
                  "vfovs": list(vfovs), "seeds": list(seeds), "duration_s": duration, "width": width,
                  "height": height, "quick": args.quick, "reference": args.reference,
                  "set": dict(sets),
                  "clips": [{"clip": str(p), "name": c, "terrain": k} for p, c, k in clips],
                  "skipped_clips": skipped_clips, "bags": [asdict(s) | {"name": s.name} for s in specs]}
        records = run_bench(out_dir, specs, runs, run_timeout_s=args.run_timeout, config=config,
                            retry_errors=args.retry_errors, reference_stride=args.reference_stride,
                            sets=sets)
    except BenchError as exc:
        print(f"gm-bench: error: {exc}", file=sys.stderr)
        return 2
    print(format_tables(records), end="")
    n_err = sum(r["status"] == "error" for r in records)
    print(f"gm-bench: {len(records)} runs ({config['skipped']} resumed), {len(records) - n_err} scored, "
          f"{n_err} failures; wrote {out_dir / RESULTS_JSON}, {out_dir / RECORDS_JSON} and {out_dir / RESULTS_MD}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
