"""Per-pair model selection: static / homography (rotation-dominant or planar) / fundamental / invalid.

Test (documented, in this order):
1. fewer than ``min_matches`` putative matches -> invalid (MODEL_NONE) with a reason.
2. median displacement |x_b - x_a| of all putative matches < ``static_shift_px`` -> static (R = I, t = 0).
   The median is robust to a moving person covering < 50 % of the matches; a tripod clip measured ~0.08 px,
   moving clips 1-11 px, so the default 0.3 px sits well between.
3. Unbiased RANSAC for both H and F, then Torr's GRIC (Geometric Robust Information Criterion):
       GRIC = sum_i min(e_i^2 / sigma^2, lambda3 * (r - d)) + lambda1 * d * n + lambda2 * k
   with r = 4 (two 2D points), lambda1 = ln r, lambda2 = ln(r n), lambda3 = 2, and (d, k) = (3, 7) for F,
   (2, 8) for H. e_i are 4D geometric errors (Sampson for F, symmetric transfer / 4 for H). sigma is estimated
   from the F inliers (median e^2 / 0.455, the chi^2_1 median), floored by ``sigma_min_px``, because a wrong
   sigma biases GRIC (too small a sigma pushes pure rotations to F). H is chosen when
   GRIC_H <= GRIC_F + gric_margin * n: ties go to H, since a rotation-only delta is the safe answer (a
   fundamental decomposition on a degenerate pair is garbage, DESIGN.md).
4. the chosen model needs at least ``min_inliers`` inliers, else invalid.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np

from .biased_ransac import MODEL_F, MODEL_H, RansacParams, RansacResult, run_ransac
from .eight_point import sampson_sq
from .homography import transfer_sq

# Mirror of gm_msgs/CameraDelta model constants (no ROS import in the core).
MODEL_NONE = 0
MODEL_FUNDAMENTAL = 1
MODEL_HOMOGRAPHY = 2
MODEL_STATIC = 3
MODEL_NAMES = {MODEL_NONE: "invalid", MODEL_FUNDAMENTAL: "fundamental", MODEL_HOMOGRAPHY: "homography",
               MODEL_STATIC: "static"}
#: Median of the chi^2 distribution with one degree of freedom (F residual has codimension 1).
_CHI2_1_MEDIAN = 0.4549
#: Seed offset of the H run so F and H do not share one sample stream.
_H_SEED_OFFSET = 7919


@dataclass
class SelectionParams:
    """min_matches: putative matches needed at all; min_inliers: inliers needed for the chosen model;
    static_shift_px: median shift (full-resolution px) below which the pair is static; sigma_min_px: floor of
    the GRIC noise estimate; gric_margin: per-match GRIC margin in favour of F (> 0 favours H more)."""

    min_matches: int = 30
    min_inliers: int = 20
    static_shift_px: float = 0.3
    sigma_min_px: float = 0.3
    gric_margin: float = 0.0


def gric(err_sq: np.ndarray, sigma: float, d: int, k: int, r: int = 4) -> float:
    """Torr's GRIC for residuals err_sq (N,) px^2, noise sigma px, model dimension d, parameter count k."""
    n = len(err_sq)
    lam1, lam2, lam3 = np.log(r), np.log(r * max(n, 1)), 2.0
    rho = np.minimum(err_sq / (sigma * sigma), lam3 * (r - d))
    return float(rho.sum() + lam1 * d * n + lam2 * k)


@dataclass
class PairClassification:
    """Decision for one frame pair. model: MODEL_* constant; reason: human-readable why; median_shift_px;
    num_matches; gric_f / gric_h / sigma_px (nan when not computed); result: the chosen model's unbiased
    RansacResult (None for static / invalid); fundamental: the unbiased F RansacResult whichever model was chosen
    (None where no F was fitted: too few matches, static), for the wide pairs' rotations (wide_rotation.py)."""

    model: int
    reason: str
    num_matches: int
    median_shift_px: float
    gric_f: float = float("nan")
    gric_h: float = float("nan")
    sigma_px: float = float("nan")
    result: Optional[RansacResult] = None
    fundamental: Optional[RansacResult] = None


def median_shift(pts_a: np.ndarray, pts_b: np.ndarray) -> float:
    """Median image displacement in px of (N, 2) correspondences (nan for N = 0)."""
    if len(pts_a) == 0:
        return float("nan")
    return float(np.median(np.linalg.norm(pts_b - pts_a, axis=1)))


def model_seed(base_seed: int, model: str, pair_seed: int) -> int:
    """Deterministic RNG seed of one model's run for a pair (same seed for unbiased and biased runs)."""
    return int((base_seed * 1000003 + pair_seed * 31 + (_H_SEED_OFFSET if model == MODEL_H else 0)) % (2 ** 63))


def classify_pair(pts_a: np.ndarray, pts_b: np.ndarray, C: np.ndarray, ransac: RansacParams,
                  sel: SelectionParams, pair_seed: int) -> PairClassification:
    """Classify a pair and return the chosen model's unbiased RANSAC. Never raises on bad input.

    pts_a, pts_b: (N, 2) full-resolution px. C: (3, 3) intrinsics with the current focal. pair_seed: e.g. the
    frame index pair mixed into an int, so re-runs of the same pair draw the same samples.
    """
    n = len(pts_a)
    shift = median_shift(pts_a, pts_b)
    if n < sel.min_matches:
        return PairClassification(MODEL_NONE, f"too few matches ({n} < {sel.min_matches})", n, shift)
    if shift < sel.static_shift_px:
        return PairClassification(MODEL_STATIC, f"static: median shift {shift:.3f} px < {sel.static_shift_px}",
                                  n, shift)
    res_h = run_ransac(MODEL_H, pts_a, pts_b, C, ransac, model_seed(ransac.seed, MODEL_H, pair_seed))
    res_f = run_ransac(MODEL_F, pts_a, pts_b, C, ransac, model_seed(ransac.seed, MODEL_F, pair_seed))
    e_f = sampson_sq(res_f.M, pts_a, pts_b)
    e_h = transfer_sq(res_h.M, pts_a, pts_b)
    inl = e_f[res_f.inliers]
    sigma = float(np.sqrt(np.median(inl) / _CHI2_1_MEDIAN)) if len(inl) else ransac.threshold_px
    sigma = max(sigma, sel.sigma_min_px)
    g_f = gric(e_f, sigma, d=3, k=7)
    g_h = gric(e_h, sigma, d=2, k=8)
    if g_h <= g_f + sel.gric_margin * n:
        model, res, why = MODEL_HOMOGRAPHY, res_h, "homography (GRIC_H <= GRIC_F)"
    else:
        model, res, why = MODEL_FUNDAMENTAL, res_f, "fundamental (GRIC_F < GRIC_H)"
    if res.n_inliers < sel.min_inliers:
        return PairClassification(MODEL_NONE, f"too few inliers ({res.n_inliers} < {sel.min_inliers})", n, shift,
                                  g_f, g_h, sigma, None, res_f)
    return PairClassification(model, why, n, shift, g_f, g_h, sigma, res, res_f)
