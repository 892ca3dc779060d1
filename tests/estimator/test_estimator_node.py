"""The estimator node over real DDS (a child process): detections in, one final GlobalEstimate per
frame out; the bias-target exchange with a stand-in odometry (5.5.2); cVAE-only without odometry;
pending frames published on SIGINT."""
import signal
import time

import numpy as np
import pytest

from gm_detect.messages import make_keypoints2d, make_local_pose3d

from ..rosproc import SpinningNode, start_node, stop, wait_for
from .synthetic_window import IMAGE_SIZE, walk_scene

FAST = {"window_frames": 12, "stride_frames": 6, "iterations": 3, "refine_iterations": 1, "max_refinements": 2,
        "converge_rotation_deg": 0.0, "flush_idle_s": 1.0,
        "cold_focal_wait_frames": 0}  # no focal self-calibration comes in these tests


def _publish_frames(sn, frames, period=0.02):
    from builtin_interfaces.msg import Time
    from gm_msgs.msg import Keypoints2D, LocalPose3D
    from std_msgs.msg import Header

    pk = sn.node.create_publisher(Keypoints2D, "/detections/keypoints2d", 100)
    pp = sn.node.create_publisher(LocalPose3D, "/detections/pose3d", 100)
    assert wait_for(lambda: pk.get_subscription_count() > 0 and pp.get_subscription_count() > 0, 30)
    for f in frames:
        h = Header(stamp=Time(sec=int(f.stamp_ns // 10**9), nanosec=int(f.stamp_ns % 10**9)), frame_id="camera")
        pk.publish(make_keypoints2d(h, f.frame_index, "SIMULATED:test", f.person_detected, IMAGE_SIZE,
                                    f.keypoints_px, f.keypoint_conf))
        pp.publish(make_local_pose3d(h, f.frame_index, "SIMULATED:test", f.person_detected, f.local3d,
                                     f.local3d_conf))
        time.sleep(period)


def _collect(sn):
    from gm_msgs.msg import GlobalEstimate
    got = []
    sn.node.create_subscription(GlobalEstimate, "/estimator/global", got.append, 200)
    return got


def test_every_frame_gets_one_final_estimate_and_odometry_answers_are_used(tmp_path):
    from gm_msgs.msg import BiasTarget, CameraDelta, CameraDeltaArray
    from gm_estimator.geometry import matrix_to_quat

    frames, deltas, _ = walk_scene(24, seed=5)
    proc = start_node("gm_estimator.estimator.node", {**FAST, "variant": "cvae_ransac"},
                      log_path=tmp_path / "est.log")
    try:
        with SpinningNode("test_estimator_peer") as sn:
            got = _collect(sn)
            targets = []
            answer = sn.node.create_publisher(CameraDeltaArray, "/odometry/biased", 10)

            by_pair = {(d.frame_a, d.frame_b): d for d in deltas}

            def on_target(msg):  # stand-in odometry: answers with the exact deltas of the requested pairs
                targets.append((msg.window_id, msg.iteration, msg.bias_weight, list(msg.frame_indices)))
                out = CameraDeltaArray(window_id=msg.window_id, iteration=msg.iteration, bias_weight=msg.bias_weight)
                idx = list(msg.frame_indices)
                for a, b in zip(idx[:-1], idx[1:]):
                    d = by_pair[(a, b)]
                    m = CameraDelta(frame_index_a=a, frame_index_b=b, valid=True, model=d.model,
                                    translation_known=d.translation_known)
                    m.rotation.x, m.rotation.y, m.rotation.z, m.rotation.w = (float(v) for v in matrix_to_quat(d.rotation))
                    m.translation.x, m.translation.y, m.translation.z = (float(v) for v in d.translation)
                    out.deltas.append(m)
                answer.publish(out)

            sn.node.create_subscription(BiasTarget, "/estimator/bias_target", on_target, 10)
            _publish_frames(sn, frames)
            assert wait_for(lambda: len({m.frame_index for m in got if m.final}) == 24, 120), len(got)
    finally:
        stop(proc)
    assert sorted(m.frame_index for m in got) == list(range(24))
    assert all(m.final and m.mode == "cvae" and m.variant == "cvae_ransac" for m in got)
    assert all(len(m.joints) == 72 and len(m.local_rotations) == 96 for m in got)
    assert np.isfinite([m.vfov_deg for m in got]).all()
    assert targets and targets[0][:3] == (1, 1, 20.0) and targets[0][3] == list(range(12))
    assert max(m.iteration for m in got) >= 1


def test_without_odometry_the_node_runs_cvae_only_and_says_so(tmp_path):
    frames, _, _ = walk_scene(14, seed=6)
    log = tmp_path / "est.log"
    proc = start_node("gm_estimator.estimator.node", {**FAST, "variant": "complete"}, log_path=log)
    try:
        with SpinningNode("test_estimator_alone") as sn:
            got = _collect(sn)
            _publish_frames(sn, frames)
            assert wait_for(lambda: len({m.frame_index for m in got}) == 14, 120), len(got)
    finally:
        stop(proc)
    assert "running cVAE-only" in log.read_text()
    assert [m.iteration for m in got] == [0] * 14


def test_sigint_publishes_the_frames_still_pending(tmp_path):
    frames, _, _ = walk_scene(9, seed=7)
    proc = start_node("gm_estimator.estimator.node", {**FAST, "variant": "cvae", "flush_idle_s": 600.0},
                      log_path=tmp_path / "est.log")
    try:
        with SpinningNode("test_estimator_sigint") as sn:
            got = _collect(sn)
            _publish_frames(sn, frames)  # fewer than a window: nothing is published until the end
            time.sleep(1.0)
            assert got == []
            proc.send_signal(signal.SIGINT)
            assert wait_for(lambda: len(got) == 9, 60), len(got)
            assert proc.wait(30) == 0
    finally:
        stop(proc)
    assert [m.frame_index for m in got] == list(range(9))


def test_an_unknown_mode_is_a_one_line_error(tmp_path):
    import subprocess
    import sys
    r = subprocess.run([sys.executable, "-m", "gm_estimator.estimator.node", "--ros-args", "-p", "mode:=static_bogus"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    assert r.stderr.strip().startswith("gm-estimator: error:") and "static_bogus" in r.stderr


def test_estimator_and_odometry_never_subscribe_to_ground_truth(tmp_path):
    """Honesty rule of issue 8: only the simulated detector and the evaluator read /gt/ topics."""
    est = start_node("gm_estimator.estimator.node", {**FAST, "known_intrinsics": False}, log_path=tmp_path / "e.log")
    odo = start_node("gm_odometry.node", {}, log_path=tmp_path / "o.log")
    try:
        with SpinningNode("test_gt_watch") as sn:
            def subs(name):
                try:
                    return [t for t, _ in sn.node.get_subscriber_names_and_types_by_node(name, "/")]
                except Exception:
                    return []
            assert wait_for(lambda: subs("gm_estimator") and subs("gm_odometry"), 60)
            time.sleep(1.0)
            topics = subs("gm_estimator") + subs("gm_odometry")
    finally:
        stop(est)
        stop(odo)
    assert "/detections/keypoints2d" in topics and "/odometry/focal" in topics
    assert not [t for t in topics if t.startswith("/gt/") or t == "/camera/camera_info"], topics
