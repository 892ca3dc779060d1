"""Bad input to single node processes (issue 10.3): the estimator fed out-of-order, duplicated,
NaN/inf, empty and malformed detections and a 10x burst; odometry fed duplicated and out-of-order
image stamps; the camera sim and simulated detector on a bag with a missing topic. Each must keep
running and count and log the degradation (gm_estimator.diagnostics, on /diagnostics)."""
import subprocess
import sys
import time

import numpy as np
import pytest

from gm_detect.bag import BagReader, BagWriter
from gm_detect.messages import make_keypoints2d, make_local_pose3d

from ..estimator.synthetic_window import IMAGE_SIZE, walk_scene
from ..rosproc import SpinningNode, start_node, stop, wait_for
from .live_graph import FPS, SAMPLE_BAG, Observer

SMALL = {"window_frames": 12, "stride_frames": 6, "iterations": 3, "refine_iterations": 1, "max_refinements": 1,
         "flush_idle_s": 1.0, "diagnostics_period_s": 0.5, "variant": "cvae"}
PERIOD_S = 0.03   # the normal detection rate, ~30 Hz
BURST_PERIOD_S = PERIOD_S / 10


def _header(stamp_ns):
    from builtin_interfaces.msg import Time
    from std_msgs.msg import Header

    return Header(stamp=Time(sec=int(stamp_ns // 10**9), nanosec=int(stamp_ns % 10**9)), frame_id="camera")


def test_estimator_survives_bad_detections_and_counts_them(tmp_path):
    frames, _, _ = walk_scene(40, seed=11)
    log = tmp_path / "est.log"
    proc = start_node("gm_estimator.estimator.node", SMALL, log_path=log)
    try:
        with SpinningNode("bad_detections") as sn:
            from gm_msgs.msg import Keypoints2D, LocalPose3D

            obs = Observer(sn)
            pk = sn.node.create_publisher(Keypoints2D, "/detections/keypoints2d", 200)
            pp = sn.node.create_publisher(LocalPose3D, "/detections/pose3d", 200)
            assert wait_for(lambda: pk.get_subscription_count() > 0 and pp.get_subscription_count() > 0, 60)

            def send(f, uv=None, conf=None, xyz=None, detected=None, period=PERIOD_S):
                det = f.person_detected if detected is None else detected
                h = _header(f.stamp_ns)
                pk.publish(make_keypoints2d(h, f.frame_index, "SIMULATED:test", det, IMAGE_SIZE,
                                            f.keypoints_px if uv is None else uv,
                                            f.keypoint_conf if conf is None else conf))
                pp.publish(make_local_pose3d(h, f.frame_index, "SIMULATED:test", det,
                                             f.local3d if xyz is None else xyz, f.local3d_conf))
                time.sleep(period)

            for f in frames[:10]:
                send(f)
            uv = frames[10].keypoints_px.copy()
            uv[[0, 5, 11], 0] = [np.nan, np.inf, -np.inf]
            xyz = frames[10].local3d.copy()
            xyz[3, 2] = np.nan
            send(frames[10], uv=uv, xyz=xyz)                      # NaN / inf keypoints and local pose
            send(frames[11], detected=False)                      # no person
            send(frames[12], uv=np.zeros((0, 2)), conf=np.zeros(0))  # "person" with no landmarks
            kp13 = make_keypoints2d(_header(frames[13].stamp_ns), 13, "SIMULATED:test", True, IMAGE_SIZE,
                                    frames[13].keypoints_px, frames[13].keypoint_conf)
            kp13.v = kp13.v[:10]                                   # malformed: 33 u, 10 v
            pk.publish(kp13)
            pp.publish(make_local_pose3d(_header(frames[13].stamp_ns), 13, "SIMULATED:test", True,
                                         frames[13].local3d, frames[13].local3d_conf))
            time.sleep(PERIOD_S)
            for f in frames[14:20]:
                send(f)
            send(frames[15])                                       # duplicated frame
            send(frames[8])                                        # out of order (late)
            for f in frames[20:]:
                send(f, period=BURST_PERIOD_S)                     # a 10x burst
            assert wait_for(lambda: len({m.frame_index for m in obs.finals()}) >= 40, 120), \
                log.read_text()[-3000:]
            assert wait_for(lambda: obs.value("gm_estimator", "degraded.non_finite_values") > 0, 10)
            est = lambda k: obs.value("gm_estimator", k)  # noqa: E731
            assert proc.poll() is None
    finally:
        stop(proc)
    finals = obs.finals()
    assert sorted(m.frame_index for m in finals) == list(range(40))  # one final each, the bad ones included
    by = {m.frame_index: m for m in finals}
    assert not by[11].person_detected and not by[12].person_detected and not by[13].person_detected
    assert np.isfinite(np.asarray(by[10].joints)).all()  # NaN never reaches the output
    assert est("degraded.non_finite_values") == 4  # 3 keypoints + 1 local-pose landmark
    assert est("degraded.empty_detection") == 1 and est("degraded.malformed_detection") == 1
    assert est("degraded.late_frame") + est("degraded.duplicate_frame") == 2
    assert est("frames_without_person") >= 3
    text = log.read_text()
    for kind in ("non_finite_values", "empty_detection", "malformed_detection", "late_frame"):
        assert f"degraded ({kind})" in text


def _sample_images(n):
    with BagReader(SAMPLE_BAG) as r:
        out = []
        for _, _, _, data in r.raw_messages(["/camera/image/compressed"]):
            out.append(data)
            if len(out) == n:
                return out


def test_odometry_drops_duplicated_and_out_of_order_stamps(tmp_path):
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import CompressedImage

    from gm_eval.camera_sim import stamp_of_index

    raw = _sample_images(6)
    k0 = int(time.time() * FPS)
    order = [0, 1, 1, 3, 2, 4, 5]  # a duplicate of 1, then 2 after 3
    log = tmp_path / "odo.log"
    proc = start_node("gm_odometry.node", {"frame_index_source": "epoch", "nominal_fps": FPS,
                                           "diagnostics_period_s": 0.3}, log_path=log)
    try:
        with SpinningNode("bad_stamps") as sn:
            from gm_msgs.msg import CameraDelta

            obs = Observer(sn)
            deltas = []
            sn.node.create_subscription(CameraDelta, "/odometry/delta", deltas.append, 50)
            pub = sn.node.create_publisher(CompressedImage, "/camera/image/compressed", 20)
            assert wait_for(lambda: pub.get_subscription_count() > 0, 60)
            for j in order:
                m = deserialize_message(raw[j], CompressedImage)
                m.header = _header(stamp_of_index(k0 + j, FPS))
                pub.publish(m)
                time.sleep(0.4)
            assert wait_for(lambda: len(deltas) >= 4 and obs.value("gm_odometry", "frames_in") >= 7, 60), \
                log.read_text()[-2000:]
            assert proc.poll() is None
    finally:
        stop(proc)
    assert [(d.frame_index_a - k0, d.frame_index_b - k0) for d in deltas] == [(0, 1), (1, 3), (3, 4), (4, 5)]
    assert obs.value("gm_odometry", "degraded.duplicate_frame") == 1
    assert obs.value("gm_odometry", "degraded.out_of_order_frame") == 1
    assert obs.value("gm_odometry", "frames_skipped") == 1
    text = log.read_text()
    assert "degraded (duplicate_frame)" in text and "degraded (out_of_order_frame)" in text


@pytest.fixture
def bag_without_camera_info(tmp_path):
    out = tmp_path / "no_info"
    with BagReader(SAMPLE_BAG) as r, BagWriter(out) as w:
        keep = ["/camera/image/compressed", "/gt/body", "/gt/camera_pose"]
        info = r.topics()
        for t in keep:
            w.add_topic(t, info[t].msgtype)
        n = {t: 0 for t in keep}
        for topic, msgtype, stamp, data in r.raw_messages(keep):
            if n[topic] < 30:
                w.write_raw(topic, msgtype, data, stamp)
                n[topic] += 1
    return out


def test_a_bag_missing_a_topic_degrades_the_stream_and_nothing_crashes(tmp_path, bag_without_camera_info):
    det_log, cam_log = tmp_path / "det.log", tmp_path / "cam.log"
    det = start_node("gm_detect.simulated_detector_node", {"diagnostics_period_s": 0.3}, log_path=det_log)
    cam = None
    try:
        with SpinningNode("missing_topic") as sn:
            obs = Observer(sn)
            # The simulated detector reads ground truth only: no node reads the images, so the camera waits only
            # for the detector's /gt/body (as gm-live sets it up without odometry), not its whole 30 s.
            cam = start_node("gm_eval.camera_sim", {"bag": str(bag_without_camera_info), "ground_truth": True,
                                                    "output": "compressed", "start_delay_s": 0.5,
                                                    "wait_for_subscribers_s": 30.0, "diagnostics_period_s": 0.3,
                                                    "wait_for_subscriptions": ["/gt/body=1"],
                                                    "wait_for_image_subscriber": False},
                             log_path=cam_log)
            assert cam.wait(90) == 0, cam_log.read_text()  # played to the end of the bag and stopped cleanly
            assert wait_for(lambda: obs.value("simulated_detector", "degraded.no_camera_info") > 0, 20), \
                det_log.read_text()
            assert det.poll() is None
            assert obs.value("gm_camera_sim", "degraded.missing_topic") == 1
            assert obs.value("simulated_detector", "published") == 0
    finally:
        if cam is not None:
            stop(cam)
        assert stop(det) == 0
    assert "degraded (missing_topic)" in cam_log.read_text() and "/camera/camera_info" in cam_log.read_text()
    assert "camera sim: published 30 frames" in cam_log.read_text()  # every frame of the bag, no crash
    assert "started_unready" not in cam_log.read_text()  # it did not wait for an image reader there is none of
    assert "degraded (no_camera_info)" in det_log.read_text()


def test_camera_sim_waits_for_every_ground_truth_listener_before_the_first_frame(tmp_path, bag_without_camera_info):
    """A recorder that subscribes after the detector still gets /gt/body from frame 0 (live startup race)."""
    from gm_msgs.msg import GroundTruthBody
    from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data

    qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
    heard = {"first": [], "second": []}
    cam_log = tmp_path / "cam.log"
    cam = None
    try:
        with SpinningNode("gt_listener_1") as first:
            first.node.create_subscription(GroundTruthBody, "/gt/body", lambda m: heard["first"].append(m.frame_index),
                                           qos)
            first.node.create_subscription(_compressed_image(), "/camera/image/compressed", lambda m: None,
                                           qos_profile_sensor_data)
            cam = start_node("gm_eval.camera_sim", {"bag": str(bag_without_camera_info), "ground_truth": True,
                                                    "output": "compressed", "start_delay_s": 0.2,
                                                    "wait_for_subscribers_s": 60.0,
                                                    "wait_for_subscriptions": ["/gt/body=2"]}, log_path=cam_log)
            time.sleep(4.0)  # an image subscriber and one /gt/body listener are there: not enough
            assert heard["first"] == [] and cam.poll() is None, cam_log.read_text()
            with SpinningNode("gt_listener_2") as second:
                second.node.create_subscription(GroundTruthBody, "/gt/body",
                                                lambda m: heard["second"].append(m.frame_index), qos)
                assert cam.wait(90) == 0, cam_log.read_text()
                assert wait_for(lambda: len(heard["second"]) == 30, 10), heard
    finally:
        if cam is not None:
            stop(cam)
    assert len(heard["first"]) == 30 and heard["first"] == heard["second"]
    assert "started_unready" not in cam_log.read_text()


def _compressed_image():
    from sensor_msgs.msg import CompressedImage

    return CompressedImage


def test_camera_sim_and_gm_live_refuse_unusable_input_in_one_line(tmp_path):
    empty = tmp_path / "empty"
    with BagWriter(empty) as w:
        w.add_topic("/other", "std_msgs/msg/String")
    r = subprocess.run([sys.executable, "-m", "gm_eval.camera_sim", "--ros-args", "-p", f"bag:={empty}"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and r.stderr.strip().startswith("gm-camera-sim: error:") and "no /camera/image" in r.stderr
    r = subprocess.run([sys.executable, "-m", "gm_eval.live", "--detector", "simulated"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and "--camera-sim" in r.stderr
