"""gm_msgs <-> estimator dataclasses (the ROS side of the estimator; no maths here)."""
from __future__ import annotations

import array
from typing import Optional

import numpy as np

from ..body.topology import JOINT_NAMES, NUM_BLAZEPOSE, PARENTS
from ..geometry import matrix_to_quat, quat_to_matrix, vfov_from_focal
from ..stamps import ns_from_stamp as stamp_ns  # noqa: F401 (the nodes import it from here)
from ..stamps import sec_nanosec
from .observations import FrameObservation, OdometryDelta, unit_or_none
from .sliding import BiasRequest, FrameEstimate


def _f32(x) -> array.array:
    out = array.array("f")
    out.frombytes(np.ascontiguousarray(x, dtype=np.float32).reshape(-1).tobytes())
    return out


def set_stamp(stamp, ns: int) -> None:
    """Set an rclpy builtin_interfaces/Time in place from nanoseconds."""
    stamp.sec, stamp.nanosec = sec_nanosec(ns)


def frame_from_msgs(kp, pose) -> FrameObservation:
    """Keypoints2D (+ LocalPose3D or None) -> FrameObservation (sanitised, see observations.py)."""
    size = (int(kp.image_width), int(kp.image_height))
    st = stamp_ns(kp.header.stamp)
    if not kp.person_detected or len(kp.u) == 0:
        return FrameObservation.empty(kp.frame_index, st, size)
    uv = np.stack([np.asarray(kp.u, np.float64), np.asarray(kp.v, np.float64)], -1)
    xyz = lc = None
    if pose is not None and pose.person_detected and len(pose.xyz):
        xyz, lc = np.asarray(pose.xyz, np.float64), np.asarray(pose.confidence, np.float64)
    return FrameObservation.make(kp.frame_index, st, size, uv, np.asarray(kp.confidence, np.float64), xyz, lc)



def checked_frame(kp, pose, diag) -> FrameObservation:
    """``frame_from_msgs`` for a node: malformed detections (u/v/confidence of other lengths than the 33
    BlazePose landmarks) and empty ones become frames without a person, NaN/inf landmarks get confidence
    0; each case is reported on ``diag`` (gm_estimator.diagnostics.Diagnostics), so nothing bad stops a node."""
    if kp.person_detected and len(kp.u) and not (len(kp.u) == len(kp.v) == len(kp.confidence) == NUM_BLAZEPOSE):
        diag.degrade("malformed_detection", f"frame {kp.frame_index}: {len(kp.u)}/{len(kp.v)}/"
                     f"{len(kp.confidence)} u/v/confidence values, expected {NUM_BLAZEPOSE}: used as a "
                     "frame without a person")
        diag.count("frames_without_person")
        return FrameObservation.empty(kp.frame_index, stamp_ns(kp.header.stamp),
                                      (int(kp.image_width), int(kp.image_height)))
    if kp.person_detected and not len(kp.u):
        diag.degrade("empty_detection", f"frame {kp.frame_index}: person_detected with no landmarks: used "
                     "as a frame without a person")
    f = frame_from_msgs(kp, pose)
    if f.repaired_values:
        diag.degrade("non_finite_values", f"frame {f.frame_index}: {f.repaired_values} landmarks with "
                     "NaN/inf values were given confidence 0", n=f.repaired_values)
    if not f.person_detected:
        diag.count("frames_without_person")
    return f

def delta_from_msg(m) -> OdometryDelta:
    q = m.rotation
    R = quat_to_matrix([q.x, q.y, q.z, q.w])
    t = np.array([m.translation.x, m.translation.y, m.translation.z])
    ok = bool(m.valid) and np.isfinite(R).all() and np.isfinite(t).all()
    return OdometryDelta(int(m.frame_index_a), int(m.frame_index_b), R if ok else np.eye(3), t if ok else np.zeros(3),
                         ok, ok and bool(m.translation_known), int(m.model))


def ground_up_from_msg(m) -> Optional[np.ndarray]:
    """gm_msgs/GroundPlane -> its up (3,) unit vector in frame b's camera, or None when it is not valid, not
    finite or not a direction."""
    return unit_or_none([m.up.x, m.up.y, m.up.z]) if bool(m.valid) else None


def _pose(msg_pose, R, t) -> None:
    q = matrix_to_quat(np.asarray(R, np.float64))
    msg_pose.orientation.x, msg_pose.orientation.y, msg_pose.orientation.z, msg_pose.orientation.w = (float(v) for v in q)
    msg_pose.position.x, msg_pose.position.y, msg_pose.position.z = (float(v) for v in np.asarray(t, np.float64))


def bias_target_msg(req: BiasRequest):
    from gm_msgs.msg import BiasTarget
    from geometry_msgs.msg import Pose

    m = BiasTarget()
    m.header.frame_id = "world"
    if len(req.stamps_ns):
        set_stamp(m.header.stamp, int(req.stamps_ns[-1]))
    m.window_id, m.iteration = int(req.window_id), int(req.iteration)
    m.bias_weight, m.focal_px = float(req.bias_weight), float(req.focal_px)
    m.frame_indices = [int(i) for i in req.frame_indices]
    poses = []
    for R, c in zip(req.R_wc, req.centre):
        p = Pose()
        _pose(p, R, c)
        poses.append(p)
    m.camera_poses = poses
    return m


def global_estimate_msg(e: FrameEstimate, *, mode: str, variant: str, detector: str, known_intrinsics: bool = False):
    from gm_msgs.msg import GlobalEstimate

    m = GlobalEstimate()
    set_stamp(m.header.stamp, e.stamp_ns)
    m.header.frame_id = "world"
    m.frame_index, m.window_id, m.iteration = int(e.frame_index), int(e.window_id), int(e.iteration)
    m.converged, m.final, m.person_detected = bool(e.converged), bool(e.final), bool(e.person_detected)
    m.mode, m.variant, m.detector, m.known_intrinsics = mode, variant, detector, bool(known_intrinsics)
    if e.has_body:
        m.joint_names = list(JOINT_NAMES)
        m.joints = _f32(e.joints)
        m.local_rotations = _f32(np.stack([matrix_to_quat(R) for R in np.asarray(e.local_rot, np.float64)]))
        m.beta = _f32(e.beta)
        _pose(m.root_pose, e.local_rot[0], e.root_trans)
        m.foot_contact = _f32(e.contact)
    if np.isfinite(e.centre).all():
        _pose(m.camera_pose, e.R_wc, e.centre)
    w, h = e.image_size
    m.image_width, m.image_height = int(w), int(h)
    f = float(e.focal_px)
    m.focal_px = f
    m.unit_focal = f / h if h and np.isfinite(f) else float("nan")
    m.vfov_deg = vfov_from_focal(f, h) if h and np.isfinite(f) and f > 0 else float("nan")
    m.reprojection_error_px = float(e.reprojection_px)
    return m


BONES = [(j, p) for j, p in enumerate(PARENTS) if p >= 0]
FRUSTUM_DEPTH_M = 0.3
"""Drawn length of the camera frustum in the visualisation markers."""


def markers_msg(e: FrameEstimate, stamp, ns: str = "gm"):
    """visualization_msgs/MarkerArray for Foxglove/RViz: the skeleton (LINE_LIST) and the camera
    frustum (LINE_LIST), in the world frame."""
    from geometry_msgs.msg import Point
    from std_msgs.msg import ColorRGBA
    from visualization_msgs.msg import Marker, MarkerArray

    def lines(mid, pts, rgb):
        mk = Marker()
        mk.header.frame_id = "world"
        mk.header.stamp = stamp
        mk.ns, mk.id, mk.type, mk.action = ns, mid, Marker.LINE_LIST, Marker.ADD
        mk.pose.orientation.w = 1.0
        mk.scale.x = 0.02
        mk.color = ColorRGBA(r=rgb[0], g=rgb[1], b=rgb[2], a=1.0)
        mk.points = [Point(x=float(a[0]), y=float(a[1]), z=float(a[2])) for a in pts]
        return mk

    out = MarkerArray()
    if e.has_body:
        pts = []
        for j, p in BONES:
            pts += [e.joints[j], e.joints[p]]
        out.markers.append(lines(0, pts, (1.0, 0.5, 0.1)))
    if np.isfinite(e.centre).all() and np.isfinite(e.focal_px):
        w, h = e.image_size
        d = FRUSTUM_DEPTH_M
        corners = [np.asarray(e.R_wc) @ np.array([(u - w / 2) / e.focal_px * d, (v - h / 2) / e.focal_px * d, d]) + e.centre
                   for u, v in ((0, 0), (w, 0), (w, h), (0, h))]
        pts = []
        for k in range(4):
            pts += [e.centre, corners[k], corners[k], corners[(k + 1) % 4]]
        out.markers.append(lines(1, pts, (0.2, 0.6, 1.0)))
    return out
