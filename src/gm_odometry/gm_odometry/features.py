"""SIFT detection and matching on a downscaled internal image, with a bounded per-pair match cache.

Pure core: no ROS imports. All keypoint coordinates returned to callers are in **full-resolution input
pixels** (u right, v down, OpenCV convention: pixel centres at integer coordinates, so the image centre is
((W - 1) / 2, (H - 1) / 2), the same physical point as (W / 2, H / 2) in the corner-origin convention of
CONVENTIONS.md), so the rest of the odometry never needs to know the internal resolution.

Speed budget (DESIGN.md): detect + match + RANSAC <= 33 ms per frame on one core for 540x960 portrait input.
OpenCV's SIFT doubles its input for the first octave, so its cost scales with (2 * internal size)^2; measured
here on one core: internal height 320 / 500 features ~ 21 ms detect, 288 / 500 ~ 17 ms, 480 / 500 ~ 44 ms.
Brute-force matching of 500 x 500 descriptors as one BLAS distance matrix ~ 1-2 ms (FLANN only pays off
above a few thousand features).
"""
from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass
from typing import Hashable, Optional, Tuple

import cv2
import numpy as np

#: Default internal image height in pixels (portrait input 960 high -> scale 1/3).
DEFAULT_INTERNAL_HEIGHT = 320
#: Default cap on SIFT features per frame (OpenCV keeps the strongest responses).
DEFAULT_NFEATURES = 500
#: Lowe's ratio test threshold (best / second-best descriptor distance).
DEFAULT_RATIO = 0.8
#: Default bound on the number of cached frame pairs (30 fps -> ~10 s of video).
DEFAULT_CACHE_PAIRS = 300
#: Default smallest intensity range (DN, 1st to 99th percentile of the frame) SIFT is given: a frame with less
#: (faded, under-exposed, defocused) is gained about its mean up to it first (``raise_contrast``). Why: SIFT's
#: contrast threshold is absolute, so a frame at a third of its contrast loses nearly all its features. On the
#: held-out obstacle bag mo11 (frames 38-75 at 0.3 contrast, ranges 33-45 DN) consecutive pairs had 5-17 matches
#: and no delta; gained to 96 DN they have 150-220. Frames of normal exposure are untouched: their ranges are
#: 96-141 DN on every mocap_obstacle bag and the sample (twenty-eighth session). 0 turns it off.
DEFAULT_MIN_CONTRAST_RANGE = 96.0
#: Largest gain raise_contrast applies: a nearly uniform frame (lens cap, blinding light) is not blown up into
#: sensor noise.
MAX_CONTRAST_GAIN = 8.0
#: Percentiles of the intensity range of raise_contrast (robust to a few saturated or black pixels).
CONTRAST_PERCENTILES = (1.0, 99.0)


def intensity_range(img: np.ndarray) -> tuple[float, float, float]:
    """(low, high, mean) of a (H, W) uint8 image: its CONTRAST_PERCENTILES (DN, from a 256-bin histogram)
    and its mean intensity."""
    hist = cv2.calcHist([img], [0], None, [256], [0, 256]).ravel()
    cdf = np.cumsum(hist) / max(hist.sum(), 1.0)
    lo, hi = (float(np.searchsorted(cdf, p / 100.0)) for p in CONTRAST_PERCENTILES)
    mean = float(np.dot(hist, np.arange(256)) / max(hist.sum(), 1.0))
    return lo, hi, mean


def raise_contrast(img: np.ndarray, min_range: float, stats: Optional[tuple] = None,
                   max_gain: float = MAX_CONTRAST_GAIN) -> np.ndarray:
    """``img`` (H, W) uint8 with its contrast raised about its mean until its intensity range (intensity_range)
    is ``min_range`` DN, the gain capped at ``max_gain``; returned as is where the range is already that wide
    or min_range <= 0. stats: intensity_range of the frame the statistics come from (default: ``img``'s own,
    e.g. the full-resolution frame of a downscaled ``img``)."""
    if min_range <= 0:
        return img
    lo, hi, mean = stats if stats is not None else intensity_range(img)
    spread = max(hi - lo, 1.0)
    if spread >= min_range:
        return img
    gain = min(float(min_range) / spread, float(max_gain))
    out = (img.astype(np.float32) - mean) * gain + mean
    return np.clip(out, 0, 255).astype(np.uint8)


@dataclass
class FeatureParams:
    """Parameters of detection and matching.

    internal_height: height in px of the image SIFT runs on (the input is resized keeping aspect; never
        upscaled). nfeatures: SIFT feature cap. contrast_threshold: SIFT contrast threshold (OpenCV default
        0.04; lower finds more features on low-contrast images). ratio: Lowe ratio in (0, 1]. mutual: keep
        only matches that are also the best match in the b -> a direction. min_contrast_range: a frame whose
        intensity range is below this many DN is gained up to it before SIFT (DEFAULT_MIN_CONTRAST_RANGE; 0 = off).
    """

    internal_height: int = DEFAULT_INTERNAL_HEIGHT
    nfeatures: int = DEFAULT_NFEATURES
    contrast_threshold: float = 0.03
    ratio: float = DEFAULT_RATIO
    mutual: bool = True
    min_contrast_range: float = DEFAULT_MIN_CONTRAST_RANGE

    def __post_init__(self):
        if not 0.0 <= float(self.min_contrast_range) <= 255.0:
            raise ValueError(f"min_contrast_range must be in [0, 255] DN, got {self.min_contrast_range}")


@dataclass
class Features:
    """SIFT features of one frame.

    xy: (N, 2) float64 keypoint positions in full-resolution pixels. desc: (N, 128) float32 descriptors.
    image_size: (width, height) of the full-resolution input. scale: internal / full resolution factor.
    """

    xy: np.ndarray
    desc: np.ndarray
    image_size: Tuple[int, int]
    scale: float

    def __len__(self) -> int:
        return int(self.xy.shape[0])


@dataclass
class Matches:
    """Putative correspondences between frame a (earlier) and b (later).

    pts_a, pts_b: (K, 2) float64 full-resolution pixel positions; row k of both is one match.
    image_size: (width, height) of the input images.
    """

    pts_a: np.ndarray
    pts_b: np.ndarray
    image_size: Tuple[int, int]

    def __len__(self) -> int:
        return int(self.pts_a.shape[0])


class FeatureExtractor:
    """SIFT detector + brute-force (numpy BLAS) matcher. One instance per thread (OpenCV objects are not shared)."""

    def __init__(self, params: Optional[FeatureParams] = None):
        self.params = params or FeatureParams()
        self._sift = cv2.SIFT_create(nfeatures=int(self.params.nfeatures),
                                     contrastThreshold=float(self.params.contrast_threshold))

    def detect(self, image_gray: np.ndarray) -> Features:
        """Detect SIFT features. image_gray: (H, W) uint8 (other dtypes are rescaled to uint8)."""
        img = np.asarray(image_gray)
        if img.ndim == 3:
            img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY) if img.shape[2] == 3 else img[..., 0]
        if img.dtype != np.uint8:
            img = cv2.normalize(img.astype(np.float32), None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
        h, w = img.shape[:2]
        scale = min(1.0, float(self.params.internal_height) / float(h))
        small = img if scale >= 1.0 else cv2.resize(img, (max(1, round(w * scale)), max(1, round(h * scale))),
                                                    interpolation=cv2.INTER_AREA)
        # the range is measured on the full frame (downscaling narrows it a little), the gain applied to the small one
        small = raise_contrast(small, self.params.min_contrast_range,
                               intensity_range(img) if self.params.min_contrast_range > 0 else None)
        # Real per-axis scale after rounding of the resized size.
        sx, sy = small.shape[1] / float(w), small.shape[0] / float(h)
        kps, desc = self._sift.detectAndCompute(small, None)
        if desc is None or len(kps) == 0:
            return Features(np.zeros((0, 2)), np.zeros((0, 128), np.float32), (w, h), scale)
        xy = np.array([kp.pt for kp in kps], dtype=np.float64)
        # OpenCV keypoint coordinates use pixel centres at integers; map centre-to-centre to full resolution.
        xy[:, 0] = (xy[:, 0] + 0.5) / sx - 0.5
        xy[:, 1] = (xy[:, 1] + 0.5) / sy - 0.5
        return Features(xy, desc.astype(np.float32), (w, h), scale)

    def match(self, fa: Features, fb: Features) -> Matches:
        """Ratio-test (+ optional mutual) matches from fa to fb; never raises, may return 0 matches."""
        empty = Matches(np.zeros((0, 2)), np.zeros((0, 2)), fb.image_size)
        if len(fa) < 2 or len(fb) < 2:
            return empty
        # One BLAS distance matrix serves the ratio test and the mutual check (faster than two cv2 BF calls,
        # ~1-2 ms for 500 x 500 against ~8 ms for knnMatch + reverse match).
        da, db = fa.desc, fb.desc
        d2 = (da * da).sum(1)[:, None] + (db * db).sum(1)[None, :] - 2.0 * (da @ db.T)
        np.maximum(d2, 0.0, out=d2)
        two = np.argpartition(d2, 1, axis=1)[:, :2]                      # two nearest b per a (unordered)
        rows = np.arange(len(fa))
        d_two = d2[rows[:, None], two]
        order = np.argsort(d_two, axis=1)
        best = two[rows, order[:, 0]]
        d_best, d_second = d_two[rows, order[:, 0]], d_two[rows, order[:, 1]]
        keep = d_best < (self.params.ratio ** 2) * d_second              # Lowe ratio on squared distances
        if self.params.mutual:
            keep &= np.argmin(d2, axis=0)[best] == rows
        ia_arr, ib_arr = rows[keep], best[keep]
        if len(ia_arr) == 0:
            return empty
        return Matches(fa.xy[ia_arr].copy(), fb.xy[ib_arr].copy(), fb.image_size)


class LRUCache:
    """Small bounded LRU map (OrderedDict based). Keys: frame index or (index_a, index_b) pairs."""

    def __init__(self, capacity: int):
        self.capacity = max(1, int(capacity))
        self._d: "OrderedDict[Hashable, object]" = OrderedDict()

    def get(self, key: Hashable):
        if key not in self._d:
            return None
        self._d.move_to_end(key)
        return self._d[key]

    def put(self, key: Hashable, value) -> None:
        self._d[key] = value
        self._d.move_to_end(key)
        while len(self._d) > self.capacity:
            self._d.popitem(last=False)

    def pop(self, key: Hashable) -> None:
        self._d.pop(key, None)

    def keys(self):
        return list(self._d.keys())

    def __contains__(self, key) -> bool:
        return key in self._d

    def __len__(self) -> int:
        return len(self._d)
