"""Detector nodes over real DDS: images in, Keypoints2D/LocalPose3D out (same stamp and frame_id);
bad encodings, corrupt JPEGs and empty images handled as specified; live mode drops stale frames."""
import time

import numpy as np
import pytest
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from sensor_msgs.msg import CompressedImage, Image
from std_msgs.msg import Header

from gm_detect import image_codec as ic
from gm_detect.blazepose import PoseDetection
from gm_detect.pose_detector_node import PoseDetectorNode
from gm_msgs.msg import Keypoints2D, LocalPose3D
from ..rosproc import SpinningNode, start_node, stop, wait_for

RELIABLE = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)
TIMEOUT = 20.0


def _header(sec, nsec=0, frame_id="cam_test"):
    h = Header(frame_id=frame_id)
    h.stamp.sec, h.stamp.nanosec = sec, nsec
    return h


class Harness:
    """A spinning test node with image publishers and detection subscribers."""

    def __init__(self, sn, image_qos=RELIABLE, prefix=""):
        self.kp, self.p3 = [], []
        n = sn.node
        self.pub_img = n.create_publisher(Image, prefix + "/camera/image", image_qos)
        self.pub_cmp = n.create_publisher(CompressedImage, prefix + "/camera/image/compressed",
                                          image_qos)
        n.create_subscription(Keypoints2D, prefix + "/detections/keypoints2d", self.kp.append,
                              RELIABLE)
        n.create_subscription(LocalPose3D, prefix + "/detections/pose3d", self.p3.append, RELIABLE)

    def wait_matched(self, timeout=TIMEOUT):
        assert wait_for(lambda: self.pub_img.get_subscription_count() > 0
                        and self.pub_cmp.get_subscription_count() > 0, timeout)


def _add(sn, node):
    sn.executor.add_node(node)
    return node


@pytest.fixture(scope="module")
def real_detector_bag_mode(request):
    with SpinningNode("detect_test") as sn:
        node = _add(sn, PoseDetectorNode(context=sn.context, parameter_overrides=[
            Parameter("static_image_mode", value=True), Parameter("stats_period_s", value=0.5)]))
        h = Harness(sn)
        h.wait_matched()
        yield sn, node, h
        sn.executor.remove_node(node)
        node.destroy_node()


def test_image_in_keypoints_out_same_stamp(real_detector_bag_mode, person_bgr, blank_bgr):
    sn, node, h = real_detector_bag_mode
    hh, ww = person_bgr.shape[:2]
    # 0: a person, raw bgr8
    h.pub_img.publish(ic.numpy_to_image(person_bgr, "bgr8", header=_header(12, 345)))
    assert wait_for(lambda: len(h.kp) == 1 and len(h.p3) == 1, TIMEOUT)
    kp, p3 = h.kp[-1], h.p3[-1]
    for m in (kp, p3):
        assert (m.header.stamp.sec, m.header.stamp.nanosec) == (12, 345)
        assert m.header.frame_id == "cam_test"
        assert m.frame_index == 0 and m.person_detected and m.detector.startswith("blazepose")
        assert len(m.names) == 33 and len(m.confidence) == 33
    assert (kp.image_width, kp.image_height) == (ww, hh)
    assert len(kp.u) == 33 and len(p3.xyz) == 99
    conf = np.asarray(kp.confidence)
    assert ((conf >= 0) & (conf <= 1)).all()
    seen = conf > 0.5
    assert (np.asarray(kp.u)[seen] < ww).all() and (np.asarray(kp.v)[seen] < hh).all()

    # 1, 2: an unknown encoding, twice: skipped, counted per kind, node alive
    bad = Image(header=_header(13), height=4, width=4, encoding="yuv420", step=4, data=bytes(24))
    h.pub_img.publish(bad)
    bad.header = _header(14)
    h.pub_img.publish(bad)
    assert wait_for(lambda: node.problems.counts().get("unsupported_encoding:yuv420") == 2, TIMEOUT)
    # 3: a truncated JPEG on the compressed topic
    jpg = ic.numpy_to_compressed(person_bgr, "jpeg", header=_header(15))
    jpg.data = bytes(jpg.data)[: len(jpg.data) // 3]
    h.pub_cmp.publish(jpg)
    assert wait_for(lambda: node.problems.counts().get("corrupt_image:jpeg") == 1, TIMEOUT)
    # 4: no person -> person_detected = false, empty arrays, frame_index counts every arrival
    h.pub_img.publish(ic.numpy_to_image(blank_bgr, "bgr8", header=_header(16)))
    assert wait_for(lambda: len(h.kp) == 2 and len(h.p3) == 2, TIMEOUT)
    kp, p3 = h.kp[-1], h.p3[-1]
    assert not kp.person_detected and not p3.person_detected
    assert len(kp.u) == 0 and len(kp.names) == 0 and len(p3.xyz) == 0
    assert kp.frame_index == 4 and kp.header.stamp.sec == 16
    assert (kp.image_width, kp.image_height) == (360, 480)
    # 5: a good JPEG after the bad ones still works; 6: the same stamp again is a duplicate
    good = ic.numpy_to_compressed(person_bgr, "jpeg", header=_header(17))
    h.pub_cmp.publish(good)
    assert wait_for(lambda: len(h.kp) == 3, TIMEOUT)
    assert h.kp[-1].person_detected and h.kp[-1].frame_index == 5
    h.pub_img.publish(ic.numpy_to_image(person_bgr, "bgr8", header=_header(17)))
    assert wait_for(lambda: node.stats["duplicates"] == 1, TIMEOUT)
    counts = node.all_counts()
    assert counts["received"] == 6 and counts["processed"] == 3
    assert counts["published_person"] == 2 and counts["published_no_person"] == 1


class SlowFakeDetector:
    """Stands in for BlazePose in the live-mode test: fixed answer, fixed latency."""
    name = "fake"

    def __init__(self, latency_s):
        self.latency_s = latency_s

    def detect(self, bgr):
        time.sleep(self.latency_s)
        h, w = bgr.shape[:2]
        return PoseDetection(True, np.zeros((33, 2), np.float32), np.ones(33, np.float32),
                             np.zeros((33, 3), np.float32), (w, h))


def test_live_mode_keeps_only_newest_frame():
    n_frames = 12
    with SpinningNode("detect_live_test") as sn:
        node = _add(sn, PoseDetectorNode(detector=SlowFakeDetector(0.15), context=sn.context,
                                         parameter_overrides=[
                                             Parameter("mode", value="live"),
                                             Parameter("image_topic", value="/live/camera/image"),
                                             Parameter("compressed_topic",
                                                       value="/live/camera/image/compressed"),
                                             Parameter("keypoints_topic",
                                                       value="/live/detections/keypoints2d"),
                                             Parameter("pose3d_topic",
                                                       value="/live/detections/pose3d")]))
        try:
            h = Harness(sn, image_qos=qos_profile_sensor_data, prefix="/live")
            h.wait_matched()
            img = np.zeros((8, 8, 3), np.uint8)
            for k in range(n_frames):
                h.pub_img.publish(ic.numpy_to_image(img, "bgr8", header=_header(100 + k)))
                time.sleep(0.02)
            # the last frame is always processed
            assert wait_for(lambda: h.kp and h.kp[-1].header.stamp.sec == 100 + n_frames - 1, TIMEOUT)
            time.sleep(0.3)
            s = node.all_counts()
            assert s["received"] == n_frames  # best effort, but local: nothing is lost in transit
            assert s["dropped_superseded"] > 0 and s["processed"] < n_frames
            assert s["processed"] + s["dropped_superseded"] + s["dropped_stale"] == n_frames
            stamps = [m.header.stamp.sec for m in h.kp]
            assert stamps == sorted(stamps) and len(set(stamps)) == len(stamps)
            # frame_index is the arrival position, dropped frames included
            assert all(m.frame_index == m.header.stamp.sec - 100 for m in h.kp)
            # a frame older than the last processed one is stale
            h.pub_img.publish(ic.numpy_to_image(img, "bgr8", header=_header(50)))
            assert wait_for(lambda: node.stats["dropped_stale"] >= 1, TIMEOUT)
        finally:
            sn.executor.remove_node(node)
            node.destroy_node()


def test_console_node_process(tmp_path, person_bgr):
    """The installed entry point, as its own process: an image comes back as detections.
    (An empty string parameter must be spelled '' on the ROS command line.)"""
    log = tmp_path / "detector.log"
    proc = start_node("gm_detect.pose_detector_node",
                      {"static_image_mode": True, "image_topic": "/proc/camera/image",
                       "compressed_topic": "''", "keypoints_topic": "/proc/detections/keypoints2d",
                       "pose3d_topic": "/proc/detections/pose3d"}, log_path=log)
    try:
        with SpinningNode("detect_proc_test") as sn:
            h = Harness(sn, prefix="/proc")
            assert wait_for(lambda: h.pub_img.get_subscription_count() > 0, 40), log.read_text()
            h.pub_img.publish(ic.numpy_to_image(person_bgr[..., ::-1].copy(), "rgb8",
                                                header=_header(3, 7, "optical")))
            assert wait_for(lambda: h.kp and h.p3, 40), log.read_text()
            kp = h.kp[0]
            assert kp.person_detected and kp.header.frame_id == "optical"
            assert (kp.header.stamp.sec, kp.header.stamp.nanosec) == (3, 7)
    finally:
        assert stop(proc) == 0, log.read_text()
