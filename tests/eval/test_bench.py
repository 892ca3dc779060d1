"""gm-bench: generated bags, one record per bag x variant, refused variants recorded as errors."""
import json
import math
import subprocess
import sys

import pytest

from gm_eval import bench, score

BENCH_TIMEOUT_S = 240


def _bench(*args):
    return subprocess.run([sys.executable, "-m", "gm_eval.bench", *map(str, args)], capture_output=True, text=True,
                          timeout=BENCH_TIMEOUT_S)


@pytest.fixture(scope="module")
def quick_bench(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench")
    proc = _bench("--out", out, "--quick", "--variants", "odometry,fixed_ground")
    assert proc.returncode == 0, proc.stderr[-3000:]
    return out, proc


def test_quick_bench_scores_odometry_and_records_refused_variant(quick_bench):
    out, proc = quick_bench
    records = json.loads((out / bench.RESULTS_JSON).read_text())["records"]
    assert [r["variant"] for r in records] == ["odometry", "fixed_ground"]
    odo, complete = records
    assert odo["status"] == "ok" and odo["error"] is None
    assert odo["terrain"] == "flat" and odo["path"] == "lateral90" and odo["vfov_deg"] == 90.0 and odo["seed"] == 0
    assert odo["frames"] > 0 and odo["frames_scored"] == odo["frames"] and odo["wall_s"] > 0
    assert odo["camera_path_position_error_mm"] is not None and odo["camera_path_position_error_mm"] > 0
    assert odo["subject_mean_position_error_mm"] is None  # odometry alone has no body
    assert complete["status"] == "error" and "fixed-ground" in complete["error"]
    assert all(complete[k] is None for k in score.METRIC_KEYS)
    md = (out / bench.RESULTS_MD).read_text()
    assert "table 5.1" in md and "table 5.3" in md and "| fixed_ground |" in md
    assert "1 scored, 1 errors" in proc.stdout


def test_existing_bag_is_reused(quick_bench):
    out, _ = quick_bench
    spec = bench.bag_specs(["flat"], ["lateral90"], [90.0], [0], bench.QUICK_DURATION_S, bench.QUICK_WIDTH,
                           bench.QUICK_HEIGHT)[0]
    path = out / bench.BAGS_DIR / spec.name
    before = (path / bench.BAG_MARKER).stat().st_mtime_ns
    assert bench.ensure_bag(spec, out / bench.BAGS_DIR) == path
    assert (path / bench.BAG_MARKER).stat().st_mtime_ns == before


def _rec(variant, terrain, path, subject, camera, status="ok"):
    return {"variant": variant, "terrain": terrain, "terrain_class": bench.terrain_class(terrain), "path": path,
            "status": status, "error": None if status == "ok" else "boom",
            "subject_mean_position_error_mm": subject, "camera_path_position_error_mm": camera,
            "fov_error_deg": None, "root_relative_mpjpe_mm": None}


def test_tables_split_flat_obstacle_and_path():
    records = [_rec("cvae", "flat", "radial", 10.0, 1.0), _rec("cvae", "flat", "lateral90", 30.0, 3.0),
               _rec("cvae", "single-step", "radial", 50.0, 5.0), _rec("cvae", "double-step", "radial", 70.0, 7.0),
               _rec("cvae", "flat", "radial", None, None, status="error")]
    md = bench.format_tables(records)
    # flat: mean of 10 and 30 (the error run is not averaged); obstacle: single- and double-step together.
    assert "| cvae | 20.0 | 2.0 | n/a | n/a | 60.0 | 6.0 | n/a | n/a | 2/3 | 2/2 |" in md
    assert "| radial | cvae | 43.3 | 4.3 | n/a | n/a | 3/4 |" in md
    assert "| lateral90 | cvae | 30.0 | 3.0 | n/a | n/a | 1/1 |" in md
    assert "`cvae` x1: boom" in md
    assert math.isnan(bench._mean([records[-1]], "subject_mean_position_error_mm"))


def test_unknown_variant_is_an_argument_error(tmp_path):
    proc = _bench("--out", tmp_path / "b", "--quick", "--variants", "odometry,nope")
    assert proc.returncode == 2
    err = proc.stderr.strip()
    assert len(err.splitlines()) == 1 and err.startswith("gm-bench: error:") and "nope" in err, err
    assert not (tmp_path / "b").exists()
