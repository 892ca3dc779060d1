"""A few training steps lower the loss on a tiny batch; the command writes its files and warm-restarts."""
import json

import numpy as np
import pytest
import torch

from gm_estimator.static_camera.model import StaticCameraConfig, StaticCameraNet, regression_loss
from gm_estimator.static_camera import train
from gm_estimator.static_camera.train import SequencePool
from tests.tiny_corpus import write_tiny_corpus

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


def _command_args(corpus, out):
    return ["--data", str(corpus), "--out", str(out), "--steps-per-epoch", "2", "--pool", "2", "--batch", "2",
            "--val-sequences", "1", "--quiet"]


def test_training_command_writes_weights_and_curve(tmp_path):
    corpus = tmp_path / "corpus.npz"
    write_tiny_corpus(corpus)
    assert train.main(_command_args(corpus, tmp_path / "run") + ["--epochs", "1"]) == 0
    for f in ("last.pt", "static_camera.pt", "loss_curve.png", "history.json", "data.json"):
        assert (tmp_path / "run" / f).exists(), f
    assert json.loads((tmp_path / "run" / "data.json").read_text())["val_clips"] == ["82_01"]


def test_init_warm_restarts_from_trained_weights_and_records_them(tmp_path):
    """--init: a new run from trained weights (fresh optimiser, small first learning rate); its weights stay near
    them and its metadata records what they had cost."""
    corpus = tmp_path / "corpus.npz"
    write_tiny_corpus(corpus)
    first = tmp_path / "first"
    assert train.main(_command_args(corpus, first) + ["--epochs", "1"]) == 0
    second = tmp_path / "second"
    assert train.main(_command_args(corpus, second) + ["--epochs", "1", "--init", str(first / "static_camera.pt"),
                                                       "--lr-start", "1e-5"]) == 0
    a, b = StaticCameraNet.load(first / "static_camera.pt"), StaticCameraNet.load(second / "static_camera.pt")
    torch.manual_seed(123)
    fresh = StaticCameraNet(a.config)
    moved = sum((pa - pb).abs().sum() for pa, pb in zip(a.parameters(), b.parameters()))
    apart = sum((pa - pf).abs().sum() for pa, pf in zip(a.parameters(), fresh.parameters()))
    assert moved < 0.01 * apart
    assert b.meta["init"]["epoch"] == 1 and b.meta["init"]["cpu_s"] == a.meta["cpu_s"]


def test_init_and_resume_together_are_refused(tmp_path):
    with pytest.raises(SystemExit, match="--init"):
        train.main(["--data", str(tmp_path / "none.npz"), "--out", str(tmp_path / "run"), "--init", "w.pt",
                    "--resume"])
