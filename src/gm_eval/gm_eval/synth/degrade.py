"""Realistic handheld-video degradations of rendered frames, deterministic for a seed.

Each is a flag in DegradeConfig, on by default at a realistic level:
* motion blur from the camera's own motion: a line kernel along the image motion of the
  image centre between the previous and the current frame, over the exposure time;
* exposure changes: a slow drift plus occasional auto-exposure steps that settle back;
* low-texture stretches: some stretches of frames lose most of their contrast (as when the
  camera sweeps past a plain wall or is blinded), on top of the scene's plain wall section;
* sensor noise: shot noise (variance proportional to the signal) plus read noise;
* JPEG compression (quality ~85), as a GoPro's encoder leaves blocks and ringing.

Per-frame schedules (exposure, low-texture stretches) are drawn once for the whole clip
at construction, so frame k looks the same however and in whatever order it is processed.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.ndimage import gaussian_filter1d


@dataclass(frozen=True)
class DegradeConfig:
    """Flags and levels. Times in seconds, exposure in stops (log2 of gain)."""

    motion_blur: bool = True
    exposure_fraction: float = 0.5
    """Shutter open for this fraction of the frame period (GoPro in daylight: 1/60-1/120 s at 30 fps)."""
    max_blur_px: float = 40.0

    exposure: bool = True
    exposure_drift_stops: float = 0.15
    """Std of the slow exposure drift."""
    exposure_drift_s: float = 3.0
    exposure_step_rate_hz: float = 0.1
    """Mean rate of auto-exposure steps."""
    exposure_step_stops: float = 0.3
    exposure_step_settle_s: float = 1.0

    low_texture: bool = True
    low_texture_rate_hz: float = 0.05
    """Mean rate of low-texture stretches (one every ~20 s)."""
    low_texture_duration_s: tuple[float, float] = (0.5, 1.5)
    low_texture_contrast: float = 0.3
    """Contrast left during a stretch (and a slight defocus)."""

    noise: bool = True
    read_noise_dn: float = 2.0
    shot_noise_gain: float = 0.08
    """Shot-noise variance per DN of signal."""

    jpeg: bool = True
    jpeg_quality: int = 85


def blur_vector_px(T_prev, T_curr, K, depth_centre_m: float) -> np.ndarray:
    """(2,) image motion (pixels) of the image centre's scene point from the previous frame to this one.

    T_prev, T_curr: (4, 4) T_world_camera of the previous and current frame; K: (3, 3);
    depth_centre_m: depth of the scene at the current image centre (RenderResult.depth).
    """
    T_prev, T_curr, K = (np.asarray(a, dtype=float) for a in (T_prev, T_curr, K))
    cx, cy = K[0, 2], K[1, 2]
    ray = np.linalg.inv(K) @ np.array([cx, cy, 1.0])
    X = T_curr[:3, :3] @ (ray * depth_centre_m) + T_curr[:3, 3]
    p = T_prev[:3, :3].T @ (X - T_prev[:3, 3])
    if p[2] <= 1e-6:
        return np.zeros(2)
    uv_prev = (K @ (p / p[2]))[:2]
    return np.array([cx, cy]) - uv_prev


def _line_kernel(vec: np.ndarray) -> np.ndarray | None:
    length = float(np.linalg.norm(vec))
    if length < 1.0:
        return None
    n = int(np.ceil(length)) | 1
    k = np.zeros((n, n), np.float32)
    c = n // 2
    d = vec / length * (length / 2)
    cv2.line(k, (int(round(c * 16 - d[0] * 16)), int(round(c * 16 - d[1] * 16))),
             (int(round(c * 16 + d[0] * 16)), int(round(c * 16 + d[1] * 16))), 1.0, 1, cv2.LINE_AA, 4)
    s = k.sum()
    return k / s if s > 0 else None


class Degrader:
    """Degrades the frames of one clip of `n_frames` frames at `fps`, deterministic for `seed`."""

    def __init__(self, n_frames: int, fps: float = 30.0, seed: int = 0, config: DegradeConfig | None = None):
        self.cfg = cfg = config or DegradeConfig()
        self.n = int(n_frames)
        self.fps = float(fps)
        self.seed = int(seed)
        rng = np.random.default_rng(seed)
        n = max(self.n, 1)
        # Exposure schedule (stops): slow drift + steps that settle back exponentially.
        sigma = cfg.exposure_drift_s * fps
        pad = int(4 * sigma) + 1
        drift = gaussian_filter1d(rng.standard_normal(n + 2 * pad), sigma)[pad:pad + n]
        # Normalise by the filter's theoretical output std (not the clip's own, which for a clip
        # shorter than the drift time would blow a tiny wander up to full size).
        drift *= cfg.exposure_drift_stops * np.sqrt(2.0 * np.sqrt(np.pi) * sigma)
        steps = np.zeros(n)
        tau = cfg.exposure_step_settle_s * fps
        for k in np.flatnonzero(rng.random(n) < cfg.exposure_step_rate_hz / fps):
            size = rng.choice([-1, 1]) * cfg.exposure_step_stops * rng.uniform(0.5, 1.0)
            steps[k:] += size * np.exp(-np.arange(n - k) / tau)
        self.exposure_stops = (drift + steps) if cfg.exposure else np.zeros(n)
        # Low-texture stretches.
        low = np.zeros(n, bool)
        for k in np.flatnonzero(rng.random(n) < cfg.low_texture_rate_hz / fps):
            low[k:k + int(rng.uniform(*cfg.low_texture_duration_s) * fps)] = True
        self.low_texture = low if cfg.low_texture else np.zeros(n, bool)

    def apply(self, frame_index: int, image: np.ndarray, blur_px=None) -> np.ndarray:
        """Degrade one (H, W, 3) uint8 RGB frame; blur_px (2,) from blur_vector_px (None: no blur)."""
        cfg = self.cfg
        k = int(frame_index)
        if not 0 <= k < self.n:
            raise ValueError(f"frame_index {k} outside the clip of {self.n} frames")
        img = image.astype(np.float32)
        if cfg.motion_blur and blur_px is not None:
            vec = np.asarray(blur_px, float) * cfg.exposure_fraction
            norm = np.linalg.norm(vec)
            if norm > cfg.max_blur_px:
                vec = vec * (cfg.max_blur_px / norm)
            kern = _line_kernel(vec)
            if kern is not None:
                img = cv2.filter2D(img, -1, kern, borderType=cv2.BORDER_REFLECT)
        if self.low_texture[k]:
            mean = img.mean(axis=(0, 1), keepdims=True)
            img = cv2.GaussianBlur(img, (0, 0), 1.5)
            img = mean + cfg.low_texture_contrast * (img - mean)
        if cfg.exposure:
            img = img * np.float32(2.0 ** self.exposure_stops[k])
        if cfg.noise:
            # Per-frame generator: frame k's noise does not depend on which frames came before.
            rng = np.random.default_rng((self.seed, k))
            sigma = np.sqrt(cfg.read_noise_dn ** 2 + cfg.shot_noise_gain * np.clip(img, 0, 255))
            img = img + sigma * rng.standard_normal(img.shape, dtype=np.float32)
        out = np.clip(img + 0.5, 0, 255).astype(np.uint8)
        if cfg.jpeg:
            ok, buf = cv2.imencode(".jpg", out[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, int(cfg.jpeg_quality)])
            if not ok:
                raise RuntimeError("JPEG encoding failed")
            out = cv2.imdecode(buf, cv2.IMREAD_COLOR)[..., ::-1].copy()
        return out
