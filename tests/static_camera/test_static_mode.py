"""Mode static_unknown (thesis 4.4): the one-shot regressor on a stream, in the estimator node, through gm-run.

The core (``static_camera.streaming``) is tested without ROS on synthetic static-camera sequences (the
fixtures of this folder); the node over real DDS as a child process; gm-run end to end on a short
static PFST-style bag from gm-synth.
"""
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from gm_estimator.static_camera.articulation import articulate, fk_error_m
from gm_estimator.static_camera.streaming import static_unknown_predictor

from ..rosproc import fresh_domain_env, SpinningNode, start_node, stop, wait_for
from ..static_modes import HORIZON, STREAM_FRAMES, UPDATE, gm_run, make_sequence, synth_static_bag
from ..static_modes import frames as _frames
from ..static_modes import publish_keypoints as _publish_keypoints
from ..static_modes import stream as _stream
PLAUSIBLE_VFOV_DEG = 20.0
"""The shipped model's mean held-out vFoV error is 5.9 deg (MODEL_CARD.md); a test sequence is one draw, so
the node tests only that the focal is in the right range, not the model's accuracy."""
FK_TOLERANCE_M = 0.005
"""Derived rotations + fitted shape must reproduce exact (FK-made) joints to within 5 mm (measured 1.4 mm)."""


@pytest.fixture(scope="module")
def predictor():
    return static_unknown_predictor()[0]


@pytest.fixture(scope="module")
def sequence(walk_clips, skeleton):
    return make_sequence(walk_clips, skeleton)


def test_every_frame_comes_out_once_final_in_order_with_a_bounded_buffer(predictor, sequence, skeleton):
    """4.4: the one-shot regression streamed; frames leaving the horizon become final, memory stays bounded."""
    frames = _frames(sequence, STREAM_FRAMES)
    core, out = _stream(predictor, frames, skeleton)
    finals = [e.frame_index for e in out if e.final]
    assert finals == list(range(STREAM_FRAMES))
    assert core.max_buffered < HORIZON + UPDATE and core.buffered_frames == 0
    provisional = [e.frame_index for e in out if not e.final]
    assert provisional == list(range(STREAM_FRAMES // UPDATE * UPDATE))  # one per frame a run covered first
    runs = [e.window_id for e in out]
    assert runs == sorted(runs)  # window_id = run number, increasing
    assert all(np.isfinite(e.focal_px) and e.focal_px > 0 and (e.has_body or not e.person_detected)
               for e in out if e.final)


def test_a_stream_within_the_horizon_gets_the_one_shot_result_at_finish(predictor, sequence, skeleton):
    """4.4.1: a sequence no longer than the horizon is regressed in one shot over all of its frames."""
    n = HORIZON
    _, out = _stream(predictor, _frames(sequence, n), skeleton)
    final = [e for e in out if e.final]
    ref = predictor(sequence.keypoints_px[:n], sequence.confidence[:n], sequence.camera.width,
                    sequence.camera.height)
    assert [e.frame_index for e in final] == list(range(n))
    assert np.allclose(np.stack([e.joints for e in final]), ref.joints)
    assert all(e.focal_px == ref.focal_px for e in final)
    assert np.allclose(final[0].centre, ref.T_world_camera[:3, 3])


def test_frames_without_a_person_still_come_out(predictor, sequence, skeleton):
    """4.4: undetected frames are emitted like in the cVAE path: interpolated body inside, none outside."""
    lead, gap = set(range(0, 10)), set(range(30, 45))
    _, out = _stream(predictor, _frames(sequence, HORIZON, drop=lead | gap), skeleton)
    final = {e.frame_index: e for e in out if e.final}
    assert sorted(final) == list(range(HORIZON))
    for i in lead:
        assert not final[i].person_detected and not final[i].has_body and np.isnan(final[i].joints).all()
        assert np.isfinite(final[i].centre).all() and np.isfinite(final[i].focal_px)  # the sequence's camera
    for i in gap:
        assert not final[i].person_detected and final[i].has_body and np.isfinite(final[i].joints).all()


def test_a_stream_without_any_person_comes_out_without_a_body(predictor, sequence, skeleton):
    """4.4: no detection at all (NoDetectionsError) is not an error: every frame is final, without a body."""
    _, out = _stream(predictor, _frames(sequence, 25, drop=set(range(25))), skeleton)
    assert [e.frame_index for e in out if e.final] == list(range(25))
    assert not any(e.has_body for e in out) and all(np.isnan(e.focal_px) for e in out)


def test_missing_frame_indices_keep_the_time_grid_and_are_not_emitted(predictor, sequence, skeleton):
    """4.4.1: the TCNN's taps assume 30 fps frames, so an index gap is filled (as undetected) for the run."""
    frames = [f for f in _frames(sequence, HORIZON) if not 20 <= f.frame_index < 26]
    _, out = _stream(predictor, frames, skeleton)
    final = [e for e in out if e.final]
    assert [e.frame_index for e in final] == [f.frame_index for f in frames]
    kp, conf = sequence.keypoints_px[:HORIZON].copy(), sequence.confidence[:HORIZON].copy()
    conf[20:26] = 0.0
    ref = predictor(kp, conf, sequence.camera.width, sequence.camera.height)
    assert final[0].focal_px == ref.focal_px


def test_derived_rotations_and_shape_reproduce_the_joints(sequence, skeleton):
    """4.4.2 regresses joint angles and shape; we regress positions and derive rotations + beta from them."""
    art = articulate(sequence.joints, np.ones(sequence.num_frames, bool), skeleton)
    err = fk_error_m(art, sequence.joints[:, 0], sequence.joints, skeleton)
    assert err.mean() < FK_TOLERANCE_M, err.mean()
    assert art.local_rot.shape == (sequence.num_frames, 24, 3, 3)
    assert np.allclose(np.linalg.det(art.local_rot), 1.0, atol=1e-6)


# ---------------------------------------------------------------- the node over DDS
def test_node_in_mode_static_unknown_publishes_a_final_estimate_per_frame(sequence, tmp_path):
    """4.4 in the node: mode static_unknown, provisional estimates while the stream grows, finals at its end."""
    from gm_msgs.msg import GlobalEstimate

    n = 50
    proc = start_node("gm_estimator.estimator.node", {"mode": "static_unknown", "update_frames": 20,
                                                      "flush_idle_s": 1.0}, log_path=tmp_path / "est.log")
    try:
        with SpinningNode("test_static_peer") as sn:
            got = []
            sn.node.create_subscription(GlobalEstimate, "/estimator/global", got.append, 500)
            _publish_keypoints(sn, sequence, range(n))
            assert wait_for(lambda: len({m.frame_index for m in got if m.final}) == n, 60), \
                (len(got), (tmp_path / "est.log").read_text()[-2000:])
    finally:
        stop(proc)
    final = [m for m in got if m.final]
    assert sorted(m.frame_index for m in final) == list(range(n))
    assert len([m for m in got if not m.final]) == 40  # two update runs of 20 frames
    assert all(m.mode == "static_unknown" and m.variant == "static_camera" and not m.known_intrinsics for m in got)
    assert all(len(m.joints) == 72 and len(m.local_rotations) == 96 and len(m.beta) > 0 for m in final)
    vfov = np.array([m.vfov_deg for m in final])
    assert np.allclose(vfov, vfov[0]) and abs(vfov[0] - sequence.camera.vfov_deg) < PLAUSIBLE_VFOV_DEG
    assert final[0].focal_px == pytest.approx(sequence.camera.height / (2 * np.tan(np.radians(vfov[0]) / 2)), rel=1e-3)


def test_node_refuses_known_intrinsics_in_mode_static_unknown_with_one_line_error():
    """4.4 estimates the focal: a known camera is mode static_known (chapter 3)."""
    r = subprocess.run([sys.executable, "-m", "gm_estimator.estimator.node", "--ros-args", "-p", "mode:=static_unknown",
                        "-p", "known_intrinsics:=true"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, r.stderr[-2000:]
    assert r.stderr.strip().startswith("gm-estimator: error:") and "static_known" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr


def test_node_in_mode_static_unknown_publishes_pending_frames_final_on_sigint(sequence, tmp_path):
    """4.4 at shutdown: SIGINT finishes the sequence, so no received frame is lost."""
    from gm_msgs.msg import GlobalEstimate

    n = 15
    proc = start_node("gm_estimator.estimator.node", {"mode": "static_unknown", "flush_idle_s": 600.0},
                      log_path=tmp_path / "est.log")
    try:
        with SpinningNode("test_static_sigint") as sn:
            got = []
            sn.node.create_subscription(GlobalEstimate, "/estimator/global", got.append, 500)
            _publish_keypoints(sn, sequence, range(n))  # fewer than update_frames: nothing is published until the end
            time.sleep(1.0)
            assert got == []
            proc.send_signal(signal.SIGINT)
            assert wait_for(lambda: len(got) == n, 60), len(got)
            assert proc.wait(30) == 0
    finally:
        stop(proc)
    assert [m.frame_index for m in got] == list(range(n)) and all(m.final for m in got)


# ---------------------------------------------------------------- gm-run end to end
@pytest.fixture(scope="module")
def static_bag(tmp_path_factory):
    return synth_static_bag(tmp_path_factory)


def test_gm_run_mode_static_unknown_estimates_and_scores_every_frame(static_bag, tmp_path):
    """4.4 end to end: detector -> static-camera regressor -> recorder, scored with 5.6.1; no odometry."""
    from gm_detect.bag import BagReader

    _, n, out = gm_run(static_bag, tmp_path, "static_unknown")
    with BagReader(out) as b:
        topics = b.topics()
    assert "/odometry/delta" not in topics and topics["/estimator/global"].count >= n


def test_gm_run_static_mode_refuses_cvae_options(static_bag, tmp_path):
    """4.4 has no cVAE variants or window parameters: gm-run says so before starting anything."""
    for extra, text in ((["--variant", "complete"], "--variant"), (["--set", "window_frames=20"], "window_frames")):
        r = subprocess.run([sys.executable, "-m", "gm_eval.run", "--bag", str(static_bag), "--out",
                            str(tmp_path / "o"), "--mode", "static_unknown", *extra],
                           capture_output=True, text=True, timeout=120, env=fresh_domain_env())
        assert r.returncode == 2 and r.stderr.startswith("gm-run: error:") and text in r.stderr, r.stderr
