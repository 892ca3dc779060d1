"""The evaluator node, run as a real process over DDS, reports what score_run computes on the same data."""
import math
import time

import numpy as np
import pytest
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

from gm_detect.bag import BagReader
from gm_estimator.ros_runtime import import_message
from gm_eval import score
from gm_eval.evaluator_node import REPORT_TOPIC, REPORT_TYPE
from ..rosproc import SpinningNode, start_node, stop, wait_for
from . import score_fixtures as fx

DISCOVERY_TIMEOUT_S = 20.0
REPORT_TIMEOUT_S = 20.0
QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000, reliability=ReliabilityPolicy.RELIABLE)


@pytest.fixture(scope="module")
def bags(tmp_path_factory):
    """A ground-truth bag and a refined, imperfect estimate bag (metrics clearly non-zero)."""
    d = tmp_path_factory.mktemp("evaluator")
    joints, rots, centres = fx.scene()
    rng = np.random.default_rng(7)
    ej, er, ec = fx.transform(joints, rots, centres, scale=0.8, R=fx.rz(0.7), t=np.array([1.0, 2.0, 0.0]))
    ej = ej + 0.03 * rng.standard_normal(ej.shape)
    ec = ec + 0.05 * rng.standard_normal(ec.shape)
    est = (fx.estimate_messages(ej + 0.3, er, ec, vfov_deg=80.0, iteration=1, final=False)
           + fx.estimate_messages(ej, er, ec, vfov_deg=fx.VFOV_DEG + 3.0, iteration=2, frames=range(fx.T - 4)))
    return fx.write_bag(d / "gt", fx.gt_messages(joints, rots, centres)), fx.write_bag(d / "est", est)


def _publish_bags(sn: SpinningNode, paths) -> None:
    """Publish every message of the bags, as raw CDR, once the evaluator subscribes to each topic."""
    pubs = {}
    for path in paths:
        with BagReader(path) as r:
            for topic, info in r.topics().items():
                pubs[topic] = sn.node.create_publisher(import_message(info.msgtype), topic, QOS)
    assert wait_for(lambda: all(p.get_subscription_count() > 0 for p in pubs.values()), DISCOVERY_TIMEOUT_S), \
        "the evaluator did not subscribe to " + ", ".join(t for t, p in pubs.items() if not p.get_subscription_count())
    for path in paths:
        with BagReader(path) as r:
            for topic, _, _, data in r.raw_messages():
                pubs[topic].publish(data)


def _assert_report_equals(report, expected: score.ScoreResult):
    assert report.frames_scored == expected.frames_scored
    assert report.variant == expected.variant
    for k in score.METRIC_KEYS:
        got, want = getattr(report, k), getattr(expected, k)
        assert got == pytest.approx(want, rel=1e-9, abs=1e-9), k
    extras = dict(zip(report.extra_names, report.extra_values))
    for k, v in expected.extras().items():
        assert (math.isnan(v) and math.isnan(extras[k])) or extras[k] == pytest.approx(v, rel=1e-9), k


def _start(tmp_path, period_s):
    return start_node("gm_eval.evaluator_node", {"report_period_s": period_s, "sequence": "gt"},
                      log_path=tmp_path / "evaluator.log")


def test_periodic_report_equals_score_run(tmp_path, bags):
    gt_bag, est_bag = bags
    expected = score.score_run(score.load_ground_truth(gt_bag), score.load_estimate(est_bag))
    assert expected.frames_scored == fx.T and expected.subject_mean_position_error_mm > 1.0
    reports = []
    with SpinningNode("gm_test_evaluator_periodic") as sn:
        sn.node.create_subscription(import_message(REPORT_TYPE), REPORT_TOPIC, reports.append, QOS)
        proc = _start(tmp_path, 0.3)
        try:
            _publish_bags(sn, [gt_bag, est_bag])
            complete = lambda: [i for i, r in enumerate(reports)  # noqa: E731
                                if r.frames_scored == fx.T and dict(zip(r.extra_names, r.extra_values))
                                .get("frames_gt") == fx.T]
            assert wait_for(complete, REPORT_TIMEOUT_S), (
                f"{len(reports)} reports, none complete; log:\n{(tmp_path / 'evaluator.log').read_text()}")
            first = complete()[0]
            # A report published after the first complete one: every message has arrived by then.
            assert wait_for(lambda: len(reports) > first + 1, REPORT_TIMEOUT_S)
            later = reports[first + 1]
        finally:
            stop(proc)
    assert later.sequence == "gt"
    _assert_report_equals(later, expected)


def test_final_report_on_shutdown(tmp_path, bags):
    gt_bag, est_bag = bags
    expected = score.score_run(score.load_ground_truth(gt_bag), score.load_estimate(est_bag))
    reports = []
    with SpinningNode("gm_test_evaluator_final") as sn:
        sn.node.create_subscription(import_message(REPORT_TYPE), REPORT_TOPIC, reports.append, QOS)
        proc = _start(tmp_path, 3600.0)  # no periodic report during the test
        try:
            _publish_bags(sn, [gt_bag, est_bag])
            time.sleep(1.5)  # let the reliable streams drain into the evaluator
            assert not reports
        finally:
            code = stop(proc)
        assert wait_for(lambda: len(reports) == 1, REPORT_TIMEOUT_S), (
            f"{len(reports)} reports after SIGINT; log:\n{(tmp_path / 'evaluator.log').read_text()}")
    assert code == 0
    _assert_report_equals(reports[0], expected)
