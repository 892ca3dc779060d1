"""The lifted-depth term (``w_lifted_depth``): the person's distance from where the detector's metric local pose
reprojects onto the 2D keypoints, so that a body can not come closer by folding its unobserved spine and neck."""
import numpy as np
import torch

from gm_estimator.body.topology import BLAZEPOSE_INDEX
from gm_estimator.estimator import losses as L
from gm_estimator.estimator.camera import MIN_LIFT_LANDMARKS, lift_hip_position

F_PX, SIZE = 600.0, (640, 480)
HIPS = [BLAZEPOSE_INDEX["left_hip"], BLAZEPOSE_INDEX["right_hip"]]


def _detections(tau: np.ndarray, seed: int = 0):
    """Noise-free 2D keypoints and hip-centred local poses of random bodies at mid-hip positions tau (T, 3)."""
    g = np.random.default_rng(seed)
    local = g.normal(0, 0.3, (len(tau), 33, 3))
    local -= 0.5 * local[:, HIPS].sum(1, keepdims=True)
    pc = local + tau[:, None]
    uv = np.stack([F_PX * pc[..., 0] / pc[..., 2] + SIZE[0] / 2, F_PX * pc[..., 1] / pc[..., 2] + SIZE[1] / 2], -1)
    t = lambda a: torch.as_tensor(a, dtype=torch.float64)  # noqa: E731
    return t(uv), t(np.ones((len(tau), 33))), t(local), pc


def test_lift_hip_position_recovers_the_mid_hip_and_flags_frames_with_too_few_landmarks():
    tau = np.array([[0.2, -0.1, 3.0], [-0.4, 0.3, 5.5], [0.0, 0.0, 2.0]])
    uv, conf, local, _ = _detections(tau)
    conf[2, MIN_LIFT_LANDMARKS - 1:] = 0.0  # one landmark too few in frame 2
    est, ok = lift_hip_position(uv, conf, local, conf, F_PX, SIZE)
    assert ok.tolist() == [True, True, False]
    assert torch.allclose(est[:2], torch.as_tensor(tau[:2]), atol=1e-9)
    assert torch.all(est[2] == 0)


def test_lifted_depth_loss_is_zero_at_the_lifted_depth_and_grows_as_the_body_comes_closer():
    tau = np.array([[0.1, 0.2, 2.5], [0.0, 0.1, 2.4]])
    uv, conf, local, pc = _detections(tau)
    lifted, ok = lift_hip_position(uv, conf, local, conf, F_PX, SIZE)
    R, C = torch.eye(3).expand(2, 3, 3), torch.zeros(2, 3)
    losses = [float(L.lifted_depth_loss(torch.as_tensor(pc * s, dtype=torch.float32), R, C, lifted[:, 2].float(),
                                        ok, 0.1)) for s in (1.0, 0.9, 0.75, 0.65)]
    assert losses[0] < 1e-8
    assert losses[0] < losses[1] < losses[2] < losses[3] < 1.0  # robust: bounded by 1 per frame


def test_lifted_depth_loss_pushes_a_too_close_body_away_from_the_camera():
    tau = np.array([[0.0, 0.1, 2.5]])
    uv, conf, local, pc = _detections(tau)
    lifted, ok = lift_hip_position(uv, conf, local, conf, F_PX, SIZE)
    near = torch.as_tensor(pc * 0.7, dtype=torch.float32).requires_grad_(True)
    L.lifted_depth_loss(near, torch.eye(3)[None], torch.zeros(1, 3), lifted[:, 2].float(), ok, 0.1).backward()
    assert float(near.grad[0, HIPS, 2].sum()) < 0  # descent moves the hips to larger depth


def test_lifted_depth_loss_ignores_frames_without_a_lift():
    tau = np.array([[0.0, 0.1, 2.5]])
    uv, conf, local, pc = _detections(tau)
    lifted, _ = lift_hip_position(uv, conf, local, conf, F_PX, SIZE)
    loss = L.lifted_depth_loss(torch.as_tensor(pc * 0.5, dtype=torch.float32), torch.eye(3)[None], torch.zeros(1, 3),
                               lifted[:, 2].float(), torch.tensor([False]), 0.1)
    assert float(loss) == 0.0
