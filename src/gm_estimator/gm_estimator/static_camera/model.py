"""The one-shot static-camera regressor of thesis 4.4.1 (TCNN + repeated global max-pooling).

Per frame t the network sees a 32-tap temporal neighbourhood of keypoint features (taps
``t + (k - 16) * frame_step``, k = 0..31; ``frame_step = 3`` at 30 fps spans 3.2 s, the thesis'
32 frames at 10 fps). Every tap is embedded by one shared linear layer; five 1D convolutions (kernel 2,
stride 2) reduce the 32 embeddings to one vector, to which a linear skip of the centre frame's embedding
is added (without it the centre frame's pose had to squeeze through five mixing layers: measured 124 vs
164 mm MPJPE after 1000 steps; an addition to the thesis' TCNN). Then,
three times: max-pool a projection of the per-frame hidden units over **the whole sequence**
(PointNet-style, so every frame sees sequence-level information and any length works), concatenate
it to every frame's units and apply a fully connected layer (residual, layer-normed). The last layer
regresses, per frame, the *raw* output (denormalised by stored target statistics; layout ``RAW_*``):

* pose: the 24 joint positions relative to the pelvis, in camera axes [m] (positions, not
  rotations: the estimator needs joint positions, the BlazePose input carries no twist about the
  bones, and the loss is then directly MPJPE-like; README "Substitutions");
* the pelvis as a camera ray and a depth: its image position ((u - W/2) / H, (v - H/2) / H) and the log
  of its depth z_cam [log m] (the thesis' height-normalised translation T, in the camera frame);
* the camera view V = (pitch [deg], roll [deg], camera height [m], vertical FoV [deg]) (the same
  target in every frame; aggregated over frames at inference).

:func:`decode` turns that into the ground-camera frame G (the "G form", layout ``SL_*``): pose and
pelvis rotated by the view's R_wc, the pelvis ray scaled by the FoV, the camera height added. The loss
(:func:`regression_loss`) is taken on the G form, i.e. on the quantities of thesis eq. 4.5.
Deviation from the thesis, which regresses T in G directly: with a small model and one CPU hour, the
pinhole decoding lets the network spend its capacity on depth and camera (the pelvis' image position
and the log depth are nearly linear in the input features). Body shape beta is not regressed (it is
implicit in the joint positions).

Two evaluation paths with the same weights: :meth:`StaticCameraNet.forward_windows` on sampled
neighbourhoods (training; the pooling runs over the K sampled windows of a sequence, thesis:
"a fixed number of temporal neighbourhoods") and :meth:`StaticCameraNet.forward_sequence` on whole
sequences (inference, one shot): the strided convolutions become dilated ones (dilation
``frame_step * 2**l``) over the zero-padded sequence, which computes exactly the windowed result for
every frame at once. Frames without a detection and taps outside the sequence have all-zero features.

Ablations (config flags): ``temporal_conv=False`` replaces the TCNN by an FC layer on the centre frame's
embedding (no temporal convolutions); ``global_pool=False`` drops the pooling; ``mean_pool=True`` adds a
mean next to the max (not used by the shipped model). The "only FC" model
of table 4.2 is both off (``StaticCameraConfig.only_fc()``): fully connected layers on single frames.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from pathlib import Path

import torch
import torch.nn as nn
import torch.nn.functional as F

from ..body.topology import NUM_BLAZEPOSE, NUM_JOINTS

NUM_VIEW = 4
"""View components: pitch [deg], roll [deg], camera height [m], vertical FoV [deg]."""
POSE_DIM = NUM_JOINTS * 3
OUT_DIM = POSE_DIM + 3 + NUM_VIEW
# G form (targets, decoded outputs): pelvis-relative joints in G, pelvis in G [m], view.
SL_POSE = slice(0, POSE_DIM)
SL_ROOT = slice(POSE_DIM, POSE_DIM + 3)
SL_VIEW = slice(POSE_DIM + 3, OUT_DIM)
# Raw form (network output): pelvis-relative joints in camera axes, pelvis image position, log depth, view.
RAW_POSE = SL_POSE
RAW_UV = slice(POSE_DIM, POSE_DIM + 2)
RAW_LOGDEPTH = POSE_DIM + 2
RAW_VIEW = SL_VIEW
MIN_DEPTH_M = 0.05
"""Depths are clamped to at least this before the log (targets only; detected pelvises are in front)."""
VFOV_CLAMP_DEG = (5.0, 160.0)
"""Predicted vertical FoVs are clamped to this range before decoding (keeps tan finite)."""
VIEW_NAMES = ("pitch_deg", "roll_deg", "height_m", "vfov_deg")
FEATURE_DIM = NUM_BLAZEPOSE * 2 + NUM_BLAZEPOSE + NUM_BLAZEPOSE * 2 + 2 + 1 + 1 + 1
"""Per-frame input: keypoints (66), confidences (33), keypoints about their centre / spread (66),
centre (2), log spread (1), detected flag (1), image aspect W/H (1)."""
MIN_TARGET_STD = 1e-2
"""Floor of the output normalisation's spreads (the pelvis row of the relative pose is constant 0)."""
MIN_SPREAD = 1e-3
"""Lower bound of the keypoint spread (image-height units) before its log is taken."""

# Loss weights. Thesis 4.5.2: l_theta = 1000, l_beta = 10, l_T = 100 per m, l_V = 1, trained to convergence on
# 70k sequences. Our pose is joint positions (no beta): l_pose = 500 per metre of mean per-joint L1 error.
# With one CPU hour, l_V = 1 left the camera terms ~2 % of the gradient (weight x output spread) and they barely
# trained (measured: the roll error stayed at its prior level, 4.2 deg, after 8 min), so l_V = 10; V is
# compared in degrees and centimetres, so 1 deg of FoV / pitch / roll costs like 1 cm of camera height.
W_POSE_PER_M = 500.0
W_ROOT_PER_M = 100.0
W_VIEW = 10.0
VIEW_LOSS_UNITS = (1.0, 1.0, 100.0, 1.0)
"""Multipliers taking (deg, deg, m, deg) to the loss units (deg, deg, cm, deg)."""


@dataclass
class StaticCameraConfig:
    window: int = 32
    """Taps per temporal neighbourhood (a power of two: log2(window) conv layers)."""
    frame_step: int = 3
    """Frames between taps (30 fps input; 3 = the thesis' 10 fps)."""
    conv_channels: int = 128
    hidden: int = 256
    pooled: int = 128
    blocks: int = 3
    temporal_conv: bool = True
    global_pool: bool = True
    mean_pool: bool = False
    """Also concatenate the masked *mean* of the pooled projection (an extension of the thesis' max-pooling)."""

    @classmethod
    def only_fc(cls, **kw) -> "StaticCameraConfig":
        """Table 4.2's "only FC": no temporal convolutions, no global pooling."""
        return cls(temporal_conv=False, global_pool=False, **kw)

    @property
    def conv_layers(self) -> int:
        n = int(round(math.log2(self.window)))
        if 2 ** n != self.window:
            raise ValueError(f"window must be a power of two, got {self.window}")
        return n

    @property
    def tap_offsets(self) -> torch.Tensor:
        """(window,) frame offsets of the taps from the centre frame."""
        return (torch.arange(self.window) - self.window // 2) * self.frame_step

    @property
    def name(self) -> str:
        if self.temporal_conv and self.global_pool:
            return "TCNN + global pooling"
        if not self.temporal_conv and not self.global_pool:
            return "only FC"
        return "TCNN, no pooling" if self.temporal_conv else "FC + global pooling"


def rotation_from_view_t(pitch_deg: torch.Tensor, roll_deg: torch.Tensor) -> torch.Tensor:
    """Torch version of :func:`.view.rotation_from_view`: (...) degrees -> (..., 3, 3) R_wc."""
    p, r = torch.deg2rad(pitch_deg), torch.deg2rad(roll_deg)
    cp, sp, cr, sr = p.cos(), p.sin(), r.cos(), r.sin()
    z, o = torch.zeros_like(p), torch.ones_like(p)
    # R_LEVEL @ Rx(-p) @ Rz(r), multiplied out.
    rows = [torch.stack([cr, -sr, z], -1),
            torch.stack([-sp * sr, -sp * cr, cp], -1),
            torch.stack([-cp * sr, -cp * cr, -sp], -1)]
    return torch.stack(rows, -2)


def _ray_scale(vfov_deg: torch.Tensor) -> torch.Tensor:
    """1 / f_unit = 2 tan(vfov / 2): image-height units per unit of x/z."""
    return 2.0 * torch.tan(torch.deg2rad(vfov_deg.clamp(*VFOV_CLAMP_DEG)) / 2.0)


def decode(raw: torch.Tensor, view: torch.Tensor | None = None) -> torch.Tensor:
    """Raw network output (..., OUT_DIM) -> G form (..., OUT_DIM) (module docstring).

    view: (..., 4) or (4,) a view to decode with instead of the per-frame one (inference: the
    sequence's aggregated view); it is also what the G form's view part holds then.
    """
    v = raw[..., RAW_VIEW] if view is None else torch.as_tensor(view, dtype=raw.dtype).expand(raw[..., RAW_VIEW].shape)
    R = rotation_from_view_t(v[..., 0], v[..., 1])
    pose_c = raw[..., RAW_POSE].reshape(*raw.shape[:-1], NUM_JOINTS, 3)
    k = _ray_scale(v[..., 3])
    uv = raw[..., RAW_UV]
    ray = torch.stack([uv[..., 0] * k, uv[..., 1] * k, torch.ones_like(k)], -1)
    root_c = raw[..., RAW_LOGDEPTH].exp()[..., None] * ray
    root = (R @ root_c[..., None])[..., 0]
    root = torch.cat([root[..., :2], root[..., 2:] + v[..., 2:3]], -1)
    pose = pose_c @ R.transpose(-1, -2)
    return torch.cat([pose.flatten(-2), root, v], -1)


def encode(target: torch.Tensor) -> torch.Tensor:
    """Inverse of :func:`decode`: G form (..., OUT_DIM) -> raw form (for the output statistics)."""
    v = target[..., SL_VIEW]
    R = rotation_from_view_t(v[..., 0], v[..., 1])
    pose = target[..., SL_POSE].reshape(*target.shape[:-1], NUM_JOINTS, 3)
    root = target[..., SL_ROOT].clone()
    root[..., 2] = root[..., 2] - v[..., 2]
    root_c = (R.transpose(-1, -2) @ root[..., None])[..., 0]
    z = root_c[..., 2].clamp_min(MIN_DEPTH_M)
    uv = root_c[..., :2] / z[..., None] / _ray_scale(v[..., 3])[..., None]
    return torch.cat([(pose @ R).flatten(-2), uv, z.log()[..., None], v], -1)


def frame_features(x: torch.Tensor, aspect: torch.Tensor | float) -> torch.Tensor:
    """Per-frame network input.

    x (..., 33, 3): ((u - W/2) / H, (v - H/2) / H, confidence) per landmark (data.normalise_keypoints),
    zeros for missing landmarks; aspect: W / H, scalar or (...). Returns (..., FEATURE_DIM); all zeros
    for a frame without any confident landmark (= a frame without detection = padding).
    """
    c = x[..., 2]
    xy = x[..., :2]
    m = (c > 0).to(x.dtype)
    wsum = c.sum(-1, keepdim=True)
    det = (wsum > 0).to(x.dtype)
    wn = c / wsum.clamp_min(1e-9)
    centre = (wn[..., None] * xy).sum(-2)
    d = xy - centre[..., None, :]
    spread = ((wn * (d ** 2).sum(-1)).sum(-1, keepdim=True)).sqrt().clamp_min(MIN_SPREAD)
    rel = d / spread[..., None] * m[..., None]
    asp = torch.as_tensor(aspect, dtype=x.dtype, device=x.device).expand(c.shape[:-1])[..., None]
    f = torch.cat([(xy * m[..., None]).flatten(-2), c, rel.flatten(-2), centre, spread.log(), det, asp], -1)
    return f * det


class StaticCameraNet(nn.Module):
    """Module docstring. Buffers ``target_mean`` / ``target_std`` (OUT_DIM,) denormalise the output."""

    def __init__(self, config: StaticCameraConfig = StaticCameraConfig()):
        super().__init__()
        self.config = cfg = config
        C, H = cfg.conv_channels, cfg.hidden
        self.embed = nn.Linear(FEATURE_DIM, C)
        if cfg.temporal_conv:
            self.convs = nn.ModuleList(nn.Conv1d(C, C, kernel_size=2) for _ in range(cfg.conv_layers))
            self.skip = nn.Linear(C, C)
        else:
            self.frame_fc = nn.Sequential(nn.Linear(C, C), nn.GELU())
        self.inp = nn.Linear(C, H)
        P = cfg.pooled * (1 + int(cfg.mean_pool)) if cfg.global_pool else 0
        if cfg.global_pool:
            self.pool_proj = nn.ModuleList(nn.Linear(H, cfg.pooled) for _ in range(cfg.blocks))
        self.norms = nn.ModuleList(nn.LayerNorm(H + P) for _ in range(cfg.blocks))
        self.fcs = nn.ModuleList(nn.Linear(H + P, H) for _ in range(cfg.blocks))
        self.out = nn.Linear(H, OUT_DIM)
        self.register_buffer("target_mean", torch.zeros(OUT_DIM))
        self.register_buffer("target_std", torch.ones(OUT_DIM))

    def set_target_stats(self, targets: torch.Tensor) -> None:
        """targets (N, OUT_DIM) in the G form -> normalisation of the raw output (std floored for constant parts)."""
        raw = encode(targets)
        self.target_mean.copy_(raw.mean(0))
        self.target_std.copy_(raw.std(0).clamp_min(MIN_TARGET_STD))

    # ------------------------------------------------------------------------------ trunk
    def _head(self, h: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        """h (B, N, C) per-frame temporal features, mask (B, N) bool frames that pool -> (B, N, OUT_DIM)."""
        h = F.gelu(self.inp(h))
        for i in range(self.config.blocks):
            z = h
            if self.config.global_pool:
                q = F.gelu(self.pool_proj[i](h))
                g = q.masked_fill(~mask[..., None], float("-inf")).amax(1, keepdim=True)
                g = torch.where(torch.isfinite(g), g, torch.zeros_like(g))
                if self.config.mean_pool:
                    w = mask[..., None].to(q.dtype)
                    g = torch.cat([g, (q * w).sum(1, keepdim=True) / w.sum(1, keepdim=True).clamp_min(1.0)], -1)
                z = torch.cat([h, g.expand(-1, h.shape[1], -1)], -1)
            h = h + F.gelu(self.fcs[i](self.norms[i](z)))
        return self.out(h) * self.target_std + self.target_mean

    def forward_windows(self, feat: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
        """feat (B, K, window, FEATURE_DIM): K neighbourhoods of each of B sequences (taps at
        config.tap_offsets around each centre frame; zeros outside the sequence). mask (B, K) bool:
        the windows that take part in the pooling (default all). Returns (B, K, OUT_DIM): the raw outputs
        of the K centre frames (:func:`decode` them)."""
        B, K, W, Fd = feat.shape
        if W != self.config.window:
            raise ValueError(f"expected {self.config.window} taps, got {W}")
        if self.config.temporal_conv:
            e = F.gelu(self.embed(feat))
            h = e.reshape(B * K, W, -1).transpose(1, 2)
            for conv in self.convs:
                h = F.gelu(F.conv1d(h, conv.weight, conv.bias, stride=2))
            h = h[..., 0].reshape(B, K, -1) + self.skip(e[:, :, W // 2])
        else:
            h = self.frame_fc(F.gelu(self.embed(feat[:, :, W // 2])))
        if mask is None:
            mask = torch.ones(B, K, dtype=torch.bool, device=feat.device)
        return self._head(h, mask)

    def forward_sequence(self, feat: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
        """feat (B, T, FEATURE_DIM) whole sequences (frame_features of every frame), mask (B, T) bool
        frames that take part in the pooling (default: frames with a detection). -> (B, T, OUT_DIM) raw."""
        cfg = self.config
        if mask is None:
            mask = feat.abs().sum(-1) > 0
        # Padding frames must embed like the windowed path's zero taps: embed first, then zero them.
        e = F.gelu(self.embed(feat))
        if cfg.temporal_conv:
            pad0 = F.gelu(self.embed.bias)[None, :, None]
            left, right = cfg.window // 2 * cfg.frame_step, (cfg.window // 2 - 1) * cfg.frame_step
            h = torch.cat([pad0.expand(e.shape[0], -1, left), e.transpose(1, 2), pad0.expand(e.shape[0], -1, right)], 2)
            for i, conv in enumerate(self.convs):
                h = F.gelu(F.conv1d(h, conv.weight, conv.bias, dilation=cfg.frame_step * 2 ** i))
            h = h.transpose(1, 2) + self.skip(e)
        else:
            h = self.frame_fc(e)
        return self._head(h, mask)

    # ------------------------------------------------------------------------------ io
    def num_parameters(self) -> int:
        return sum(p.numel() for p in self.parameters())

    def save(self, path: str | Path, meta: dict | None = None) -> None:
        torch.save({"config": asdict(self.config), "state_dict": self.state_dict(), "meta": meta or {}}, path)

    @classmethod
    def load(cls, path: str | Path, map_location="cpu") -> "StaticCameraNet":
        ck = torch.load(path, map_location=map_location, weights_only=False)
        m = cls(StaticCameraConfig(**ck["config"]))
        m.load_state_dict(ck["state_dict"])
        m.meta = ck.get("meta", {})
        return m.float().eval()


def regression_loss(pred: torch.Tensor, target: torch.Tensor) -> tuple[torch.Tensor, dict]:
    """Weighted L1 (thesis eq. 4.5 without the adversarial term) of (..., OUT_DIM) G forms (pred = decode(raw)).

    pose: mean over joints 1..23 of the L1 norm (xyz) of the pelvis-relative error x W_POSE_PER_M;
    root: L1 norm of the pelvis error x W_ROOT_PER_M; view: L1 norm in (deg, deg, cm, deg) x W_VIEW.
    Means over all leading dims. Returns (loss, parts as floats).
    """
    d = pred - target
    pose = d[..., SL_POSE].reshape(*d.shape[:-1], NUM_JOINTS, 3)[..., 1:, :].abs().sum(-1).mean()
    root = d[..., SL_ROOT].abs().sum(-1).mean()
    units = torch.tensor(VIEW_LOSS_UNITS, dtype=d.dtype, device=d.device)
    view = (d[..., SL_VIEW] * units).abs().sum(-1).mean()
    loss = W_POSE_PER_M * pose + W_ROOT_PER_M * root + W_VIEW * view
    return loss, {"loss": loss.item(), "pose_l1_m": pose.item(), "root_l1_m": root.item(), "view_l1": view.item()}


__all__ = ["StaticCameraConfig", "StaticCameraNet", "frame_features", "regression_loss", "decode", "encode",
           "rotation_from_view_t", "FEATURE_DIM", "OUT_DIM", "SL_POSE", "SL_ROOT", "SL_VIEW", "RAW_POSE", "RAW_UV",
           "RAW_LOGDEPTH", "RAW_VIEW", "VIEW_NAMES", "NUM_VIEW"]
