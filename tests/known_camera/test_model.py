"""Generator, body decoding, critics and the reprojection loss of thesis chapter 3."""
import math

import numpy as np
import pytest
import torch

from gm_detect.simulated import project_to_camera
from gm_estimator.known_camera.data import (FEATURE_DIM, KnownCamera, canonical_camera, pack_inputs,
                                            repose_clip, sequence_inputs, stack_windows)
from gm_estimator.known_camera.model import (MOTION_FEATURE_DIM, OUT_DIM, POSE_FEATURE_DIM, BodyDecoder, BodyParams,
                                             KnownCameraConfig, MotionDiscriminator, PoseDiscriminator,
                                             UNetGenerator, decode_output, motion_features, pose_features,
                                             reprojection_loss)
from gm_estimator.static_camera.data import sample_camera

TINY = KnownCameraConfig(channels=(8, 16, 32), motion_channels=16, pose_hidden=16)
GT_REPROJECTION_PX = 1e-2
"""L_rep of the true motion on noise-free keypoints, in px: only float32 rounding (measured 2e-5 px)."""
WRONG_FOCAL_MIN_PX = 2.0
"""The same motion through a camera with a 10 % longer focal: several px (a check that can fail)."""


def _batch(B=2, T=64, seed=0):
    g = torch.Generator().manual_seed(seed)
    feat = torch.randn(B, T, FEATURE_DIM, generator=g)
    base = torch.cat([torch.nn.functional.normalize(torch.tensor([0.0, 1.0, -0.2]).expand(B, T, 3), dim=-1),
                      torch.full((B, T, 1), math.log(5.0))], -1)
    return feat, base, torch.full((B,), 1.5)


def test_shapes_of_generator_decoder_and_critics(skeleton):
    torch.manual_seed(0)
    G = UNetGenerator(TINY)
    feat, base, h = _batch()
    raw = G(feat)
    assert raw.shape == (2, 64, OUT_DIM)
    p = decode_output(raw, base, h, G.rot6_init)
    assert p.root.shape == (2, 64, 3) and p.local_rot.shape == (2, 64, 24, 3, 3) and p.beta.shape == (2, 64, 8)
    j, g, lm = BodyDecoder(skeleton)(p)
    assert j.shape == (2, 64, 24, 3) and g.shape == (2, 64, 24, 3, 3) and lm.shape == (2, 64, 33, 3)
    mf, pf = motion_features(p.local_rot, p.root, j), pose_features(p.local_rot)
    n10 = len(range(0, 64, 3))  # the motion critic sees every 3rd frame (10 fps): 22 frames, 21 velocities
    assert mf.shape == (2, n10 - 1, MOTION_FEATURE_DIM) and pf.shape == (2, 64, POSE_FEATURE_DIM)
    assert MotionDiscriminator(TINY)(mf).shape == (2,) and PoseDiscriminator(TINY)(pf.flatten(0, 1)).shape == (128,)
    with pytest.raises(ValueError):
        G(feat[:, :60])  # not divisible by 2^3


def test_generator_gradients_flow_from_every_loss(skeleton):
    torch.manual_seed(0)
    G, DM, DP, body = UNetGenerator(TINY), MotionDiscriminator(TINY), PoseDiscriminator(TINY), BodyDecoder(skeleton)
    feat, base, h = _batch()
    p = decode_output(G(feat), base, h, G.rot6_init)
    j, _, lm = body(p)
    R = torch.eye(3)[None].expand(2, 3, 3) @ torch.tensor([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]])
    obs, conf = torch.zeros(2, 64, 33, 2), torch.ones(2, 64, 33)
    for loss in (reprojection_loss(lm, obs, conf, R, h, torch.ones(2)), DM(motion_features(p.local_rot, p.root, j)).mean(),
                 DP(pose_features(p.local_rot).flatten(0, 1)).mean()):
        G.zero_grad()
        loss.backward(retain_graph=True)
        for name, prm in G.named_parameters():
            assert prm.grad is not None and torch.isfinite(prm.grad).all(), name
            assert prm.grad.abs().sum() > 0, name


def _true_motion_and_keypoints(clip, skeleton, camera, yaw=1.0):
    """A procedural clip on a random body, turned and placed on the camera's subject area; its noise-free
    BlazePose keypoints through that camera."""
    beta = np.random.default_rng(3).standard_normal(8).astype(np.float32)
    m = repose_clip(clip, beta, skeleton)
    R = torch.tensor([[math.cos(yaw), -math.sin(yaw), 0.0], [math.sin(yaw), math.cos(yaw), 0.0], [0.0, 0.0, 1.0]])
    centre = m.root[0, :, :2].mean(0)
    area = torch.tensor([camera.area_xy[0], camera.area_xy[1], 0.0], dtype=torch.float32)
    root = (m.root[0] - torch.cat([centre, torch.zeros(1)])) @ R.T + area
    rot = m.local_rot[0].clone()
    rot[:, 0] = R @ rot[:, 0]
    p = BodyParams(root[None], rot[None], torch.as_tensor(beta).expand(1, root.shape[0], 8))
    _, _, lm = BodyDecoder(skeleton)(p)
    T = camera.T_world_camera
    uv, _, front = project_to_camera(lm[0].reshape(-1, 3).numpy(), T[:3, :3], T[:3, 3], camera.K)
    assert front.all()
    return lm, uv.reshape(-1, 33, 2)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_reprojection_of_the_true_motion_is_zero_and_of_a_wrong_camera_is_not(walk_clips, skeleton, seed):
    cam = sample_camera(np.random.default_rng(seed))
    lm, uv = _true_motion_and_keypoints(walk_clips[seed], skeleton, cam)
    kc = KnownCamera(cam.focal_px, cam.width, cam.height, cam.pitch_deg, cam.roll_deg, cam.height_m)
    for focal_scale, check in ((1.0, lambda px: px < GT_REPROJECTION_PX), (1.1, lambda px: px > WRONG_FOCAL_MIN_PX)):
        k2 = KnownCamera(kc.focal_px * focal_scale, kc.width, kc.height, kc.pitch_deg, kc.roll_deg, kc.height_m)
        b = stack_windows([(pack_inputs(sequence_inputs(uv, np.ones(uv.shape[:2]), k2)), 0)])
        px = reprojection_loss(lm[:, :64], b.obs, b.conf, b.R_Gc, b.height_m, b.f_unit).item() * cam.height
        assert check(px), (focal_scale, px)


def test_canonical_camera_splits_yaw_and_ground_position():
    cam = sample_camera(np.random.default_rng(5))
    a = 2.4
    Rz = np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])
    T = np.eye(4)
    T[:3, :3] = Rz @ cam.T_world_camera[:3, :3]
    T[:3, 3] = [3.0, -1.0, cam.height_m]
    kc = canonical_camera(T, cam.focal_px, cam.width, cam.height)
    assert abs(kc.pitch_deg - cam.pitch_deg) < 1e-6 and abs(kc.roll_deg - cam.roll_deg) < 1e-6
    assert abs(kc.yaw_rad - a) < 1e-9 and np.allclose(kc.T_world_camera, T)
    down = np.eye(4)
    down[:3, :3] = [[1, 0, 0], [0, -1, 0], [0, 0, -1]]  # optical axis = -z
    down[2, 3] = 3.0
    with pytest.raises(ValueError):
        canonical_camera(down, 500.0, 640, 480)
