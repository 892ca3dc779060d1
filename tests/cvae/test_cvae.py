"""Motion cVAE (issue 7): shapes, gradients, a tiny training run, shipped weights, augmentation."""
import pytest
import torch

from gm_estimator.body import egocentric as ego
from gm_estimator.body import procedural
from gm_estimator.body.skeleton import SkeletonModel
from gm_estimator.cvae import data as D
from gm_estimator.cvae.model import CVAEConfig, MotionCVAE
from gm_estimator.cvae.rollout import DEFAULT_WEIGHTS, encode_sequence, load_pretrained, rollout, sample_prior
from gm_estimator.body.topology import FOOT_JOINTS
from gm_estimator.cvae.train import foot_velocity, heading_joints, normalization_stats, window_loss

torch.set_num_threads(1)
TINY = CVAEConfig(latent=8, enc_hidden=32, dec_hidden=48, dec_layers=2)


@pytest.fixture(scope="module")
def clip():
    c = D._from_motion(procedural.walk(duration=3.0, turn_rate=0.3, seed=1).to_motion())
    return D.add_features(c)


@pytest.fixture(scope="module")
def tiny(clip):
    torch.manual_seed(0)
    m = MotionCVAE(TINY)
    m.set_normalization(*normalization_stats([clip]))
    return m


def _start(clip, s=0, B=2):
    f = s + 1
    x0 = clip.feat[s][None].repeat(B, 1)
    ini = ego.InitialState(clip.local_rot[f, 0][None].repeat(B, 1, 1), clip.root_trans[f][None].repeat(B, 1),
                           clip.local_rot[f, 1:][None].repeat(B, 1, 1, 1))
    return x0, ini


def test_rollout_shapes(tiny, clip):
    B, T, F = 2, 12, ego.FEATURE_SIZE
    x0, ini = _start(clip, B=B)
    r = rollout(tiny, x0, ini, torch.randn(B, T, TINY.latent))
    assert r.features.shape == (B, T + 1, F)
    assert r.root_rot.shape == (B, T + 1, 3, 3) and r.root_trans.shape == (B, T + 1, 3)
    assert r.local_rot.shape == (B, T + 1, 24, 3, 3) and r.joints.shape == (B, T + 1, 24, 3)
    assert r.contact_prob.shape == (B, T + 1, 2) and r.step_plane_prob.shape == (B, T + 1)
    assert r.prior_nll.shape == (B, T)
    assert torch.isfinite(r.joints).all()
    # frame 0 is the given pose
    torch.testing.assert_close(r.root_trans[:, 0], ini.root_trans)
    torch.testing.assert_close(r.local_rot[:, 0, 0], ini.root_rot)
    assert encode_sequence(tiny, clip.feat[None, :T + 1]).shape == (1, T, TINY.latent)


def test_gradients_reach_latents_and_initial_state(tiny, clip):
    x0, ini = _start(clip)
    x0 = x0.clone().requires_grad_(True)
    rr = ini.root_rot.clone().requires_grad_(True)
    rt = ini.root_trans.clone().requires_grad_(True)
    z = torch.randn(2, 10, TINY.latent, requires_grad=True)
    r = rollout(tiny, x0, ego.InitialState(rr, rt, ini.local_rot), z)
    loss = r.joints[:, -1].pow(2).sum() + r.prior_nll.sum() + r.contact_prob.sum()
    loss.backward()
    for name, t in (("z", z), ("x0", x0), ("root_rot", rr), ("root_trans", rt)):
        assert t.grad is not None and torch.isfinite(t.grad).all() and t.grad.abs().sum() > 0, name
    assert (z.grad[:, -1].abs().sum() > 0) and (z.grad[:, 0].abs().sum() > 0)


def test_short_training_lowers_loss(clip):
    torch.manual_seed(0)
    m = MotionCVAE(TINY)
    m.set_normalization(*normalization_stats([clip]))
    sk = SkeletonModel()
    batch = D.WindowSampler([clip], 8, seed=0).sample(16)
    opt = torch.optim.AdamW(m.parameters(), lr=3e-3)
    l0, _ = window_loss(m, sk, batch, 0.0, 1e-3, sample_z=False)
    for i in range(30):
        loss, _ = window_loss(m, sk, batch, 0.5 if i % 2 else 0.0, 1e-3)
        opt.zero_grad()
        loss.backward()
        opt.step()
    l1, _ = window_loss(m, sk, batch, 0.0, 1e-3, sample_z=False)
    assert l1.item() < 0.7 * l0.item(), (l0.item(), l1.item())


def _true_foot_velocity(clip, fixed_ground=False):
    # add_features shifts a fixed-ground clip in place: featurise a fresh one, not the shared fixture
    c = D.add_features(D._from_motion(procedural.walk(duration=3.0, turn_rate=0.3, seed=1).to_motion()),
                       fixed_ground=True) if fixed_ground else clip
    sk = SkeletonModel()
    x = c.feat[None]
    beta = c.beta[None]
    xi, xo = x[:, :-1], x[:, 1:]
    v = foot_velocity(xi, xo, heading_joints(sk, beta, xi), heading_joints(sk, beta, xo), fixed_ground)
    jv = xo[..., ego.FEATURE_SLICES["joint_vel"]].reshape(1, -1, 24, 3)[:, :, list(FOOT_JOINTS)]
    return v, jv


@pytest.mark.parametrize("fixed_ground", [False, True])
def test_foot_velocity_of_true_states_is_the_feet_world_velocity(clip, fixed_ground):
    """The contact-velocity regulariser (HuMoR) sees the feet's world velocity: on true states, the
    velocity rebuilt from FK, root velocity and yaw rate equals the features' own joint velocities."""
    v, jv = _true_foot_velocity(clip, fixed_ground)
    assert jv.abs().max() > 0.5  # the procedural walk's feet do move
    torch.testing.assert_close(v, jv, atol=1e-3, rtol=0)


def test_contact_velocity_term_penalises_a_sliding_planted_foot(tiny, clip):
    """Shifting every decoded root velocity sideways makes planted feet slide: the term grows."""
    sk = SkeletonModel()
    batch = D.WindowSampler([clip], 8, seed=0).sample(4)
    torch.manual_seed(0)
    _, base = window_loss(tiny, sk, batch, 0.0, 1e-3, sample_z=False)
    slid = dict(batch)
    f = batch["feat"].clone()
    f[:, :, ego.FEATURE_SLICES["trans_vel"].start] += 1.0  # +1 m/s to the right, input and target alike
    slid["feat"] = f
    _, moved = window_loss(tiny, sk, slid, 0.0, 1e-3, sample_z=False)
    assert batch["contact"].sum() > 0
    assert moved["contact_vel"] > base["contact_vel"] + 1.0


def test_fixed_ground_mismatch_raises(tiny, clip):
    x0, ini = _start(clip)
    with pytest.raises(ValueError):
        rollout(tiny, x0, ini, torch.zeros(2, 3, TINY.latent), fixed_ground=True)


def test_mirror_is_an_involution_and_fk_consistent(clip):
    m = D.mirror(clip)
    mm = D.mirror(m)
    torch.testing.assert_close(mm.local_rot, clip.local_rot)
    torch.testing.assert_close(mm.joints, clip.joints)
    # procedural bodies use the (left/right symmetric) mean skeleton: FK of mirrored rotations = mirrored joints
    sk = SkeletonModel()
    j, _ = sk.forward_kinematics(sk.zero_beta(1), m.local_rot[None], m.root_trans[None])
    assert (j[0] - m.joints).abs().max() < 5e-3
    sp = D.change_speed(clip, 1.15)
    assert abs(sp.num_frames - clip.num_frames / 1.15) < 2


@pytest.mark.skipif(not DEFAULT_WEIGHTS.exists(), reason="no shipped weights")
def test_shipped_weights_deterministic(clip):
    m1, m2 = load_pretrained(), load_pretrained()
    x0, ini = _start(clip, s=5)
    z = torch.randn(2, 20, m1.config.latent, generator=torch.Generator().manual_seed(3))
    with torch.no_grad():
        a, b = rollout(m1, x0, ini, z), rollout(m2, x0, ini, z)
    assert torch.equal(a.joints, b.joints) and torch.equal(a.contact_prob, b.contact_prob)
    assert torch.isfinite(a.joints).all()
    # posterior latents of a real motion reproduce it closely over a short window (1/3 s)
    T = 10
    with torch.no_grad():
        zmu = encode_sequence(m1, clip.feat[None, 5:5 + T + 1])
        r = rollout(m1, x0[:1], ego.InitialState(ini.root_rot[:1], ini.root_trans[:1], ini.local_rot[:1]), zmu)
    err = (r.joints[0] - clip.joints[6:6 + T + 1]).norm(dim=-1).mean()
    assert err < 0.05, float(err)
    with torch.no_grad():
        s = sample_prior(m1, x0, ini, 30, generator=torch.Generator().manual_seed(0))
    assert torch.isfinite(s.joints).all()
