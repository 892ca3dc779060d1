"""ROS 2 node ``gm-simulated-detector``: ground truth in, simulated detections out.

**This node reads ground truth.** It is the adapter that makes synthetic (ground-truth) bags
look like detector output, and it must never be used in place of the real detector by
accident. Therefore every message it publishes has ``detector = "SIMULATED:<noise params>,
seed=<seed>"`` (gm_msgs/Keypoints2D, LocalPose3D; consumers and the evaluator can and should
check the prefix), it logs a warning at start, and it keeps the header's ``frame_id`` the
camera's (from CameraInfo), exactly as the real detector keeps the image's.

Inputs (reliable, keep-all QoS: bag playback; matched by header stamp):

* ``/gt/body`` gm_msgs/GroundTruthBody: 24 world joints (metres, z up), ``frame_index``.
* ``/gt/camera_pose`` geometry_msgs/PoseStamped: T_world_camera (camera-to-world).
* ``/camera/camera_info`` sensor_msgs/CameraInfo: true K and image size. The one with the
  body's stamp is used if it has arrived; otherwise the newest one (K rarely changes, and a
  bag may carry a single CameraInfo).

A body and a camera pose are matched when their stamps differ by at most
``stamp_tolerance_s``. Per match the 33 BlazePose landmarks are computed from the joints with
``gm_estimator.body.keypoints.blazepose_from_skeleton`` (joint rotations, which the message
lacks, estimated from the positions: :mod:`gm_detect.skeleton_frames`), projected with K, turned into a
hip-centred local pose in camera axes, passed through :class:`~gm_detect.simulated.
SimulatedDetector` and published on the same two topics as the real detector, with the
body's stamp and ``frame_index``. Unmatched entries older than ``max_buffer`` frames are
dropped and counted. Counters and rates go to ``/diagnostics`` (gm_estimator.diagnostics) with a
one-line status log; a stream without CameraInfo (nothing can be projected) is a logged, counted
degradation, not a silent stall.
"""
from __future__ import annotations

import sys
import threading

import numpy as np
from geometry_msgs.msg import PoseStamped
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import CameraInfo
from std_msgs.msg import Header

from gm_estimator.diagnostics import Diagnostics
from gm_estimator.ros_runtime import declare, declare_detector_downstream_wait, run_main, subscribe_when_heard
from gm_estimator.stamps import ns_from_stamp
from gm_msgs.msg import GroundTruthBody, Keypoints2D, LocalPose3D

from .messages import make_keypoints2d, make_local_pose3d
from .node_util import ProblemCounter, log_final
from .simulated import LEFT_HIP, RIGHT_HIP, NoiseParams, SimulatedDetector, project_to_camera

NODE_NAME = "simulated_detector"
_NS = 1_000_000_000
_NUM_BODY_JOINTS = 24
NO_INFO_GRACE_FRAMES = 5
"""Bodies that may wait for the first CameraInfo (start-up order) before that counts as a degradation."""

# Declared parameter ranges of the noise model: (lo, hi, description).
_NOISE_PARAM_DOCS = {
    "pixel_sigma_px": (0.0, 100.0, "Gaussian pixel noise std per axis of a confidence-1 landmark."),
    "conf_beta_a": (0.01, 1000.0, "Per-landmark confidence ~ Beta(a, b): a."),
    "conf_beta_b": (0.01, 1000.0, "Per-landmark confidence ~ Beta(a, b): b."),
    "low_conf_gain": (0.0, 100.0, "Noise std factor 1 + gain * (1 - confidence)."),
    "outlier_rate": (0.0, 1.0, "Gross-outlier probability = rate * (1 - confidence)."),
    "outlier_sigma_frac": (0.0, 10.0, "Gross-outlier std as a fraction of the person's bbox height."),
    "missed_frame_prob": (0.0, 1.0, "Probability that a frame has no detection."),
    "missed_joint_prob": (0.0, 1.0, "Probability that a landmark has confidence 0."),
    "off_image_conf_scale": (0.0, 1.0, "Confidence factor for landmarks outside the image."),
    "min_joints_in_image": (0, 33, "Fewer landmarks inside the image -> no detection."),
    "xyz_sigma_x_m": (0.0, 1.0, "Local-3D noise std along camera x, metres."),
    "xyz_sigma_y_m": (0.0, 1.0, "Local-3D noise std along camera y, metres."),
    "xyz_sigma_z_m": (0.0, 1.0, "Local-3D noise std along camera z (depth), metres."),
}


def quat_xyzw_to_matrix(q) -> np.ndarray:
    """(x, y, z, w) quaternion (normalised here) -> (3, 3) rotation matrix."""
    x, y, z, w = (float(v) for v in q)
    n = np.sqrt(x * x + y * y + z * z + w * w)
    if n == 0:
        raise ValueError("zero quaternion")
    x, y, z, w = x / n, y / n, z / n, w / n
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def _default_landmark_fn():
    try:
        from .skeleton_frames import SkeletonLandmarks

        return SkeletonLandmarks()
    except ImportError as e:
        raise RuntimeError("gm_estimator.body.keypoints.blazepose_from_skeleton is not available "
                           f"({e}); the simulated detector needs it") from e


class SimulatedDetectorNode(Node):
    """See module docstring. ``landmark_fn(joints (24, 3), beta (K,), height_m) -> (33, 3)``
    world landmarks; default :class:`~gm_detect.skeleton_frames.SkeletonLandmarks`
    (``blazepose_from_skeleton`` with joint rotations estimated from the positions, see
    :mod:`gm_detect.skeleton_frames`); injectable for tests."""

    def __init__(self, landmark_fn=None, **node_kwargs):
        super().__init__(NODE_NAME, **node_kwargs)
        defaults = NoiseParams()
        values = {}
        for name, (lo, hi, doc) in _NOISE_PARAM_DOCS.items():
            values[name] = declare(self, name, getattr(defaults, name), doc, low=lo, high=hi)
        self.noise = NoiseParams(**values)
        seed = declare(self, "seed", 0, "Noise seed; with frame_index it fixes every draw.",
                       low=0, high=2**31 - 1)
        self.core = SimulatedDetector(self.noise, seed)
        body_topic = declare(self, "body_topic", "/gt/body", "gm_msgs/GroundTruthBody input.")
        pose_topic = declare(self, "camera_pose_topic", "/gt/camera_pose",
                             "geometry_msgs/PoseStamped T_world_camera input.")
        info_topic = declare(self, "camera_info_topic", "/camera/camera_info",
                             "sensor_msgs/CameraInfo input (true K).")
        kp_topic = declare(self, "keypoints_topic", "/detections/keypoints2d",
                           "gm_msgs/Keypoints2D output.")
        p3_topic = declare(self, "pose3d_topic", "/detections/pose3d", "gm_msgs/LocalPose3D output.")
        self.tol_ns = int(declare(self, "stamp_tolerance_s", 0.001, "Max stamp difference of a "
                                  "matched body and camera pose.", low=0.0, high=1.0) * _NS)
        self.max_buffer = declare(self, "max_buffer", 300, "Unmatched messages kept per input.",
                                  low=1, high=100000)
        self.landmark_fn = landmark_fn or _default_landmark_fn()
        self.problems = ProblemCounter(self.get_logger())
        self.stats = dict(published=0, published_no_person=0, dropped_unmatched=0)
        self.diag = Diagnostics.declare(self, "gm_detect", status_keys=(
            "bodies_in_hz", "frames_out_hz", "published", "published_no_person", "dropped_unmatched"))
        self.diag.add_source(lambda: dict(self.stats, **self.problems.counts()))
        self._lock = threading.Lock()
        self._bodies: dict[int, GroundTruthBody] = {}
        self._poses: dict[int, PoseStamped] = {}
        self._infos: dict[int, CameraInfo] = {}
        self._latest_info: CameraInfo | None = None

        qos = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)
        self.pub_kp = self.create_publisher(Keypoints2D, kp_topic, qos)
        self.pub_3d = self.create_publisher(LocalPose3D, p3_topic, qos)

        def subscribe():
            self.create_subscription(GroundTruthBody, body_topic, self._on_body, qos)
            self.create_subscription(PoseStamped, pose_topic, self._on_pose, qos)
            self.create_subscription(CameraInfo, info_topic, self._on_info, qos)

        subscribe_when_heard(self, (self.pub_kp, self.pub_3d), *declare_detector_downstream_wait(self), subscribe)
        self.get_logger().warning(
            f"SIMULATED detector (reads ground truth): {self.core.name} -> {kp_topic}, {p3_topic}")

    # ------------------------------------------------------------------ inputs
    def _store(self, buf: dict, stamp: int, msg) -> None:
        buf[stamp] = msg
        while len(buf) > self.max_buffer:
            buf.pop(min(buf))
            self.stats["dropped_unmatched"] += 1
            self.diag.degrade("dropped_unmatched", f"more than max_buffer {self.max_buffer} unmatched messages "
                              "waiting (a missing camera pose, body or CameraInfo?): the oldest is dropped")

    def _on_body(self, msg: GroundTruthBody) -> None:
        with self._lock:
            self._store(self._bodies, ns_from_stamp(msg.header.stamp), msg)
        self.diag.tick("bodies_in")
        if self._latest_info is None and len(self._bodies) > NO_INFO_GRACE_FRAMES:
            self.diag.degrade("no_camera_info", "bodies arrive but no CameraInfo (true K) has: they wait, "
                              f"and beyond max_buffer {self.max_buffer} the oldest are dropped")
        self._match()

    def _on_pose(self, msg: PoseStamped) -> None:
        with self._lock:
            self._store(self._poses, ns_from_stamp(msg.header.stamp), msg)
        self._match()

    def _on_info(self, msg: CameraInfo) -> None:
        with self._lock:
            stamp = ns_from_stamp(msg.header.stamp)
            if self._latest_info is None or stamp >= ns_from_stamp(self._latest_info.header.stamp):
                self._latest_info = msg
            self._infos[stamp] = msg
            while len(self._infos) > self.max_buffer:
                self._infos.pop(min(self._infos))
        self._match()

    def _find_pose(self, stamp: int) -> int | None:
        if stamp in self._poses:
            return stamp
        best = min(self._poses, key=lambda s: abs(s - stamp), default=None)
        if best is not None and abs(best - stamp) <= self.tol_ns:
            return best
        return None

    def _match(self) -> None:
        ready = []
        with self._lock:
            if self._latest_info is None:
                return
            for stamp in sorted(self._bodies):
                ps = self._find_pose(stamp)
                if ps is None:
                    continue
                info = self._infos.get(stamp, self._latest_info)
                ready.append((self._bodies.pop(stamp), self._poses.pop(ps), info))
            # CameraInfo entries older than the newest processed stamp are no longer needed.
            if ready:
                newest = ns_from_stamp(ready[-1][0].header.stamp)
                for s in [s for s in self._infos if s < newest]:
                    del self._infos[s]
        for body, pose, info in ready:
            try:
                self._process(body, pose, info)
            except Exception as e:  # noqa: BLE001 -- a bad GT message skips a frame, not the node
                self.problems.report(f"process_error:{type(e).__name__}", str(e))
                self.diag.degrade(f"process_error:{type(e).__name__}", str(e), log=False)

    # ------------------------------------------------------------------ processing
    def _process(self, body: GroundTruthBody, pose: PoseStamped, info: CameraInfo) -> None:
        joints = np.asarray(body.joints, np.float64)
        if joints.size != 3 * _NUM_BODY_JOINTS:
            raise ValueError(f"GroundTruthBody has {joints.size} joint values, expected "
                             f"{3 * _NUM_BODY_JOINTS}")
        landmarks_world = np.asarray(self.landmark_fn(
            joints.reshape(_NUM_BODY_JOINTS, 3), np.asarray(body.beta, np.float64),
            float(body.height_m)), np.float64)
        o, t = pose.pose.orientation, pose.pose.position
        R_wc = quat_xyzw_to_matrix((o.x, o.y, o.z, o.w))
        c = np.array([t.x, t.y, t.z])
        K = np.asarray(info.k, np.float64).reshape(3, 3)
        uv, p_cam, in_front = project_to_camera(landmarks_world, R_wc, c, K)
        local = p_cam - 0.5 * (p_cam[LEFT_HIP] + p_cam[RIGHT_HIP])
        size = (int(info.width), int(info.height))
        det = self.core.detect(uv, local, int(body.frame_index), image_size=size, in_front=in_front)
        # The header of the image this frame belongs to: the body's stamp, the camera's frame.
        header = Header(stamp=body.header.stamp, frame_id=info.header.frame_id)
        name = self.core.name
        self.pub_kp.publish(make_keypoints2d(header, body.frame_index, name, det.person_detected,
                                             size, np.stack([det.u, det.v], -1), det.conf))
        self.pub_3d.publish(make_local_pose3d(header, body.frame_index, name, det.person_detected,
                                              det.xyz, det.conf))
        self.stats["published" if det.person_detected else "published_no_person"] += 1
        self.diag.tick("frames_out")


def main(args=None) -> int:
    # Bad parameters or a missing keypoint mapping: one line, exit 1.
    return run_main("gm-simulated-detector", SimulatedDetectorNode, args, error_code=1,
                    on_shutdown=lambda n: log_final(n, f"counters: {n.stats} problems: {n.problems.counts()}"))


if __name__ == "__main__":
    sys.exit(main())
