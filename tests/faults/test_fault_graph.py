"""Fault injection on a running live graph (issue 10.3): real node processes over real DDS.

One graph (camera sim -> simulated detector -> odometry -> estimator) runs for the whole module;
each test injects one fault and checks that the graph degrades in a counted, logged way and recovers:
odometry killed and restarted, the detector killed and restarted, a stream with duplicated and
out-of-order stamps and a 10x burst, and the recorder killed with SIGKILL mid-stream."""
import signal
import time

import pytest

from gm_detect.bag import BagError, BagReader, recover

from ..rosproc import SpinningNode, start_node, stop, wait_for
from .live_graph import DIAG_NAMES, FPS, LiveGraph, Observer, wait_or_fail

START_TIMEOUT_S = 90.0
PHASE_TIMEOUT_S = 40.0


@pytest.fixture(scope="module")
def graph(tmp_path_factory):
    g = LiveGraph(tmp_path_factory.mktemp("faults"))
    with SpinningNode("fault_observer") as sn:
        obs = Observer(sn)
        g.start_all()
        try:
            wait_or_fail(lambda: len(obs.finals()) >= 12, START_TIMEOUT_S, g, "no final estimates after start")
            yield g, obs
        finally:
            g.close()


def _biased(ms):
    return [m for m in ms if m.iteration >= 1]


def test_odometry_killed_estimator_goes_cvae_only_and_resumes_biasing(graph):
    g, obs = graph
    est = DIAG_NAMES["estimator"]
    wait_or_fail(lambda: _biased(obs.finals()), PHASE_TIMEOUT_S, g, "no biased (iteration 1) window while odometry ran")
    g.kill("odometry", signal.SIGKILL)
    t_kill = time.monotonic()
    # Windows after the kill: cVAE-only (iteration 0), said in the log and on /diagnostics.
    wait_or_fail(lambda: [m for m in obs.finals(t_kill + 2.0) if m.iteration == 0 and m.window_id > 0],
                 PHASE_TIMEOUT_S, g, "no cVAE-only window after odometry was killed")
    wait_or_fail(lambda: obs.value(est, "odometry", "") == "cvae-only", PHASE_TIMEOUT_S, g,
                 "diagnostics do not say cvae-only")
    assert "running cVAE-only" in g.logs_text("estimator")
    assert obs.value(est, "degraded.odometry_lost") >= 1
    assert g.alive("estimator")
    g.start("odometry")
    t_back = time.monotonic()
    wait_or_fail(lambda: _biased(obs.finals(t_back)), PHASE_TIMEOUT_S + 30, g, "biasing did not resume")
    wait_or_fail(lambda: obs.value(est, "odometry", "") == "biased", PHASE_TIMEOUT_S, g, "diagnostics still cvae-only")
    assert "odometry answers again" in g.logs_text("estimator")
    ids = [m.window_id for m in obs.finals()]
    assert ids == sorted(ids)  # windows only move forward through the outage


def test_detector_killed_and_restarted_estimation_resumes_at_the_next_window(graph):
    g, obs = graph
    g.kill("detector", signal.SIGKILL)
    time.sleep(3.0)  # > flush_idle_s: the estimator finishes what it had
    last_window = max(m.window_id for m in obs.finals())
    g.start("detector")
    t_back = time.time()
    # frame indices are epoch indices (round(stamp * fps)): frames captured after the restart
    after = lambda: [m for m in obs.finals() if m.frame_index / FPS > t_back]  # noqa: E731
    wait_or_fail(lambda: any(len(m.joints) == 72 for m in after()), PHASE_TIMEOUT_S + 30, g,
                 "no estimate of a frame captured after the detector came back")
    assert all(m.window_id > last_window for m in after())  # a new window, not a stale one
    assert g.alive("estimator") and g.alive("odometry")


def test_duplicated_out_of_order_and_bursting_stamps_are_counted_not_fatal(graph):
    g, obs = graph
    g.kill("camera", signal.SIGINT)
    g.start("camera", duplicate_every=7, swap_every=11, burst_at_frame=40, burst_frames=30, burst_factor=10.0,
            max_frames=150, loop=False)
    t0 = time.monotonic()
    wait_or_fail(lambda: not g.alive("camera"), 60, g, "the faulty camera did not finish", node="camera")
    time.sleep(3.0)
    est, cam = DIAG_NAMES["estimator"], DIAG_NAMES["camera"]
    assert obs.value(cam, "duplicated") > 0 and obs.value(cam, "swapped") > 0 and obs.value(cam, "burst_frames") == 30
    # (odometry keeps only the newest 2 images here, so which duplicates it sees is timing: its own
    # duplicate / out-of-order counting is tested deterministically in test_fault_inputs.py)
    # the estimator's pairing drops repeated and late frame indices, counted and logged
    est_drops = obs.value(est, "degraded.duplicate_frame") + obs.value(est, "degraded.late_frame")
    assert est_drops > 0
    assert "degraded (duplicate_frame)" in g.logs_text("estimator") or "degraded (late_frame)" in g.logs_text("estimator")
    finals = obs.finals(t0)
    assert finals, "no final estimates from the faulty stream"
    idx = [m.frame_index for m in finals]
    assert len(idx) == len(set(idx)) and idx == sorted(idx)  # still one final per frame, in order
    for name in ("estimator", "odometry", "detector"):
        assert g.alive(name), f"{name} died:\n{g.logs_text(name)[-2000:]}"
    g.start("camera")  # back to the clean looping camera for the next test


RECORDER_LAG_S = 2.0
"""How much later than the observer the recorder may receive an estimate on a loaded 2-core machine: with no
allowance, a full-suite CI run once missed the estimates of the last second before the flush window."""


RECORDER_MATCH_S = 2.0
"""At most this long after the discovery sleep the recorder must be receiving estimates."""
MIN_SURE_ESTIMATES = 10
"""Estimates that must fall in the checked span (about 30 per second are published)."""


def test_recorder_sigkill_keeps_every_estimate_flushed_before_the_signal(graph, tmp_path):
    g, obs = graph
    bag = tmp_path / "rec"
    flush_s = 0.5
    rec = start_node("gm_eval.recorder", {"bag": str(bag), "topics": ["/estimator/global"],
                                          "types": ["/estimator/global=gm_msgs/msg/GlobalEstimate"],
                                          "flush_period_s": flush_s}, log_path=tmp_path / "rec.log")
    try:
        assert wait_for(lambda: "recording" in (tmp_path / "rec.log").read_text(), 30)
        time.sleep(2.0)  # discovery
        t_on = time.monotonic()
        wait_or_fail(lambda: len(obs.since(t_on)) >= 20, PHASE_TIMEOUT_S, g, "no estimates while recording")
        time.sleep(2.0 + RECORDER_LAG_S)
        t_kill = time.monotonic()
        rec.send_signal(signal.SIGKILL)
        rec.wait(10)
    finally:
        stop(rec)
    with pytest.raises(BagError, match="not closed"):
        BagReader(bag)
    recover(bag, tmp_path / "fixed")
    with BagReader(tmp_path / "fixed") as r:
        got = {(m.frame_index, m.window_id, m.final, m.iteration) for _, _, m in r.messages(["/estimator/global"])}
    # Every estimate the observer saw between the recorder's first message and the last flush before the kill
    # is on disk (allowing the recorder, a separate subscriber, to receive it up to RECORDER_LAG_S after the
    # observer). The start is the first estimate on disk, not a fixed discovery sleep: on a loaded machine the
    # recorder's subscription was once matched 0.7 s after the sleep, and the estimates published before that
    # were never sent to it (a discovery delay, not a lost flush).
    def key(m):
        return (m.frame_index, m.window_id, m.final, m.iteration)
    recorded = [t for t, m in obs.estimates if t >= t_on and key(m) in got]
    assert recorded, "the recorder wrote none of the estimates the observer saw"
    t_first = min(recorded)
    assert t_first - t_on < RECORDER_MATCH_S, f"the recorder's first estimate came {t_first - t_on:.1f} s late"
    sure = [m for t, m in obs.estimates if t_first <= t <= t_kill - 2 * flush_s - RECORDER_LAG_S]
    assert len(sure) >= MIN_SURE_ESTIMATES, len(sure)
    missing = [(m.frame_index, m.window_id) for m in sure if key(m) not in got]
    assert not missing, missing[:10]
