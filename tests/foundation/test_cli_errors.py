"""Bad bags give a one-line error naming the problem, no traceback, non-zero exit (issue 2)."""
import subprocess
import sys

import pytest

from gm_detect.bag import BagWriter, typestore
from .sample_messages import example


def run(venv_bin, *args):
    return subprocess.run([str(venv_bin / args[0]), *args[1:]], capture_output=True, text=True, timeout=60)


@pytest.fixture
def good_bag(tmp_path):
    path = tmp_path / "good"
    with BagWriter(path) as w:
        for k in range(200):
            w.write("/delta", example("gm_msgs/msg/CameraDelta", seed=k), 1_000_000 + k)
    return path


def assert_one_line_error(proc, *needles):
    assert proc.returncode != 0
    err = proc.stderr.strip()
    assert "Traceback" not in err, err
    assert len(err.splitlines()) == 1, err
    for n in needles:
        assert n in err, err


def test_missing_bag_path(venv_bin, tmp_path):
    assert_one_line_error(run(venv_bin, "gm-bag", "info", str(tmp_path / "nope")), "no such bag", "nope")


def test_not_a_bag(venv_bin, tmp_path):
    (tmp_path / "x").mkdir()
    (tmp_path / "x" / "notes.txt").write_text("hello")
    assert_one_line_error(run(venv_bin, "gm-bag", "info", str(tmp_path / "x")), "not a rosbag2 bag")


def test_truncated_bag(venv_bin, good_bag):
    (mcap_file,) = good_bag.glob("*.mcap")
    data = mcap_file.read_bytes()
    mcap_file.write_bytes(data[: len(data) // 2])
    assert_one_line_error(run(venv_bin, "gm-bag", "info", str(good_bag)), str(good_bag))


def test_corrupt_bag(venv_bin, good_bag):
    (mcap_file,) = good_bag.glob("*.mcap")
    data = bytearray(mcap_file.read_bytes())
    data[100:4000] = bytes(3900)  # zero a stretch of the data section
    mcap_file.write_bytes(bytes(data))
    assert_one_line_error(run(venv_bin, "gm-bag", "info", str(good_bag)), str(good_bag))


def test_unknown_topic_type_in_player(venv_bin, tmp_path):
    """A bag may carry a type this ROS environment cannot publish: the player says which."""
    from rosbags.typesys import get_types_from_msg

    typestore().register(get_types_from_msg("int32 value", "foo_msgs/msg/Bar"))
    path = tmp_path / "foreign"
    with BagWriter(path) as w:
        w.write("/foo", typestore().types["foo_msgs/msg/Bar"](value=3), 1)
    proc = run(venv_bin, "gm-player", "--ros-args", "-p", f"bag:={path}")
    assert_one_line_error(proc, "/foo", "foo_msgs/msg/Bar")


def test_player_missing_topic(venv_bin, good_bag):
    proc = run(venv_bin, "gm-player", "--ros-args", "-p", f"bag:={good_bag}", "-p", "topics:=['/absent']")
    assert_one_line_error(proc, "missing topic", "/absent")
