"""Node over real DDS: Images in -> CameraDelta out (and a GroundPlane per delta); BiasTarget in -> CameraDeltaArray
(same window/iteration).

The node runs as a subprocess (`python -m gm_odometry.node`), with a ROS_DOMAIN_ID unique to this test process.
"""
import os
import subprocess
import sys
import time

import numpy as np
import pytest

DOMAIN = str(os.getpid() % 200 + 20)
os.environ["ROS_DOMAIN_ID"] = DOMAIN  # before rclpy.init, also inherited by the node subprocess

import rclpy  # noqa: E402
from geometry_msgs.msg import Pose  # noqa: E402
from gm_msgs.msg import BiasTarget, CameraDelta, CameraDeltaArray, GroundPlane  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402
from sensor_msgs.msg import CompressedImage, Image  # noqa: E402

from gm_odometry import synthetic as S  # noqa: E402
from gm_odometry.odometry import delta_from_poses, focal_from_vfov  # noqa: E402
from gm_estimator.geometry import matrix_to_quat, quat_to_matrix  # noqa: E402

N_FRAMES = 4
IMG_TOPIC, DELTA_TOPIC = "/test_odo/image", "/test_odo/delta"


def _image_msg(img, k):
    m = Image()
    m.header.stamp.sec, m.header.stamp.nanosec = 100 + k // 30, int((k % 30) * 1e9 / 30)
    m.header.frame_id = "camera"
    m.height, m.width = img.shape
    m.encoding, m.step, m.is_bigendian = "mono8", img.shape[1], 0
    m.data = img.tobytes()
    return m


def _spin_until(node, cond, timeout):
    t_end = time.time() + timeout
    while time.time() < t_end and not cond():
        rclpy.spin_once(node, timeout_sec=0.05)
    return cond()


@pytest.fixture(scope="module")
def ros():
    env = dict(os.environ, ROS_DOMAIN_ID=DOMAIN, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen([sys.executable, "-m", "gm_odometry.node", "--ros-args",
                             "-p", f"image_topic:={IMG_TOPIC}", "-p", f"delta_topic:={DELTA_TOPIC}",
                             "-p", "compressed_topic:=/test_odo/image/compressed"],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    rclpy.init()
    node = rclpy.create_node("test_odo_client")
    try:
        yield node, proc
    finally:
        node.destroy_node()
        rclpy.shutdown()
        if proc.poll() is None:
            proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def test_node_round_trip(ros):
    node, proc = ros
    deltas, arrays, grounds = [], [], []
    qos = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)
    node.create_subscription(CameraDelta, DELTA_TOPIC, deltas.append, qos)
    node.create_subscription(GroundPlane, "/odometry/ground_plane", grounds.append, qos)
    node.create_subscription(CameraDeltaArray, "/odometry/biased", arrays.append, 10)
    pub_img = node.create_publisher(Image, IMG_TOPIC, qos)
    pub_cmp = node.create_publisher(CompressedImage, "/test_odo/image/compressed", 10)
    pub_bias = node.create_publisher(BiasTarget, "/estimator/bias_target", 10)
    # wait for discovery of the node's subscriptions
    assert _spin_until(node, lambda: pub_img.get_subscription_count() > 0 and pub_bias.get_subscription_count() > 0,
                       30.0), "odometry node did not come up"
    # a corrupt JPEG and an unknown encoding are skipped (logged once), not counted as frames
    bad = CompressedImage(format="jpeg", data=b"\xff\xd8nonsense")
    pub_cmp.publish(bad)
    weird = Image(encoding="bayer_rggb8", height=2, width=2, step=4, data=b"0" * 8)
    pub_img.publish(weird)
    f = focal_from_vfov(70.0, 960)
    imgs, poses = S.rotation_sequence(N_FRAMES, f)
    for k, im in enumerate(imgs):
        pub_img.publish(_image_msg(im, k))
        rclpy.spin_once(node, timeout_sec=0.05)
    assert _spin_until(node, lambda: len(deltas) >= N_FRAMES - 1, 30.0), f"got {len(deltas)} deltas"
    for k, d in enumerate(sorted(deltas, key=lambda d: d.frame_index_b), start=1):
        assert (d.frame_index_a, d.frame_index_b) == (k - 1, k)
        assert d.model == CameraDelta.MODEL_HOMOGRAPHY and d.valid and not d.translation_known
        R = quat_to_matrix([d.rotation.x, d.rotation.y, d.rotation.z, d.rotation.w])
        R_gt, _ = delta_from_poses(poses[k - 1], poses[k])
        assert S.rotation_angle_deg(R, R_gt) < 0.3
        assert d.window_id == 0 and d.iteration == 0
    # a camera that only turns shows no scene depth: every frame's GroundPlane says so instead of guessing
    assert _spin_until(node, lambda: len(grounds) >= N_FRAMES - 1, 10.0), f"got {len(grounds)} ground planes"
    assert sorted(g.frame_index_b for g in grounds) == list(range(1, N_FRAMES))
    assert all(not g.valid and g.reason for g in grounds), [g.reason for g in grounds]
    bt = BiasTarget(window_id=7, iteration=2, bias_weight=40.0, focal_px=float(f),
                    frame_indices=list(range(N_FRAMES)))
    bt.header.frame_id = "world"
    for T in poses:
        p = Pose()
        p.position.x, p.position.y, p.position.z = (float(v) for v in T[:3, 3])
        q = matrix_to_quat(T[:3, :3])
        p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w = (float(v) for v in q)
        bt.camera_poses.append(p)
    pub_bias.publish(bt)
    assert _spin_until(node, lambda: len(arrays) >= 1, 30.0), "no CameraDeltaArray"
    a = arrays[0]
    assert a.window_id == 7 and a.iteration == 2 and abs(a.bias_weight - 40.0) < 1e-6
    assert len(a.deltas) == N_FRAMES - 1
    assert all(d.window_id == 7 and d.iteration == 2 and d.valid for d in a.deltas)
    assert [(d.frame_index_a, d.frame_index_b) for d in a.deltas] == [(k, k + 1) for k in range(N_FRAMES - 1)]
    assert proc.poll() is None, "node died"
    proc.terminate()
    out, _ = proc.communicate(timeout=15)
    assert "skipping bad image (corrupt)" in out and "skipping bad image (encoding:bayer_rggb8)" in out, out
