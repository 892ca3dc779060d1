"""Focal-length self-calibration from fundamental matrices, or from the homographies of a rotating camera
(pure numpy, no ROS).

Model
-----
Square pixels, principal point at the image centre (CONVENTIONS.md), one focal f (px) shared by every
frame. For a frame pair with fundamental matrix F (x_b^T F x_a = 0, pixels) the essential matrix is

    E(f) = K(f)^T F K(f),    K(f) = [[f, 0, cx], [0, f, cy], [0, 0, 1]],  (cx, cy) = ((W - 1) / 2, (H - 1) / 2).

E is essential (singular values (s, s, 0)) for the true f (Huang-Faugeras). So with the singular values
s1 >= s2 >= s3 of E(f), the normalised gap (Mendonca & Cipolla, CVPR 1999)

    c(f) = (s1 - s2) / s1     in [0, 1],   0 <=> E(f) essential,

is zero at the true focal, and f is estimated by a 1-D search over a focal range (default vertical FoV
20-150 deg) of the robust weighted cost

    J(f) = sum_i w_i rho(c_i(f)),   rho(c) = tau^2 log(1 + c^2 / tau^2)   (Cauchy, tau = robust_scale),

on a grid uniform in log f followed by golden-section refinement of the best grid cell. F is scale-free and
the gap is scale-invariant, so F needs no normalisation. The weights w_i (e.g. inlier counts) are
rescaled to sum to the Kish effective number n_eff = (sum w)^2 / sum w^2.

Uncertainty (how the caller tells a meaningless estimate)
---------------------------------------------------------
The result carries rel_std, an estimate of the standard deviation of log f (~ relative error of f), the
larger of
* profile: treat c_i as residuals with a common noise s^2 = J_min / max(n_eff - 1, 1) (floored by
  GAP_NOISE_FLOOR^2). The 1-sigma set is {f : J(f) <= J_min + s^2} (for a quadratic J this is
  +- sqrt(2 s^2 / J'')). Its half-extent in log f over the grid -- all grid points under the threshold, so
  a second basin elsewhere widens it -- and the curvature value sqrt(2 s^2 / J'') at the minimum (for
  minima sharper than a grid step) are both computed; the larger is used. With groups (below) it is
  multiplied by sqrt(n_eff / g_eff) (design effect: pairs of a group count as one observation; g_eff is the
  Kish number of the group weights).
* bootstrap (>= BOOTSTRAP_MIN_PAIRS pairs, or groups when given): pairs -- or whole groups of pairs --
  resampled with replacement, the grid minimum (with parabolic interpolation) of each resample;
  rel_std_bootstrap = half the 16-84 % inter-percentile range of log f.
Pairs that share frames have correlated errors; without groups both measures are then optimistic. Pass
groups (e.g. the later frame index // the largest span: a block bootstrap over time) for such pairs.
confidence = 1 / (1 + (rel_std / confidence_scale)^2) in [0, 1], and 0 when the minimum is at a bound of
the range (the data want a focal outside it, or the cost is flat). well_posed = confidence >=
min_confidence, not at a bound, and at least min_groups groups (independent pairs when no groups are
given), so that the bootstrap ran: the profile measure alone is over-confident for one or two pairs (one F,
one unknown: its residual says little about the error).

Failure cases (when the gap carries no or little information on f)
-----------------------------------------------------------------
* Pure translation, or rotation about the optical axis only: with A = K(f_true)^-1 K(f) = diag(a, a, 1)
  and R commuting with A, E(f) = A [t]_x R A = det(A) [A^-1 t]_x R is essential for EVERY f. The cost is
  flat, rel_std is large. Camera paths with little rotation (walking sideways, forward or backward while
  looking straight, i.e. nearly parallel optical axes) are close to this: the gap grows only with the
  rotation angle between the views, so short baselines (consecutive frames at 30 fps) carry almost none.
* Optical axes intersecting at a point equidistant from both centres (an orbit around a fixated subject):
  a critical configuration for a constant focal (Sturm, "On focal length calibration from two views",
  CVPR 2001): a one-parameter family of f fits exactly.
* Pure rotation or a planar scene: F itself is not determined by the points (a 3-parameter family
  [e]_x H fits), so a fitted F has an arbitrary epipole e. For exact pure rotation (H = K R K^-1) this is
  harmless -- K^T [e]_x K R is essential for every e, so the gap still vanishes at the true f (rotation
  carries the focal information, as in rotating-camera calibration) -- but with a little translation and a
  dominant near plane (ground), H = K (R + t n^T / d) K^-1 is not the infinite homography and the arbitrary
  epipole makes E(f_true) non-essential: a bias of several % shared by all pairs of a clip (measured on the
  PFST "radial" path, bench_focal.py), which no bootstrap over pairs can see. F alone does not reveal this.
  Callers pass conditioning (design_conditioning() of each pair's inliers: s8 / s9 of the eight-point
  design matrix, ~1 for an undetermined epipole); pairs under min_conditioning are dropped. The odometry's
  GRIC model selection removes the clear cases (H chosen) before that.
* Wrong principal point, non-square pixels or lens distortion bias the estimate (the model assumes none).
* Outlier F (moving person dominant, wrong RANSAC): limited but not removed by the Cauchy rho.

A camera that turns but hardly moves (an operator standing and panning after the subject: the PFST radial
path) gives homography pairs only, and no F at all. For those, estimate_focal_rotating() runs the same
search and uncertainty on the rotation gap of M(f) = K(f)^-1 H K(f): for H = K R K^-1, M is a scaled
rotation (three equal singular values) exactly at the true f (Hartley, "Self-calibration from multiple
views with a rotating camera", ECCV 1994), so c(f) = (s1 - s3) / s1 vanishes there. Rotation about the
optical axis alone carries no information (it commutes with K). A little translation in front of a near
plane biases it, as it biases F above; on the dev radial bags (bench/estimator/dev_set.py d2, d6, 103 deg)
the estimate was within 0.3-1 deg of the truth after 2-3 s.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Optional, Sequence, Tuple

import numpy as np

from gm_estimator.geometry import focal_from_vfov, vfov_from_focal  # noqa: F401 (re-exported)

#: Default focal search range as vertical FoV in degrees (wide angle .. telephoto).
DEFAULT_VFOV_RANGE_DEG = (20.0, 150.0)
#: Default number of log-spaced grid points of the coarse search (neighbours 1.3 % apart over 20-150 deg).
DEFAULT_GRID_POINTS = 241
#: Default Cauchy scale tau of rho on the normalised singular-value gap (gaps of good pairs are ~0.001-0.05).
DEFAULT_ROBUST_SCALE = 0.05
#: Floor of the residual gap noise s used by the profile uncertainty (guards exact, noise-free data).
GAP_NOISE_FLOOR = 1e-4
#: Golden-section stopping width in log f.
REFINE_TOL_LOG = 1e-6
#: Step in log f of the central finite difference of J'' at the minimum.
CURVATURE_STEP_LOG = 2e-3
#: Bootstrap resamples and the fewest pairs for which the bootstrap is run.
DEFAULT_BOOTSTRAP = 64
BOOTSTRAP_MIN_PAIRS = 4
#: rel_std at which the confidence is 0.5. bench_focal.py (31 PFST-style bags, spans 8 + 16): rel_std is
#: conservative there (rms of error / rel_std 0.5), and no bag with rel_std <= 0.10 had |f error| > 4.4 %.
DEFAULT_CONFIDENCE_SCALE = 0.10
#: Default confidence needed for well_posed (rel_std <= confidence_scale).
DEFAULT_MIN_CONFIDENCE = 0.5
#: Default least design_conditioning() of a pair's inliers: s8 / s9 of the eight-point design matrix. Measured
#: (bench_focal.py, spans 8 and 16): PFST radial pairs 1.3-2.4 (10-90 %; epipole undetermined, biased f),
#: lateral45 3.4-10.3, follow-fast 2.3-6.0; exact pure rotation with 0.5 px noise ~1.1.
DEFAULT_MIN_CONDITIONING = 3.0
#: 16 / 84 percentiles: +-1 sigma of a normal distribution.
_SIGMA_PERCENTILES = (15.865, 84.135)
_INV_GOLDEN = (math.sqrt(5.0) - 1.0) / 2.0


@dataclass
class SelfCalibParams:
    """vfov_range_deg: (min, max) vertical FoV of the search, degrees (the focal range is derived from it and
    the image height). grid_points: log-spaced coarse grid size. robust_scale: Cauchy tau on the gap.
    bootstrap: resamples (0 = off); seed: bootstrap RNG seed. confidence_scale: rel_std at confidence 0.5.
    min_confidence / min_groups: requirements for well_posed (groups: see estimate_focal). min_conditioning:
    pairs whose given conditioning (design_conditioning()) is below it are dropped (near-undetermined F)."""

    vfov_range_deg: Tuple[float, float] = DEFAULT_VFOV_RANGE_DEG
    grid_points: int = DEFAULT_GRID_POINTS
    robust_scale: float = DEFAULT_ROBUST_SCALE
    bootstrap: int = DEFAULT_BOOTSTRAP
    seed: int = 0
    confidence_scale: float = DEFAULT_CONFIDENCE_SCALE
    min_confidence: float = DEFAULT_MIN_CONFIDENCE
    min_groups: int = BOOTSTRAP_MIN_PAIRS
    min_conditioning: float = DEFAULT_MIN_CONDITIONING


@dataclass
class FocalEstimate:
    """Result of estimate_focal().

    focal_px / vfov_deg: the estimate (nan without usable pairs). rel_std: std of log f (~ relative error of f;
    inf when undetermined), the max of rel_std_profile and rel_std_bootstrap (nan when not run).
    confidence in [0, 1]; well_posed: see module doc; at_bound: the minimum lies at an end of the range.
    pairs_used: F matrices that entered the cost (finite, rank >= 2, weight > 0); n_eff: Kish effective number;
    groups_used: distinct groups among them (= pairs_used without groups); pairs_rejected: pairs dropped for
    conditioning < min_conditioning; design_effect: n_eff / g_eff (1 without groups).
    cost_min: J at the estimate; gap_median: median gap c_i at the estimate. reason: short why when not
    well posed. grid_focal_px (G,), grid_cost (G,): the coarse cost curve (for plots and diagnostics).
    """

    focal_px: float
    vfov_deg: float
    rel_std: float
    confidence: float
    well_posed: bool
    pairs_used: int
    n_eff: float = 0.0
    groups_used: int = 0
    pairs_rejected: int = 0
    design_effect: float = 1.0
    at_bound: bool = False
    rel_std_profile: float = float("nan")
    rel_std_bootstrap: float = float("nan")
    cost_min: float = float("nan")
    gap_median: float = float("nan")
    reason: str = ""
    grid_focal_px: np.ndarray = field(default_factory=lambda: np.zeros(0), repr=False)
    grid_cost: np.ndarray = field(default_factory=lambda: np.zeros(0), repr=False)

    def as_dict(self) -> dict:
        """JSON-friendly summary (no grid arrays)."""
        keys = ("focal_px", "vfov_deg", "rel_std", "confidence", "well_posed", "pairs_used", "n_eff", "groups_used",
                "pairs_rejected", "design_effect",
                "at_bound", "rel_std_profile", "rel_std_bootstrap", "cost_min", "gap_median", "reason")
        return {k: (v if not isinstance(v, (np.floating, np.bool_)) else v.item())
                for k, v in ((k, getattr(self, k)) for k in keys)}


def intrinsics_batch(focals: np.ndarray, image_size: Tuple[int, int]) -> np.ndarray:
    """(G, 3, 3) K for focals (G,) px; image_size (width, height) px; principal point ((W-1)/2, (H-1)/2)."""
    w, h = image_size
    f = np.asarray(focals, dtype=float).reshape(-1)
    K = np.zeros((len(f), 3, 3))
    K[:, 0, 0] = f
    K[:, 1, 1] = f
    K[:, 0, 2] = (w - 1) / 2.0
    K[:, 1, 2] = (h - 1) / 2.0
    K[:, 2, 2] = 1.0
    return K


def singular_value_gap(F: np.ndarray, focals: np.ndarray, image_size: Tuple[int, int]) -> np.ndarray:
    """Normalised gap c = (s1 - s2) / s1 of E = K(f)^T F K(f).

    F: (N, 3, 3) or (3, 3) fundamental matrices (any scale); focals: (G,) px. Returns (N, G) (or (G,) for a
    single F) in [0, 1]; 0 where E(f) is essential."""
    Fa = np.asarray(F, dtype=float)
    single = Fa.ndim == 2
    Fa = Fa[None] if single else Fa
    K = intrinsics_batch(focals, image_size)                      # (G, 3, 3)
    E = np.swapaxes(K, -1, -2)[None] @ Fa[:, None] @ K[None]      # (N, G, 3, 3)
    s = np.linalg.svd(E, compute_uv=False)                        # (N, G, 3), descending
    c = (s[..., 0] - s[..., 1]) / np.maximum(s[..., 0], 1e-300)
    return c[0] if single else c


def rotation_gap(H: np.ndarray, focals: np.ndarray, image_size: Tuple[int, int]) -> np.ndarray:
    """Normalised spread c = (s1 - s3) / s1 of the singular values of M = K(f)^-1 H K(f).

    H: (N, 3, 3) or (3, 3) homographies x_b ~ H x_a (pixels, any scale); focals: (G,) px. Returns (N, G) (or
    (G,) for a single H) in [0, 1]; 0 where M is a scaled rotation, i.e. H = K(f) R K(f)^-1."""
    Ha = np.asarray(H, dtype=float)
    single = Ha.ndim == 2
    Ha = Ha[None] if single else Ha
    K = intrinsics_batch(focals, image_size)                      # (G, 3, 3)
    M = np.linalg.inv(K)[None] @ Ha[:, None] @ K[None]            # (N, G, 3, 3)
    s = np.linalg.svd(M, compute_uv=False)                        # (N, G, 3), descending
    c = (s[..., 0] - s[..., 2]) / np.maximum(s[..., 0], 1e-300)
    return c[0] if single else c


def _rho(c: np.ndarray, tau: float) -> np.ndarray:
    return tau * tau * np.log1p((c / tau) ** 2)


def _finite_with_rank(M: np.ndarray, rank: int) -> np.ndarray:
    """(N,) bool: finite (N, 3, 3) matrices whose ``rank`` largest singular values are all non-negligible."""
    ok = np.isfinite(M).all(axis=(1, 2))
    s = np.zeros((len(M), 3))
    if ok.any():
        s[ok] = np.linalg.svd(M[ok], compute_uv=False)
    return ok & (s[:, rank - 1] > 1e-9 * np.maximum(s[:, 0], 1e-300))


def _usable(F: np.ndarray) -> np.ndarray:
    """(N,) bool: finite F with at least two non-negligible singular values (a rank-2 fundamental matrix)."""
    return _finite_with_rank(F, 2)


def _usable_homography(H: np.ndarray) -> np.ndarray:
    """(N,) bool: finite, invertible homographies (all three singular values non-negligible)."""
    return _finite_with_rank(H, 3)


def _parabolic_min(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Vertex abscissa of the parabola through 3 points per row: x (R, 3), y (R, 3) -> (R,), clamped to the
    outer points; falls back to the middle point for non-convex triples."""
    x0, x1, x2 = x[:, 0], x[:, 1], x[:, 2]
    y0, y1, y2 = y[:, 0], y[:, 1], y[:, 2]
    num = (x1 - x0) ** 2 * (y1 - y2) - (x1 - x2) ** 2 * (y1 - y0)
    den = (x1 - x0) * (y1 - y2) - (x1 - x2) * (y1 - y0)
    with np.errstate(divide="ignore", invalid="ignore"):
        v = x1 - 0.5 * num / den
    bad = ~np.isfinite(v) | (den == 0)
    v = np.where(bad, x1, v)
    return np.clip(v, np.minimum(x0, x2), np.maximum(x0, x2))


def _grid_minima(costs: np.ndarray, logf: np.ndarray) -> np.ndarray:
    """Refined minimiser (log f) of each row of costs (R, G) on the grid logf (G,): argmin + parabola."""
    k = np.argmin(costs, axis=1)
    G = len(logf)
    kk = np.clip(k, 1, G - 2)
    idx = np.stack([kk - 1, kk, kk + 1], axis=1)
    rows = np.arange(len(costs))[:, None]
    v = _parabolic_min(logf[idx], costs[rows, idx])
    return np.where((k == 0) | (k == G - 1), logf[k], v)


def _golden(fun, lo: float, hi: float, tol: float = REFINE_TOL_LOG) -> float:
    """Golden-section minimiser of a unimodal scalar fun on [lo, hi]."""
    a, b = lo, hi
    c = b - _INV_GOLDEN * (b - a)
    d = a + _INV_GOLDEN * (b - a)
    fc, fd = fun(c), fun(d)
    while b - a > tol:
        if fc <= fd:
            b, d, fd = d, c, fc
            c = b - _INV_GOLDEN * (b - a)
            fc = fun(c)
        else:
            a, c, fc = c, d, fd
            d = a + _INV_GOLDEN * (b - a)
            fd = fun(d)
    return 0.5 * (a + b)


def focal_range_px(image_height: int, vfov_range_deg: Tuple[float, float] = DEFAULT_VFOV_RANGE_DEG
                   ) -> Tuple[float, float]:
    """(f_min, f_max) px of a vertical-FoV range (the widest FoV gives the smallest focal)."""
    lo, hi = sorted(float(v) for v in vfov_range_deg)
    if not (0.0 < lo < hi < 180.0):
        raise ValueError(f"vfov_range_deg must satisfy 0 < min < max < 180, got {vfov_range_deg}")
    return focal_from_vfov(hi, image_height), focal_from_vfov(lo, image_height)


def _empty(reason: str, grid_f=None, grid_c=None, pairs: int = 0) -> FocalEstimate:
    return FocalEstimate(float("nan"), float("nan"), float("inf"), 0.0, False, pairs, reason=reason,
                         grid_focal_px=np.zeros(0) if grid_f is None else grid_f,
                         grid_cost=np.zeros(0) if grid_c is None else grid_c)


def estimate_focal(fundamentals: Sequence[np.ndarray], image_size: Tuple[int, int],
                   weights: Optional[Sequence[float]] = None,
                   params: Optional[SelfCalibParams] = None,
                   groups: Optional[Sequence[int]] = None,
                   conditioning: Optional[Sequence[float]] = None, *,
                   gap=singular_value_gap, usable=_usable, what: str = "fundamental matrices") -> FocalEstimate:
    """Focal (px) minimising the robust singular-value gap of E = K^T F K over all pairs (see module doc).

    fundamentals: (N, 3, 3) fundamental matrices in full-resolution pixels, x_b^T F x_a = 0 (any scale).
    image_size: (width, height) px of the images the F belong to. weights: optional (N,) >= 0 (e.g. inlier
    counts; default all 1). groups: optional (N,) integer labels of correlated pairs (e.g. pairs sharing
    frames), resampled together by the bootstrap (see module doc). conditioning: optional (N,)
    design_conditioning() of each pair's inliers; pairs below params.min_conditioning are dropped (nan: kept).
    Non-finite / rank < 2 F and zero weights are ignored. Never raises on data; raises ValueError on
    inconsistent shapes or an invalid range. gap / usable / what: the per-pair gap function, the filter of
    usable matrices and their name in messages (estimate_focal_rotating passes the homography ones).
    """
    p = params or SelfCalibParams()
    F = np.asarray(fundamentals, dtype=float).reshape(-1, 3, 3) if len(fundamentals) else np.zeros((0, 3, 3))
    w = np.ones(len(F)) if weights is None else np.asarray(weights, dtype=float).reshape(-1)
    if len(w) != len(F):
        raise ValueError(f"weights has {len(w)} entries for {len(F)} {what}")
    g = np.arange(len(F)) if groups is None else np.asarray(groups).reshape(-1)
    if len(g) != len(F):
        raise ValueError(f"groups has {len(g)} entries for {len(F)} {what}")
    cond = np.full(len(F), np.inf) if conditioning is None else np.asarray(conditioning, dtype=float).reshape(-1)
    if len(cond) != len(F):
        raise ValueError(f"conditioning has {len(cond)} entries for {len(F)} {what}")
    width, height = int(image_size[0]), int(image_size[1])
    f_lo, f_hi = focal_range_px(height, p.vfov_range_deg)
    G = max(int(p.grid_points), 5)
    logf = np.linspace(math.log(f_lo), math.log(f_hi), G)
    keep = usable(F) & np.isfinite(w) & (w > 0)
    well_conditioned = ~(cond < p.min_conditioning)                     # nan counts as unknown: kept
    rejected = int((keep & ~well_conditioned).sum())
    keep &= well_conditioned
    F, w = F[keep], w[keep]
    _, g = np.unique(g[keep], return_inverse=True)                     # groups relabelled 0 .. n_groups - 1
    n_groups = int(g.max()) + 1 if len(g) else 0
    n = len(F)
    if n == 0:
        est = _empty(f"no usable {what}" + (f" ({rejected} ill-conditioned pairs dropped)"
                                                          if rejected else ""))
        est.pairs_rejected = rejected
        return est
    n_eff = float(w.sum() ** 2 / (w * w).sum())
    w = w * (n_eff / w.sum())
    w_group = np.bincount(g, weights=w, minlength=n_groups)
    g_eff = float(w_group.sum() ** 2 / (w_group * w_group).sum())
    design = max(n_eff / g_eff, 1.0)
    tau = float(p.robust_scale)
    gaps = gap(F, np.exp(logf), (width, height))                        # (n, G)
    rho = _rho(gaps, tau)
    J = w @ rho                                                          # (G,)

    def cost(lf: float) -> float:
        c = gap(F, np.array([math.exp(lf)]), (width, height))[:, 0]
        return float(w @ _rho(c, tau))

    k = int(np.argmin(J))
    at_bound = k == 0 or k == G - 1
    if at_bound:
        lf_hat = float(logf[k])
    else:
        lf_hat = _golden(cost, float(logf[k - 1]), float(logf[k + 1]))
    J_min = min(cost(lf_hat), float(J[k]))
    # Profile uncertainty: residual noise level and the 1-sigma set of the cost.
    s2 = max(J_min / max(n_eff - 1.0, 1.0), GAP_NOISE_FLOOR ** 2)
    below = np.flatnonzero(J <= J_min + s2)
    half_extent = 0.5 * float(logf[below].max() - logf[below].min()) if len(below) else 0.0
    h = CURVATURE_STEP_LOG
    curv = (cost(lf_hat + h) - 2.0 * cost(lf_hat) + cost(lf_hat - h)) / (h * h)
    sd_curv = math.sqrt(2.0 * s2 / curv) if curv > 0 else float("inf")
    rel_profile = max(half_extent, sd_curv) * math.sqrt(design)
    # Bootstrap over pairs (or groups of pairs).
    rel_boot = float("nan")
    if p.bootstrap > 0 and n_groups >= BOOTSTRAP_MIN_PAIRS:
        rng = np.random.default_rng(p.seed)
        B = int(p.bootstrap)
        draw = rng.integers(0, n_groups, size=(B, n_groups))
        group_counts = np.zeros((B, n_groups))
        np.add.at(group_counts, (np.arange(B)[:, None], draw), 1.0)
        counts = group_counts[:, g]                                      # (B, n): each pair as often as its group
        lf_b = _grid_minima((counts * w[None]) @ rho, logf)
        lo_p, hi_p = np.percentile(lf_b, _SIGMA_PERCENTILES)
        rel_boot = 0.5 * float(hi_p - lo_p)
    rel_std = max(rel_profile, rel_boot) if math.isfinite(rel_boot) else rel_profile
    confidence = 0.0 if at_bound else 1.0 / (1.0 + (rel_std / p.confidence_scale) ** 2)
    well = (not at_bound) and confidence >= p.min_confidence and n_groups >= p.min_groups
    if well:
        reason = ""
    elif at_bound:
        reason = "cost minimum at the end of the focal range (flat cost or focal outside the range)"
    elif n_groups < p.min_groups:
        reason = f"too few independent pairs / groups ({n_groups} < {p.min_groups})"
    else:
        reason = (f"focal poorly determined (rel. std {rel_std:.3g} > {p.confidence_scale:.3g}: little rotation, "
                  "degenerate motion or noisy F)")
    f_hat = math.exp(lf_hat)
    gap_hat = gap(F, np.array([f_hat]), (width, height))[:, 0]
    return FocalEstimate(focal_px=f_hat, vfov_deg=vfov_from_focal(f_hat, height), rel_std=float(rel_std),
                         confidence=float(confidence), well_posed=bool(well), pairs_used=n, n_eff=n_eff,
                         groups_used=n_groups, pairs_rejected=rejected, design_effect=design,
                         at_bound=bool(at_bound), rel_std_profile=float(rel_profile),
                         rel_std_bootstrap=rel_boot, cost_min=J_min, gap_median=float(np.median(gap_hat)),
                         reason=reason, grid_focal_px=np.exp(logf), grid_cost=J)


def estimate_focal_rotating(homographies: Sequence[np.ndarray], image_size: Tuple[int, int],
                            weights: Optional[Sequence[float]] = None, params: Optional[SelfCalibParams] = None,
                            groups: Optional[Sequence[int]] = None) -> FocalEstimate:
    """Focal (px) of a camera that (nearly) only rotates, from its homographies x_b ~ H x_a (pixels): the search,
    uncertainty and well_posed rule of estimate_focal on ``rotation_gap`` (see module doc)."""
    return estimate_focal(homographies, image_size, weights, params, groups, gap=rotation_gap,
                          usable=_usable_homography, what="homographies")


def design_conditioning(pts_a: np.ndarray, pts_b: np.ndarray) -> float:
    """How well correspondences determine F: ratio s8 / s9 of the two smallest singular values of the
    Hartley-normalised eight-point design matrix (N, 9).

    pts_a, pts_b: (N, 2) px, N >= 9. General motion with parallax: s9 ~ noise, s8 ~ signal, ratio >> 1. Pure
    rotation or a planar scene: a 3-parameter family F = [e]_x H fits, s7 ~ s8 ~ s9 ~ noise, ratio ~ 1
    (noise-free: s8 ~ s9 ~ 0). Returns inf when s9 is exactly 0 while s8 is not."""
    from .eight_point import _epipolar_rows, hartley_normalise
    pa, pb = np.asarray(pts_a, float), np.asarray(pts_b, float)
    if len(pa) < 9:
        raise ValueError(f"need at least 9 correspondences, got {len(pa)}")
    xa, _ = hartley_normalise(pa)
    xb, _ = hartley_normalise(pb)
    s = np.linalg.svd(_epipolar_rows(xa, xb), compute_uv=False)
    return float(s[7] / s[8]) if s[8] > 0 else float("inf")
