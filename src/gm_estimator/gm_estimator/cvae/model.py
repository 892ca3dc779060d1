"""HuMoR-style conditional VAE over egocentric state features (thesis 5.4, Rempe et al. 2021).

State x_t = ``egocentric.to_features`` of frame t, F = 289 floats (yaw rate, root velocity in the
previous heading frame, root pitch/roll 6D, 23 local rotations 6D, root-relative joints, joint
velocities; see ``body/egocentric.py``).

* encoder / posterior  q(z_t | x_{t-1}, x_t) = N(mu_q, sigma_q)
* learned conditional prior  p(z_t | x_{t-1}) = N(mu_p, sigma_p)   (HuMoR; not N(0, I))
* decoder  d(x_{t-1}, z_t) -> x_t as a *residual*: x_t = x_{t-1} + delta_mean + delta_std * net(...)
  (HuMoR predicts the change of state; a zero output continues the mean change, which keeps long
  rollouts smooth), plus logits for the two foot contacts (left, right) and the step-plane label S_t.
* ``state_head(x_t)``: the same 3 logits from a state alone, for frame 0 of a rollout, which has no
  decoder step.

Sizes (``CVAEConfig``): latent 48 (HuMoR's size; the thesis uses 24 -- 48 keeps the one-step
reconstruction under 1 cm, and the latent count costs nothing in the estimator's optimiser), encoder
and prior 2 x 256, decoder 3 x 384 with z re-injected at every layer (HuMoR's decoder does the same so
that the latent is not washed out by the state). At batch 1 a decoder step is ~10 small matmuls, so a
rollout + backward + Adam step through autograd is dominated by per-op overhead, not by width; 384 was
the largest width that did not slow training on the 2-core machine noticeably. The estimator, whose
decoder is frozen, runs the chain as one autograd node with a hand-written backward
(``fused_chain.py``; both timed by ``bench/cvae/bench_rollout.py``).

All inputs are normalised with per-feature mean/std of the training set, stored as buffers with the
weights (``feat_mean``, ``feat_std``, ``delta_mean``, ``delta_std``).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
from torch import nn

from ..body.egocentric import FEATURE_SIZE, FEATURE_SLICES
from ..body.rotations import orthonormalize_rot6d

NUM_CONTACTS = 2  # left, right foot
STD_FLOOR = 1e-3
"""Lower bound of a normalisation std (feature units: rad, m, m/s): constant features (e.g. a 6D
component that never moves) would otherwise blow up tiny numerical noise."""
LOGVAR_RANGE = (-12.0, 6.0)  # clamp of predicted log-variances, keeps exp() finite in long rollouts


@dataclass
class CVAEConfig:
    feature_size: int = FEATURE_SIZE
    latent: int = 48
    enc_hidden: int = 256
    enc_layers: int = 2
    dec_hidden: int = 384
    dec_layers: int = 3
    fps: float = 30.0
    fixed_ground: bool = False  # trained on the z-traversal features (False) or the HuMoR variant


def _mlp(inp: int, hidden: int, layers: int, out: int) -> nn.Sequential:
    mods, d = [], inp
    for _ in range(layers):
        mods += [nn.Linear(d, hidden), nn.GELU()]
        d = hidden
    mods.append(nn.Linear(d, out))
    return nn.Sequential(*mods)


class _SkipDecoder(nn.Module):
    """MLP whose every layer sees [h, z] (HuMoR's latent skip connections)."""

    def __init__(self, x_dim: int, z_dim: int, hidden: int, layers: int, out: int):
        super().__init__()
        self.inp = nn.Linear(x_dim + z_dim, hidden)
        self.hidden = nn.ModuleList([nn.Linear(hidden + z_dim, hidden) for _ in range(layers - 1)])
        self.out = nn.Linear(hidden + z_dim, out)
        self.act = nn.GELU()

    def forward(self, x: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        h = self.act(self.inp(torch.cat([x, z], -1)))
        for lin in self.hidden:
            h = self.act(lin(torch.cat([h, z], -1)))
        return self.out(torch.cat([h, z], -1))


# The root's and the joints' 6D rotations lie side by side in the features: one slot of 24 rotations.
ROT_SPAN = slice(FEATURE_SLICES["root_pr"].start, FEATURE_SLICES["local_rot"].stop)
assert FEATURE_SLICES["root_pr"].stop == FEATURE_SLICES["local_rot"].start


def orthonormalize_features(x: torch.Tensor) -> torch.Tensor:
    """Project the 6D rotation slots of features (..., F) onto valid rotations (Gram-Schmidt).

    Applied to every decoded state before it conditions the next step, so a rollout never feeds
    the network a non-rotation (errors would otherwise compound over hundreds of steps).
    """
    r6 = x[..., ROT_SPAN].reshape(*x.shape[:-1], -1, 6)
    return torch.cat([x[..., :ROT_SPAN.start], orthonormalize_rot6d(r6).flatten(-2), x[..., ROT_SPAN.stop:]], -1)


class MotionCVAE(nn.Module):
    """The motion prior. All methods take raw (un-normalised) features; shapes (..., F)."""

    def __init__(self, config: CVAEConfig | None = None):
        super().__init__()
        self.config = c = config or CVAEConfig()
        F, D = c.feature_size, c.latent
        self.register_buffer("feat_mean", torch.zeros(F))
        self.register_buffer("feat_std", torch.ones(F))
        self.register_buffer("delta_mean", torch.zeros(F))
        self.register_buffer("delta_std", torch.ones(F))
        self.encoder = _mlp(2 * F, c.enc_hidden, c.enc_layers, 2 * D)
        self.prior_net = _mlp(F, c.enc_hidden, c.enc_layers, 2 * D)
        self.decoder = _SkipDecoder(F, D, c.dec_hidden, c.dec_layers, F + NUM_CONTACTS + 1)
        self.state_net = _mlp(F, 128, 1, NUM_CONTACTS + 1)
        # Start the residual at "continue the mean change": zero output layer.
        nn.init.zeros_(self.decoder.out.weight)
        nn.init.zeros_(self.decoder.out.bias)

    # -------------------------------------------------------------------- normalisation
    def set_normalization(self, feats: torch.Tensor, deltas: torch.Tensor) -> None:
        """Set stats from (N, F) training features and (N, F) one-step changes x_t - x_{t-1}."""
        self.feat_mean.copy_(feats.mean(0))
        self.feat_std.copy_(feats.std(0).clamp_min(STD_FLOOR))
        self.delta_mean.copy_(deltas.mean(0))
        self.delta_std.copy_(deltas.std(0).clamp_min(STD_FLOOR))

    def normalize(self, x: torch.Tensor) -> torch.Tensor:
        return (x - self.feat_mean) / self.feat_std

    # -------------------------------------------------------------------- distributions
    @staticmethod
    def _split(h: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        mu, logvar = h.chunk(2, dim=-1)
        return mu, logvar.clamp(*LOGVAR_RANGE)

    def posterior(self, x_prev: torch.Tensor, x_cur: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """q(z | x_{t-1}, x_t): (..., F) x2 -> mu, logvar (..., D)."""
        return self._split(self.encoder(torch.cat([self.normalize(x_prev), self.normalize(x_cur)], -1)))

    def prior(self, x_prev: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """p(z | x_{t-1}): (..., F) -> mu, logvar (..., D)."""
        return self._split(self.prior_net(self.normalize(x_prev)))

    def decode(self, x_prev: torch.Tensor, z: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """d(x_{t-1}, z_t): -> x_t (..., F) (rotations orthonormalised), contact logits (..., 2),
        step-plane logit (...)."""
        out = self.decoder(self.normalize(x_prev), z)
        F = self.config.feature_size
        x = x_prev + self.delta_mean + self.delta_std * out[..., :F]
        return orthonormalize_features(x), out[..., F:F + NUM_CONTACTS], out[..., F + NUM_CONTACTS]

    def state_head(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Contact logits (..., 2) and step-plane logit (...) from a state alone (frame 0)."""
        out = self.state_net(self.normalize(x))
        return out[..., :NUM_CONTACTS], out[..., NUM_CONTACTS]

    # -------------------------------------------------------------------- io
    def save(self, path) -> None:
        torch.save({"config": asdict(self.config), "state_dict": self.state_dict()}, path)

    @classmethod
    def load(cls, path, map_location="cpu") -> "MotionCVAE":
        ck = torch.load(path, map_location=map_location, weights_only=False)
        m = cls(CVAEConfig(**ck["config"]))
        m.load_state_dict(ck["state_dict"])
        return m.eval()


def gaussian_nll(z: torch.Tensor, mu: torch.Tensor, logvar: torch.Tensor) -> torch.Tensor:
    """-log N(z; mu, exp(logvar)) summed over the last dim (nats). (..., D) -> (...)."""
    return 0.5 * (((z - mu) ** 2) * torch.exp(-logvar) + logvar + 1.8378770664093453).sum(-1)


def kl_gaussians(mu_q, logvar_q, mu_p, logvar_p) -> torch.Tensor:
    """KL(q || p) of diagonal gaussians, summed over the last dim (nats). (..., D) -> (...)."""
    return 0.5 * (logvar_p - logvar_q + (torch.exp(logvar_q) + (mu_q - mu_p) ** 2) * torch.exp(-logvar_p)
                  - 1.0).sum(-1)
