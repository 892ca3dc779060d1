"""gm-export: a run's GlobalEstimate stream as BVH, read back with the project's BVH reader."""
import subprocess
import sys

import numpy as np
import pytest

from gm_estimator.body.bvh import bvh_fk, read_bvh
from gm_estimator.body.bvh_export import bvh_to_world_points
from gm_estimator.body.topology import JOINT_NAMES
from gm_eval import export
from . import run_fixtures as F

TOL_M = 1e-3


def _bvh_world_joints(path, units):
    b = read_bvh(path)
    pos, _ = bvh_fk(b)
    return b, bvh_to_world_points(pos[:, [b.index(n) for n in JOINT_NAMES]], units)


@pytest.fixture(scope="module")
def run_bag(tmp_path_factory):
    d = tmp_path_factory.mktemp("export")
    scene = F.make_scene(beta_value=0.5)
    exp = F.write_run_bag(d / "run", scene)
    return d / "run", exp


@pytest.mark.parametrize("units", ["m", "cm"])
def test_export_reproduces_published_joints(tmp_path, run_bag, capsys, units):
    run, exp = run_bag
    out = tmp_path / f"motion_{units}.bvh"
    assert export.main(["--run", str(run), "--bvh", str(out), "--units", units]) == 0
    msg = capsys.readouterr().out
    assert "gm-export: wrote" in msg and "held from a neighbour" in msg
    b, joints = _bvh_world_joints(out, units)
    T = len(exp.present)
    assert b.num_frames == T  # the missing frame keeps its slot on the timeline
    assert b.fps == pytest.approx(F.FPS, rel=1e-6)
    rows = exp.present
    assert np.linalg.norm(joints[rows] - exp.joints[rows], axis=-1).max() < TOL_M
    (gap,) = F.MISSING
    assert np.linalg.norm(joints[gap] - exp.joints[gap - 1], axis=-1).max() < TOL_M  # held


def test_export_fits_stature_of_published_joints(tmp_path):
    """A 1.90 m body: the BVH skeleton is scaled so its FK still matches the published joints."""
    scene = F.make_scene(seconds=0.5, height=1.90)
    exp = F.write_run_bag(tmp_path / "run", scene, no_person=(), missing=())
    res = export.export_run(tmp_path / "run", tmp_path / "tall.bvh")
    assert res.height_m == pytest.approx(1.90, rel=1e-3)
    assert res.max_joint_error_mm < 1.0
    _, joints = _bvh_world_joints(res.path, "m")
    assert np.linalg.norm(joints - exp.joints, axis=-1).max() < TOL_M


def test_export_errors(tmp_path, capsys):
    assert export.main(["--run", str(tmp_path / "nope"), "--bvh", str(tmp_path / "x.bvh")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("gm-export: error:") and "no such bag" in err and "\n" not in err
    scene = F.make_scene(seconds=0.3)
    F.write_run_bag(tmp_path / "empty", scene, no_person=tuple(range(scene.T)), missing=(),
                    empty_body_when_absent=True)
    assert export.main(["--run", str(tmp_path / "empty"), "--bvh", str(tmp_path / "x.bvh")]) == 2
    err = capsys.readouterr().err.strip()
    assert "local_rotations" in err and "\n" not in err
    assert not (tmp_path / "x.bvh").exists()


def test_module_entry_point(tmp_path):
    res = subprocess.run([sys.executable, "-m", "gm_eval.export", "--run", str(tmp_path / "missing"),
                          "--bvh", str(tmp_path / "x.bvh")], capture_output=True, text=True, timeout=60)
    assert res.returncode == 2 and res.stderr.startswith("gm-export: error:")
