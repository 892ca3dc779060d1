"""gm-bench: results.json's documented shape, failure counting, resuming, BVH folders, the pycolmap reference."""
import json
import math
import pathlib
import shutil
import subprocess
import sys

import pytest

from gm_eval import bench, colmap_reference, score

BENCH_TIMEOUT_S = 240
MOCAP = pathlib.Path("/work/shared/data/mocap")
TINY_CLIP = MOCAP / "cmu-mb_chrystianosaraujo-motion-viewer/09/09_02.bvh"  # a short run, ~100 kB
SPLIT_KEYS = {"subject_mm", "camera_mm", "fov_deg", "mpjpe_mm", "sequences", "failures", "realtime_factor"}
# odometry scores; cvae is refused by gm-run (a bad estimator parameter); the pycolmap reference gets one
# image (stride 1000) and fails fast: two failures to count.
QUICK_ARGS = ("--quick", "--variants", "odometry,cvae", "--set", "schedule=bogus", "--reference-stride", "1000")


def _bench(*args):
    return subprocess.run(["nice", sys.executable, "-m", "gm_eval.bench", *map(str, args)], capture_output=True,
                          text=True, timeout=BENCH_TIMEOUT_S)


@pytest.fixture(scope="module")
def quick_bench(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench")
    proc = _bench("--out", out, *QUICK_ARGS)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return out, proc


def _check_split(split):
    assert set(split) == SPLIT_KEYS, split
    assert isinstance(split["sequences"], int) and isinstance(split["failures"], int)
    for k in SPLIT_KEYS - {"sequences", "failures"}:
        assert split[k] is None or (isinstance(split[k], float) and math.isfinite(split[k])), (k, split[k])


def test_results_json_has_the_documented_shape(quick_bench):
    out, proc = quick_bench
    results = json.loads((out / bench.RESULTS_JSON).read_text())
    assert set(results) == {"odometry", "cvae", "pycolmap"}
    for variant, entry in results.items():
        assert set(entry) == {"all", "flat", "obstacle", "paths"}, variant
        assert set(entry["paths"]) == {"lateral90"}
        for split in [entry["all"], entry["flat"], entry["obstacle"], *entry["paths"].values()]:
            _check_split(split)
        assert entry["obstacle"]["sequences"] == 0  # --quick: flat terrain only
        assert entry["all"]["sequences"] == entry["flat"]["sequences"] == 1
    odo = results["odometry"]["all"]
    assert odo["failures"] == 0 and odo["camera_mm"] > 0 and odo["realtime_factor"] > 0
    assert odo["subject_mm"] is None and odo["fov_deg"] is None and odo["mpjpe_mm"] is None  # no body, no focal
    cvae = results["cvae"]["all"]
    assert cvae["failures"] == 1 and all(cvae[k] is None for k in ("subject_mm", "camera_mm", "realtime_factor"))
    ref = results["pycolmap"]["all"]
    assert ref["failures"] == 1 and ref["subject_mm"] is None and ref["mpjpe_mm"] is None
    assert results["odometry"]["paths"]["lateral90"] == odo

    records = json.loads((out / bench.RECORDS_JSON).read_text())["records"]
    assert [r["variant"] for r in records] == ["odometry", "cvae", "pycolmap"]
    odo_rec, cvae_rec, ref_rec = records
    assert odo_rec["status"] == "ok" and odo_rec["frames_scored"] == odo_rec["frames"] > 0
    assert odo_rec["video_s"] > 0 and odo_rec["wall_s"] > 0
    assert cvae_rec["status"] == "error" and "schedule" in cvae_rec["error"]
    assert all(cvae_rec[k] is None for k in score.METRIC_KEYS)
    assert ref_rec["status"] == "error" and "pycolmap" in ref_rec["error"]
    md = (out / bench.RESULTS_MD).read_text()
    assert "table 5.1" in md and "table 5.3" in md and "table 5.4" in md and "| cvae |" in md
    assert "1 scored, 2 failures" in proc.stdout


def test_second_run_skips_finished_items(quick_bench):
    out, _ = quick_bench
    recs = sorted((out / bench.RUNS_DIR).rglob("*" + bench.RECORD_SUFFIX))
    assert len(recs) == 3
    before = {p: p.stat().st_mtime_ns for p in recs}
    results = (out / bench.RESULTS_JSON).read_text()
    proc = _bench("--out", out, *QUICK_ARGS)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "(3 resumed)" in proc.stdout
    assert {p: p.stat().st_mtime_ns for p in recs} == before
    assert (out / bench.RESULTS_JSON).read_text() == results


def test_existing_bag_is_reused(quick_bench):
    out, _ = quick_bench
    spec = bench.bag_specs(["flat"], ["lateral90"], [90.0], [0], bench.QUICK_DURATION_S, bench.QUICK_WIDTH,
                           bench.QUICK_HEIGHT)[0]
    path = out / bench.BAGS_DIR / spec.name
    before = (path / bench.BAG_MARKER).stat().st_mtime_ns
    assert bench.ensure_bag(spec, out / bench.BAGS_DIR) == path
    assert (path / bench.BAG_MARKER).stat().st_mtime_ns == before


def test_pycolmap_reference_on_a_tiny_bag(quick_bench):
    reason = colmap_reference.available()
    if reason:
        pytest.skip(f"pycolmap is not importable here: {reason}")
    out, _ = quick_bench
    bag = next((out / bench.BAGS_DIR).iterdir())
    res = colmap_reference.run_reference(bag, stride=3)
    assert res.status in ("ok", "failed")
    if res.status == "ok":
        assert res.camera_path_position_error_mm >= 0 and math.isfinite(res.fov_error_deg)
        assert res.frames_registered >= colmap_reference.MIN_REGISTERED_FRACTION * res.frames_used
    else:
        assert res.error.startswith("pycolmap")


def test_unavailable_reference_is_a_counted_failure(monkeypatch, tmp_path):
    monkeypatch.setattr(colmap_reference, "available", lambda: "pycolmap unavailable (test)")
    res = colmap_reference.run_reference(tmp_path / "no-bag")
    assert res.status == "unavailable" and "unavailable" in res.error


@pytest.mark.skipif(not TINY_CLIP.exists(), reason=f"{TINY_CLIP} not present")
def test_motion_folder_of_bvh_clips_makes_bags(tmp_path):
    clips = tmp_path / "clips" / "sub"
    clips.mkdir(parents=True)
    shutil.copy(TINY_CLIP, clips / "My Clip.bvh")  # never seen before, odd name, in a subfolder
    out = tmp_path / "b"
    proc = _bench("--out", out, "--quick", "--motion", tmp_path / "clips", "--variants", "cvae",
                  "--set", "schedule=bogus", "--reference", "none")
    assert proc.returncode == 0, proc.stderr[-3000:]
    bags = sorted(p.name for p in (out / bench.BAGS_DIR).iterdir())
    assert len(bags) == 1 and bags[0].startswith("sub-My-Clip_") and "lateral90" in bags[0], bags
    assert (out / bench.BAGS_DIR / bags[0] / bench.BAG_MARKER).exists()
    config = json.loads((out / bench.RECORDS_JSON).read_text())["config"]
    assert config["clips"][0]["name"] == "sub-My-Clip"
    results = json.loads((out / bench.RESULTS_JSON).read_text())
    assert set(results) == {"cvae"} and results["cvae"]["all"]["failures"] == 1


def test_clip_grid_follows_the_clip_terrain():
    clips = [("/a.bvh", "a", "flat"), ("/b.bvh", "b", "single-step")]
    specs = bench.bag_specs(["flat", "single-step"], ["lateral90", "radial"], [90.0], [0], 2.0, 10, 10, clips)
    assert [(s.clip, s.terrain, s.path) for s in specs] == [
        ("a", "flat", "lateral90"), ("a", "flat", "radial"), ("b", "single-step", "lateral90"),
        ("b", "single-step", "radial")]
    assert [s.clip for s in bench.bag_specs(["flat"], ["radial"], [90.0], [0], 2.0, 10, 10, clips)] == ["a"]
    assert bench.SMALL_GRID["vfovs"] == (90.0,) and len(bench.SMALL_GRID["paths"]) == 2
    runs = bench.run_specs(("odometry", "complete"), bench.SCHEDULES, "pycolmap")
    assert [r.name for r in runs] == ["odometry", "complete", "complete[schedule=zero]",
                                      "complete[schedule=constant]", "complete[schedule=linear]", "pycolmap"]


def _rec(variant, terrain, path, subject, camera, status="ok", fov=None, video_s=2.0, wall_s=4.0):
    base = variant.split("[")[0]
    sets = dict([variant[len(base) + 1:-1].split("=")]) if "[" in variant else {}
    return {"variant": variant, "base_variant": base, "set": sets, "terrain": terrain,
            "terrain_class": bench.terrain_class(terrain), "path": path, "status": status,
            "error": None if status == "ok" else "boom", "subject_mean_position_error_mm": subject,
            "camera_path_position_error_mm": camera, "fov_error_deg": fov, "root_relative_mpjpe_mm": None,
            "video_s": video_s, "wall_s": wall_s}


def test_tables_and_results_split_flat_obstacle_path_and_schedules():
    records = [_rec("cvae", "flat", "radial", 10.0, 1.0), _rec("cvae", "flat", "lateral90", 30.0, 3.0),
               _rec("cvae", "single-step", "radial", 50.0, 5.0), _rec("cvae", "double-step", "radial", 70.0, 7.0),
               _rec("cvae", "flat", "radial", None, None, status="error"),
               _rec("complete", "flat", "radial", 5.0, 1.0), _rec("complete[schedule=zero]", "flat", "radial", 8.0, 2.0),
               _rec("pycolmap", "flat", "radial", None, 0.5, fov=1.5, video_s=2.0, wall_s=1.0)]
    md = bench.format_tables(records)
    # all: mean of 10, 30, 50, 70; obstacle: single- and double-step together; flat: 10 and 30 (error not averaged).
    assert "| cvae | 40.0 | 4.0 | n/a | n/a | 60.0 | 6.0 | n/a | n/a | 20.0 | 2.0 | n/a | n/a | 4/5 | 2/2 | 2/3 |" in md
    assert "table 5.2" in md and "| complete[schedule=zero] | 8.0 | 2.0 |" in md
    assert "| radial | cvae | n/a | 43.3 | 4.3 | 3/4 |" in md
    assert "| radial | pycolmap | 1.5 | n/a | 0.5 | 1/1 |" in md
    assert "| pycolmap | n/a | 0.5 | 1.5 | n/a | 2.00 | 1/1 |" in md  # table 5.4, flat only
    assert "`cvae` x1: boom" in md
    results = bench.results_json(records)
    assert set(results) == {"cvae", "complete", "pycolmap"}  # schedule runs only in the Markdown
    cvae = results["cvae"]
    assert cvae["all"]["sequences"] == 5 and cvae["all"]["failures"] == 1 and cvae["all"]["subject_mm"] == 40.0
    assert cvae["obstacle"]["camera_mm"] == 6.0 and cvae["flat"]["subject_mm"] == 20.0
    assert cvae["all"]["realtime_factor"] == 0.5  # 8 video s / 16 processing s over the scored runs
    assert set(cvae["paths"]) == {"radial", "lateral90"} and cvae["paths"]["lateral90"]["subject_mm"] == 30.0
    assert results["pycolmap"]["all"]["subject_mm"] is None and results["pycolmap"]["all"]["fov_deg"] == 1.5
    assert math.isnan(bench._mean([records[4]], "subject_mean_position_error_mm"))


def test_unknown_variant_is_an_argument_error(tmp_path):
    proc = _bench("--out", tmp_path / "b", "--quick", "--variants", "odometry,nope")
    assert proc.returncode == 2
    err = proc.stderr.strip()
    assert len(err.splitlines()) == 1 and err.startswith("gm-bench: error:") and "nope" in err, err
    assert not (tmp_path / "b").exists()
