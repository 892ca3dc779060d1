"""A replayed graph starts only when every hop listens, and never waits for ever on a stalled consumer.

DDS matches each writer/reader pair on its own: a player that sees the detector's subscriptions cannot
see whether the detector's outputs are matched yet, and what a reliable volatile writer sends before
that is lost (a CI run lost all 38 detections of a short bag that way, and the paced player then
waited for estimates for ever)."""
import os
import signal
import subprocess
import sys
import tempfile
import time

import pytest

from gm_detect.bag import BagWriter
from gm_eval.graph import GraphRunner, GraphSpec, NodeSpec
from ..rosproc import SpinningNode, start_node, stop, wait_for
from .sample_messages import example

HOLD_S = 2.0  # how long a node must keep its inputs closed while its outputs are unheard


@pytest.mark.parametrize("module,outputs,inp", [
    ("gm_detect.simulated_detector_node", ["/detections/keypoints2d", "/detections/pose3d"], "/gt/body"),
    ("gm_odometry.node", ["/odometry/delta"], "/camera/image/compressed"),
])
def test_node_subscribes_to_its_inputs_only_once_its_outputs_are_heard(module, outputs, inp):
    from gm_estimator.ros_runtime import import_message

    types = {"/detections/keypoints2d": "gm_msgs/msg/Keypoints2D", "/detections/pose3d": "gm_msgs/msg/LocalPose3D",
             "/odometry/delta": "gm_msgs/msg/CameraDelta"}
    proc = start_node(module, {"wait_for_downstream": 1, "wait_for_downstream_s": 120.0})
    try:
        with SpinningNode("gm_test_listener") as sn:
            assert wait_for(lambda: all(sn.node.count_publishers(t) >= 1 for t in outputs), 30), \
                "the node's outputs never appeared"
            time.sleep(HOLD_S)
            assert sn.node.count_subscribers(inp) == 0, "subscribed to its input before anyone listened"
            for t in outputs:
                sn.node.create_subscription(import_message(types[t]), t, lambda _m: None, 10)
            assert wait_for(lambda: sn.node.count_subscribers(inp) >= 1, 30), \
                "did not subscribe to its input once its outputs were heard"
    finally:
        assert stop(proc) in (0, -2, 130)


def test_a_detector_whose_pose3d_needs_fewer_listeners_subscribes_once_the_keypoints_are_heard():
    """``wait_for_downstream_pose3d``: a static-camera estimator reads only the keypoints, so gm-run's static
    graphs want one listener (the recorder) on pose3d. Wanting two there left the player idle for the 30-s
    timeout (and 60 s of each static gm-run) before the detector subscribed."""
    from gm_msgs.msg import Keypoints2D

    proc = start_node("gm_detect.simulated_detector_node", {"wait_for_downstream": 1, "wait_for_downstream_pose3d": 0,
                                                            "wait_for_downstream_s": 120.0})
    try:
        with SpinningNode("gm_test_listener") as sn:
            assert wait_for(lambda: sn.node.count_publishers("/detections/keypoints2d") >= 1, 30)
            time.sleep(HOLD_S)
            assert sn.node.count_subscribers("/gt/body") == 0, "subscribed before its keypoints were heard"
            sn.node.create_subscription(Keypoints2D, "/detections/keypoints2d", lambda _m: None, 10)
            assert wait_for(lambda: sn.node.count_subscribers("/gt/body") >= 1, 30), \
                "waited for pose3d listeners it was told it does not need"
    finally:
        assert stop(proc) in (0, -2, 130)


def test_node_without_a_downstream_wait_subscribes_at_once():
    proc = start_node("gm_detect.simulated_detector_node")
    try:
        with SpinningNode("gm_test_listener") as sn:
            assert wait_for(lambda: sn.node.count_subscribers("/gt/body") >= 1, 30)
    finally:
        stop(proc)


def test_paced_player_gives_up_on_a_stalled_consumer(tmp_path):
    """pace_stall_s: a consumer that never answers makes the player exit 1 with a message, not hang."""
    from gm_msgs.msg import CameraDelta
    from std_msgs.msg import String

    bag = tmp_path / "bag"
    with BagWriter(bag) as w:
        for k in range(20):
            w.write("/g/delta", example("gm_msgs/msg/CameraDelta", seed=k), 10_000_000 * (k + 1))
    log = tmp_path / "player.log"
    with SpinningNode("gm_test_consumer") as sn:
        sn.node.create_subscription(CameraDelta, "/g/delta", lambda _m: None, 100)
        sn.node.create_publisher(String, "/g/answers", 10)  # a consumer that never answers
        t0 = time.monotonic()
        proc = start_node("gm_eval.player", {"bag": str(bag), "rate": 0.0, "pace_topics": ["/g/answers"],
                                             "pace_source": "/g/delta", "max_ahead": 5, "pace_stall_s": 3.0,
                                             "wait_for_subscribers_s": 20.0}, log_path=log)
        try:
            proc.wait(60)
        except subprocess.TimeoutExpired:
            stop(proc)
            pytest.fail("the player did not give up")
    assert proc.returncode == 1
    assert time.monotonic() - t0 >= 3.0
    text = log.read_text()
    assert "held back" in text and "5 messages of /g/delta sent" in text and "/g/answers 0" in text


def test_graph_stops_when_a_node_fails(tmp_path, monkeypatch):
    """A node that exits with a failure code stops the graph at once: the others would wait for it."""
    (tmp_path / "sleeper.py").write_text("import time\ntime.sleep(300)\n")
    (tmp_path / "failer.py").write_text("import sys, time\ntime.sleep(1)\nsys.exit(3)\n")
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(filter(None, [str(tmp_path), os.environ.get("PYTHONPATH")])))
    runner = GraphRunner(GraphSpec([NodeSpec("sleeper", "sleeper"), NodeSpec("failer", "failer")],
                                   exit_when=["sleeper"]), quiet=True, grace_s=5.0)
    assert runner.run() == 1
    assert runner.procs["failer"].returncode == 3
    assert runner.procs["sleeper"].returncode == -signal.SIGINT, "the sleeper was not stopped by the graph"


def test_graph_removes_its_parameters_folder_when_it_ends(tmp_path, monkeypatch):
    """The temporary folder holding the nodes' parameters file is gone once the graph has stopped (275 of
    them had piled up in /tmp before)."""
    (tmp_path / "quick.py").write_text("import time\ntime.sleep(0.5)\n")
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(filter(None, [str(tmp_path), os.environ.get("PYTHONPATH")])))
    runner = GraphRunner(GraphSpec([NodeSpec("quick", "quick")], exit_when=["quick"]), quiet=True, grace_s=5.0)
    assert runner.run() == 0
    assert runner._tmp and not os.path.exists(runner._tmp), "the parameters folder was left behind"


def test_live_graph_runs_on_past_a_failed_node_and_removes_its_parameters_folder(tmp_path, monkeypatch):
    """gm-live's runner (`live.run_graph`): a node that fails leaves the others running until the duration
    ends, and the parameters folder is gone afterwards (gm-live runs had left one in /tmp each)."""
    from gm_eval.live import run_graph

    (tmp_path / "sleeper.py").write_text("import time\ntime.sleep(300)\n")
    (tmp_path / "failer.py").write_text("import sys\nsys.exit(3)\n")
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(filter(None, [str(tmp_path), os.environ.get("PYTHONPATH")])))
    temp_root = tmp_path / "temp"
    temp_root.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(temp_root))
    t0 = time.monotonic()
    code = run_graph(GraphSpec([NodeSpec("sleeper", "sleeper"), NodeSpec("failer", "failer")]), duration_s=3.0,
                     grace_s=5.0, log_dir=str(tmp_path / "logs"))
    assert code == 1, "the failed node was not reported"
    assert time.monotonic() - t0 >= 3.0, "the graph stopped before its duration"
    assert list(temp_root.iterdir()) == [], "the parameters folder was left behind"


def test_graph_nodes_stop_cleanly_when_the_graph_process_is_killed(tmp_path):
    """gm-graph's nodes do not outlive it as orphans: killed by a timeout (SIGKILL), its recorder still
    closes its bag, which a second library then reads."""
    import yaml
    from mcap.reader import make_reader

    out = tmp_path / "rec"
    graph = tmp_path / "g.yaml"
    graph.write_text(yaml.safe_dump({"nodes": {"gm_recorder": {"module": "gm_eval.recorder", "params": {
        "bag": str(out), "topics": ["/g/delta"], "types": ["/g/delta=gm_msgs/msg/CameraDelta"]}}}}))
    # SIGKILL leaves gm-graph no chance to remove its parameters folder: keep it under tmp_path, not /tmp
    proc = subprocess.Popen([sys.executable, "-m", "gm_eval.graph", str(graph), "--log-dir", str(tmp_path / "logs")],
                            env=dict(os.environ, TMPDIR=str(tmp_path)))
    with SpinningNode("gm_test_probe") as sn:
        assert wait_for(lambda: sn.node.count_subscribers("/g/delta") >= 1, 60), "the recorder never came up"
        proc.kill()
        proc.wait(10)
        assert wait_for(lambda: sn.node.count_subscribers("/g/delta") == 0, 30), "the recorder outlived gm-graph"
    mcap = next(out.glob("*.mcap"))
    with open(mcap, "rb") as f:
        assert make_reader(f).get_summary() is not None  # closed: the summary section was written
    assert "has gone: stopping" in (tmp_path / "logs" / "gm_recorder.log").read_text()
