"""Hand-made run bags and input bags for the report and export tests.

A procedural walk (gm_estimator.body.procedural) posed through SkeletonModel FK is the subject; a
camera dollies alongside it looking at the pelvis. The *input bag* holds small JPEG frames,
CameraInfo and PFST-style ground truth; the *run bag* holds what gm-run records with the
estimator: GlobalEstimate messages over two refinement iterations (iteration 1 deliberately wrong,
iteration 2 final and equal to the truth with a 5 % focal error), Keypoints2D (the truth
projected), a gap without any estimate, and frames without a person (body held, no keypoints).
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import torch

from gm_detect import bag
from gm_estimator.body import contacts, procedural
from gm_estimator.body.keypoints import BLAZEPOSE_JOINT_PAIRS
from gm_estimator.body.skeleton import SkeletonModel
from gm_estimator.body.topology import BLAZEPOSE_NAMES, JOINT_NAMES, NUM_BLAZEPOSE
from gm_estimator.geometry import focal_from_vfov, intrinsics, matrix_to_quat, vfov_from_focal

FPS = 30.0
WIDTH, HEIGHT = 216, 384        # portrait, small so the video is quick
TRUE_VFOV_DEG = 80.0
FOCAL_ERROR = 1.05              # the final estimate's focal = 1.05 x the true one
WRONG_FOCAL = 1.6               # iteration 1's focal factor (must never be selected)
WRONG_OFFSET_M = 0.5            # iteration 1's joints are shifted by this (must never be selected)
START_NS = 1_700_000_000 * 10**9
CAMERA_SIDE_M = 3.5             # camera this far to the subject's side (world +x)
CAMERA_HEIGHT_M = 1.4
NO_PERSON = (10, 11, 12)        # frames without a detection (body held from frame 9)
MISSING = (20,)                 # frame with no GlobalEstimate at all
NOT_FINAL_TAIL = 3              # the last frames only reach iteration 2 without `final`
JPEG_QUALITY = 80
KEYPOINT_CONFIDENCE = 0.9


def stamp(k: int) -> int:
    return START_NS + int(round(k * 1e9 / FPS))


def look_at(centre, target) -> np.ndarray:
    """R_world_camera (OpenCV optical: x right, y down, z forward) looking from centre at target."""
    z = target - centre
    z = z / np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x = x / np.linalg.norm(x)
    y = np.cross(z, x)
    return np.stack([x, y, z], axis=1)


@dataclass
class Scene:
    """Truth of the test video. joints (T, 24, 3), local_rot (T, 24, 3, 3), root (T, 3),
    cam_R (T, 3, 3), cam_c (T, 3), contact (T, 2) float; beta (K,)."""

    joints: np.ndarray
    local_rot: np.ndarray
    root: np.ndarray
    cam_R: np.ndarray
    cam_c: np.ndarray
    contact: np.ndarray
    beta: np.ndarray

    @property
    def T(self) -> int:
        return len(self.joints)


def make_scene(seconds: float = 1.2, seed: int = 3, beta_value: float = 0.0, height: float | None = None) -> Scene:
    """The walk posed with SkeletonModel FK for beta = beta_value (every coefficient) at
    ``height`` m (None: 1.72)."""
    clip = procedural.walk(duration=seconds, seed=seed, turn_rate=0.3)
    model = SkeletonModel(dtype=torch.float64)
    beta = model.zero_beta(1) + beta_value
    with torch.no_grad():
        joints, _ = model.forward_kinematics(beta, torch.from_numpy(clip.local_rot)[None],
                                             torch.from_numpy(clip.root_trans)[None], height)
    joints = joints[0].numpy()
    T = len(joints)
    t = np.arange(T) / FPS
    cam_c = np.stack([np.full(T, CAMERA_SIDE_M), clip.root_trans[:, 1] - 0.5 + 0.2 * t, np.full(T, CAMERA_HEIGHT_M)], 1)
    cam_R = np.stack([look_at(cam_c[k], joints[k, 0]) for k in range(T)])
    contact = contacts.detect_contacts(joints, fps=FPS).in_contact.astype(float)
    return Scene(joints, clip.local_rot.copy(), clip.root_trans.copy(), cam_R, cam_c, contact, beta[0].numpy())


def project(points, R, c, focal):
    pc = (points - c) @ R
    return np.stack([focal * pc[:, 0] / pc[:, 2] + WIDTH / 2, focal * pc[:, 1] / pc[:, 2] + HEIGHT / 2], -1)


@dataclass
class Expected:
    """What the selected estimate of every frame is (dense grid 0..T-1, NaN where MISSING)."""

    joints: np.ndarray
    local_rot: np.ndarray
    root: np.ndarray
    cam_R: np.ndarray
    cam_c: np.ndarray
    contact: np.ndarray
    focal: np.ndarray
    vfov: np.ndarray
    reproj: np.ndarray
    person: np.ndarray
    present: np.ndarray


def estimate_msg(k, joints, local_rot, root, R, c, focal, *, iteration, final, detected, contact, reproj,
                 beta, empty_body=False):
    quats = matrix_to_quat(local_rot).astype(np.float32).reshape(-1)
    root_pose = bag.pose(local_rot[0], root)
    return bag.msg_class("gm_msgs/msg/GlobalEstimate")(
        header=bag.header(stamp(k), "world"), frame_index=k, window_id=k // 10, iteration=iteration,
        converged=final, final=final, person_detected=detected, mode="cvae", variant="complete",
        detector="SIMULATED:test", known_intrinsics=False, joint_names=list(JOINT_NAMES),
        joints=np.zeros(0, np.float32) if empty_body else joints.astype(np.float32).reshape(-1),
        local_rotations=np.zeros(0, np.float32) if empty_body else quats,
        beta=np.asarray(beta, np.float32), root_pose=root_pose, camera_pose=bag.pose(R, c),
        focal_px=float(focal), unit_focal=float(focal / HEIGHT), vfov_deg=float(vfov_from_focal(focal, HEIGHT)),
        image_width=WIDTH, image_height=HEIGHT,
        foot_contact=np.zeros(0, np.float32) if empty_body else np.asarray(contact, np.float32),
        reprojection_error_px=float(reproj))


def keypoints_msg(k, uv, detected):
    conf = np.zeros(NUM_BLAZEPOSE, np.float32)
    full = np.zeros((NUM_BLAZEPOSE, 2), np.float32)
    for lm, j in BLAZEPOSE_JOINT_PAIRS:
        full[lm] = uv[j]
        conf[lm] = KEYPOINT_CONFIDENCE
    KP = bag.msg_class("gm_msgs/msg/Keypoints2D")
    if not detected:
        e = np.zeros(0, np.float32)
        return KP(header=bag.header(stamp(k), "camera"), frame_index=k, detector="SIMULATED:test",
                  person_detected=False, image_width=WIDTH, image_height=HEIGHT, names=[], u=e, v=e, confidence=e)
    return KP(header=bag.header(stamp(k), "camera"), frame_index=k, detector="SIMULATED:test", person_detected=True,
              image_width=WIDTH, image_height=HEIGHT, names=list(BLAZEPOSE_NAMES), u=full[:, 0].copy(),
              v=full[:, 1].copy(), confidence=conf)


def write_run_bag(path, scene: Scene, no_person=NO_PERSON, missing=MISSING, empty_body_when_absent=False) -> Expected:
    """The run bag; returns the values a correct reader must select for each frame."""
    T = scene.T
    true_focal = focal_from_vfov(TRUE_VFOV_DEG, HEIGHT)
    rng = np.random.default_rng(0)
    exp = Expected(joints=np.full((T, 24, 3), np.nan), local_rot=np.full((T, 24, 3, 3), np.nan),
                   root=np.full((T, 3), np.nan), cam_R=np.full((T, 3, 3), np.nan), cam_c=np.full((T, 3), np.nan),
                   contact=np.full((T, 2), np.nan), focal=np.full(T, np.nan), vfov=np.full(T, np.nan),
                   reproj=np.full(T, np.nan), person=np.zeros(T, bool), present=np.zeros(T, bool))
    with bag.BagWriter(path) as w:
        held = 0
        for k in range(T):
            detected = k not in no_person
            src = k if detected else held
            held = k if detected else held
            uv = project(scene.joints[k], scene.cam_R[k], scene.cam_c[k], true_focal)
            w.write("/detections/keypoints2d", keypoints_msg(k, uv, detected), stamp(k))
            if k in missing:
                continue
            empty = empty_body_when_absent and not detected
            focal = true_focal * FOCAL_ERROR
            reproj = float(rng.uniform(1.0, 4.0)) if detected else float("nan")
            # iteration 1: wrong everywhere (superseded)
            w.write("/estimator/global", estimate_msg(
                k, scene.joints[src] + WRONG_OFFSET_M, scene.local_rot[src], scene.root[src] + WRONG_OFFSET_M,
                scene.cam_R[k], scene.cam_c[k] + WRONG_OFFSET_M, true_focal * WRONG_FOCAL, iteration=1, final=False,
                detected=detected, contact=1.0 - scene.contact[src], reproj=reproj + 10.0, beta=scene.beta,
                empty_body=empty), stamp(k))
            final = k < T - NOT_FINAL_TAIL
            w.write("/estimator/global", estimate_msg(
                k, scene.joints[src], scene.local_rot[src], scene.root[src], scene.cam_R[k], scene.cam_c[k], focal,
                iteration=2, final=final, detected=detected, contact=scene.contact[src], reproj=reproj,
                beta=scene.beta, empty_body=empty), stamp(k))
            if not final:  # a stale, lower iteration received later must not win either
                w.write("/estimator/global", estimate_msg(
                    k, scene.joints[src] - WRONG_OFFSET_M, scene.local_rot[src], scene.root[src],
                    scene.cam_R[k], scene.cam_c[k], true_focal * WRONG_FOCAL, iteration=1, final=False,
                    detected=detected, contact=scene.contact[src], reproj=reproj, beta=scene.beta), stamp(k))
            exp.present[k] = True
            exp.person[k] = detected
            if not empty:
                exp.joints[k], exp.local_rot[k], exp.root[k] = scene.joints[src], scene.local_rot[src], scene.root[src]
                exp.contact[k] = scene.contact[src]
            else:
                exp.root[k] = scene.root[src]
            exp.cam_R[k], exp.cam_c[k] = scene.cam_R[k], scene.cam_c[k]
            exp.focal[k], exp.vfov[k], exp.reproj[k] = focal, vfov_from_focal(focal, HEIGHT), reproj
            delta = bag.msg_class("gm_msgs/msg/CameraDelta")
            if k > 0:
                Q, V = bag.msg_class("geometry_msgs/msg/Quaternion"), bag.msg_class("geometry_msgs/msg/Vector3")
                w.write("/odometry/delta", delta(
                    header=bag.header(stamp(k), "camera"), frame_index_a=k - 1, frame_index_b=k,
                    stamp_a=bag.stamp_from_ns(stamp(k - 1)), model=3, valid=True, translation_known=False,
                    reason="", rotation=Q(x=0.0, y=0.0, z=0.0, w=1.0), translation=V(x=0.0, y=0.0, z=0.0),
                    num_matches=50, num_inliers=40, median_shift_px=0.5, score=0.1, focal_px=float(focal),
                    window_id=0, iteration=0, bias_weight=0.0), stamp(k))
    return exp


def write_input_bag(path, scene: Scene, frames: int | None = None, with_gt: bool = True) -> None:
    """JPEG frames (a gradient plus the frame number), CameraInfo, and ground truth."""
    from gm_eval.synth_cli import camera_info_msg

    T = scene.T if frames is None else frames
    K = intrinsics(focal_from_vfov(TRUE_VFOV_DEG, HEIGHT), WIDTH, HEIGHT)
    CI = bag.msg_class("sensor_msgs/msg/CompressedImage")
    PS = bag.msg_class("geometry_msgs/msg/PoseStamped")
    Body = bag.msg_class("gm_msgs/msg/GroundTruthBody")
    base = np.zeros((HEIGHT, WIDTH, 3), np.uint8)
    base[..., 1] = np.linspace(40, 120, HEIGHT, dtype=np.uint8)[:, None]
    with bag.BagWriter(path) as w:
        for k in range(T):
            s = stamp(k)
            img = base.copy()
            cv2.putText(img, str(k), (10, HEIGHT - 10), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (200, 200, 200), 1)
            ok, jpg = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
            assert ok
            w.write("/camera/image/compressed", CI(header=bag.header(s, "camera"), format="jpeg",
                                                    data=np.frombuffer(jpg.tobytes(), np.uint8)), s)
            w.write("/camera/camera_info", camera_info_msg(s, K, WIDTH, HEIGHT), s)
            if with_gt:
                w.write("/gt/camera_pose", PS(header=bag.header(s, "world"), pose=bag.pose(scene.cam_R[k], scene.cam_c[k])), s)
                w.write("/gt/body", Body(header=bag.header(s, "world"), frame_index=k, joint_names=list(JOINT_NAMES),
                                         joints=scene.joints[k].astype(np.float32).reshape(-1),
                                         root_pose=bag.pose(scene.local_rot[k, 0], scene.root[k]),
                                         beta=np.asarray(scene.beta, np.float32), height_m=1.72,
                                         foot_contact=scene.contact[k] > 0.5), s)
