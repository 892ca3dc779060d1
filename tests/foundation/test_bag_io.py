"""Bag I/O without ROS tools (issue 2.4): bags written by gm are read back field for field by
rosbags and, independently, by `mcap` with the `mcap_ros2` decoder."""
import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from gm_detect.bag import BagError, BagReader, BagWriter, msg_class
from .sample_messages import GM_TYPES, as_plain, example

EXTRA_TYPES = ["sensor_msgs/msg/CompressedImage", "sensor_msgs/msg/CameraInfo",
               "geometry_msgs/msg/PoseStamped"]


def topic_of(msgtype):
    return "/test/" + msgtype.split("/")[-1].lower()


@pytest.fixture
def written_bag(tmp_path):
    path = tmp_path / "all_types"
    sent = {}
    with BagWriter(path) as w:
        for k, msgtype in enumerate(GM_TYPES + EXTRA_TYPES):
            msgs = [example(msgtype, seed=k * 10 + j) for j in range(3)]
            for j, m in enumerate(msgs):
                w.write(topic_of(msgtype), m, 1_000_000_000 + 1000 * (k * 3 + j))
            sent[topic_of(msgtype)] = [as_plain(m) for m in msgs]
    return path, sent


def floats_close(a, b):
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(floats_close(a[k], b[k]) for k in a)
    if isinstance(a, list):
        return len(a) == len(b) and all(floats_close(x, y) for x, y in zip(a, b))
    if isinstance(a, float):
        return np.isclose(a, b, rtol=1e-6)
    return a == b


def test_rosbags_reads_back_every_field(written_bag):
    path, sent = written_bag
    got = {}
    with BagReader(path) as r:
        assert set(r.topics()) == set(sent)
        for topic, _, msg in r.messages():
            got.setdefault(topic, []).append(as_plain(msg))
    for topic in sent:
        assert floats_close(sent[topic], got[topic]), topic


def test_mcap_ros2_decoder_reads_back_every_field(written_bag):
    """The definitions are embedded: mcap_ros2 decodes gm_msgs types with no setup."""
    path, sent = written_bag
    (mcap_file,) = path.glob("*.mcap")
    got = {}
    with open(mcap_file, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _schema, channel, _message, decoded in reader.iter_decoded_messages():
            got.setdefault(channel.topic, []).append(as_plain(decoded))
    for topic in sent:
        assert floats_close(sent[topic], got[topic]), topic


def test_writer_refuses_to_overwrite(tmp_path):
    with BagWriter(tmp_path / "b"):
        pass
    with pytest.raises(BagError, match="exists already"):
        BagWriter(tmp_path / "b")


def test_reader_names_missing_topics(written_bag):
    path, _ = written_bag
    with BagReader(path) as r, pytest.raises(BagError, match="missing topic.*/nope"):
        r.require(["/nope"])


def test_unknown_message_type_is_rejected_by_name(tmp_path):
    with BagWriter(tmp_path / "b") as w, pytest.raises(BagError, match="unknown message type 'foo_msgs/msg/Bar'"):
        w.add_topic("/x", "foo_msgs/msg/Bar")
    assert msg_class("gm_msgs/msg/CameraDelta").__msgtype__ == "gm_msgs/msg/CameraDelta"
