"""A synthetic moving-camera window for estimator tests: a procedural walk filmed by a camera that
follows it, detections from the project's simulated detector (seeded noise), and exact odometry."""
from __future__ import annotations

import numpy as np
import torch

from gm_detect.simulated import SimulatedDetector
from gm_estimator.body import procedural
from gm_estimator.body.keypoints import blazepose_from_skeleton
from gm_estimator.body.skeleton import DEFAULT_HEIGHT_M, SkeletonModel
from gm_estimator.estimator.camera import relative_motion
from gm_estimator.estimator.observations import FrameObservation, OdometryDelta
from gm_estimator.geometry import focal_from_vfov

IMAGE_SIZE = (540, 960)
VFOV_DEG = 65.0  # the estimator starts from its default 80 deg


def walk_scene(frames: int = 40, seed: int = 0, camera_distance: float = 3.5, static_camera: bool = False):
    """Returns (frames: list[FrameObservation], deltas: list[OdometryDelta], truth: dict)."""
    clip = procedural.walk(duration=frames / 30.0 + 0.5, speed=1.2)
    sk = SkeletonModel()
    lr = torch.as_tensor(clip.local_rot[:frames], dtype=torch.float32)[None]
    rt = torch.as_tensor(clip.root_trans[:frames], dtype=torch.float32)[None]
    joints, grot = sk.forward_kinematics(sk.zero_beta(1), lr, rt)
    lm = blazepose_from_skeleton(joints[0], grot[0], DEFAULT_HEIGHT_M).numpy().astype(np.float64)
    root = rt[0].numpy().astype(np.float64)
    # Camera: beside the walker (looking along -x... at the subject), following it, 1.5 m high, pitched down a bit.
    direction = root[-1, :2] - root[0, :2]
    direction /= np.linalg.norm(direction)
    side = np.array([-direction[1], direction[0]])
    centres = np.concatenate([root[:, :2] + camera_distance * side, np.full((frames, 1), 1.5)], 1)
    if static_camera:  # a tripod beside the middle of the walk
        centres[:] = centres[frames // 2]
    R_wc = np.zeros((frames, 3, 3))
    for t in range(frames):
        z = np.array([*(-side), 0.0]) + np.array([0, 0, -0.15])
        z /= np.linalg.norm(z)
        x = np.cross(z, [0.0, 0.0, 1.0])
        x /= np.linalg.norm(x)
        y = np.cross(z, x)
        R_wc[t] = np.stack([x, y, z], 1)
    f = focal_from_vfov(VFOV_DEG, IMAGE_SIZE[1])
    det = SimulatedDetector(seed=seed)
    frames_out, deltas = [], []
    for t in range(frames):
        pc = (lm[t] - centres[t]) @ R_wc[t]
        uv = np.stack([f * pc[:, 0] / pc[:, 2] + IMAGE_SIZE[0] / 2, f * pc[:, 1] / pc[:, 2] + IMAGE_SIZE[1] / 2], 1)
        d = det.detect(uv, pc, t, IMAGE_SIZE)
        if d.person_detected:
            frames_out.append(FrameObservation.make(t, t * 33_333_333, IMAGE_SIZE, np.stack([d.u, d.v], 1), d.conf,
                                                    d.xyz, d.conf))
        else:
            frames_out.append(FrameObservation.empty(t, t * 33_333_333, IMAGE_SIZE))
    Rba, tba = relative_motion(torch.as_tensor(R_wc), torch.as_tensor(centres))
    for t in range(frames - 1):
        tn = tba[t].numpy()
        n = float(np.linalg.norm(tn))
        moving = n > 1e-6  # the clip starts standing: a static camera has no translation direction
        deltas.append(OdometryDelta(t, t + 1, Rba[t].numpy(), tn / n if moving else np.zeros(3), True, moving,
                                    1 if moving else 3))
    truth = {"joints": joints[0].numpy(), "root": root, "centres": centres, "R_wc": R_wc, "focal_px": f}
    return frames_out, deltas, truth
