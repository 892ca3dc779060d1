"""Our own (biased) RANSAC for the fundamental matrix and the homography, thesis eq. 5.21-5.23.

    d_RANSAC = d_rep + b * d_cVAE,   d_cVAE = s_RT * |R_8P - R_cVAE|_F + |t_8P - t_cVAE|_2

* d_rep is the MSAC (truncated quadratic) cost  sum_i min(e_i^2 / th^2, 1)  over all putative matches, with
  e_i the Sampson distance (F) or half symmetric transfer error (H) in full-resolution pixels. Its unit is
  "outlier equivalents": an outlier costs exactly 1, a perfect inlier 0. So b reads as "how many outliers one
  unit of d_cVAE is worth". d_cVAE is at most 2 * s_RT * sqrt(2) + 2 (~7.7 with s_RT = 2); a 1 deg rotation
  difference is ~0.049, a 10 deg translation-direction difference ~0.17. With the thesis/DESIGN schedule
  b_i = i * 10..20 (i = 1..10) the bias grows from "a few outliers per 10 deg" to "the target wins unless the
  data disagree by tens of matches" -- a sensible range for 100..1000 matches per pair.
* Hypotheses come from vectorised minimal samples (8 points for F, 4 for H); the sample stream depends only on
  the seed and the number of matches, and adaptive termination uses only the unbiased inlier count, so the
  biased and unbiased runs score the *same* hypothesis set and b = 0 reproduces plain RANSAC bit-exactly
  (the d_cVAE term is not even evaluated when b = 0).
* Local optimisation (LO-RANSAC): the selected hypothesis is re-fitted by least squares on its inliers with
  Sampson-gradient IRLS weights (F) and accepted only while the biased score decreases.
* For H the translation is unknown and d_cVAE keeps only the rotation term.
* Target-guided hypotheses (biased runs only, so b = 0 is untouched): the target pose itself as a model
  (F_T = C^-T [t]_x R C^-1, H_T = C R C^-1) and its least-squares re-fit on the matches it explains are
  appended to the hypothesis set. Minimal samples rarely land exactly on a minority / weakly supported
  motion, so without them a strong bias could only pick "the nearest random hypothesis" (measured: 3 deg
  away on a 35 % minority motion). With them, a strong bias follows the target as far as the data allow,
  and the selection rule is still exactly argmin d_rep + b * d_cVAE over the (extended) set.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from .eight_point import (decompose_essential, eight_point, essential_from_fundamental, rays,
                          sampson_sq, sampson_weights)
from .homography import (PLANAR_MAX_TILT_DEG, PLANAR_MIN_EXCESS, homography_dlt, planar_rotation_from_homography,
                         rotation_from_homography, transfer_sq)

MODEL_F = "F"
MODEL_H = "H"
#: Minimal sample sizes.
MINIMAL = {MODEL_F: 8, MODEL_H: 4}
#: Default relative weight of rotation vs translation in d_cVAE (thesis s_R/T).
DEFAULT_S_RT = 2.0


@dataclass
class RansacParams:
    """threshold_px: inlier threshold on the (Sampson / transfer) error in full-resolution px.
    max_iterations / min_iterations: bounds on the number of minimal-sample hypotheses; batch: hypotheses
    scored per numpy call. confidence: adaptive-termination probability. lo_iterations: LO re-fits.
    s_rt: s_R/T of eq. 5.22. seed: base RNG seed (the caller mixes in the frame pair for per-pair seeds).
    cheirality_points: matches used to pick the E decomposition of every hypothesis in biased runs.
    planar_homography: a final homography whose C^-1 H C is not a rotation (sigma_1 / sigma_3 - 1 over
    planar_min_excess) is read as the floor (normal within planar_max_tilt_deg of the camera's up) seen by a
    translating camera, and gives that decomposition's rotation (homography.planar_rotation_from_homography)."""

    threshold_px: float = 2.0
    max_iterations: int = 512
    min_iterations: int = 64
    batch: int = 64
    confidence: float = 0.999
    lo_iterations: int = 4
    s_rt: float = DEFAULT_S_RT
    seed: int = 0
    cheirality_points: int = 64
    # on (twenty-seventh session): rotation drift at the true focal, mocap mo1 49.4 -> 15.2 deg over 139 frames,
    # m6 1.1 -> 0.6, m11 0.7 -> 0.6, no bag worse; gm-estimate subject mm mo1 148.2 -> 84.2, mocap m1-m14 flat /
    # obstacle 29.8 / 110.8 -> 30.4 / 109.9, mo1-mo15 in the log
    planar_homography: bool = True
    planar_min_excess: float = PLANAR_MIN_EXCESS
    planar_max_tilt_deg: float = PLANAR_MAX_TILT_DEG


@dataclass
class PoseTarget:
    """Bias target of one pair: R (3, 3) R_ba and unit t (3,) t_ba (t may be None: rotation-only bias)."""

    R: np.ndarray
    t: Optional[np.ndarray] = None


@dataclass
class RansacResult:
    """Outcome of one (biased) RANSAC run.

    model: MODEL_F / MODEL_H; M: (3, 3) F or H; R: (3, 3) R_ba; t: (3,) unit t_ba (None for H);
    inliers: (N,) bool; d_rep, d_cvae (nan when no target), score = d_rep + b * d_cvae (as used for selection);
    n_hypotheses: minimal-sample hypotheses scored; chosen: index of the selected hypothesis before LO;
    hyp_d_rep / hyp_d_cvae: (n_hypotheses,) per-hypothesis costs (d_cvae only filled when b > 0).
    """

    model: str
    M: np.ndarray
    R: np.ndarray
    t: Optional[np.ndarray]
    inliers: np.ndarray
    d_rep: float
    d_cvae: float
    score: float
    bias_weight: float
    n_hypotheses: int
    chosen: int
    hyp_d_rep: np.ndarray = field(repr=False)
    hyp_d_cvae: np.ndarray = field(repr=False)

    @property
    def n_inliers(self) -> int:
        return int(self.inliers.sum())


def pose_distance(R: np.ndarray, t: Optional[np.ndarray], target: PoseTarget, s_rt: float) -> np.ndarray:
    """d_cVAE of eq. 5.22 for (..., 3, 3) R and (..., 3) unit t (t or target.t None: rotation term only)."""
    d = s_rt * np.linalg.norm(R - target.R, axis=(-2, -1))
    if t is not None and target.t is not None:
        d = d + np.linalg.norm(t - target.t, axis=-1)
    return d


def _msac(err_sq: np.ndarray, th: float) -> np.ndarray:
    return np.minimum(err_sq / (th * th), 1.0).sum(axis=-1)


class _Kit:
    """Model-specific operations for the generic loop."""

    def __init__(self, model: str, pts_a: np.ndarray, pts_b: np.ndarray, C: np.ndarray, n_cheir: int,
                 params: Optional["RansacParams"] = None):
        self.model, self.pa, self.pb, self.C = model, pts_a, pts_b, C
        self.params = params
        self.ra, self.rb = rays(pts_a, C), rays(pts_b, C)
        n = len(pts_a)
        # Fixed, evenly spread subset for the per-hypothesis cheirality vote (deterministic, seed-independent).
        self.cheir_idx = np.unique(np.linspace(0, n - 1, min(n, n_cheir)).astype(int))

    def fit(self, ia: np.ndarray, ib: np.ndarray, w: Optional[np.ndarray] = None) -> np.ndarray:
        return eight_point(ia, ib, w) if self.model == MODEL_F else homography_dlt(ia, ib, w)

    def err(self, M: np.ndarray) -> np.ndarray:
        return sampson_sq(M, self.pa, self.pb) if self.model == MODEL_F else transfer_sq(M, self.pa, self.pb)

    def poses(self, M: np.ndarray, inlier_mask: np.ndarray):
        """R (S, 3, 3), t (S, 3) or None for hypotheses M (S, 3, 3); inlier_mask (S, N) votes in cheirality."""
        if self.model == MODEL_H:
            return rotation_from_homography(M, self.C), None
        E = essential_from_fundamental(M, self.C)
        idx = self.cheir_idx
        R, t, _ = decompose_essential(E, self.ra[idx], self.rb[idx], inlier_mask[:, idx])
        return R, t

    def final_pose(self, M: np.ndarray, inliers: np.ndarray):
        if self.model == MODEL_H:
            p = self.params
            if p is not None and p.planar_homography:
                R, _ = planar_rotation_from_homography(M, self.C, self.pa[inliers], self.pb[inliers],
                                                       p.planar_min_excess, p.planar_max_tilt_deg)
                return R, None
            return rotation_from_homography(M, self.C), None
        E = essential_from_fundamental(M[None], self.C)
        R, t, _ = decompose_essential(E, self.ra, self.rb, inliers[None])
        return R[0], t[0]


def _guided_hypotheses(kit: "_Kit", target: PoseTarget, th2: float) -> Optional[np.ndarray]:
    """(G, 3, 3) models from the target pose: the target model and its re-fit on its inliers (see module doc)."""
    Cinv = np.linalg.inv(kit.C)
    if kit.model == MODEL_H:
        M_t = kit.C @ target.R @ Cinv
    else:
        if target.t is None:
            return None
        tx = np.array([[0, -target.t[2], target.t[1]], [target.t[2], 0, -target.t[0]],
                       [-target.t[1], target.t[0], 0]])
        M_t = Cinv.T @ tx @ target.R @ Cinv
    M_t = M_t / np.linalg.norm(M_t)
    out = [M_t]
    inl = kit.err(M_t) < th2
    if inl.sum() >= 2 * MINIMAL[kit.model]:
        out.append(kit.fit(kit.pa[inl], kit.pb[inl]))
    return np.stack(out)


def run_ransac(model: str, pts_a: np.ndarray, pts_b: np.ndarray, C: np.ndarray, params: RansacParams,
               seed: int, target: Optional[PoseTarget] = None, bias_weight: float = 0.0) -> RansacResult:
    """(Biased) RANSAC + LO for model F or H.

    pts_a, pts_b: (N, 2) full-resolution px, N >= minimal sample size (8 for F, 4 for H). C: (3, 3) intrinsics
    with the current focal (used for E = C^T F C, R from H, and cheirality). seed: RNG seed of this pair.
    target / bias_weight: eq. 5.23 bias (ignored when bias_weight == 0 or target is None).
    """
    m = MINIMAL[model]
    n = len(pts_a)
    if n < m:
        raise ValueError(f"need at least {m} matches for model {model}, got {n}")
    kit = _Kit(model, pts_a, pts_b, C, params.cheirality_points, params)
    th = float(params.threshold_px)
    th2 = th * th
    biased = target is not None and bias_weight > 0.0
    target_index = -1   # index of the target-pose hypothesis in biased runs
    rng = np.random.default_rng(seed)
    models, d_reps, d_cvaes, n_inl = [], [], [], []
    total, best_inl = 0, 0
    while total < params.max_iterations:
        k = min(params.batch, params.max_iterations - total)
        # k distinct-index samples: argpartition of uniform keys is a vectorised draw without replacement.
        sample = np.argpartition(rng.random((k, n)), m - 1, axis=1)[:, :m]
        M = kit.fit(pts_a[sample], pts_b[sample])
        e = kit.err(M)
        d_rep = _msac(e, th)
        inl = e < th2
        cnt = inl.sum(axis=1)
        if biased:
            R, t = kit.poses(M, inl)
            d_cvaes.append(pose_distance(R, t, target, params.s_rt))
        models.append(M)
        d_reps.append(d_rep)
        n_inl.append(cnt)
        total += k
        best_inl = max(best_inl, int(cnt.max()))
        # Standard adaptive termination on the unbiased inlier ratio (keeps the hypothesis set b-independent).
        w = best_inl / n
        if total >= params.min_iterations:
            if w >= 1.0:
                break
            p_good = w ** m
            if p_good > 0:
                need = np.log(1.0 - params.confidence) / np.log(max(1e-300, 1.0 - p_good))
                if total >= need:
                    break
    if biased:
        guided = _guided_hypotheses(kit, target, th2)
        if guided is not None:
            e = kit.err(guided)
            inl = e < th2
            R, t = kit.poses(guided, inl)
            dc = pose_distance(R, t, target, params.s_rt)
            # Hypothesis 0 *is* the target pose: decomposing its F again could flip t when the data
            # contradict the target (its few "inliers" triangulate behind the camera), so use it as is.
            target_index = total
            dc[0] = 0.0
            models.append(guided)
            d_reps.append(_msac(e, th))
            d_cvaes.append(dc)
            total += len(guided)
    models_a = np.concatenate(models)
    d_rep_a = np.concatenate(d_reps)
    d_cvae_a = np.concatenate(d_cvaes) if biased else np.full(total, np.nan)
    score_a = d_rep_a + bias_weight * d_cvae_a if biased else d_rep_a
    # Ties are broken by the lowest index (np.argmin), so results are deterministic.
    chosen = int(np.argmin(score_a))
    best_M = models_a[chosen]
    best_e = kit.err(best_M)
    best_inliers = best_e < th2

    def _pose(M_, inl_, is_target):
        if is_target:
            return target.R.copy(), (None if model == MODEL_H else target.t.copy())
        return kit.final_pose(M_, inl_)

    best_is_target = chosen == target_index

    def _score(M_, inl_, e_, is_target=False):
        dr = float(_msac(e_, th))
        if not biased:
            return dr, dr, np.nan
        R_, t_ = _pose(M_, inl_, is_target)
        dc = float(pose_distance(R_, t_, target, params.s_rt))
        return dr + bias_weight * dc, dr, dc

    best_score, best_dr, best_dc = _score(best_M, best_inliers, best_e, best_is_target)
    for _ in range(params.lo_iterations):
        if best_inliers.sum() <= m:
            break
        ia, ib = pts_a[best_inliers], pts_b[best_inliers]
        w = sampson_weights(best_M, ia, ib) if model == MODEL_F else None
        M_new = kit.fit(ia, ib, w)
        e_new = kit.err(M_new)
        inl_new = e_new < th2
        s_new, dr_new, dc_new = _score(M_new, inl_new, e_new)
        if not s_new < best_score - 1e-9:
            break
        best_M, best_e, best_inliers, best_is_target = M_new, e_new, inl_new, False
        best_score, best_dr, best_dc = s_new, dr_new, dc_new
    R, t = _pose(best_M, best_inliers, best_is_target)
    if not biased and target is not None:
        best_dc = float(pose_distance(R, t, target, params.s_rt))  # reported only, not used for selection
    return RansacResult(model=model, M=best_M, R=R, t=t, inliers=best_inliers, d_rep=best_dr, d_cvae=best_dc,
                        score=best_score, bias_weight=float(bias_weight), n_hypotheses=total, chosen=chosen,
                        hyp_d_rep=d_rep_a, hyp_d_cvae=d_cvae_a)
