"""`gm-graph` starts nodes from a YAML graph without launch and stops them cleanly (issue 2.5)."""
import subprocess

import pytest
import yaml

from gm_detect.bag import BagReader, BagWriter
from gm_eval.graph import GraphError, load_graph
from .sample_messages import example

TOPICS = ["/g/delta", "/g/estimate"]


def _bag(path, n=50):
    with BagWriter(path) as w:
        for k in range(n):
            w.write(TOPICS[0], example("gm_msgs/msg/CameraDelta", seed=k), 10_000_000 * (k + 1))
            w.write(TOPICS[1], example("gm_msgs/msg/GlobalEstimate", seed=k), 10_000_000 * (k + 1) + 1)
    return path


def _graph(tmp_path, src, out):
    g = {"nodes": {
        "gm_recorder": {"module": "gm_eval.recorder",
                        "params": {"bag": str(out), "topics": TOPICS,
                                   "types": [f"{TOPICS[0]}=gm_msgs/msg/CameraDelta",
                                             f"{TOPICS[1]}=gm_msgs/msg/GlobalEstimate"]}},
        "gm_player": {"module": "gm_eval.player",
                      "params": {"bag": str(src), "rate": 0.0, "wait_for_subscribers_s": 20.0}}},
        "exit_when": ["gm_player"], "stop_delay_s": 1.0}
    path = tmp_path / "graph.yaml"
    path.write_text(yaml.safe_dump(g))
    return path


@pytest.mark.parametrize("in_process", [False, True])
def test_graph_plays_and_records_every_message(tmp_path, venv_bin, in_process):
    src, out = _bag(tmp_path / "src"), tmp_path / "out"
    cmd = [str(venv_bin / "gm-graph"), str(_graph(tmp_path, src, out))]
    if in_process:
        cmd.append("--in-process")
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-3000:]
    with BagReader(out) as r:
        counts = {t: i.count for t, i in r.topics().items()}
    assert counts == {TOPICS[0]: 50, TOPICS[1]: 50}


def test_overrides_and_bad_specs(tmp_path):
    spec = load_graph({"nodes": {"a": {"module": "m", "params": {"x": 1}}}}, ["a.x=2.5", "a.y=[1, 2]"])
    assert spec.nodes[0].params == {"x": 2.5, "y": [1, 2]}
    with pytest.raises(GraphError, match="NODE.PARAM=VALUE"):
        load_graph({"nodes": {"a": {"module": "m"}}}, ["b.x=1"])
    with pytest.raises(GraphError, match="needs a 'module'"):
        load_graph({"nodes": {"a": {}}})
    with pytest.raises(GraphError, match="cannot read"):
        load_graph(str(tmp_path / "missing.yaml"))
