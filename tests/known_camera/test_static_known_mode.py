"""Mode static_known (thesis chapter 3): the known-camera generator on a stream, in the estimator node, through gm-run.

The core (``static_camera.streaming.StaticCameraSequence`` with ``known_camera_predictor``) is tested without ROS
on a synthetic static-camera sequence; the node over real DDS as a child process (the camera given by
parameters, or the focal from CameraInfo); gm-run end to end on a short static PFST-style bag from gm-synth,
where gm-run takes the camera from the bag. Patterns as tests/static_camera/test_static_mode.py.
"""
import math
import subprocess
import sys
import time

import numpy as np
import pytest

from gm_estimator.geometry import matrix_to_quat, quat_to_matrix
from gm_estimator.known_camera import known_camera_predictor, load_known_camera_regressor, predict_known

from ..rosproc import fresh_domain_env, SpinningNode, start_node, stop, wait_for
from ..static_modes import HORIZON, STREAM_FRAMES, UPDATE, gm_run, make_sequence, synth_static_bag
from ..static_modes import frames as _frames
from ..static_modes import publish_keypoints as _publish_keypoints
from ..static_modes import stream as _stream

NODE_FRAMES = 50
POSE_DECIMALS = 9
"""The given camera_pose is passed to the node with this many decimals (and compared after that rounding)."""


@pytest.fixture(scope="module")
def model():
    return load_known_camera_regressor()


@pytest.fixture(scope="module")
def sequence(walk_clips, skeleton):
    return make_sequence(walk_clips, skeleton)


@pytest.fixture(scope="module")
def camera(sequence):
    """The sequence's camera placed in another world (yaw 0.7 rad, ground offset), as camera_pose rounded to
    POSE_DECIMALS: the pose the node is given -> (pose (7,), T_world_camera (4, 4), focal_px)."""
    a = 0.7
    M = np.eye(4)
    M[:2, :2] = [[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]]
    M[:2, 3] = [2.0, -1.5]
    T = M @ sequence.camera.T_world_camera
    pose = np.round(np.concatenate([T[:3, 3], matrix_to_quat(T[:3, :3])]), POSE_DECIMALS)
    Tr = np.eye(4)
    Tr[:3, :3], Tr[:3, 3] = quat_to_matrix(pose[3:]), pose[:3]
    return pose, Tr, float(sequence.camera.focal_px)


def test_core_with_the_known_camera_emits_every_frame_final_in_order_with_the_given_camera(model, sequence, camera,
                                                                                          skeleton):
    """Chapter 3 streamed: every frame once final, in order, with the given camera; memory bounded."""
    _, T, f = camera
    predictor, label = known_camera_predictor(T, f, model=model)
    assert label == "known_camera"
    core, out = _stream(predictor, _frames(sequence, STREAM_FRAMES), skeleton)
    final = [e for e in out if e.final]
    assert [e.frame_index for e in final] == list(range(STREAM_FRAMES))
    assert core.max_buffered < HORIZON + UPDATE and core.buffered_frames == 0
    assert [e.frame_index for e in out if not e.final] == list(range(STREAM_FRAMES // UPDATE * UPDATE))
    for e in out:
        assert np.allclose(e.R_wc, T[:3, :3], atol=1e-12) and np.allclose(e.centre, T[:3, 3], atol=1e-12)
        assert e.focal_px == f
    assert all(e.has_body or not e.person_detected for e in final)


def test_a_stream_within_the_horizon_gets_predict_known_at_finish(model, sequence, camera, skeleton):
    """A sequence no longer than the horizon: the final estimates are predict_known's one-shot result."""
    _, T, f = camera
    predictor, _ = known_camera_predictor(T, f, model=model)
    _, out = _stream(predictor, _frames(sequence, HORIZON), skeleton)
    final = [e for e in out if e.final]
    c = sequence.camera
    ref = predict_known(model, sequence.keypoints_px[:HORIZON], sequence.confidence[:HORIZON], c.width, c.height, f, T)
    assert [e.frame_index for e in final] == list(range(HORIZON))
    assert np.allclose(np.stack([e.joints for e in final]), ref.joints)
    assert np.allclose(np.stack([e.root_trans for e in final]), ref.root)


def test_known_camera_predictor_refuses_a_camera_it_cannot_use(model):
    with pytest.raises(ValueError, match="straight up or down"):
        known_camera_predictor(np.eye(4), 500.0, model=model)  # the identity looks straight up
    T = np.eye(4)
    T[:3, :3] = quat_to_matrix([-0.6, 0.0, 0.0, 0.8])  # looks along +y, 16 deg down
    T[2, 3] = -0.5
    with pytest.raises(ValueError, match="above the ground"):
        known_camera_predictor(T, 500.0, model=model)
    T[2, 3] = 1.5
    with pytest.raises(ValueError, match="positive"):
        known_camera_predictor(T, 0.0, model=model)


# ---------------------------------------------------------------- the node over DDS
def _pose_args(pose) -> list[str]:
    return ["--ros-args", "-p", "camera_pose:=[" + ",".join(f"{v:.{POSE_DECIMALS}f}" for v in pose) + "]"]


def _start(params, pose, tmp_path):
    return start_node("gm_estimator.estimator.node", {"mode": "static_known", "flush_idle_s": 1.0, **params},
                      extra_args=_pose_args(pose), log_path=tmp_path / "est.log")


def _subscriptions(sn, name="gm_estimator"):
    try:
        return [t for t, _ in sn.node.get_subscriber_names_and_types_by_node(name, "/")]
    except Exception:
        return []


def _check_camera(msgs, T, f):
    for m in msgs:
        p, q = m.camera_pose.position, m.camera_pose.orientation
        assert np.allclose([p.x, p.y, p.z], T[:3, 3], atol=1e-9)
        assert np.allclose(quat_to_matrix([q.x, q.y, q.z, q.w]), T[:3, :3], atol=1e-6)
        assert m.focal_px == pytest.approx(f, rel=1e-6)  # float32 in the message


def test_node_in_mode_static_known_publishes_final_estimates_with_the_given_camera(sequence, camera, tmp_path):
    """Chapter 3 in the node: camera_pose and focal_px given; finals carry them; no /gt/ or CameraInfo read."""
    from gm_msgs.msg import GlobalEstimate

    pose, T, f = camera
    proc = _start({"focal_px": f, "update_frames": 20}, pose, tmp_path)
    try:
        with SpinningNode("test_static_known_peer") as sn:
            got = []
            sn.node.create_subscription(GlobalEstimate, "/estimator/global", got.append, 500)
            _publish_keypoints(sn, sequence, range(NODE_FRAMES))
            topics = _subscriptions(sn)
            assert wait_for(lambda: len({m.frame_index for m in got if m.final}) == NODE_FRAMES, 60), \
                (len(got), (tmp_path / "est.log").read_text()[-2000:])
    finally:
        stop(proc)
    assert set(topics) - {"/parameter_events", "/clock"} == {"/detections/keypoints2d"}, topics  # no /gt/, no CameraInfo
    final = [m for m in got if m.final]
    assert [m.frame_index for m in final] == list(range(NODE_FRAMES))  # in order
    assert len([m for m in got if not m.final]) == 40  # two update runs of 20 frames
    assert all(m.mode == "static_known" and m.variant == "known_camera" and m.known_intrinsics for m in got)
    assert all(len(m.joints) == 72 and len(m.local_rotations) == 96 for m in final if m.person_detected)
    _check_camera(got, T, f)
    log = (tmp_path / "est.log").read_text()
    assert "known camera given" in log


def test_node_in_mode_static_known_waits_for_camera_info(sequence, camera, tmp_path):
    """known_intrinsics:=true: frames are held until the first CameraInfo, whose K[0] is the focal."""
    from gm_msgs.msg import GlobalEstimate
    from sensor_msgs.msg import CameraInfo

    pose, T, _ = camera
    c = sequence.camera
    f = float(c.focal_px) * 1.02  # a focal that differs from the sequence's own, so its source is visible
    proc = _start({"known_intrinsics": True, "update_frames": 20}, pose, tmp_path)
    try:
        with SpinningNode("test_static_known_info") as sn:
            got = []
            sn.node.create_subscription(GlobalEstimate, "/estimator/global", got.append, 500)
            info_pub = sn.node.create_publisher(CameraInfo, "/camera/camera_info", 10)
            pub = _publish_keypoints(sn, sequence, range(30))  # more than update_frames: all held
            assert wait_for(lambda: info_pub.get_subscription_count() > 0, 30)
            topics = _subscriptions(sn)
            time.sleep(0.5)
            assert got == []
            info = CameraInfo(width=c.width, height=c.height)
            info.k = [f, 0.0, c.width / 2, 0.0, f, c.height / 2, 0.0, 0.0, 1.0]
            info_pub.publish(info)
            assert wait_for(lambda: len(got) > 0, 30), (tmp_path / "est.log").read_text()[-2000:]
            _publish_keypoints(sn, sequence, range(30, NODE_FRAMES), pub=pub)
            assert wait_for(lambda: len({m.frame_index for m in got if m.final}) == NODE_FRAMES, 60), len(got)
    finally:
        stop(proc)
    assert "/camera/camera_info" in topics and not [t for t in topics if t.startswith("/gt/")], topics
    final = [m for m in got if m.final]
    assert [m.frame_index for m in final] == list(range(NODE_FRAMES))
    assert all(m.mode == "static_known" and m.known_intrinsics for m in got)
    _check_camera(got, T, f)
    assert "known intrinsics from CameraInfo" in (tmp_path / "est.log").read_text()


@pytest.mark.parametrize("params, pose, text", [
    ({"focal_px": 500.0}, None, "camera_pose is not set"),
    ({"focal_px": 500.0}, [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0], "identity"),
    ({}, [0.0, -4.0, 1.5, -0.6, 0.0, 0.0, 0.8], "focal_px"),
])
def test_node_refuses_static_known_without_the_camera_with_one_line_error(params, pose, text):
    """Chapter 3 assumes a calibrated camera: without its pose (or focal) the node does not start."""
    from ..rosproc import ros_param_args

    cmd = [sys.executable, "-m", "gm_estimator.estimator.node"] + ros_param_args({"mode": "static_known", **params})
    if pose is not None:
        cmd += ["-p", "camera_pose:=[" + ",".join(str(v) for v in pose) + "]"]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, r.stderr[-2000:]
    err = r.stderr.strip()
    assert err.startswith("gm-estimator: error:") and "static_known" in err and text in err, err
    assert len(err.splitlines()) == 1, err


# ---------------------------------------------------------------- gm-run end to end
@pytest.fixture(scope="module")
def static_bag(tmp_path_factory):
    return synth_static_bag(tmp_path_factory)


def test_gm_run_mode_static_known_takes_the_camera_from_the_bag_and_scores_every_frame(static_bag, tmp_path):
    """Chapter 3 end to end: detector -> known-camera generator -> recorder, scored with 5.6.1; camera given."""
    from gm_detect.bag import BagReader

    summary, n, out = gm_run(static_bag, tmp_path, "static_known")
    with BagReader(static_bag) as b:
        gt = next(m.pose for _, _, m in b.messages(["/gt/camera_pose"]))
        k = next(m.k for _, _, m in b.messages(["/camera/camera_info"]))
    assert summary["camera"] == "given" and "/gt/camera_pose" in summary["camera_given"]["pose_source"]
    assert summary["camera_given"]["focal_px"] == pytest.approx(k[0])
    assert summary["scores"]["fov_error_deg"] < 1e-3  # the focal was given
    T = np.eye(4)
    T[:3, :3] = quat_to_matrix([gt.orientation.x, gt.orientation.y, gt.orientation.z, gt.orientation.w])
    T[:3, 3] = [gt.position.x, gt.position.y, gt.position.z]
    with BagReader(out) as b:
        topics = b.topics()
        est = [m for _, _, m in b.messages(["/estimator/global"])]
    assert "/odometry/delta" not in topics and len(est) >= n
    assert all(m.mode == "static_known" and m.variant == "known_camera" and m.known_intrinsics for m in est)
    _check_camera(est, T, float(k[0]))


def test_gm_run_static_known_needs_the_camera_for_a_bag_without_ground_truth(static_bag, tmp_path):
    """A bag without /gt/camera_pose: gm-run asks for --set camera_pose and focal_px before starting anything."""
    from gm_detect.bag import BagReader, BagWriter

    bag = tmp_path / "no_gt"
    with BagReader(static_bag) as rd, BagWriter(bag) as w:
        kept = {t: i.msgtype for t, i in rd.topics().items() if not t.startswith("/gt/")}
        for t, m in kept.items():
            w.add_topic(t, m)
        for t, m, stamp, data in rd.raw_messages(list(kept)):
            w.write_raw(t, m, data, stamp)
    pose = "--set=camera_pose=[0.0,-4.0,1.5,-0.6,0.0,0.0,0.8]"
    for extra, text in (([], "camera_pose"), ([pose], "focal_px")):
        r = subprocess.run([sys.executable, "-m", "gm_eval.run", "--bag", str(bag), "--out", str(tmp_path / "o"),
                            "--mode", "static_known", *extra], capture_output=True, text=True, timeout=120, env=fresh_domain_env())
        assert r.returncode == 2 and r.stderr.startswith("gm-run: error:") and text in r.stderr, r.stderr
        assert "/gt/camera_pose" in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
