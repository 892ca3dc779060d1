"""Shared by the tests of the two static-camera modes (tests/static_camera/test_static_mode.py: static_unknown,
tests/known_camera/test_static_known_mode.py: static_known): the synthetic stream, the streaming core run
over it, keypoints published to the node, and the short static gm-synth bag run through gm-run."""
import json
from pathlib import Path
import subprocess
import sys
import time

import numpy as np

from gm_estimator.estimator.observations import FrameObservation
from gm_estimator.static_camera.data import ClipCycle, synthesize_sequence
from gm_estimator.static_camera.streaming import StaticCameraSequence, StaticModeConfig

from .rosproc import fresh_domain_env, synth_bag, wait_for

FRAME_NS = 33_333_333  # 30 fps stamps
UPDATE, HORIZON = 20, 60  # small, so a 200-frame stream runs into the horizon several times
STREAM_FRAMES = 200


def make_sequence(walk_clips, skeleton):
    """A synthetic static-camera sequence (procedural walks, never trained on), >= STREAM_FRAMES frames."""
    rng = np.random.default_rng(5)  # a draw whose person is in view in 196 of the first 200 frames
    return synthesize_sequence(ClipCycle(walk_clips, rng), rng, STREAM_FRAMES, skeleton)


def frames(seq, n=None, drop=()):
    """FrameObservations of the first n frames of a SyntheticSequence; frames in ``drop`` without a person."""
    n = seq.num_frames if n is None else n
    size = (seq.camera.width, seq.camera.height)
    out = []
    for i in range(n):
        if i in drop:
            out.append(FrameObservation.empty(i, i * FRAME_NS, size))
        else:
            out.append(FrameObservation.make(i, i * FRAME_NS, size, seq.keypoints_px[i], seq.confidence[i]))
    return out


def stream(predictor, frames, skeleton, config=StaticModeConfig(UPDATE, HORIZON)):
    """Runs the streaming core over ``frames`` and finishes it -> (core, every estimate it emitted)."""
    out = []
    core = StaticCameraSequence(predictor, config, out.append, skeleton=skeleton)
    for f in frames:
        core.add_frame(f)
    core.finish()
    return core, out


def publish_keypoints(sn, seq, frames, period=0.01, pub=None):
    """Publishes the sequence's ``frames`` (indices) as Keypoints2D (on ``pub``, else on a new publisher once
    the node subscribes) -> the publisher."""
    from builtin_interfaces.msg import Time
    from gm_detect.messages import make_keypoints2d
    from gm_msgs.msg import Keypoints2D
    from std_msgs.msg import Header

    if pub is None:
        pub = sn.node.create_publisher(Keypoints2D, "/detections/keypoints2d", 200)
        assert wait_for(lambda: pub.get_subscription_count() > 0, 60)
    for i in frames:
        ns = i * FRAME_NS
        h = Header(stamp=Time(sec=ns // 10**9, nanosec=ns % 10**9), frame_id="camera")
        pub.publish(make_keypoints2d(h, i, "SIMULATED:test", bool(seq.detected[i]),
                                     (seq.camera.width, seq.camera.height), seq.keypoints_px[i], seq.confidence[i]))
        time.sleep(period)
    return pub


def synth_static_bag(tmp_path_factory):
    """A 2.5 s static PFST-style bag from gm-synth (flat terrain, 90 deg vFoV, 270 x 480)."""
    return synth_bag(tmp_path_factory.mktemp("bag") / "static", "static", 2.5)


def gm_run(bag, tmp_path, mode):
    """gm-run in ``mode`` over ``bag`` into tmp_path/run -> (its JSON summary, the bag's image count, the run)."""
    from gm_detect.bag import BagReader

    out = tmp_path / "run"
    r = subprocess.run([sys.executable, "-m", "gm_eval.run", "--bag", str(bag), "--out", str(out),
                        "--mode", mode, "--set", "flush_idle_s=1.0", "--json", str(tmp_path / "s.json")],
                       capture_output=True, text=True, timeout=600, env=fresh_domain_env())
    assert r.returncode == 0, r.stderr[-3000:]
    logs = {p.stem: p.read_text() for p in Path(f"{out}.logs").glob("*.log")}
    # every node waited only for listeners the graph has (a wait for one it has not cost a static run 60 s)
    assert "gm_player" in logs and "gm_simulated_detector" in logs, sorted(logs)
    assert "no subscriber on" not in logs["gm_player"], logs["gm_player"][-2000:]
    assert "downstream not all listening" not in logs["gm_simulated_detector"]
    summary = json.loads((tmp_path / "s.json").read_text())
    with BagReader(bag) as b:
        n = b.topics()["/camera/image/compressed"].count
    assert summary["mode"] == mode and summary["estimates_final"] == n
    s = summary["scores"]
    assert all(s[k] is not None and s[k] >= 0 for k in ("subject_mean_position_error_mm", "fov_error_deg",
                                                           "root_relative_mpjpe_mm")), (s, summary["score_notes"])
    return summary, n, out
