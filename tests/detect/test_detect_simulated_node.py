"""Simulated detector node over real DDS: ground truth (body, camera pose, camera info) in,
detections out, matched by stamp, marked SIMULATED, projections as the camera sees them."""
import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import CameraInfo
from std_msgs.msg import Header

from gm_detect.simulated import LEFT_HIP, RIGHT_HIP
from gm_detect.simulated_detector_node import SimulatedDetectorNode, quat_xyzw_to_matrix
from gm_estimator.body.topology import BLAZEPOSE_NAMES, JOINT_INDEX
from gm_msgs.msg import GroundTruthBody, Keypoints2D, LocalPose3D
from ..rosproc import SpinningNode, wait_for

RELIABLE = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)
TIMEOUT = 20.0
W, H, F = 540, 960, 900.0

# A stand-in for gm_estimator.body.keypoints.blazepose_from_skeleton: each landmark at a joint.
_NEAREST_JOINT = {
    "nose": "head", "left_eye_inner": "head", "left_eye": "head", "left_eye_outer": "head",
    "right_eye_inner": "head", "right_eye": "head", "right_eye_outer": "head",
    "left_ear": "head", "right_ear": "head", "mouth_left": "neck", "mouth_right": "neck",
    "left_shoulder": "left_shoulder", "right_shoulder": "right_shoulder",
    "left_elbow": "left_elbow", "right_elbow": "right_elbow", "left_wrist": "left_wrist",
    "right_wrist": "right_wrist", "left_pinky": "left_hand", "right_pinky": "right_hand",
    "left_index": "left_hand", "right_index": "right_hand", "left_thumb": "left_hand",
    "right_thumb": "right_hand", "left_hip": "left_hip", "right_hip": "right_hip",
    "left_knee": "left_knee", "right_knee": "right_knee", "left_ankle": "left_ankle",
    "right_ankle": "right_ankle", "left_heel": "left_ankle", "right_heel": "right_ankle",
    "left_foot_index": "left_foot", "right_foot_index": "right_foot",
}
_MAP = np.array([JOINT_INDEX[_NEAREST_JOINT[n]] for n in BLAZEPOSE_NAMES])


def fake_landmarks(joints, beta=None, height_m=None):
    return np.asarray(joints)[..., _MAP, :]


def _header(sec, frame_id):
    h = Header(frame_id=frame_id)
    h.stamp.sec = sec
    return h


def _body(sec, frame_index):
    rng = np.random.default_rng(frame_index)
    # a person around the world origin, ~1.7 m tall, z up
    joints = np.column_stack([rng.uniform(-0.25, 0.25, 24), rng.uniform(-0.15, 0.15, 24),
                              rng.uniform(0.05, 1.7, 24)])
    m = GroundTruthBody(header=_header(sec, "world"), frame_index=frame_index)
    m.joint_names = [""] * 24
    m.joints = joints.astype(np.float32).reshape(-1).tolist()
    return m, joints.astype(np.float32).astype(np.float64)


def _camera_pose(sec):
    # camera 4 m in front of the person (at -y), 1 m high, looking along world +y
    R_wc = np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]])
    # (x, y, z, w) of R_wc: rotation of -90 deg about x
    s = np.sqrt(0.5)
    q = (-s, 0.0, 0.0, s)
    np.testing.assert_allclose(quat_xyzw_to_matrix(q), R_wc, atol=1e-12)
    m = PoseStamped(header=_header(sec, "world"))
    m.pose.position.x, m.pose.position.y, m.pose.position.z = 0.0, -4.0, 1.0
    (m.pose.orientation.x, m.pose.orientation.y, m.pose.orientation.z,
     m.pose.orientation.w) = q
    return m, R_wc, np.array([0.0, -4.0, 1.0])


def _info(sec):
    m = CameraInfo(header=_header(sec, "camera_optical"), width=W, height=H)
    m.k = [F, 0.0, W / 2, 0.0, F, H / 2, 0.0, 0.0, 1.0]
    return m


@pytest.fixture
def harness():
    with SpinningNode("sim_test") as sn:
        got = {"kp": [], "p3": []}
        n = sn.node
        pubs = dict(body=n.create_publisher(GroundTruthBody, "/gt/body", RELIABLE),
                    pose=n.create_publisher(PoseStamped, "/gt/camera_pose", RELIABLE),
                    info=n.create_publisher(CameraInfo, "/camera/camera_info", RELIABLE))
        n.create_subscription(Keypoints2D, "/detections/keypoints2d", got["kp"].append, RELIABLE)
        n.create_subscription(LocalPose3D, "/detections/pose3d", got["p3"].append, RELIABLE)
        nodes = []

        def start(**params):
            node = SimulatedDetectorNode(landmark_fn=fake_landmarks, context=sn.context,
                                         parameter_overrides=[Parameter(k, value=v)
                                                              for k, v in params.items()])
            sn.executor.add_node(node)
            nodes.append(node)
            assert wait_for(lambda: all(p.get_subscription_count() > 0 for p in pubs.values()),
                            TIMEOUT)
            return node

        yield start, pubs, got
        for node in nodes:
            sn.executor.remove_node(node)
            node.destroy_node()


def test_noise_free_detections_are_the_projections(harness):
    start, pubs, got = harness
    start(pixel_sigma_px=0.0, outlier_rate=0.0, missed_frame_prob=0.0, missed_joint_prob=0.0,
          xyz_sigma_x_m=0.0, xyz_sigma_y_m=0.0, xyz_sigma_z_m=0.0)
    pubs["info"].publish(_info(10))  # one CameraInfo serves every later frame
    frames = []
    for k, sec in enumerate((10, 11, 12)):
        body, joints = _body(sec, 40 + k)
        pose, R_wc, c = _camera_pose(sec)
        # the order of arrival does not matter: matching is by stamp
        if k % 2:
            pubs["pose"].publish(pose)
            pubs["body"].publish(body)
        else:
            pubs["body"].publish(body)
            pubs["pose"].publish(pose)
        frames.append((sec, 40 + k, joints, R_wc, c))
    assert wait_for(lambda: len(got["kp"]) == 3 and len(got["p3"]) == 3, TIMEOUT)
    K = np.array([[F, 0, W / 2], [0, F, H / 2], [0, 0, 1]])
    for kp, p3, (sec, fi, joints, R_wc, c) in zip(got["kp"], got["p3"], frames):
        for m in (kp, p3):
            assert m.detector.startswith("SIMULATED:") and "seed=0" in m.detector
            assert m.header.stamp.sec == sec and m.header.frame_id == "camera_optical"
            assert m.frame_index == fi and m.person_detected and list(m.names) == list(BLAZEPOSE_NAMES)
        assert (kp.image_width, kp.image_height) == (W, H)
        p_cam = (fake_landmarks(joints) - c) @ R_wc
        uv = p_cam @ K.T
        uv = uv[:, :2] / uv[:, 2:]
        np.testing.assert_allclose(np.c_[kp.u, kp.v], uv, atol=1e-2)
        local = p_cam - 0.5 * (p_cam[LEFT_HIP] + p_cam[RIGHT_HIP])
        np.testing.assert_allclose(np.asarray(p3.xyz).reshape(33, 3), local, atol=1e-5)
        assert ((np.asarray(kp.confidence) > 0) & (np.asarray(kp.confidence) <= 1)).all()


def test_default_noise_is_seeded_and_missed_frames_publish_no_person(harness):
    start, pubs, got = harness
    node = start(seed=5, missed_frame_prob=1.0)
    pubs["info"].publish(_info(20))
    body, _ = _body(20, 7)
    pubs["body"].publish(body)
    pubs["pose"].publish(_camera_pose(20)[0])
    assert wait_for(lambda: got["kp"] and got["p3"], TIMEOUT)
    kp = got["kp"][0]
    assert not kp.person_detected and len(kp.u) == 0 and kp.frame_index == 7
    assert "miss_f=1" in kp.detector and "seed=5" in kp.detector
    assert node.stats["published_no_person"] == 1


def test_default_landmarks_from_the_real_mapping(harness):
    """With the real skeleton -> BlazePose mapping: body-joint landmarks project exactly."""
    pytest.importorskip("gm_estimator.body.keypoints")
    from gm_estimator.body.keypoints import BLAZEPOSE_JOINT_PAIRS
    from gm_estimator.body.skeleton import SkeletonModel

    start, pubs, got = harness
    node = start(pixel_sigma_px=0.0, outlier_rate=0.0, missed_frame_prob=0.0,
                 missed_joint_prob=0.0)
    from gm_detect.skeleton_frames import SkeletonLandmarks

    node.landmark_fn = SkeletonLandmarks()  # the node's default, instead of the harness' fake
    m = SkeletonModel()
    joints = m.rest_joints(m.zero_beta())[0].double().numpy() + [0.0, 0.0, 1.0]
    body = GroundTruthBody(header=_header(30, "world"), frame_index=3, height_m=1.72)
    body.joints = joints.astype(np.float32).reshape(-1).tolist()
    pubs["info"].publish(_info(30))
    pubs["body"].publish(body)
    pose, R_wc, c = _camera_pose(30)
    pubs["pose"].publish(pose)
    assert wait_for(lambda: got["kp"], TIMEOUT)
    kp = got["kp"][0]
    assert kp.person_detected and kp.detector.startswith("SIMULATED:")
    K = np.array([[F, 0, W / 2], [0, F, H / 2], [0, 0, 1]])
    p = (joints.astype(np.float32).astype(np.float64) - c) @ R_wc @ K.T
    uv = p[:, :2] / p[:, 2:]
    for lm, j in BLAZEPOSE_JOINT_PAIRS:
        np.testing.assert_allclose([kp.u[lm], kp.v[lm]], uv[j], atol=0.05)
    # the nose is above the shoulders in the image
    assert kp.v[0] < kp.v[11]
