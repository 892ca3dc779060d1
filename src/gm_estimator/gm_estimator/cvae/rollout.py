"""Decoder rollouts of the motion cVAE: the API the estimator uses (thesis eq. 5.1 + Phi').

Frame convention of a rollout of T steps: frame 0 is given (absolute pose ``initial`` and its
egocentric features ``x0_features``), frames 1..T are decoded by chaining the decoder,
x_t = d(x_{t-1}, z_t), and integrated to world poses with ``egocentric.deegocentrize`` (z-traversal).
World: metres, z up (docs/CONVENTIONS.md). Everything is differentiable w.r.t. z, x0 and the initial
pose (no in-place ops, no detach).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import torch

from ..body import egocentric as ego
from ..body.skeleton import SkeletonModel
from .fused_chain import fused_decoder_chain
from .model import MotionCVAE, gaussian_nll

WEIGHTS_DIR = Path(__file__).with_name("weights")
DEFAULT_WEIGHTS = WEIGHTS_DIR / "cvae.pt"
FIXED_GROUND_WEIGHTS = WEIGHTS_DIR / "cvae_fixed_ground.pt"


@dataclass
class Rollout:
    """Result of :func:`rollout` (B batch, T decoded steps; index 0 = the given frame 0).

    features (B, T+1, F) egocentric features; root_rot (B, T+1, 3, 3); root_trans (B, T+1, 3) m world
    z-up; local_rot (B, T+1, 24, 3, 3) with [..., 0] = root orientation in world (Motion convention);
    joints (B, T+1, 24, 3) m world; contact_prob (B, T+1, 2) left/right foot in contact; step_plane_prob
    (B, T+1) P(S_t = 1) (next contact on the current plane); prior_nll (B, T) nats,
    -log p(z_t | x_{t-1}) under the learned conditional prior (summed over latent dims).
    """

    features: torch.Tensor
    root_rot: torch.Tensor
    root_trans: torch.Tensor
    local_rot: torch.Tensor
    joints: torch.Tensor
    contact_prob: torch.Tensor
    step_plane_prob: torch.Tensor
    prior_nll: torch.Tensor
    z: Optional[torch.Tensor] = None  # (B, T, D) the latents used (set by sample_prior)
    global_rot: Optional[torch.Tensor] = None  # (B, T+1, 24, 3, 3) world joint orientations (FK)


_SKELETON: dict = {}


def default_skeleton(device=None, dtype=torch.float32) -> SkeletonModel:
    """Shared SkeletonModel (mean body shape space), cached per device/dtype."""
    key = (str(device), dtype)
    if key not in _SKELETON:
        _SKELETON[key] = SkeletonModel(dtype=dtype).to(device or "cpu")
    return _SKELETON[key]


def _check_ground(model: MotionCVAE, fixed_ground: bool) -> None:
    if bool(fixed_ground) != bool(model.config.fixed_ground):
        raise ValueError(f"model was trained with fixed_ground={model.config.fixed_ground}; a rollout with "
                         f"fixed_ground={fixed_ground} needs a model trained that way (gm-train-cvae --fixed-ground)")


def _chain(model: MotionCVAE, x0: torch.Tensor, z: Optional[torch.Tensor], steps: int,
           eps: Optional[torch.Tensor] = None):
    """Decoder chain. Either z (B, T, D) is given, or z_t = mu_p + sigma_p * eps_t is drawn from the prior.

    Given latents and a frozen decoder on the CPU (the estimator's case), the chain runs as one fused autograd
    node (``fused_chain``, the same values up to float rounding); otherwise step by step through autograd."""
    fusable = x0.device.type == "cpu" and not any(p.requires_grad for p in model.decoder.parameters())
    if z is not None and fusable:
        feats, cl, pl = fused_decoder_chain(model, x0, z)
        c0, s0 = model.state_head(x0)
        mu_p, logvar_p = model.prior(feats[:, :-1])
        contact = torch.sigmoid(torch.cat([c0[:, None], cl], 1))
        plane = torch.sigmoid(torch.cat([s0[:, None], pl], 1))
        return feats, contact, plane, gaussian_nll(z, mu_p, logvar_p), z
    xs, cl, pl, nll, zs = [x0], [], [], [], []
    x = x0
    for t in range(steps):
        if z is None:  # sampling: the prior's mean and std are needed to draw z_t
            mu_p, logvar_p = model.prior(x)
            zt = mu_p + torch.exp(0.5 * logvar_p) * eps[:, t]
            nll.append(gaussian_nll(zt, mu_p, logvar_p))
        else:
            zt = z[:, t]
        x, c, s = model.decode(x, zt)
        xs.append(x)
        cl.append(c)
        pl.append(s)
        zs.append(zt)
    c0, s0 = model.state_head(x0)
    feats = torch.stack(xs, 1)
    zs = torch.stack(zs, 1)
    if z is None:
        nll = torch.stack(nll, 1)
    else:
        # Given latents, the prior does not feed the chain: one batched call over all previous states
        # instead of one per step (the estimator's inner loop; same values).
        mu_p, logvar_p = model.prior(feats[:, :-1])
        nll = gaussian_nll(zs, mu_p, logvar_p)
    contact = torch.sigmoid(torch.stack([c0] + cl, 1))
    plane = torch.sigmoid(torch.stack([s0] + pl, 1))
    return feats, contact, plane, nll, zs


def features_to_world(features: torch.Tensor, initial: ego.InitialState, beta: Optional[torch.Tensor] = None,
                      fps: float = 30.0, fixed_ground: bool = False, skeleton: Optional[SkeletonModel] = None):
    """Integrate features (B, T+1, F) (frame 0 = ``initial``) to root_rot, root_trans, local_rot (24),
    joints and the joints' world orientations (B, T+1, 24, 3, 3).

    Frame 0's non-root local rotations come from ``initial.local_rot`` when given, else from the
    frame-0 features.
    """
    B = features.shape[0]
    st = ego.from_features(features[:, 1:], fps=fps, fixed_ground=fixed_ground)
    root_rot, root_trans, _ = ego.deegocentrize(initial, st)
    if initial.local_rot is not None:  # frames 1..T are the decoded ones, already unpacked in st (the estimator's case)
        il = initial.local_rot
        if il.shape[-3] == st.local_rot.shape[-3] + 1:  # (B, 24, 3, 3) Motion convention: drop the root entry
            il = il[..., 1:, :, :]
        loc = torch.cat([il[:, None].to(st.local_rot), st.local_rot], 1)
    else:
        loc = ego.from_features(features, fps=fps).local_rot  # (B, T+1, 23, 3, 3)
    local_rot = torch.cat([root_rot[:, :, None], loc], 2)
    sk = skeleton or default_skeleton(features.device, features.dtype)
    if beta is None:
        beta = sk.zero_beta(B)
    joints, global_rot = sk.forward_kinematics(beta.to(features), local_rot, root_trans)
    return root_rot, root_trans, local_rot, joints, global_rot


def rollout(model: MotionCVAE, x0_features: torch.Tensor, initial: ego.InitialState, z: torch.Tensor,
            fixed_ground: bool = False, beta: Optional[torch.Tensor] = None,
            skeleton: Optional[SkeletonModel] = None) -> Rollout:
    """Decode latents z (B, T, D) from frame 0 and integrate to world motion.

    Args:
        model: the cVAE (``load_pretrained()``).
        x0_features: (B, F) egocentric features of frame 0 incl. joints (``to_features(egocentrize(..))``
            of the clip, the entry for frame 0, i.e. its motion relative to the frame before).
        initial: absolute pose of frame 0, batched: root_rot (B, 3, 3), root_trans (B, 3) m, optional
            local_rot (B, 23, 3, 3) (or (B, 24, 3, 3) with the root first, Motion convention).
        z: (B, T, D) latents, one per decoded frame.
        fixed_ground: must equal the model's training variant (see ``CVAEConfig.fixed_ground``).
        beta: (B, K) body shape for the FK of ``joints``; default the template (zeros).
    Returns:
        :class:`Rollout` with T+1 frames.
    """
    _check_ground(model, fixed_ground)
    feats, contact, plane, nll, _ = _chain(model, x0_features, z, z.shape[1])
    rr, rt, lr, j, g = features_to_world(feats, initial, beta, model.config.fps, fixed_ground, skeleton)
    return Rollout(feats, rr, rt, lr, j, contact, plane, nll, global_rot=g)


def sample_prior(model: MotionCVAE, x0_features: torch.Tensor, initial: ego.InitialState, steps: int,
                 generator: Optional[torch.Generator] = None, temperature: float = 1.0,
                 beta: Optional[torch.Tensor] = None) -> Rollout:
    """Random motion from the learned prior: z_t ~ p(z | x_{t-1}) with std scaled by ``temperature``.

    ``Rollout.z`` holds the drawn latents, so ``rollout(model, x0, initial, r.z)`` reproduces it.
    """
    B, D = x0_features.shape[0], model.config.latent
    eps = torch.randn(B, steps, D, generator=generator, dtype=x0_features.dtype) * temperature
    feats, contact, plane, nll, zs = _chain(model, x0_features, None, steps, eps.to(x0_features.device))
    rr, rt, lr, j, g = features_to_world(feats, initial, beta, model.config.fps, model.config.fixed_ground)
    return Rollout(feats, rr, rt, lr, j, contact, plane, nll, zs, g)


def encode_sequence(model: MotionCVAE, features: torch.Tensor) -> torch.Tensor:
    """Posterior means of a feature sequence (B, T+1, F) -> z_mu (B, T, D) (latent initialisation).

    Each z_t = mu_q(x_{t-1}, x_t) from the *true* previous frame (teacher forcing); decoding them in
    a chain reproduces the motion closely over short windows but drifts slowly over long ones.
    """
    mu, _ = model.posterior(features[:, :-1], features[:, 1:])
    return mu


@torch.no_grad()
def encode_tracking(model: MotionCVAE, x0_features: torch.Tensor, initial: ego.InitialState,
                    target_features: torch.Tensor, target_root_rot: torch.Tensor,
                    target_root_trans: torch.Tensor) -> torch.Tensor:
    """Latents (B, T, D) whose decoder chain *tracks* a target motion (initialisation of the estimator).

    :func:`encode_sequence` conditions every posterior on the true previous frame; chaining those
    latents drifts (the yaw rate and root velocity errors integrate: ~0.5-0.9 m over 1.5 s on the
    shipped model). Here each z_t = mu_q(x^_{t-1}, x*_t) is taken against the *decoded* previous state
    x^_{t-1}, and the target's yaw rate and root velocity are re-expressed relative to where the chain
    actually is (its integrated heading and root position), so the chain is steered back onto the
    target instead of accumulating its error.

    target_features (B, T, F) egocentric features of target frames 1..T; target_root_rot (B, T, 3, 3),
    target_root_trans (B, T, 3) their absolute root poses; x0/initial as for :func:`rollout`. For a
    fixed_ground model the height is tracked absolutely (its z slot) and only x, y are steered.
    """
    fixed = bool(model.config.fixed_ground)
    S = ego.FEATURE_SLICES
    fps = model.config.fps
    x = x0_features
    heading = ego.heading_angle(initial.root_rot)
    root = initial.root_trans
    h_tgt = ego.heading_angle(target_root_rot)  # (B, T)
    zs = []
    for t in range(target_features.shape[1]):
        tgt = target_features[:, t].clone()
        dphi = ego._wrap(h_tgt[:, t] - heading) * fps
        tgt[:, S["dphi"]] = dphi[:, None]
        vel = ego.rotate_z(-heading, target_root_trans[:, t] - root) * fps
        if fixed:  # HuMoR ground: the z slot is the absolute root height, not a velocity
            vel = torch.cat([vel[:, :2], target_root_trans[:, t, 2:3]], -1)
        tgt[:, S["trans_vel"]] = vel
        mu, _ = model.posterior(x, tgt)
        zs.append(mu)
        x, _, _ = model.decode(x, mu)
        # integrate the decoded step exactly as Phi' does
        dec = x[:, S["trans_vel"]]
        if fixed:
            step = ego.rotate_z(heading, torch.cat([dec[:, :2], torch.zeros_like(dec[:, 2:])], -1)) / fps
            root = torch.cat([(root + step)[:, :2], dec[:, 2:3]], -1)
        else:
            root = root + ego.rotate_z(heading, dec) / fps
        heading = heading + x[:, S["dphi"]][:, 0] / fps
    return torch.stack(zs, 1)


def load_pretrained(path: Optional[str | Path] = None, fixed_ground: bool = False) -> MotionCVAE:
    """The shipped weights on CPU in eval mode, float32. Deterministic.

    Default file: ``cvae/weights/cvae.pt`` (z-traversal), or ``cvae_fixed_ground.pt`` with
    ``fixed_ground`` (the HuMoR-ground ablation of thesis table 5.1)."""
    if path is not None:
        p = Path(path)
    else:
        p = FIXED_GROUND_WEIGHTS if fixed_ground else DEFAULT_WEIGHTS
    if not p.exists():
        flag = " --fixed-ground" if fixed_ground else ""
        raise FileNotFoundError(f"{p} missing: train with `gm-train-cvae --data <corpus> --out <dir>{flag}`")
    return MotionCVAE.load(p, map_location="cpu").float().eval()


__all__ = ["Rollout", "rollout", "sample_prior", "encode_sequence", "encode_tracking", "load_pretrained", "features_to_world"]
