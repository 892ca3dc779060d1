"""The recorder stopped by a signal mid-stream leaves a complete bag (issue 2.4, issue 10.3):
both rosbags and mcap open it and it holds every message received before the signal."""
import re
import signal
import time

import pytest
from mcap.reader import make_reader
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import UInt64

from gm_detect.bag import BagError, BagReader, recover
from ..rosproc import SpinningNode, start_node, stop, wait_for

TOPIC = "/rec_test/seq"
RATE_HZ = 100
PUBLISH_S = 2.0
FLUSH_PERIOD_S = 0.2


def _record_while_publishing(tmp_path, sig):
    bag = tmp_path / "rec"
    log = tmp_path / "recorder.log"
    with SpinningNode("publisher") as sn:
        pub = sn.node.create_publisher(UInt64, TOPIC, QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
        rec = start_node("gm_eval.recorder", {"bag": str(bag), "topics": [TOPIC],
                                              "types": [f"{TOPIC}=std_msgs/msg/UInt64"],
                                              "flush_period_s": FLUSH_PERIOD_S}, log_path=log)
        assert wait_for(lambda: pub.get_subscription_count() > 0, 20), log.read_text()
        seq = 0
        t_end = time.monotonic() + PUBLISH_S
        while time.monotonic() < t_end:  # publish while the recorder is recording
            pub.publish(UInt64(data=seq))
            seq += 1
            time.sleep(1 / RATE_HZ)
        sent_before_signal = seq
        rec.send_signal(sig)
        while rec.poll() is None and seq < 100000:  # keep publishing through the shutdown
            pub.publish(UInt64(data=seq))
            seq += 1
            time.sleep(1 / RATE_HZ)
        stop(rec)
    return bag, log, sent_before_signal


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_recorder_stopped_by_signal_leaves_complete_bag(tmp_path, sig):
    bag, log, _ = _record_while_publishing(tmp_path, sig)
    with BagReader(bag) as r:
        values = [m.data for _, _, m in r.messages([TOPIC])]
    # Reliable QoS: what was received is a gap-free run of sequence numbers from the start.
    assert len(values) > RATE_HZ  # more than a second of data
    assert values == list(range(values[0], values[0] + len(values)))
    logged = re.search(rf"closed .*: {TOPIC} (\d+)", log.read_text())
    assert logged and int(logged.group(1)) == len(values)
    (mcap_file,) = bag.glob("*.mcap")
    with open(mcap_file, "rb") as f:
        assert sum(1 for _ in make_reader(f).iter_messages()) == len(values)


def test_recorder_killed_keeps_every_flushed_message(tmp_path):
    """SIGKILL: no metadata.yaml is written; `recover` keeps everything up to the last flush."""
    bag, _, sent = _record_while_publishing(tmp_path, signal.SIGKILL)
    with pytest.raises(BagError, match="not closed"):
        BagReader(bag)
    counts = recover(bag, tmp_path / "fixed")
    with BagReader(tmp_path / "fixed") as r:
        values = [m.data for _, _, m in r.messages([TOPIC])]
    assert counts[TOPIC] == len(values)
    # Flushing every 0.2 s: at most the last flush period plus the signal's delivery (0.3 s allowed) is lost, at
    # the rate the publisher reached (a loaded machine publishes fewer than 100 Hz: 142 in 2 s under CI load).
    lost_s = FLUSH_PERIOD_S + 0.3
    assert len(values) >= sent * (1.0 - lost_s / PUBLISH_S), (len(values), sent)
    assert values == list(range(values[0], values[0] + len(values)))
