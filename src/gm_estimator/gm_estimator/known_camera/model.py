"""Generator, body decoding, egocentrization and the two WGAN-GP critics of thesis chapter 3.

**Generator G** (thesis 3.3.2, :class:`UNetGenerator`): a temporal U-Net of 1D convolutions over a window
of per-frame input features (:data:`.data.FEATURE_DIM`, the keypoints as viewing rays of the known
camera). ``N_d`` down-sampling blocks (stride-2 convolution, channels doubled), ``N_k`` keep blocks and
``N_u = N_d`` up-sampling blocks (nearest-neighbour x2, then a convolution halving the channels); the
n-th down block's output is added to the input of the matching up block (the thesis' residual skips);
ReLU after every block but the output layer. Thesis: N_d = 3, N_k = 1, filter length 15, 128 frames at
10 fps, 512 channels after the first down block. Here (one CPU core, 45 minutes): N_d = 3, N_k = 1,
filter length 9, 64 frames at 30 fps, 64 / 128 / 256 channels (:class:`KnownCameraConfig`). As in the
thesis there is no full-resolution path from the input to the output layer.

**Output per frame** (:func:`decode_output` -> :class:`BodyParams`), the thesis' {beta, theta, t}
(eq. 3.1) for our skeleton instead of SMPL:

* root (pelvis) position in G: ``c + exp(log_d) * normalise(r)`` with c = (0, 0, h) the camera centre,
  ``r = centre ray + dr`` and ``log_d = pinhole log distance + dlog_d`` (the bases come from the 2D input,
  :func:`.data.sequence_inputs`; the network outputs the corrections);
* 24 joint rotations as 6D (Zhou et al. 2019): joint 0 = pelvis orientation in G, 1..23 local; starting
  from ``rot6_init`` (the corpus' mean local pose; the pelvis upright, facing the camera);
* shape beta (8) per frame, of the height-normalised shape space (body.skeleton), kept stable over time
  by the thesis' shape term (``c_beta``).

:class:`BodyDecoder` runs the skeleton's forward kinematics (bone lengths fixed by beta, as SMPL's are)
and the BlazePose landmark mapping, giving joints (B, T, 24, 3) and landmarks (B, T, 33, 3) in G.

**Critics** (WGAN-GP, Gulrajani et al. 2017):

* :class:`MotionDiscriminator` (3.3.5): temporal conv net like G with one down, one keep and one up
  block, filter length 9 (thesis: 384 channels; here 128) on egocentrized motion windows at 10 fps
  (:func:`motion_features`, :data:`MOTION_FRAME_STEP`): per frame the yaw rate, the root velocity in the
  previous heading frame, the absolute root height (listing 3.1 ``trans_heights``: the ground is known, so
  is the height above it), the root's pitch/roll, the joints about the pelvis in the heading frame and the
  joint velocities. It scores every frame; a window's score is the mean.
* :class:`PoseDiscriminator` (3.3.6): an MLP with two hidden layers of 512 on the 23 local joint
  rotations of a single frame (6D; the thesis uses axis-angle), the pelvis orientation excluded.

Losses (:func:`reprojection_loss`, :func:`gradient_penalty`, :func:`shape_stability`) are documented
where defined. Signs as eq. 3.8-3.10: the critics minimise D(real) - D(fake) + c_pen R_pen, the
generator minimises D(fake) + c_rep L_rep + c_beta L_beta.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import torch
import torch.nn as nn
import torch.nn.functional as F

from ..body.egocentric import egocentrize
from ..body.keypoints import blazepose_from_skeleton
from ..body.rotations import matrix_to_rot6d, rot6d_to_matrix
from ..body.skeleton import DEFAULT_HEIGHT_M, SkeletonModel
from ..body.topology import NUM_JOINTS
from .data import FEATURE_DIM, FPS, WINDOW

NUM_BETAS = 8
"""Shape coefficients of the skeleton's shape space (body/shape_space.json)."""
ROT6 = 6
OUT_DIM = 3 + 1 + NUM_JOINTS * ROT6 + NUM_BETAS
"""Generator output per frame: root ray correction (3), log distance correction (1), 24 x 6D, beta (8)."""
SL_DIR, SL_LOGD = slice(0, 3), 3
SL_ROT = slice(4, 4 + NUM_JOINTS * ROT6)
SL_BETA = slice(4 + NUM_JOINTS * ROT6, OUT_DIM)
DIR_SCALE = 0.1
"""Root-ray corrections are output x DIR_SCALE: the pelvis is within ~0.1 rad of the landmarks' centre ray."""
HEAD_INIT_SCALE = 0.1
"""The output layer's initial weights are scaled by this, so training starts near the bases / mean pose."""
MIN_DEPTH_M = 0.05
"""Camera-frame depths are clamped to at least this before dividing (landmarks behind the camera)."""
MOTION_FRAME_STEP = 3
"""The motion critic sees every 3rd frame (10 fps, the thesis' rate). At 30 fps the detector's noise dominates
frame-to-frame velocities (3 px at 5 m and f = 1000 px is 1.5 cm, i.e. 0.45 m/s). With a 30 fps critic, G
answered the jitter penalty by moving the person closer to the camera, where the same angular noise is fewer
metres: after 2.2 minutes 27 of 28 validation sequences were too close (distance ratio 0.84-1.01) and the val
translation error had grown from 375 to 780 mm; with the 10 fps critic it stayed at 410-520 mm (measured)."""
MOTION_FEATURE_DIM = 1 + 3 + 1 + ROT6 + (NUM_JOINTS - 1) * 3 + NUM_JOINTS * 3
"""Egocentric motion features per frame (:func:`motion_features`): 152."""
POSE_FEATURE_DIM = (NUM_JOINTS - 1) * ROT6
"""Pose-critic input per frame: 23 local rotations as 6D (138)."""
MIN_FEATURE_STD = 1e-3
"""Floor of the critics' feature normalisation spreads (constant features)."""


@dataclass
class KnownCameraConfig:
    """Sizes of G and the critics (module docstring: thesis values and ours)."""

    window: int = WINDOW
    channels: tuple[int, ...] = (64, 128, 256)
    """Channels after down block 1..N_d (N_d = len(channels))."""
    keep_blocks: int = 1
    kernel: int = 9
    motion_channels: int = 128
    motion_kernel: int = 9
    pose_hidden: int = 512

    def __post_init__(self):
        self.channels = tuple(self.channels)
        if self.kernel % 2 == 0 or self.motion_kernel % 2 == 0:
            raise ValueError("filter lengths must be odd (same-length convolutions)")
        if self.window % (2 ** len(self.channels)) != 0:
            raise ValueError(f"window {self.window} must be divisible by 2^{len(self.channels)}")


def _conv(cin: int, cout: int, k: int, stride: int = 1) -> nn.Conv1d:
    return nn.Conv1d(cin, cout, k, stride=stride, padding=k // 2)


class UNetGenerator(nn.Module):
    """G (module docstring). Buffers: ``feat_mean`` / ``feat_std`` (FEATURE_DIM,) input normalisation
    (statistics of 2D input features only), ``rot6_init`` (24, 6) the start pose."""

    def __init__(self, config: KnownCameraConfig = KnownCameraConfig()):
        super().__init__()
        self.config = cfg = config
        k, C = cfg.kernel, cfg.channels
        self.down = nn.ModuleList(_conv(ci, co, k, 2) for ci, co in zip((FEATURE_DIM,) + C[:-1], C))
        self.keep = nn.ModuleList(_conv(C[-1], C[-1], k) for _ in range(cfg.keep_blocks))
        ups = list(C[::-1][1:])  # channels after up blocks 1..N_d - 1; the last up block is the output layer
        self.up = nn.ModuleList(_conv(ci, co, k) for ci, co in zip(C[::-1], ups))
        self.out = _conv(C[0], OUT_DIM, k)
        with torch.no_grad():
            self.out.weight.mul_(HEAD_INIT_SCALE)
            self.out.bias.zero_()
        self.register_buffer("feat_mean", torch.zeros(FEATURE_DIM))
        self.register_buffer("feat_std", torch.ones(FEATURE_DIM))
        init = torch.zeros(NUM_JOINTS, ROT6)
        init[:, 0] = init[:, 4] = 1.0  # identity
        init[0] = torch.tensor([-1.0, 0.0, 0.0, 0.0, -1.0, 0.0])  # pelvis: Rz(pi), upright facing -y (the camera)
        self.register_buffer("rot6_init", init)

    def set_input_stats(self, features: torch.Tensor) -> None:
        """features (N, FEATURE_DIM) of 2D inputs -> the input normalisation."""
        self.feat_mean.copy_(features.mean(0))
        self.feat_std.copy_(features.std(0).clamp_min(MIN_FEATURE_STD))

    def set_init_pose(self, local_rot: torch.Tensor) -> None:
        """local_rot (N, 24, 3, 3) of real motion -> ``rot6_init`` rows 1..23 = their mean 6D (the pelvis row
        stays upright facing the camera)."""
        self.rot6_init[1:] = matrix_to_rot6d(local_rot[:, 1:]).mean(0)

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        """features (B, T, FEATURE_DIM), T divisible by 2^N_d -> raw output (B, T, OUT_DIM)."""
        B, T, _ = features.shape
        if T % (2 ** len(self.down)) != 0:
            raise ValueError(f"T = {T} must be divisible by {2 ** len(self.down)}")
        x = ((features - self.feat_mean) / self.feat_std).transpose(1, 2)
        skips, h = [], x
        for conv in self.down:
            h = F.relu(conv(h))
            skips.append(h)
        for conv in self.keep:
            h = F.relu(conv(h))
        for i, conv in enumerate(self.up):
            h = F.relu(conv(F.interpolate(h + skips[-1 - i], scale_factor=2.0, mode="nearest")))
        h = self.out(F.interpolate(h + skips[0], scale_factor=2.0, mode="nearest"))
        return h.transpose(1, 2)

    def num_parameters(self) -> int:
        return sum(p.numel() for p in self.parameters())

    def save(self, path: str | Path, meta: dict | None = None) -> None:
        torch.save({"config": asdict(self.config), "state_dict": self.state_dict(), "meta": meta or {}}, path)

    @classmethod
    def load(cls, path: str | Path, map_location="cpu") -> "UNetGenerator":
        ck = torch.load(path, map_location=map_location, weights_only=False)
        m = cls(KnownCameraConfig(**ck["config"]))
        m.load_state_dict(ck["state_dict"])
        m.meta = ck.get("meta", {})
        return m.float().eval()


@dataclass
class BodyParams:
    """Decoded generator output in G: root (B, T, 3) m, local_rot (B, T, 24, 3, 3) ([.., 0] = pelvis
    orientation in G), beta (B, T, 8)."""

    root: torch.Tensor
    local_rot: torch.Tensor
    beta: torch.Tensor


def decode_output(raw: torch.Tensor, base: torch.Tensor, height_m: torch.Tensor,
                  rot6_init: torch.Tensor) -> BodyParams:
    """raw (B, T, OUT_DIM), base (B, T, 4) (:func:`.data.sequence_inputs`), height_m (B,) camera heights,
    rot6_init (24, 6) -> :class:`BodyParams` (module docstring, "Output per frame")."""
    r = base[..., :3] + DIR_SCALE * raw[..., SL_DIR]
    r = r / r.norm(dim=-1, keepdim=True).clamp_min(1e-6)
    dist = torch.exp(base[..., 3] + raw[..., SL_LOGD])
    c = torch.zeros_like(r)
    c[..., 2] = height_m[:, None]
    rot6 = raw[..., SL_ROT].reshape(*raw.shape[:-1], NUM_JOINTS, ROT6) + rot6_init
    return BodyParams(c + dist[..., None] * r, rot6d_to_matrix(rot6), raw[..., SL_BETA])


def blend_params(params: BodyParams) -> torch.Tensor:
    """BodyParams -> (B, T, 3 + 24 * 6 + 8) a linear form (root, 6D, beta) that can be averaged over
    overlapping windows; :func:`unblend_params` turns it back."""
    return torch.cat([params.root, matrix_to_rot6d(params.local_rot).flatten(-2), params.beta], -1)


def unblend_params(x: torch.Tensor) -> BodyParams:
    """Inverse of :func:`blend_params` (6D re-orthonormalised)."""
    rot = rot6d_to_matrix(x[..., 3:3 + NUM_JOINTS * ROT6].reshape(*x.shape[:-1], NUM_JOINTS, ROT6))
    return BodyParams(x[..., :3], rot, x[..., 3 + NUM_JOINTS * ROT6:])


class BodyDecoder(nn.Module):
    """BodyParams -> joints (B, T, 24, 3), global rotations (B, T, 24, 3, 3) and BlazePose landmarks
    (B, T, 33, 3), all in G [m]: the skeleton's FK with a per-frame beta, at the 1.72 m stature."""

    def __init__(self, skeleton: SkeletonModel | None = None):
        super().__init__()
        self.skeleton = skeleton or SkeletonModel()

    def forward(self, p: BodyParams) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        B, T = p.root.shape[:2]
        j, g = self.skeleton.forward_kinematics(p.beta.reshape(B * T, -1),
                                                p.local_rot.reshape(B * T, 1, NUM_JOINTS, 3, 3),
                                                p.root.reshape(B * T, 1, 3))
        j, g = j.reshape(B, T, NUM_JOINTS, 3), g.reshape(B, T, NUM_JOINTS, 3, 3)
        return j, g, blazepose_from_skeleton(j, g, DEFAULT_HEIGHT_M)


# ------------------------------------------------------------------------------------------- losses
def project_normalised(points: torch.Tensor, R_Gc: torch.Tensor, height_m: torch.Tensor) -> torch.Tensor:
    """points (B, T, N, 3) in G, R_Gc (B, 3, 3), height_m (B,) -> (B, T, N, 2) normalised camera
    coordinates (x / z, y / z) of the camera at (0, 0, h); depths clamped to MIN_DEPTH_M."""
    c = torch.zeros(points.shape[0], 3, dtype=points.dtype, device=points.device)
    c[:, 2] = height_m
    p = torch.einsum("btni,bij->btnj", points - c[:, None, None], R_Gc)  # R_Gc^T (p - c)
    return p[..., :2] / p[..., 2:3].clamp_min(MIN_DEPTH_M)


def reprojection_loss(landmarks: torch.Tensor, obs: torch.Tensor, conf: torch.Tensor, R_Gc: torch.Tensor,
                      height_m: torch.Tensor, f_unit: torch.Tensor) -> torch.Tensor:
    """L_rep (thesis eq. 3.7), confidence-weighted: sum_{t,k} c_tk |P(x_tk) - x2d_tk|_1 / sum c_tk.

    landmarks (B, T, 33, 3) in G; obs (B, T, 33, 2) normalised detections; conf (B, T, 33); camera:
    R_Gc (B, 3, 3), height_m (B,), f_unit (B,) = f_px / H. The L1 (|du| + |dv|) is in **image-height
    units** (pixels / H), so the loss means the same for every image size and focal length.
    """
    x = project_normalised(landmarks, R_Gc, height_m)
    r = (x - obs).abs().sum(-1) * f_unit[:, None, None]
    return (r * conf).sum() / conf.sum().clamp_min(1e-6)


def reprojection_px(landmarks: torch.Tensor, obs: torch.Tensor, conf: torch.Tensor, R_Gc: torch.Tensor,
                    height_m: torch.Tensor, f_unit: torch.Tensor, image_height: torch.Tensor) -> torch.Tensor:
    """Per-landmark Euclidean reprojection error [px] (B, T, 33) (a diagnostic; conf > 0 entries count)."""
    x = project_normalised(landmarks, R_Gc, height_m)
    return (x - obs).norm(dim=-1) * (f_unit * image_height)[:, None, None]


def shape_stability(beta: torch.Tensor) -> torch.Tensor:
    """L_beta: mean over frames and coefficients of (beta_t - mean_t beta)^2 (the thesis' c_beta term:
    the body shape of one person must not change within a window). beta (B, T, K)."""
    return ((beta - beta.mean(1, keepdim=True)) ** 2).mean()


def motion_features(local_rot: torch.Tensor, root: torch.Tensor, joints: torch.Tensor,
                    step: int = MOTION_FRAME_STEP, offset: int = 0) -> torch.Tensor:
    """Egocentrization Phi (thesis 3.3.3; :func:`gm_estimator.body.egocentric.egocentrize`) -> critic input.

    local_rot (B, T, 24, 3, 3), root (B, T, 3) m, joints (B, T, 24, 3) m, world z up, ground z = 0, 30 fps;
    every ``step``-th frame from ``offset`` is used (:data:`MOTION_FRAME_STEP`). Returns (B, N - 1,
    MOTION_FEATURE_DIM) for the N used frames: [yaw rate rad/s (1), root velocity in the previous heading
    frame m/s (3), root height m (1), root pitch/roll 6D (6), joints 1..23 - pelvis in the heading frame
    m (69), joint velocities in the previous heading frame m/s (72)]. Invariant to yaw and ground position.
    """
    sl = slice(offset, None, step)
    local_rot, root, joints = local_rot[:, sl], root[:, sl], joints[:, sl]
    ego = egocentrize(local_rot[..., 0, :, :], root, local_rot, joints, fps=FPS / step, accum_dtype=None)
    return torch.cat([ego.dphi[..., None], ego.trans_vel, ego.root_height[..., None], matrix_to_rot6d(ego.root_pr),
                      ego.joints_rel.flatten(-2), ego.joint_vel.flatten(-2)], -1)


def pose_features(local_rot: torch.Tensor) -> torch.Tensor:
    """local_rot (..., 24, 3, 3) -> (..., 138) the 23 local rotations as 6D (the pelvis' is excluded, 3.3.6)."""
    return matrix_to_rot6d(local_rot[..., 1:, :, :]).flatten(-2)


class _Normalised(nn.Module):
    """Feature normalisation by buffers ``mean`` / ``std`` (set from real data)."""

    def __init__(self, dim: int):
        super().__init__()
        self.register_buffer("mean", torch.zeros(dim))
        self.register_buffer("std", torch.ones(dim))

    def set_stats(self, x: torch.Tensor) -> None:
        x = x.reshape(-1, x.shape[-1])
        self.mean.copy_(x.mean(0))
        self.std.copy_(x.std(0).clamp_min(MIN_FEATURE_STD))

    def normalise(self, x: torch.Tensor) -> torch.Tensor:
        return (x - self.mean) / self.std


class MotionDiscriminator(_Normalised):
    """D_Motion (module docstring). forward: (B, T', MOTION_FEATURE_DIM) -> (B,) window scores (mean of the
    per-frame scores)."""

    def __init__(self, config: KnownCameraConfig = KnownCameraConfig()):
        super().__init__(MOTION_FEATURE_DIM)
        C, k = config.motion_channels, config.motion_kernel
        self.down = _conv(MOTION_FEATURE_DIM, C, k, 2)
        self.keep = _conv(C, C, k)
        self.up = _conv(C, C // 2, k)
        self.skip = nn.Conv1d(MOTION_FEATURE_DIM, C // 2, 1)
        self.head = nn.Conv1d(C // 2, 1, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        T = x.shape[1]
        h0 = self.normalise(x).transpose(1, 2)
        h0 = F.pad(h0, (0, T % 2))
        h = F.relu(self.down(h0))
        h = F.relu(self.keep(h))
        h = F.relu(self.up(F.interpolate(h, scale_factor=2.0, mode="nearest")) + self.skip(h0))
        return self.head(h)[:, 0, :T].mean(-1)


class PoseDiscriminator(_Normalised):
    """D_Pose (module docstring). forward: (N, POSE_FEATURE_DIM) -> (N,) scores."""

    def __init__(self, config: KnownCameraConfig = KnownCameraConfig()):
        super().__init__(POSE_FEATURE_DIM)
        H = config.pose_hidden
        self.net = nn.Sequential(nn.Linear(POSE_FEATURE_DIM, H), nn.ReLU(), nn.Linear(H, H), nn.ReLU(), nn.Linear(H, 1))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(self.normalise(x))[..., 0]


def gradient_penalty(critic: nn.Module, real: torch.Tensor, fake: torch.Tensor,
                     generator: torch.Generator | None = None) -> torch.Tensor:
    """R_pen of WGAN-GP: E[(|grad_x D(x)|_2 - 1)^2] at random points x between real and fake samples
    (same shape (N, ...); one interpolation weight per sample). fake must be detached."""
    eps = torch.rand((real.shape[0],) + (1,) * (real.dim() - 1), generator=generator, dtype=real.dtype)
    x = (eps * real + (1.0 - eps) * fake).requires_grad_(True)
    g, = torch.autograd.grad(critic(x).sum(), x, create_graph=True)
    return ((g.flatten(1).norm(dim=1) - 1.0) ** 2).mean()


__all__ = ["KnownCameraConfig", "UNetGenerator", "BodyParams", "BodyDecoder", "decode_output", "blend_params",
           "unblend_params", "MotionDiscriminator", "PoseDiscriminator", "motion_features", "pose_features",
           "reprojection_loss", "reprojection_px", "shape_stability", "gradient_penalty", "project_normalised",
           "OUT_DIM", "MOTION_FEATURE_DIM", "MOTION_FRAME_STEP", "POSE_FEATURE_DIM", "NUM_BETAS"]
