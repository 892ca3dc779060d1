"""gm-live end to end (issue 10.1): the sample bag through gm-camera-sim as a 30 Hz camera, the
simulated detector, odometry and the live estimator, all real processes; the recorded bag shows the
anytime behaviour (a quick non-final estimate first, the final one later) within the latency target,
and every node's diagnostics."""
import subprocess
import sys

import numpy as np

from gm_detect.bag import BagReader

from .live_graph import SAMPLE_BAG
from ..rosproc import fresh_domain_env

LATENCY_TARGET_S = 2.0  # image stamp -> first global estimate (issue 10)


def test_gm_live_on_a_camera_sim_stream(tmp_path):
    out, logs = tmp_path / "live", tmp_path / "logs"
    r = subprocess.run([sys.executable, "-m", "gm_eval.live", "--camera-sim", SAMPLE_BAG, "--detector", "simulated",
                        "--sim-output", "compressed", "--record", str(out), "--log-dir", str(logs)],
                       capture_output=True, text=True, timeout=300, env=fresh_domain_env())
    assert r.returncode == 0, r.stderr[-3000:]
    est, diag = [], {}
    with BagReader(out) as b:
        n_frames = b.topics()["/gt/body"].count
        for topic, t, m in b.messages(["/estimator/global", "/diagnostics"]):
            if topic == "/estimator/global":
                st = m.header.stamp.sec * 10**9 + m.header.stamp.nanosec
                est.append((t, st, m))
            else:
                for s in m.status:
                    diag[s.name] = {kv.key: kv.value for kv in s.values}
    assert n_frames == 136
    provisional = [(t, st, m) for t, st, m in est if m.window_id == 0]
    first_pass = [m for _, _, m in est if m.window_id > 0 and not m.final]
    finals = [m for _, _, m in est if m.final]
    assert provisional and all(not m.final and m.iteration == 0 for _, _, m in provisional)
    assert any(len(m.joints) == 72 for _, _, m in provisional)
    assert first_pass and finals
    # the recorder's log time is its arrival wall time; the stamp is the capture time
    first = {}
    for t, st, m in est:
        first.setdefault(m.frame_index, (t - st) / 1e9)
    lat = np.array([first[m.frame_index] for _, _, m in provisional if first[m.frame_index] is not None])
    assert np.percentile(lat, 95) < LATENCY_TARGET_S, np.percentile(lat, [50, 95])
    # anytime: a frame's final estimate comes after a non-final one; one final per frame, in order
    order = {}
    for k, (_, _, m) in enumerate(est):
        order.setdefault((m.frame_index, m.final), k)
    for m in finals:
        if len(m.joints):
            assert order[(m.frame_index, False)] < order[(m.frame_index, True)]
    idx = [m.frame_index for m in finals]
    assert idx == sorted(set(idx))
    # every node reported on /diagnostics; the estimator's drops and windows are counted there
    for name in ("gm_estimator", "gm_odometry", "simulated_detector", "gm_camera_sim"):
        assert name in diag, sorted(diag)
    assert int(diag["gm_estimator"]["frames_in"]) > 0 and "window_seconds" in diag["gm_estimator"]
    assert "frames_in_hz" in diag["gm_odometry"] and int(diag["gm_camera_sim"]["frames_published"]) > 100
    dropped = int(diag["gm_estimator"].get("degraded.dropped_behind", 0))
    assert len(set(idx)) + dropped >= 0.5 * n_frames  # frames are estimated or counted as dropped
    assert "status" in (logs / "gm_estimator.log").read_text()  # the one-line status log
