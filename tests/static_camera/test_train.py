"""A few training steps lower the loss on a tiny batch."""
import numpy as np
import torch

from gm_estimator.static_camera.model import StaticCameraConfig, StaticCameraNet, regression_loss
from gm_estimator.static_camera.train import SequencePool

STEPS = 40


def test_a_few_steps_lower_the_loss(walk_clips, skeleton):
    torch.manual_seed(0)
    pool = SequencePool(walk_clips, 2, np.random.default_rng(1), skeleton, seconds=(4.0, 4.0))
    cfg = StaticCameraConfig(conv_channels=16, hidden=32, pooled=8, blocks=2)
    net = StaticCameraNet(cfg)
    net.set_target_stats(pool.targets())
    feat, targ = pool.batch(2, 8, cfg)
    opt = torch.optim.Adam(net.parameters(), lr=3e-3)
    losses = []
    for _ in range(STEPS):
        loss, _ = regression_loss(net.forward_windows(feat), targ)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    assert losses[-1] < 0.5 * losses[0]
