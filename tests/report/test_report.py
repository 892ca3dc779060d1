"""gm-report on hand-made run bags: every file, numbers equal to plausibility.py / metrics.py
computed directly, frame selection over refinement iterations, frames without a person, errors."""
import json
import subprocess
import sys

import cv2
import numpy as np
import pytest

from gm_detect import bag
from gm_eval import metrics, plausibility as P, report
from . import run_fixtures as F

PLOTS = (report.BIRDSEYE_FILE, report.ROOT_HEIGHT_FILE, report.SPEED_FILE, report.FOV_FILE, report.REPROJECTION_FILE)


def f32(a):
    """The values as they travel in float32 message fields."""
    return np.asarray(a, np.float32).astype(np.float64)


@pytest.fixture(scope="module")
def scene():
    return F.make_scene()


@pytest.fixture(scope="module")
def bags(tmp_path_factory, scene):
    d = tmp_path_factory.mktemp("report_bags")
    exp = F.write_run_bag(d / "run", scene)
    F.write_input_bag(d / "in", scene)
    return d / "run", d / "in", exp


@pytest.fixture(scope="module")
def full_report(tmp_path_factory, bags):
    run, inp, exp = bags
    out = tmp_path_factory.mktemp("report_out") / "rep"
    code = report.main(["--run", str(run), "--bag", str(inp), "--out", str(out), "--no-progress"])
    assert code == 0
    return out, json.loads((out / report.SUMMARY_JSON).read_text())


def test_every_file_is_written(full_report, scene):
    out, summary = full_report
    for name in PLOTS + (report.VIDEO_FILE, report.SUMMARY_JSON, report.SUMMARY_MD):
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    for name in PLOTS:
        img = cv2.imread(str(out / name))
        assert img is not None and img.shape[0] > 200 and img.shape[1] > 200
    stills = sorted(out.glob("still_*.png"))
    assert len(stills) == report.DEFAULT_STILLS
    assert set(summary["files"]) == {p.name for p in out.iterdir()}
    cap = cv2.VideoCapture(str(out / report.VIDEO_FILE))
    n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
    ok, frame = cap.read()
    cap.release()
    assert ok and frame.shape[:2] == (F.HEIGHT, F.WIDTH)
    assert n == scene.T == summary["image_frames"]
    assert summary["matched_by_stamp"] == scene.T - len(F.MISSING) and summary["matched_by_index"] == 0
    md = (out / report.SUMMARY_MD).read_text()
    assert "foot skating" in md and "10-12" in md and "subject mean position error" in md


def test_summary_matches_direct_computation(full_report, bags):
    _, s = full_report
    _, _, e = bags
    T = len(e.present)
    assert s["frames"] == T - len(F.MISSING)
    assert s["frames_missing"] == len(F.MISSING) and s["frames_missing_list"] == "20"
    assert s["frames_with_person"] == T - len(F.MISSING) - len(F.NO_PERSON)
    assert s["frames_without_person"] == len(F.NO_PERSON) and s["frames_without_person_list"] == "10-12"
    assert s["fps"] == pytest.approx(F.FPS, rel=1e-6)
    assert s["duration_s"] == pytest.approx((T - 1) / F.FPS, rel=1e-6)
    assert s["mean_reprojection_error_px"] == pytest.approx(np.nanmean(f32(e.reproj[e.person])), rel=1e-6)
    # the final / highest iteration was selected, never iteration 1 (focal x 1.6, joints + 0.5 m)
    assert s["estimated_focal_px"] == pytest.approx(np.nanmedian(e.focal), rel=1e-5)
    assert s["estimated_vfov_deg"] == pytest.approx(np.nanmedian(e.vfov), rel=1e-5)
    assert s["max_iteration"] == 2
    root = f32(e.root)
    length = P.path_length(root)
    assert s["subject_path_length_m"] == pytest.approx(length, rel=1e-5)
    assert s["mean_speed_m_s"] == pytest.approx(length / ((T - 1) / F.FPS), rel=1e-5)
    direct = P.plausibility(f32(e.joints), F.FPS, e.cam_c, e.cam_R, e.contact).to_dict()
    got = s["plausibility"]
    assert got["contact_source"] == "estimator"
    for k, v in direct.items():
        if isinstance(v, str):
            assert got[k] == v
        elif np.isnan(v):
            assert got[k] is None, k
        else:
            assert got[k] == pytest.approx(v, rel=1e-4, abs=1e-6), k
    assert got["camera_translation_extent_m"] > 0.1  # a moving camera


def test_ground_truth_metrics_match_metrics_module(full_report, bags, scene):
    _, s = full_report
    _, _, e = bags
    gt = s["ground_truth"]
    rows = e.present
    assert gt["subject_position_error_mm"] == pytest.approx(
        metrics.subject_position_error(f32(e.root[rows]), f32(scene.root[rows])).error_mm, rel=1e-3, abs=1e-3)
    assert gt["root_relative_mpjpe_mm"] == pytest.approx(
        metrics.root_relative_mpjpe(f32(e.joints[rows]), f32(scene.joints[rows])).error_mm, rel=1e-3, abs=1e-3)
    assert gt["fov_error_deg"] == pytest.approx(metrics.fov_error(e.vfov[rows], F.TRUE_VFOV_DEG), rel=1e-5)
    assert gt["fov_error_deg"] > 1.0  # the 5 % focal error is visible
    assert gt["true_vfov_deg"] == pytest.approx(F.TRUE_VFOV_DEG, rel=1e-6)
    # held bodies on 3 frames give a non-zero but small subject error; the camera is exact
    assert 0.0 < gt["subject_position_error_mm"] < 50.0
    assert gt["camera_path_position_error_mm"] == pytest.approx(0.0, abs=1e-3)


def test_still_shows_reprojected_skeleton_and_keypoints(full_report, bags, scene):
    """In a still's overlay half, the estimate's colour lies on the projected thigh and the
    detector's colour at the projected knee; the input half has neither."""
    out, _ = full_report
    _, _, e = bags
    still = sorted(out.glob("still_*.png"))[1]
    k = int(still.stem.split("_")[1])
    img = cv2.imread(str(still)).astype(int)
    left, right = img[:, :F.WIDTH], img[:, F.WIDTH:]
    focal = e.focal[k]
    uv = F.project(e.joints[k], e.cam_R[k], e.cam_c[k], focal)
    mid = 0.5 * (uv[1] + uv[4])  # left_hip -> left_knee
    true_uv = F.project(scene.joints[k], scene.cam_R[k], scene.cam_c[k],
                        F.focal_from_vfov(F.TRUE_VFOV_DEG, F.HEIGHT))

    def near(half, p, colour, r=2):
        u, v = int(round(p[0])), int(round(p[1]))
        patch = half[max(v - r, 0):v + r + 1, max(u - r, 0):u + r + 1].reshape(-1, 3)
        return np.linalg.norm(patch - np.array(colour), axis=1).min() < 60

    assert near(right, mid, report.ESTIMATE_BGR)
    assert not near(left, mid, report.ESTIMATE_BGR)
    assert near(right, true_uv[4], report.DETECTOR_BGR)
    assert not near(left, true_uv[4], report.DETECTOR_BGR)


def test_video_codec_fallback(tmp_path, bags, monkeypatch, capsys):
    """Without an MP4 encoder the video becomes MJPG AVI; without any, it is skipped and said so."""
    run, inp, _ = bags
    monkeypatch.setattr(report, "VIDEO_FOURCC", "ZZZZ")  # a codec no OpenCV build has
    out = tmp_path / "avi"
    assert report.main(["--run", str(run), "--bag", str(inp), "--out", str(out), "--stills", "0", "--no-progress"]) == 0
    assert "wrote the video as overlay.avi" in capsys.readouterr().err
    assert (out / report.FALLBACK_VIDEO_FILE).stat().st_size > 0 and not (out / report.VIDEO_FILE).exists()
    cap = cv2.VideoCapture(str(out / report.FALLBACK_VIDEO_FILE))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == len(bags[2].present)
    cap.release()
    monkeypatch.setattr(report, "FALLBACK_FOURCC", "YYYY")
    out = tmp_path / "none"
    assert report.main(["--run", str(run), "--bag", str(inp), "--out", str(out), "--stills", "0", "--no-progress"]) == 0
    assert "no video written" in capsys.readouterr().err
    s = json.loads((out / report.SUMMARY_JSON).read_text())
    assert any("no video" in n for n in s["notes"]) and not list(out.glob("overlay.*"))


def test_report_without_bag_and_without_person_fields(tmp_path, scene, capsys):
    """No --bag: no video or stills, said so. Frames without a person whose messages carry no
    body at all (empty arrays) are marked, not fatal."""
    run = tmp_path / "run"
    exp = F.write_run_bag(run, scene, no_person=tuple(range(5, 15)), missing=(), empty_body_when_absent=True)
    out = tmp_path / "rep"
    assert report.main(["--run", str(run), "--out", str(out), "--no-progress"]) == 0
    s = json.loads((out / report.SUMMARY_JSON).read_text())
    assert "no --bag given" in capsys.readouterr().err
    assert any("no --bag" in n for n in s["notes"])
    assert not list(out.glob("*.mp4")) and not list(out.glob("still_*.png"))
    for name in PLOTS:
        assert (out / name).is_file()
    assert s["frames_without_person"] == 10 and s["frames_without_person_list"] == "5-14"
    assert "ground_truth" not in s
    direct = P.plausibility(f32(exp.joints), F.FPS, exp.cam_c, exp.cam_R, exp.contact)
    assert s["plausibility"]["joint_jitter_m_s2"] == pytest.approx(direct.joint_jitter_m_s2, rel=1e-4)
    assert s["plausibility"]["foot_skating_samples"] == direct.foot_skating_samples


def test_run_with_no_person_at_all(tmp_path, scene):
    run = tmp_path / "run"
    F.write_run_bag(run, scene, no_person=tuple(range(scene.T)), missing=(), empty_body_when_absent=True)
    out = tmp_path / "rep"
    assert report.main(["--run", str(run), "--out", str(out), "--no-progress"]) == 0
    s = json.loads((out / report.SUMMARY_JSON).read_text())
    assert s["frames_with_person"] == 0 and s["mean_reprojection_error_px"] is None
    assert s["plausibility"]["joint_jitter_m_s2"] is None
    assert s["plausibility"]["camera_translation_extent_m"] > 0.1


def test_errors_exit_2_with_one_line(tmp_path, bags, capsys):
    run, inp, _ = bags
    assert report.main(["--run", str(tmp_path / "nope"), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "no such bag" in err
    # a bag without /estimator/global (e.g. an odometry-only gm-run)
    with bag.BagWriter(tmp_path / "odo") as w:
        w.write("/detections/keypoints2d", F.keypoints_msg(0, np.zeros((24, 2)), True), F.stamp(0))
    assert report.main(["--run", str(tmp_path / "odo"), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "/estimator/global" in err
    # --bag without images
    assert report.main(["--run", str(run), "--bag", str(run), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "/camera/image/compressed" in err


def test_module_entry_point(tmp_path):
    """`python -m gm_eval.report` is the CLI (what the gm-report console script calls)."""
    res = subprocess.run([sys.executable, "-m", "gm_eval.report", "--run", str(tmp_path / "missing"),
                          "--out", str(tmp_path / "o")], capture_output=True, text=True, timeout=60)
    assert res.returncode == 2
    assert res.stderr.startswith("gm-report: error:") and "no such bag" in res.stderr


def test_time_plots_mark_frames_without_person(bags):
    run = report.load_run(bags[0])
    plt = report._plt()
    fig, ax = plt.subplots()
    report._shade(ax, run)
    spans = {p.get_label(): p.get_bbox() for p in ax.patches if not p.get_label().startswith("_")}
    plt.close(fig)
    half = 0.5 / F.FPS
    no_person = spans["no person detected"]
    assert no_person.x0 == pytest.approx(F.NO_PERSON[0] / F.FPS - half)
    assert no_person.x1 == pytest.approx(F.NO_PERSON[-1] / F.FPS + half)
    gap = spans["no estimate"]
    assert gap.x0 == pytest.approx(F.MISSING[0] / F.FPS - half) and gap.x1 == pytest.approx(F.MISSING[0] / F.FPS + half)
    assert report.frame_ranges([3, 4, 5, 9, 11, 12]) == "3-5, 9, 11-12" and report.frame_ranges([]) == ""


def test_frame_selection_is_gm_scores(tmp_path, scene):
    """A frame refined by two windows: the later window wins over a higher iteration of the earlier one,
    in gm-report as in gm-score (one rule: score.estimate_rank)."""
    from gm_eval import score

    true_focal = F.focal_from_vfov(F.TRUE_VFOV_DEG, F.HEIGHT)
    run = tmp_path / "run"
    with bag.BagWriter(run) as w:
        for k in range(3):
            for window, iteration, focal in ((1, 3, true_focal * F.WRONG_FOCAL), (2, 1, true_focal)):
                m = F.estimate_msg(k, scene.joints[k], scene.local_rot[k], scene.root[k], scene.cam_R[k],
                                   scene.cam_c[k], focal, iteration=iteration, final=False, detected=True,
                                   contact=scene.contact[k], reproj=1.0, beta=scene.beta)
                m.window_id = window
                w.write("/estimator/global", m, F.stamp(k))
    assert report.load_run(run).focal_px == pytest.approx([true_focal] * 3, rel=1e-6)
    est = score.load_estimate(run)
    assert est.vfov_deg == pytest.approx([F.vfov_from_focal(true_focal, F.HEIGHT)] * 3, rel=1e-5)
