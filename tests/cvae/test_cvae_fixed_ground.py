"""fixed_ground cVAE (thesis table 5.1 "fixed_ground", HuMoR ground, no z-traversal).

gm-train-cvae --fixed-ground on procedural motion: the loss goes down, the saved model says
config.fixed_ground=True, and its rollouts take the root height straight from the decoded z slot
(decode -> from_features(fixed_ground=True) -> deegocentrize), without integrating a vertical velocity.
"""
import pytest
import torch

from gm_estimator.body import egocentric as ego
from gm_estimator.body.skeleton import SkeletonModel
from gm_estimator.cvae import data as D
from gm_estimator.cvae import train as T
from gm_estimator.cvae.model import CVAEConfig, MotionCVAE
from gm_estimator.cvae.rollout import features_to_world, rollout, sample_prior

torch.set_num_threads(1)
Z = ego.FEATURE_SLICES["trans_vel"].start + 2  # z slot: absolute root height in the fixed_ground variant
TINY = dict(latent=8, enc_hidden=32, dec_hidden=48)
SOURCE = "procedural:4"  # 3 train clips + 1 val clip (procedural subject "val")


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    out = tmp_path_factory.mktemp("cvae_fg")
    argv = ["--data", SOURCE, "--out", str(out), "--fixed-ground", "--no-augment", "--quiet", "--threads", "1",
            "--epochs", "5", "--batches-per-epoch", "6", "--window", "8", "--batch", "16",
            "--latent", str(TINY["latent"]), "--enc-hidden", str(TINY["enc_hidden"]),
            "--dec-hidden", str(TINY["dec_hidden"])]
    assert T.main(argv) == 0
    return MotionCVAE.load(out / "cvae.pt")


@pytest.fixture(scope="module")
def clips():
    return D.prepare(SOURCE, augment_train=False, fixed_ground=True)


def test_fixed_ground_features_are_ground_relative_heights():
    c = D.load_clips("procedural:1")[0]
    lifted = D.Clip(c.name, c.subject, c.beta, c.local_rot.clone(), c.root_trans + torch.tensor([0.0, 0.0, 0.3]),
                    c.joints + torch.tensor([0.0, 0.0, 0.3]))
    D.add_features(c, fixed_ground=True)
    D.add_features(lifted, fixed_ground=True)
    # procedural ground is z = 0 with the foot joint SOLE_BELOW_FOOT above it: ground level 0, resp. 0.3
    assert abs(c.meta["ground_z"]) < 1e-3 and abs(lifted.meta["ground_z"] - 0.3) < 1e-3
    torch.testing.assert_close(lifted.root_trans, c.root_trans, atol=1e-5, rtol=0)
    torch.testing.assert_close(lifted.feat, c.feat, atol=1e-5, rtol=0)
    # z slot = absolute root height of that egocentric frame (clip frame i + 1), not a velocity
    torch.testing.assert_close(c.feat[:, Z], c.root_trans[1:, 2])
    assert 0.7 < float(c.feat[:, Z].mean()) < 1.1
    # default (z-traversal) features are untouched: the z slot is the vertical velocity
    d = D.add_features(D.load_clips("procedural:1")[0])
    torch.testing.assert_close(d.feat[:, Z], (d.root_trans[1:, 2] - d.root_trans[:-1, 2]) * D.FPS,
                               atol=1e-4, rtol=0)


def test_training_lowers_loss_and_saves_fixed_ground(trained, clips):
    assert trained.config.fixed_ground is True
    train, val = clips
    torch.manual_seed(0)
    init = MotionCVAE(CVAEConfig(fixed_ground=True, **TINY))
    init.set_normalization(*T.normalization_stats(train))
    sk = SkeletonModel()
    batch = D.WindowSampler(train, 8, seed=3).sample(32)
    with torch.no_grad():
        l0, _ = T.window_loss(init, sk, batch, 0.0, T.KL_WEIGHT, sample_z=False)
        l1, _ = T.window_loss(trained, sk, batch, 0.0, T.KL_WEIGHT, sample_z=False)
    assert l1.item() < 0.8 * l0.item(), (l0.item(), l1.item())


def _start(c, s=4, B=2):
    f = s + 1
    x0 = c.feat[s][None].repeat(B, 1)
    ini = ego.InitialState(c.local_rot[f, 0][None].repeat(B, 1, 1), c.root_trans[f][None].repeat(B, 1),
                           c.local_rot[f, 1:][None].repeat(B, 1, 1, 1))
    return x0, ini


def test_rollout_height_is_decoded_absolute_height(trained, clips):
    c = clips[1][0]
    x0, ini = _start(c)
    z = torch.randn(2, 20, trained.config.latent, generator=torch.Generator().manual_seed(1))
    with pytest.raises(ValueError):
        rollout(trained, x0, ini, z)  # a fixed_ground model refuses z-traversal rollouts
    with torch.no_grad():
        r = rollout(trained, x0, ini, z, fixed_ground=True)
        # the pipeline spelled out: decoded features -> from_features(fixed_ground) -> deegocentrize
        st = ego.from_features(r.features[:, 1:], fps=trained.config.fps, fixed_ground=True)
        _, root_trans, _ = ego.deegocentrize(ini, st)
    assert torch.isfinite(r.joints).all()
    torch.testing.assert_close(r.root_trans, root_trans)
    assert torch.equal(r.root_trans[:, 0], ini.root_trans)
    assert torch.equal(r.root_trans[:, 1:, 2], r.features[:, 1:, Z])  # height = decoded z slot, exactly
    assert (r.features[:, 1:, Z] - 0.9).abs().max() < 0.5  # a plausible pelvis height above the ground
    # what a z-traversal integration of the same slot would give is something else entirely
    integrated = ini.root_trans[:, None, 2] + torch.cumsum(r.features[:, 1:, Z], 1) / trained.config.fps
    assert (integrated - r.root_trans[:, 1:, 2]).abs().max() > 0.1
    with torch.no_grad():
        s = sample_prior(trained, x0, ini, 15, generator=torch.Generator().manual_seed(0))
    assert torch.equal(s.root_trans[:, 1:, 2], s.features[:, 1:, Z])


def test_height_of_a_frame_depends_only_on_its_own_z_slot(trained, clips):
    """d root_z[t] / d feature[s] is one-hot at (s = t, z slot): no integration over earlier frames."""
    c = clips[1][0]
    _, ini = _start(c, B=1)
    feats = c.feat[4:4 + 11][None].clone().requires_grad_(True)  # frame 0 + 10 frames
    t = 7
    _, root_trans, _, _, _ = features_to_world(feats, ini, fps=trained.config.fps, fixed_ground=True)
    root_trans[0, t, 2].backward()
    g = feats.grad[0]
    expected = torch.zeros_like(g)
    expected[t, Z] = 1.0
    torch.testing.assert_close(g, expected)
