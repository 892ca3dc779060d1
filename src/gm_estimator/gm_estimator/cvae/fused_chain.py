"""The decoder chain x_t = d(x_{t-1}, z_t), t = 1..T, as one autograd node with a hand-written backward.

This is the estimator's inner loop: every Adam step decodes a window's whole chain and back-propagates
through it. Through autograd a 44-step chain is ~2600 graph nodes at batch 1, and the engine's per-node
overhead, not the arithmetic, dominated (53 ms of a 69 ms step on the 2-core machine, twelfth session).
Here the forward runs without building a graph and the backward is an explicit reverse loop over the
saved activations. Only the gradients with respect to the inputs (x_0 and z) are computed; the decoder's
weights must be frozen (the estimator freezes them). Training keeps the plain autograd path
(``MotionCVAE.decode``), because it needs weight gradients.

The arithmetic is the decoder's own, re-associated:
* the latent's share of every layer, W_z z_t + b, is one batched matmul over all steps before the loop;
* the 6D rotations' Gram-Schmidt (``orthonormalize_features``) is differentiated through its 6 x 6
  Jacobian per rotation, computed batched over all steps after the forward loop.
So values agree with ``MotionCVAE.decode`` chained step by step up to float rounding (tested).

Both loops run in NumPy on the tensors' memory (CPU only): a step is a few matrix-vector products on one
1 x 384 row, where torch's per-op dispatch (3-5 us) cost more than the arithmetic and NumPy's is about 1 us.
The forward of a 44-step chain took 10.7 ms with torch ops and 4.1 ms in NumPy (fourteenth session, throw-away
timing); the torch-op version is in the history of this file (commit 7cfc6e1).
Shapes: x0 (B, F), z (B, T, D) -> features (B, T+1, F) (frame 0 = x0), contact logits (B, T, 2),
step-plane logit (B, T).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
from scipy.special import erf

from ..body.rotations import _EPS as GRAM_SCHMIDT_EPS
from ..body.rotations import gram_schmidt_jacobian
from .model import NUM_CONTACTS, ROT_SPAN, MotionCVAE


@dataclass(frozen=True)
class PackedDecoder:
    """The decoder's frozen weights, split into state and latent parts, and its normalisation.

    ``state_w[k]`` (out_k, in_k) multiplies layer k's state input (normalised x_{t-1} for k = 0, the previous hidden
    activation after); ``latent_w[k]`` (out_k, D) and ``bias[k]`` (out_k) the latent. The last layer is the
    output: F residual values, then the contact and step-plane logits.
    """

    state_w: tuple[torch.Tensor, ...]
    state_w_t: tuple[torch.Tensor, ...]  # the same, transposed and contiguous (the forward's row-times-matrix products)
    latent_w: tuple[torch.Tensor, ...]
    bias: tuple[torch.Tensor, ...]
    feat_mean: torch.Tensor  # (F,) the input normalisation, as in MotionCVAE.normalize
    feat_std: torch.Tensor
    delta_mean: torch.Tensor  # (F,) the residual's scale: x_t = x_{t-1} + delta_mean + delta_std * out[:F]
    delta_std: torch.Tensor
    feature_size: int


def _param_key(model: MotionCVAE) -> tuple:
    tensors = list(model.decoder.parameters()) + [model.feat_mean, model.feat_std, model.delta_mean,
                                                  model.delta_std]
    return tuple((t.data_ptr(), t._version, t.dtype, str(t.device)) for t in tensors)


def pack_decoder(model: MotionCVAE) -> PackedDecoder:
    """Split the decoder's weights (cached on the model until a weight or buffer changes)."""
    key = _param_key(model)
    cached = getattr(model, "_packed_decoder", None)
    if cached is not None and cached[0] == key:
        return cached[1]
    dec, F = model.decoder, model.config.feature_size
    with torch.no_grad():
        layers = [dec.inp, *dec.hidden, dec.out]
        state_w, latent_w, bias = [], [], []
        for k, lin in enumerate(layers):
            n_state = F if k == 0 else lin.in_features - model.config.latent
            w, b = lin.weight.detach().clone(), lin.bias.detach().clone()
            ws, wz = w[:, :n_state], w[:, n_state:]
            state_w.append(ws.contiguous())
            latent_w.append(wz.contiguous())
            bias.append(b)
        stats = [t.detach().clone() for t in (model.feat_mean, model.feat_std, model.delta_mean, model.delta_std)]
    packed = PackedDecoder(tuple(state_w), tuple(w.t().contiguous() for w in state_w), tuple(latent_w),
                           tuple(bias), *stats, F)
    object.__setattr__(model, "_packed_decoder", (key, packed))
    return packed


_INV_SQRT2 = 1.0 / math.sqrt(2.0)
_INV_SQRT_2PI = 1.0 / math.sqrt(2.0 * math.pi)


def _np_gelu(a: np.ndarray) -> np.ndarray:
    """The exact (erf) GELU of ``nn.GELU()``."""
    return 0.5 * a * (1.0 + erf(a * _INV_SQRT2))


def _np_gelu_slope(a: np.ndarray) -> np.ndarray:
    """d GELU / da = Phi(a) + a phi(a)."""
    return 0.5 * (1.0 + erf(a * _INV_SQRT2)) + a * np.exp(-0.5 * a * a) * _INV_SQRT_2PI


def _np_orthonormalise_(p: np.ndarray) -> None:
    """Gram-Schmidt on the 6D rotations of the features p (B, F), in place (``gram_schmidt_parts``)."""
    r6 = p[:, ROT_SPAN].reshape(p.shape[0], -1, 6)
    a1, a2 = r6[..., :3], r6[..., 3:]
    b1 = a1 / np.maximum(np.sqrt((a1 * a1).sum(-1, keepdims=True)), GRAM_SCHMIDT_EPS)
    u = a2 - (b1 * a2).sum(-1, keepdims=True) * b1
    b2 = u / np.maximum(np.sqrt((u * u).sum(-1, keepdims=True)), GRAM_SCHMIDT_EPS)
    p[:, ROT_SPAN] = np.concatenate([b1, b2], -1).reshape(p.shape[0], -1)


def _np_forward(x0: np.ndarray, latent_in: list, packed: "PackedDecoder"):
    """The chain in NumPy: x0 (B, F), latent_in[k] (B, T, out_k) -> feats (B, T+1, F), out (B, T, out_last),
    pre (B, T, F) residual sums before Gram-Schmidt, pre_act[k] (B, T, out_k) hidden pre-activations."""
    w_t = [w.numpy() for w in packed.state_w_t]
    mean, std = packed.feat_mean.numpy(), packed.feat_std.numpy()
    d_mean, d_std = packed.delta_mean.numpy(), packed.delta_std.numpy()
    B, T, _ = latent_in[0].shape
    F = packed.feature_size
    feats = np.empty((B, T + 1, F), x0.dtype)
    feats[:, 0] = x0
    pre = np.empty((B, T, F), x0.dtype)
    pre_act = [np.empty((B, T, w.shape[1]), x0.dtype) for w in w_t[:-1]]
    out = np.empty((B, T, w_t[-1].shape[1]), x0.dtype)
    x = x0
    for t in range(T):
        h = (x - mean) / std
        for k in range(len(w_t) - 1):
            a = h @ w_t[k] + latent_in[k][:, t]
            pre_act[k][:, t] = a
            h = _np_gelu(a)
        o = h @ w_t[-1] + latent_in[-1][:, t]
        out[:, t] = o
        p = x + d_mean + d_std * o[:, :F]
        pre[:, t] = p
        _np_orthonormalise_(p)
        feats[:, t + 1] = p
        x = p
    return feats, out, pre, pre_act


def _np_backward(g_feats: np.ndarray, g_out: np.ndarray, pre: np.ndarray, pre_act: list, jac_t: np.ndarray,
                 packed: "PackedDecoder"):
    """Reverse loop of ``_np_forward``: g_out (B, T, out_last) holds the head logits' gradients and gets the
    residual's; returns dL/dx0 (B, F) and g_pre_act[k] (B, T, out_k) for the latent products."""
    w = [m.numpy() for m in packed.state_w]
    std, d_std = packed.feat_std.numpy(), packed.delta_std.numpy()
    B, T, F = pre.shape
    slope = [_np_gelu_slope(a) for a in pre_act]
    g_pre_act = [np.empty_like(a) for a in pre_act]
    carry = np.zeros((B, F), pre.dtype)
    for t in range(T - 1, -1, -1):
        g_p = g_feats[:, t + 1] + carry
        g_r = g_p[:, ROT_SPAN].reshape(B, -1, 6, 1)
        g_p[:, ROT_SPAN] = (jac_t[:, t] @ g_r).reshape(B, -1)
        g_out[:, t, :F] = g_p * d_std
        g_h = g_out[:, t] @ w[-1]
        for k in range(len(w) - 2, -1, -1):
            g_a = g_h * slope[k][:, t]
            g_pre_act[k][:, t] = g_a
            g_h = g_a @ w[k]
        carry = g_p + g_h / std
    return g_feats[:, 0] + carry, g_pre_act


class _FusedDecoderChain(torch.autograd.Function):
    @staticmethod
    def forward(ctx, x0: torch.Tensor, z: torch.Tensor, packed: PackedDecoder):
        B, T, _ = z.shape
        F = packed.feature_size
        # the latent's share of every layer, all steps at once: (B, T, out_k)
        latent_in = [torch.addmm(b, z.reshape(B * T, -1), wz.t()).reshape(B, T, -1)
                     for wz, b in zip(packed.latent_w, packed.bias)]
        ctx.packed = packed
        feats, out, pre, pre_act = _np_forward(x0.detach().numpy(), [a.numpy() for a in latent_in], packed)
        out = torch.from_numpy(out)
        ctx.save_for_backward(torch.from_numpy(pre), *(torch.from_numpy(a) for a in pre_act))
        return torch.from_numpy(feats), out[..., F:F + NUM_CONTACTS], out[..., F + NUM_CONTACTS]

    @staticmethod
    def backward(ctx, g_feats, g_contact, g_plane):
        packed: PackedDecoder = ctx.packed
        pre, *pre_act = ctx.saved_tensors
        B, T, F = pre.shape
        n_layers = len(packed.state_w)
        if g_feats is None:
            g_feats = pre.new_zeros(B, T + 1, F)
        g_out = pre.new_zeros(B, T, packed.state_w[-1].shape[0])
        if g_contact is not None:
            g_out[..., F:F + NUM_CONTACTS] = g_contact
        if g_plane is not None:
            g_out[..., F + NUM_CONTACTS] = g_plane
        # everything that does not depend on the carried gradient, batched over the steps
        r6 = pre[..., ROT_SPAN].reshape(B, T, -1, 6)
        jac_t = gram_schmidt_jacobian(r6).transpose(-1, -2).contiguous()  # (B, T, R, 6, 6)
        g_x0, g_pre_act = _np_backward(g_feats.numpy(), g_out.numpy(), pre.numpy(),
                                       [a.numpy() for a in pre_act], jac_t.numpy(), packed)
        g_x0 = torch.from_numpy(g_x0)
        g_pre_act = [torch.from_numpy(a) for a in g_pre_act]
        g_z = g_out.reshape(B * T, -1) @ packed.latent_w[-1]
        for k in range(n_layers - 1):
            g_z = g_z + g_pre_act[k].reshape(B * T, -1) @ packed.latent_w[k]
        return g_x0, g_z.reshape(B, T, -1), None


def fused_decoder_chain(model: MotionCVAE, x0: torch.Tensor, z: torch.Tensor):
    """Chain the frozen decoder over latents z (B, T, D) from x0 (B, F), CPU tensors.

    Returns features (B, T+1, F) with frame 0 = x0, contact logits (B, T, 2) and step-plane logits (B, T),
    differentiable with respect to x0 and z (not the weights). Raises if a decoder weight requires grad or a
    tensor is not on the CPU (``rollout`` then chains step by step through autograd, on any device).
    """
    if x0.device.type != "cpu" or z.device.type != "cpu" or model.feat_mean.device.type != "cpu":
        raise ValueError("fused_decoder_chain runs on the CPU (its loops are NumPy); chain "
                         "MotionCVAE.decode step by step on other devices")
    if any(p.requires_grad for p in model.decoder.parameters()):
        raise ValueError("fused_decoder_chain needs frozen decoder weights (requires_grad False); "
                         "use MotionCVAE.decode step by step to train")
    if z.shape[1] == 0:
        return x0[:, None], z.new_zeros(z.shape[0], 0, NUM_CONTACTS), z.new_zeros(z.shape[0], 0)
    return _FusedDecoderChain.apply(x0, z, pack_decoder(model))
