"""The network of thesis 4.4.1: one shot on any length, and windowed training == whole-sequence inference."""
import pytest
import torch

from gm_estimator.static_camera.model import FEATURE_DIM, OUT_DIM, StaticCameraConfig, StaticCameraNet

TINY = dict(conv_channels=16, hidden=24, pooled=8, blocks=2)


def _feat(B, T, seed=0):
    g = torch.Generator().manual_seed(seed)
    f = torch.randn(B, T, FEATURE_DIM, generator=g)
    f[:, ::5] = 0.0  # some frames without detection
    return f


@pytest.mark.parametrize("T", [1, 7, 64, 301])
def test_one_shot_on_any_length(T):
    torch.manual_seed(0)
    net = StaticCameraNet(StaticCameraConfig(**TINY)).eval()
    with torch.no_grad():
        out = net.forward_sequence(_feat(2, T))
    assert out.shape == (2, T, OUT_DIM) and torch.isfinite(out).all()


@pytest.mark.parametrize("cfg", [StaticCameraConfig(**TINY), StaticCameraConfig.only_fc(**TINY),
                                 StaticCameraConfig(global_pool=False, **TINY)], ids=lambda c: c.name)
def test_windowed_training_path_equals_sequence_path(cfg):
    """Dilated convs over the padded sequence == strided convs on each frame's 32-tap window."""
    torch.manual_seed(0)
    net = StaticCameraNet(cfg).eval()
    T = 90
    f = _feat(1, T)[0]
    idx = torch.arange(T)[:, None] + cfg.tap_offsets[None]
    inside = (idx >= 0) & (idx < T)
    win = f[idx.clamp(0, T - 1)] * inside[..., None]
    mask = f.abs().sum(-1) > 0
    with torch.no_grad():
        seq = net.forward_sequence(f[None], mask[None])
        w = net.forward_windows(win[None], mask[None])
    assert torch.allclose(seq, w, atol=1e-5)


def test_global_pooling_makes_every_frame_see_the_whole_sequence():
    """With pooling, changing a frame far outside a frame's window changes its output; without, it does not."""
    T = 400
    f = _feat(1, T)
    g = f.clone()
    g[0, -1] += 5.0  # frame 399, far beyond frame 0's +-48-frame window
    for pool, expect_change in ((True, True), (False, False)):
        torch.manual_seed(0)
        net = StaticCameraNet(StaticCameraConfig(global_pool=pool, **TINY)).eval()
        with torch.no_grad():
            d = (net.forward_sequence(f) - net.forward_sequence(g))[0, 0].abs().max().item()
        assert (d > 1e-6) == expect_change


def test_decode_inverts_encode():
    """The raw parametrisation (camera-frame pose, pelvis ray + log depth) decodes back to G exactly."""
    from gm_estimator.static_camera.model import decode, encode
    g = torch.Generator().manual_seed(1)
    N = 6
    pose = torch.randn(N, 24, 3, generator=g, dtype=torch.float64) * 0.3
    pose[:, 0] = 0
    root = torch.stack([torch.randn(N, generator=g, dtype=torch.float64), 3 + 5 * torch.rand(N, generator=g,
                        dtype=torch.float64), 0.9 + 0.1 * torch.randn(N, generator=g, dtype=torch.float64)], -1)
    view = torch.tensor([[20.0, -3.0, 2.5, 60.0]], dtype=torch.float64).expand(N, 4)
    tgt = torch.cat([pose.flatten(1), root, view], -1)
    assert torch.allclose(decode(encode(tgt)), tgt, atol=1e-9)
