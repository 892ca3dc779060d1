"""gm-score: the scoring core, the bag loaders and the CLI (gm_eval.score)."""
import json
import math
import subprocess
import sys

import numpy as np
import pytest

from gm_eval import score
from . import score_fixtures as fx

FLOAT32_MM = 0.01  # bags carry float32 positions: "zero" error is below this, mm


@pytest.fixture(scope="module")
def scene():
    return fx.scene()


@pytest.fixture
def gt_bag(tmp_path, scene):
    return fx.write_bag(tmp_path / "gt", fx.gt_messages(*scene))


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "gm_eval.score", *map(str, args)], capture_output=True, text=True,
                          timeout=60)


def test_perfect_estimate_bag_scores_zero(tmp_path, scene, gt_bag):
    est = fx.write_bag(tmp_path / "est", fx.estimate_messages(*scene))
    r = score.score_run(score.load_ground_truth(gt_bag), score.load_estimate(est))
    assert r.frames_scored == fx.T and r.frames_without_estimate == 0
    assert r.subject_mean_position_error_mm < FLOAT32_MM
    assert r.camera_path_position_error_mm < FLOAT32_MM
    assert r.root_relative_mpjpe_mm < FLOAT32_MM
    assert r.fov_error_deg < 1e-4
    assert r.variant == "complete" and not r.camera_only


def test_yaw_scale_shift_is_aligned_away(scene):
    joints, rots, centres = scene
    ej, _, ec = fx.transform(joints, rots, centres, scale=0.6, R=fx.rz(2.1), t=np.array([5.0, -3.0, 0.4]))
    r = score.score_run(fx.arrays_gt(*scene), fx.arrays_est(ej, ec))
    assert r.subject_mean_position_error_mm < 1e-6  # limited Procrustes: yaw + scale + translation
    assert r.camera_path_position_error_mm < 1e-6
    assert r.subject.scale == pytest.approx(1 / 0.6)
    # the pose is compared in the subject-aligned world frame: an arbitrary world yaw costs nothing
    assert r.root_relative_mpjpe_mm < 1e-6


def test_tilted_estimate_keeps_subject_error(scene):
    joints, rots, centres = scene
    tilt = fx.rz(-0.3) @ fx.rx(np.radians(10.0)) @ fx.rz(0.3)  # a pitch of the ground plane
    ej, _, ec = fx.transform(joints, rots, centres, R=tilt)
    r = score.score_run(fx.arrays_gt(*scene), fx.arrays_est(ej, ec))
    assert r.subject_mean_position_error_mm > 10.0
    assert r.camera_path_position_error_mm < 1e-6  # the camera metric may rotate freely


def test_fov_error_is_mean_absolute_vfov_difference(scene):
    joints, _, centres = scene
    r = score.score_run(fx.arrays_gt(*scene), fx.arrays_est(joints, centres, vfov_deg=fx.VFOV_DEG - 2.5))
    assert r.fov_error_deg == pytest.approx(2.5)
    assert r.fov_frames_used == fx.T


def test_missing_frames_are_counted_not_scored(scene):
    frames = np.setdiff1d(np.arange(fx.T), [0, 7, 8, 30, 39])
    joints, _, centres = scene
    r = score.score_run(fx.arrays_gt(*scene), fx.arrays_est(joints, centres, frames=frames))
    assert r.frames_scored == fx.T - 5 and r.frames_without_estimate == 5
    np.testing.assert_array_equal(r.frame_index, frames)
    assert r.subject_mean_position_error_mm < 1e-6


def test_final_refinement_wins_over_later_messages(tmp_path, scene, gt_bag):
    joints, rots, centres = scene
    wrong = joints + np.array([0.0, 0.0, 0.5]) * np.linspace(0, 1, fx.T)[:, None, None]
    msgs = (fx.estimate_messages(wrong, rots, centres, iteration=1, final=False)
            + fx.estimate_messages(joints, rots, centres, iteration=2, final=True)
            + fx.estimate_messages(wrong, rots, centres, iteration=3, final=False))
    est = score.load_estimate(fx.write_bag(tmp_path / "est", msgs))
    r = score.score_run(score.load_ground_truth(gt_bag), est)
    assert r.frames_estimated == fx.T
    assert r.subject_mean_position_error_mm < FLOAT32_MM
    assert any("refinements resolved" in n for n in r.notes)


def test_highest_iteration_wins_without_final(tmp_path, scene, gt_bag):
    joints, rots, centres = scene
    wrong = joints * 1.0
    wrong[:, :, 2] += np.linspace(0, 0.5, fx.T)[:, None]
    msgs = (fx.estimate_messages(joints, rots, centres, iteration=2, final=False)
            + fx.estimate_messages(wrong, rots, centres, iteration=1, final=False))  # older, arrives later
    r = score.score_run(score.load_ground_truth(gt_bag), score.load_estimate(fx.write_bag(tmp_path / "e", msgs)))
    assert r.subject_mean_position_error_mm < FLOAT32_MM


def test_degenerate_metric_is_nan_with_note_others_scored(scene):
    joints, _, centres = scene
    r = score.score_run(fx.arrays_gt(*scene), fx.arrays_est(joints, np.zeros_like(centres)))
    assert math.isnan(r.camera_path_position_error_mm)
    assert any(n.startswith("camera path error: not scored") for n in r.notes)
    assert r.subject_mean_position_error_mm < 1e-6


def test_nothing_received_yet_scores_nan_without_raising():
    col = score.RunCollector("live")  # what the evaluator node scores before any message arrived
    r = score.score_run(col.ground_truth(), col.estimate())
    assert r.frames_scored == 0 and r.frames_gt == 0
    assert all(math.isnan(v) for v in r.metric_values().values())
    assert any("nothing scored" in n for n in r.notes)


def test_odometry_bag_scores_camera_path_only(tmp_path, scene, gt_bag):
    _, rots, centres = scene
    est = score.load_estimate(fx.write_bag(tmp_path / "odo", fx.odometry_messages(rots, centres)))
    assert est.camera_only
    r = score.score_run(score.load_ground_truth(gt_bag), est)
    assert r.frames_scored == fx.T
    assert r.camera_path_position_error_mm < FLOAT32_MM  # exact deltas: a similarity of the true path
    for k in ("subject_mean_position_error_mm", "fov_error_deg", "root_relative_mpjpe_mm"):
        assert math.isnan(getattr(r, k)), k
    assert score.CAMERA_ONLY_NOTE in r.notes


def test_cli_writes_json_markdown_and_pngs(tmp_path, scene, gt_bag):
    joints, rots, centres = scene
    noisy = joints + 0.02 * np.random.default_rng(1).standard_normal(joints.shape)
    est = fx.write_bag(tmp_path / "est", fx.estimate_messages(noisy, rots, centres))
    out = tmp_path / "report"
    proc = _cli("--gt", gt_bag, "--est", est, "--json", out / "s.json", "--markdown", out / "s.md",
                "--plots", out / "plots")
    assert proc.returncode == 0, proc.stderr
    expected = score.score_run(score.load_ground_truth(gt_bag), score.load_estimate(est))
    data = json.loads((out / "s.json").read_text())
    for k in score.METRIC_KEYS:
        assert data[k] == pytest.approx(getattr(expected, k), rel=1e-9), k
    assert data["frames_scored"] == fx.T and len(data["per_frame"]["subject_error_mm"]) == fx.T
    md = (out / "s.md").read_text()
    assert f"| subject mean position error | {expected.subject_mean_position_error_mm:.1f} | mm |" in md
    assert "subject mean position error" in proc.stdout
    for png in (score.BIRDS_EYE_PNG, score.ERROR_PNG):
        assert (out / "plots" / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", png


@pytest.mark.parametrize("case", ["no_estimate_topic", "gt_without_camera", "wrong_type"])
def test_bad_inputs_exit_2_with_one_line(tmp_path, scene, gt_bag, case):
    if case == "no_estimate_topic":
        gt, est, needle = gt_bag, gt_bag, score.ESTIMATE_TOPIC
    elif case == "gt_without_camera":
        msgs = [m for m in fx.gt_messages(*scene) if m[0] != score.GT_CAMERA_TOPIC]
        gt, est, needle = fx.write_bag(tmp_path / "gt2", msgs), gt_bag, score.GT_CAMERA_TOPIC
    else:
        from gm_detect import bag

        String = bag.msg_class("std_msgs/msg/String")
        est = fx.write_bag(tmp_path / "str", [(score.ESTIMATE_TOPIC, 1, String(data="x"))])
        gt, needle = gt_bag, "has type std_msgs/msg/String"
    proc = _cli("--gt", gt, "--est", est)
    assert proc.returncode == 2
    err = proc.stderr.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert err.startswith("gm-score: error:") and needle in err, err


def test_frames_published_without_a_body_are_not_scored_at_the_origin(scene):
    """A GlobalEstimate with empty joints (no person, no estimate) must not enter the subject error as (0, 0, 0)."""
    from types import SimpleNamespace as NS
    joints, rots, centres = scene
    col = score.RunCollector("s")
    pose = lambda p: NS(position=NS(x=float(p[0]), y=float(p[1]), z=float(p[2])))  # noqa: E731
    for k in range(len(joints)):
        body = k != 3
        col.add_estimate(NS(frame_index=k, final=True, window_id=1, iteration=0, variant="complete", detector="d",
                            person_detected=body, joints=joints[k].ravel().tolist() if body else [],
                            root_pose=pose(joints[k, 0] if body else np.zeros(3)), camera_pose=pose(centres[k]),
                            vfov_deg=float("nan"), focal_px=float("nan"), image_height=0))
    est = col.estimate()
    assert np.isnan(est.root[3]).all()
    r = score.score_run(fx.arrays_gt(*scene), est)
    assert r.subject_mean_position_error_mm < 1e-6 and r.subject.frames_dropped == 1
