"""Head-only fine-tuning of the motion cVAE (issue 7, ``gm_estimator.cvae.finetune_heads``).

Only the contact / step-plane rows of ``decoder.out`` and ``state_net``'s last layer may change, so the
decoded motion of the new weights must be bit-identical to the old one for the same latents.
"""
import numpy as np
import pytest
import torch

from gm_estimator.body import egocentric as ego
from gm_estimator.cvae import data as D
from gm_estimator.cvae import finetune_heads as FH
from gm_estimator.cvae.evaluate import step_plane_frames
from gm_estimator.cvae.model import CVAEConfig, MotionCVAE
from gm_estimator.cvae.rollout import load_pretrained, rollout
from gm_estimator.cvae.train import normalization_stats

torch.set_num_threads(1)
TINY = CVAEConfig(latent=8, enc_hidden=32, dec_hidden=48, dec_layers=2)
SOURCE = "procedural:4"  # 3 train clips + 1 val clip


@pytest.fixture(scope="module")
def clips():
    return D.prepare(SOURCE, augment_train=False)


def _tiny(train_clips, seed=0):
    """A tiny cVAE with random (non-zero) decoder output rows, so that motion and heads both move."""
    torch.manual_seed(seed)
    m = MotionCVAE(TINY)
    m.set_normalization(*normalization_stats(train_clips))
    with torch.no_grad():
        m.decoder.out.weight.normal_(0.0, 0.02)
        m.decoder.out.bias.normal_(0.0, 0.02)
    for p in m.parameters():
        p.requires_grad_(False)
    return m.eval()


@pytest.fixture(scope="module")
def tiny_inputs(clips):
    train, val = clips
    m = _tiny(train)
    return m, FH.data_inputs(m, train), FH.rollout_inputs(m, train, 1.0, 6, seed=1, stride_s=0.5)


def _start(clip, B=2):
    x0 = clip.feat[0][None].repeat(B, 1)
    ini = ego.InitialState(clip.local_rot[1, 0][None].repeat(B, 1, 1), clip.root_trans[1][None].repeat(B, 1),
                           clip.local_rot[1, 1:][None].repeat(B, 1, 1, 1))
    return x0, ini


def _head_loss(hp, inp, roll, w):
    cw_c = FH.class_weights(inp["contact"])
    r_dec, r_c = roll["dec"].flatten(0, 1), roll["contact"].flatten(0, 1)
    with torch.no_grad():
        return float((1 - w) * FH.balanced_bce(hp.dec_logits(inp["dec"])[:, :2], inp["contact"], cw_c)
                     + w * FH.balanced_bce(hp.dec_logits(r_dec)[:, :2], r_c, FH.class_weights(r_c)))


def test_tiny_finetune_lowers_head_loss(tiny_inputs):
    m, inp, roll = tiny_inputs
    before = _head_loss(FH.HeadParams(m), inp, roll, 0.5)
    hp, hist = FH.finetune(m, inp, roll, epochs=20, rollout_weight=0.5, batch=128, lr=1e-2, progress=False,
                           log=lambda *a: None)
    assert len(hist) == 20
    after = _head_loss(hp, inp, roll, 0.5)
    assert after < 0.8 * before


def test_finetuned_model_decodes_bit_identically(tiny_inputs, clips):
    m, inp, roll = tiny_inputs
    hp, _ = FH.finetune(m, inp, roll, epochs=3, batch=128, progress=False, log=lambda *a: None)
    new = hp.apply_to(m)
    assert FH.motion_params_equal(m, new)
    x0, ini = _start(clips[0][0])
    z = torch.randn(2, 20, TINY.latent, generator=torch.Generator().manual_seed(3))
    with torch.no_grad():
        a, b = rollout(m, x0, ini, z), rollout(new, x0, ini, z)
    assert torch.equal(a.features, b.features) and torch.equal(a.joints, b.joints)
    assert not torch.equal(a.contact_prob, b.contact_prob)  # the heads did change


def test_motion_check_detects_a_changed_motion_row(tiny_inputs, clips):
    m, _, _ = tiny_inputs
    bad = FH.HeadParams(m).apply_to(m)
    assert FH.motion_params_equal(m, bad)
    with torch.no_grad():
        bad.decoder.out.weight[0, 0] += 1e-6  # a motion row (feature 0), not a head row
    assert not FH.motion_params_equal(m, bad)
    x0, ini = _start(clips[0][0])
    z = torch.randn(2, 5, TINY.latent, generator=torch.Generator().manual_seed(4))
    with torch.no_grad():
        assert not torch.equal(rollout(m, x0, ini, z).features, rollout(bad, x0, ini, z).features)


def test_step_plane_rows_kept_unless_train_plane(tiny_inputs):
    m, inp, roll = tiny_inputs
    hp0 = FH.HeadParams(m)
    kept, _ = FH.finetune(m, inp, roll, epochs=2, batch=128, progress=False, log=lambda *a: None)
    assert torch.equal(kept.dec_w[2], hp0.dec_w[2]) and torch.equal(kept.st_w[2], hp0.st_w[2])
    assert not torch.equal(kept.dec_w[:2], hp0.dec_w[:2])
    trained, _ = FH.finetune(m, inp, roll, epochs=2, batch=128, train_plane=True, progress=False,
                             log=lambda *a: None)
    assert not torch.equal(trained.dec_w[2], hp0.dec_w[2])


def test_command_writes_loadable_weights(tmp_path, clips):
    m = _tiny(clips[0])
    src, out = tmp_path / "in.pt", tmp_path / "heads.pt"
    m.save(src)
    argv = ["--data", SOURCE, "--weights", str(src), "--out", str(out), "--epochs", "2", "--no-augment",
            "--rollout-seconds", "1", "--rollout-starts", "4", "--batch", "128", "--quiet",
            "--history", str(tmp_path / "h.json")]
    assert FH.main(argv) == 0
    new = load_pretrained(out)
    assert FH.motion_params_equal(load_pretrained(src), new)
    info = torch.load(out, weights_only=False)["heads_finetune"]
    assert len(info["history"]) == 2 and "val_after" in info


def test_pre_onset_frames_precede_contact_onsets(clips):
    c = clips[0][0]
    onset, pre = step_plane_frames(c)
    assert pre.any() and onset.any()
    e = np.nonzero(pre)[0]
    e = e[e + 2 < len(onset)]
    # pre-onset index e: the next detect_contacts onset is clip frame e + 2, whose contact label
    # (foot static t-1 -> t, index = clip frame) switches on at index e + 2
    assert onset[e + 2].all()
