"""Hand-made ground truth and estimates for the gm-score / evaluator / bench tests.

A body walks a curved, bobbing path; a handheld-like camera circles it at constant speed (so a
chain of unit-length odometry steps is an exact similarity of the true path). Everything is
written with gm_detect.bag.BagWriter as gm-synth and gm-run would write it.
"""
from __future__ import annotations

import numpy as np

from gm_detect import bag
from gm_estimator.body.topology import JOINT_NAMES
from gm_estimator.geometry import focal_from_vfov, intrinsics, matrix_to_quat
from gm_eval import score
from .synth_fixtures import FPS, walking_body

T = 40
WIDTH, HEIGHT = 90, 160
VFOV_DEG = 90.0
START_NS = 1_700_000_000 * 10**9
CAMERA_RADIUS_M = 3.0
CAMERA_HEIGHT_M = 1.5
CAMERA_ARC_RAD = 1.2

# Columns are the camera axes in world: x right -> +x, y down -> -z, z forward -> +y.
R_OPTICAL_TO_WORLD = np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]])


def rz(theta):
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def rx(theta):
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def stamp(k: int) -> int:
    return START_NS + int(round(k * 1e9 / FPS))


def scene(n=T):
    """joints (n, 24, 3), camera rotations (n, 3, 3) and centres (n, 3), metres, world z up."""
    joints = walking_body(n, speed=1.2, turn_rate=0.4)
    joints[..., 2] += 0.03 * np.sin(np.arange(n) / 3.0)[:, None]  # vertical bob of the whole body
    ang = np.linspace(0.0, CAMERA_ARC_RAD, n)  # constant angular speed: equal step lengths
    centres = np.stack([CAMERA_RADIUS_M * np.cos(ang), CAMERA_RADIUS_M * np.sin(ang) - 4.0,
                        np.full(n, CAMERA_HEIGHT_M)], 1)
    rots = np.array([rz(a) @ R_OPTICAL_TO_WORLD for a in ang])
    return joints, rots, centres


def gt_messages(joints, rots, centres, vfov_deg=VFOV_DEG):
    """[(topic, stamp ns, rosbags message)] of a PFST-style ground truth, frame by frame."""
    from gm_eval.synth_cli import camera_info_msg

    K = intrinsics(focal_from_vfov(vfov_deg, HEIGHT), WIDTH, HEIGHT)
    Body = bag.msg_class("gm_msgs/msg/GroundTruthBody")
    PoseStamped = bag.msg_class("geometry_msgs/msg/PoseStamped")
    out = []
    for k in range(len(joints)):
        s = stamp(k)
        out.append((score.GT_BODY_TOPIC, s, Body(
            header=bag.header(s, "world"), frame_index=k, joint_names=list(JOINT_NAMES),
            joints=joints[k].reshape(-1).astype(np.float32), root_pose=bag.pose(np.eye(3), joints[k, 0]),
            beta=np.zeros(0, np.float32), height_m=1.72, foot_contact=np.array([True, True]))))
        out.append((score.GT_CAMERA_TOPIC, s, PoseStamped(header=bag.header(s, "world"),
                                                          pose=bag.pose(rots[k], centres[k]))))
        out.append((score.CAMERA_INFO_TOPIC, s, camera_info_msg(s, K, WIDTH, HEIGHT)))
    return out


def global_estimate(k, joints_k, rot_k, centre_k, vfov_deg, *, iteration=1, window=0, final=True,
                    variant="complete", detected=True):
    """A fully populated gm_msgs/GlobalEstimate (rosbags) for frame k; joints_k (24, 3) metres."""
    focal = focal_from_vfov(vfov_deg, HEIGHT)
    return bag.msg_class("gm_msgs/msg/GlobalEstimate")(
        header=bag.header(stamp(k), "world"), frame_index=k, window_id=window, iteration=iteration,
        converged=True, final=final, person_detected=detected, mode="cvae", variant=variant,
        detector="SIMULATED:test", known_intrinsics=False, joint_names=list(JOINT_NAMES),
        joints=np.asarray(joints_k, np.float32).reshape(-1), local_rotations=np.zeros(96, np.float32),
        beta=np.zeros(0, np.float32), root_pose=bag.pose(np.eye(3), joints_k[0]), camera_pose=bag.pose(rot_k, centre_k),
        focal_px=float(focal), unit_focal=float(focal / HEIGHT), vfov_deg=float(vfov_deg),
        image_width=WIDTH, image_height=HEIGHT, foot_contact=np.zeros(2, np.float32),
        reprojection_error_px=0.5)


def transform(joints, rots, centres, scale=1.0, R=np.eye(3), t=np.zeros(3)):
    """The scene moved by p -> scale * R p + t (joints and camera centres), rotations R @ R_wc."""
    return (scale * joints @ R.T + t, np.einsum("ij,njk->nik", R, rots), scale * centres @ R.T + t)


def estimate_messages(joints, rots, centres, vfov_deg=VFOV_DEG, frames=None, **kw):
    """[(topic, stamp, GlobalEstimate)] for the given frames (default: all)."""
    frames = range(len(joints)) if frames is None else frames
    return [(score.ESTIMATE_TOPIC, stamp(k), global_estimate(k, joints[k], rots[k], centres[k], vfov_deg, **kw))
            for k in frames]


def odometry_messages(rots, centres):
    """[(topic, stamp, CameraDelta)] exact relative motion, unit translation (what odometry gives)."""
    Delta = bag.msg_class("gm_msgs/msg/CameraDelta")
    Q, V = bag.msg_class("geometry_msgs/msg/Quaternion"), bag.msg_class("geometry_msgs/msg/Vector3")
    out = []
    for b in range(1, len(rots)):
        a = b - 1
        R_ba = rots[b].T @ rots[a]
        t = rots[b].T @ (centres[a] - centres[b])
        t = t / np.linalg.norm(t)
        q = matrix_to_quat(R_ba)
        out.append((score.ODOMETRY_TOPIC, stamp(b), Delta(
            header=bag.header(stamp(b), "camera"), frame_index_a=a, frame_index_b=b,
            stamp_a=bag.stamp_from_ns(stamp(a)), model=1, valid=True, translation_known=True, reason="",
            rotation=Q(x=q[0], y=q[1], z=q[2], w=q[3]), translation=V(x=t[0], y=t[1], z=t[2]),
            num_matches=100, num_inliers=90, median_shift_px=3.0, score=0.1, focal_px=100.0,
            window_id=0, iteration=0, bias_weight=0.0)))
    return out


def write_bag(path, messages):
    with bag.BagWriter(path) as w:
        for topic, s, msg in messages:
            w.write(topic, msg, s)
    return path


def arrays_gt(joints, rots, centres, vfov_deg=VFOV_DEG) -> score.GroundTruth:
    n = len(joints)
    return score.GroundTruth(np.arange(n), joints[:, 0].copy(), joints, centres, np.full(n, vfov_deg), "arrays")


def arrays_est(joints, centres, vfov_deg=VFOV_DEG, frames=None) -> score.Estimate:
    frames = np.arange(len(joints)) if frames is None else np.asarray(frames)
    return score.Estimate(frames, joints[frames, 0].copy(), joints[frames], centres[frames],
                          np.full(len(frames), vfov_deg), variant="complete")
