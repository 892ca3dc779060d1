"""The fused decoder chain (the estimator's inner loop) against the decoder chained step by step through autograd."""
import pytest
import torch

from gm_estimator.body.rotations import gram_schmidt_jacobian, orthonormalize_rot6d
from gm_estimator.cvae.fused_chain import fused_decoder_chain
from gm_estimator.cvae.model import MotionCVAE
from gm_estimator.cvae.rollout import load_pretrained, rollout

STEPS = 20


@pytest.fixture(scope="module")
def frozen64() -> MotionCVAE:
    m = load_pretrained().to(torch.float64)
    for p in m.parameters():
        p.requires_grad_(False)
    return m


def _inputs(model: MotionCVAE, batch=2, steps=STEPS, seed=0):
    g = torch.Generator().manual_seed(seed)
    F, D = model.config.feature_size, model.config.latent
    x0 = model.feat_mean + 0.5 * model.feat_std * torch.randn(batch, F, generator=g, dtype=torch.float64)
    z = torch.randn(batch, steps, D, generator=g, dtype=torch.float64)
    return x0.requires_grad_(True), z.requires_grad_(True)


def _stepwise(model, x0, z):
    xs, cl, pl, x = [x0], [], [], x0
    for t in range(z.shape[1]):
        x, c, s = model.decode(x, z[:, t])
        xs.append(x)
        cl.append(c)
        pl.append(s)
    return torch.stack(xs, 1), torch.stack(cl, 1), torch.stack(pl, 1)


def test_gram_schmidt_jacobian_matches_autograd():
    d6 = torch.randn(7, 6, dtype=torch.float64, generator=torch.Generator().manual_seed(1))
    auto = torch.autograd.functional.jacobian(lambda a: orthonormalize_rot6d(a).sum(0), d6)  # (6, 7, 6)
    assert torch.allclose(gram_schmidt_jacobian(d6), auto.permute(1, 0, 2), atol=1e-12)


def test_fused_chain_values_equal_the_stepwise_decoder(frozen64):
    x0, z = _inputs(frozen64)
    fused = fused_decoder_chain(frozen64, x0, z)
    for a, b in zip(fused, _stepwise(frozen64, x0, z)):
        assert a.shape == b.shape
        assert torch.allclose(a, b, atol=1e-10, rtol=0)


def test_fused_chain_gradients_equal_autograd_through_the_stepwise_decoder(frozen64):
    """The hand-written backward gives dL/dx0 and dL/dz of any loss on features, contacts and step planes."""
    x0, z = _inputs(frozen64, seed=2)
    g = torch.Generator().manual_seed(3)
    fused, step = fused_decoder_chain(frozen64, x0, z), _stepwise(frozen64, x0, z)
    weights = [torch.randn(t.shape, generator=g, dtype=torch.float64) for t in step]
    grad_fused = torch.autograd.grad(sum((w * t).sum() for w, t in zip(weights, fused)), (x0, z))
    grad_step = torch.autograd.grad(sum((w * t).sum() for w, t in zip(weights, step)), (x0, z))
    for a, b in zip(grad_fused, grad_step):
        assert torch.allclose(a, b, rtol=1e-9, atol=1e-9 * float(b.abs().max()))


def test_fused_chain_passes_gradcheck_on_a_short_chain(frozen64):
    x0, z = _inputs(frozen64, batch=1, steps=3, seed=4)
    assert torch.autograd.gradcheck(lambda a, b: fused_decoder_chain(frozen64, a, b), (x0, z),
                                    eps=1e-6, atol=1e-5)


def test_the_float32_estimator_chain_matches_the_stepwise_decoder_to_float32_rounding():
    """The estimator's case: float32 weights and inputs, a 44-step window chain."""
    m = load_pretrained()
    for p in m.parameters():
        p.requires_grad_(False)
    x0, z = (t.detach().float().requires_grad_(True) for t in _inputs(m.double(), batch=1, steps=44, seed=5))
    m.float()
    fused, step = fused_decoder_chain(m, x0, z), _stepwise(m, x0, z)
    for a, b in zip(fused, step):
        assert a.dtype == torch.float32 and torch.allclose(a, b, atol=1e-4, rtol=1e-4)
    grads = [torch.autograd.grad(o[0].square().sum() + o[1].sum(), (x0, z)) for o in (fused, step)]
    for a, b in zip(*grads):
        assert torch.allclose(a, b, rtol=1e-3, atol=1e-4 * float(b.abs().max()))


def test_the_fused_chain_refuses_tensors_off_the_cpu(frozen64):
    x0, z = _inputs(frozen64, batch=1, steps=2)
    with pytest.raises(ValueError, match="CPU"):
        fused_decoder_chain(frozen64, x0.detach().to("meta"), z.detach().to("meta"))


def test_rollout_with_trainable_weights_keeps_weight_gradients():
    """Training needs weight gradients, which the fused path does not give: rollout then chains step by step."""
    m = load_pretrained()
    for p in m.parameters():
        p.requires_grad_(True)
    x0 = m.feat_mean[None].clone()
    from gm_estimator.body import egocentric as ego
    ini = ego.InitialState(torch.eye(3)[None], torch.zeros(1, 3), torch.eye(3).expand(1, 23, 3, 3).clone())
    r = rollout(m, x0, ini, torch.zeros(1, 4, m.config.latent))
    r.joints.sum().backward()
    assert m.decoder.inp.weight.grad is not None and float(m.decoder.inp.weight.grad.abs().sum()) > 0
    with pytest.raises(ValueError, match="frozen"):
        fused_decoder_chain(m, x0, torch.zeros(1, 4, m.config.latent))
