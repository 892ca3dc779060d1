"""Every gm_msgs type crosses process boundaries over real DDS (issue 2): the player (a child
process) publishes a bag holding one of each, and this process receives and compares them."""
from rclpy.qos import QoSProfile, ReliabilityPolicy

from gm_detect.bag import BagWriter
from gm_estimator.ros_runtime import import_message
from ..rosproc import SpinningNode, start_node, stop, wait_for
from .sample_messages import GM_TYPES, as_plain, example


def test_every_gm_msgs_type_published_by_player_is_received(tmp_path):
    bag = tmp_path / "all_types"
    sent = {}
    with BagWriter(bag) as w:
        for k, msgtype in enumerate(GM_TYPES):
            topic = "/rt/" + msgtype.split("/")[-1].lower()
            m = example(msgtype, seed=k + 1)
            w.write(topic, m, 1_000_000_000 + k)
            sent[topic] = (msgtype, as_plain(m))
    got = {}
    with SpinningNode() as sn:
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        for topic, (msgtype, _) in sent.items():
            sn.node.create_subscription(import_message(msgtype), topic,
                                        lambda msg, t=topic: got.setdefault(t, msg), qos)
        player = start_node("gm_eval.player", {"bag": str(bag), "rate": 0.0,
                                               "wait_for_subscribers_s": 15.0},
                            log_path=tmp_path / "player.log")
        try:
            assert wait_for(lambda: len(got) == len(sent), 40), (
                f"received {sorted(got)}; player log:\n{(tmp_path / 'player.log').read_text()}")
        finally:
            stop(player)
    for topic, (msgtype, plain) in sent.items():
        received = as_plain(got[topic])
        assert received.keys() == plain.keys(), msgtype
        assert received == plain or _close(received, plain), msgtype


def _close(a, b):
    import math

    if isinstance(a, dict):
        return all(_close(a[k], b[k]) for k in a)
    if isinstance(a, list):
        return len(a) == len(b) and all(_close(x, y) for x, y in zip(a, b))
    if isinstance(a, float):
        return math.isclose(a, b, rel_tol=1e-6)
    return a == b
