"""Unpaired training: a few steps lower the reprojection loss; the command runs, checkpoints and resumes."""
import json

import numpy as np
import torch

from gm_estimator.known_camera import train
from gm_estimator.known_camera.data import InputPool, RealMotionPool
from gm_estimator.known_camera.model import (BodyDecoder, KnownCameraConfig, MotionDiscriminator, PoseDiscriminator,
                                             UNetGenerator, decode_output, motion_features, pose_features,
                                             reprojection_loss)
from tests.tiny_corpus import write_tiny_corpus

STEPS = 30
TINY = KnownCameraConfig(channels=(16, 32, 64), motion_channels=16, pose_hidden=32)


def test_a_few_adversarial_steps_lower_the_reprojection_loss(walk_clips, skeleton):
    """L_rep + both critics (one critic step each), 30 steps on a fixed batch of procedural walks."""
    torch.manual_seed(0)
    rng = np.random.default_rng(1)
    pool, real = InputPool(walk_clips, 3, rng, skeleton), RealMotionPool(walk_clips, rng, skeleton)
    G, DM, DP, body = UNetGenerator(TINY), MotionDiscriminator(TINY), PoseDiscriminator(TINY), BodyDecoder(skeleton)
    G.set_input_stats(pool.features())
    r = real.batch(4)
    DM.set_stats(motion_features(r.local_rot, r.root, r.joints))
    DP.set_stats(pose_features(r.local_rot))
    b = pool.batch(4)
    opt = torch.optim.Adam(G.parameters(), lr=1e-3, betas=train.ADAM_BETAS)
    opt_d = torch.optim.Adam(list(DM.parameters()) + list(DP.parameters()), lr=1e-3, betas=train.ADAM_BETAS)
    reps = []
    for _ in range(STEPS):
        p = decode_output(G(b.features), b.base, b.height_m, G.rot6_init)
        j, _, lm = body(p)
        rep = reprojection_loss(lm, b.obs, b.conf, b.R_Gc, b.height_m, b.f_unit)
        mf, pf = motion_features(p.local_rot, p.root, j), pose_features(p.local_rot).flatten(0, 1)
        rm, rp = motion_features(r.local_rot, r.root, r.joints), pose_features(r.local_rot).flatten(0, 1)
        d_loss = DM(rm).mean() - DM(mf.detach()).mean() + DP(rp).mean() - DP(pf.detach()).mean()
        opt_d.zero_grad()
        d_loss.backward()
        opt_d.step()
        g_loss = train.C_REP * rep + DM(mf).mean() + DP(pf).mean()
        opt.zero_grad()
        g_loss.backward()
        opt.step()
        reps.append(rep.item())
    assert reps[-1] < 0.5 * reps[0], reps


def test_training_command_writes_checkpoint_curve_and_resumes(tmp_path):
    corpus = tmp_path / "corpus.npz"
    write_tiny_corpus(corpus)
    out = tmp_path / "run"
    args = ["--data", str(corpus), "--out", str(out), "--steps-per-epoch", "2", "--pool", "2", "--val-cameras", "1",
            "--critic-motion", "1", "--critic-pose", "1", "--quiet"]
    assert train.main(args + ["--epochs", "1"]) == 0
    for f in ("last.pt", "known_camera.pt", "loss_curve.png", "history.json", "data.json"):
        assert (out / f).exists(), f
    assert train.main(args + ["--epochs", "2", "--resume"]) == 0
    hist = json.loads((out / "history.json").read_text())
    assert [h["epoch"] for h in hist] == [1, 2]
    assert np.isfinite(hist[-1]["val"]["translation_mm"])
    assert json.loads((out / "data.json").read_text())["val_clips"] == ["82_01"]
