"""Offline visual-odometry API (pure core, no ROS): per-frame deltas and biased re-runs on cached matches.

    vo = VisualOdometry(OdometryParams())
    d = vo.process(frame_index, stamp, image_gray)      # Delta for pair (previous frame, this frame) or None
    ds = vo.rerun_biased(frame_indices, T_world_camera (M, 4, 4), bias_weight, focal_px)   # M - 1 Deltas
    ds = answer_bias_target(vo, frame_indices, T_world_camera, bias_weight, focal_px, ...)  # a BiasTarget, as the node
    vo.set_focal(f_px); vo.release(frame_indices); vo.summary()
    vo.match_pair(a, b)          # any pair of frames whose features are cached (e.g. a = b - 8): its F is kept
    est = vo.focal_estimate()    # focal self-calibration from the kept F (self_calibration.py)
    est = estimate_focal_from_images(images)           # offline: the same from a list of grey images

Convention (CameraDelta.msg): p_b = R_ba p_a + t_ba, frame a earlier, t_ba unit (scale unknown).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Dict, List, Optional, Sequence

import numpy as np

from .biased_ransac import MODEL_F, MODEL_H, PoseTarget, RansacParams, RansacResult, pose_distance, run_ransac
from .eight_point import intrinsics
from .ground_plane import GroundPlane, GroundPlaneParams, ground_plane_from_pair
from .features import DEFAULT_CACHE_PAIRS, FeatureExtractor, FeatureParams, Features, LRUCache, Matches
from .model_selection import (MODEL_FUNDAMENTAL, MODEL_HOMOGRAPHY, MODEL_NAMES, MODEL_NONE, MODEL_STATIC,
                              PairClassification, SelectionParams, classify_pair, model_seed)
from gm_estimator.geometry import focal_from_vfov  # noqa: F401 (re-exported for callers)

from .self_calibration import FocalEstimate, SelfCalibParams, design_conditioning
from .self_calibration import estimate_focal as _focal_from_fundamentals
from .self_calibration import estimate_focal_rotating as _focal_from_homographies
from .wide_rotation import (DEFAULT_MAX_DISAGREEMENT_DEG, DEFAULT_ROTATION_SPAN, DEFAULT_WIDE_MODEL,
                            DEFAULT_WIDE_WEIGHT, WIDE_MODELS,
                            blend_orientations, delta_from_orientations, rotation_angle_deg)

#: Default initial vertical field of view when the focal is unknown (DESIGN/brief: 70 deg).
DEFAULT_VFOV_DEG = 70.0
#: Default bound on the fundamental matrices kept for the focal self-calibration (~150 bytes each).
DEFAULT_CACHE_FUNDAMENTALS = 4000
#: Default frame spans of the offline self-calibration pairs (i - span, i): ~0.27 and ~0.53 s at 30 fps, so
#: the camera has rotated by a degree or more (consecutive pairs: ~0.2 deg, too little; bench_focal.py),
#: while the pairs still share hundreds of SIFT matches.
DEFAULT_FOCAL_SPANS = (8, 16)
#: Default stride between the later frames of consecutive self-calibration pairs.
DEFAULT_FOCAL_STRIDE = 2


def delta_from_poses(T_wa: np.ndarray, T_wb: np.ndarray):
    """Target delta from two T_world_camera (4, 4): R_ba = R_wb^T R_wa, t_ba = R_wb^T (c_a - c_b) normalised.

    Returns (R (3, 3), t (3,) unit or None when the centres coincide)."""
    R_wa, c_a = T_wa[:3, :3], T_wa[:3, 3]
    R_wb, c_b = T_wb[:3, :3], T_wb[:3, 3]
    R = R_wb.T @ R_wa
    t = R_wb.T @ (c_a - c_b)
    nt = np.linalg.norm(t)
    return R, (t / nt if nt > 1e-12 else None)


@dataclass
class Delta:
    """Python mirror of gm_msgs/CameraDelta.

    R: (3, 3) R_ba; t: (3,) unit t_ba (zeros when translation unknown); model: MODEL_* constant;
    median_shift_px: median displacement of the inlier matches (all matches for static); score: d_RANSAC of the
    chosen hypothesis (MSAC outlier equivalents + b * d_cVAE, lower is better); focal_px: focal used for E and
    R-from-H; stamp_a / stamp_b: opaque stamps as passed to process(). d_rep / d_cvae: the two parts of score.
    rotation_span: frames between the frames of the wider pair blended into R through the chained orientations
    (wide_rotation.py; 1: R is this pair's own). t is always this pair's own.
    """

    frame_index_a: int
    frame_index_b: int
    stamp_a: Any
    stamp_b: Any
    model: int
    valid: bool
    translation_known: bool
    reason: str
    R: np.ndarray = field(default_factory=lambda: np.eye(3))
    t: np.ndarray = field(default_factory=lambda: np.zeros(3))
    num_matches: int = 0
    num_inliers: int = 0
    median_shift_px: float = float("nan")
    score: float = float("nan")
    focal_px: float = float("nan")
    window_id: int = 0
    iteration: int = 0
    bias_weight: float = 0.0
    d_rep: float = float("nan")
    d_cvae: float = float("nan")
    rotation_span: int = 1
    #: the ground's up in camera b from the wide pair's scene points (ground_plane.py); not part of CameraDelta
    #: (the odometry node publishes it as gm_msgs/GroundPlane). None where no pair was tried.
    ground: Optional[GroundPlane] = None

    @property
    def model_name(self) -> str:
        return MODEL_NAMES.get(self.model, "?")


@dataclass
class OdometryParams:
    """features / ransac / selection: sub-parameters. vfov_deg: initial focal guess as vertical FoV, used until
    set_focal() (or focal_px here) is given. cache_frames: features kept (LRU); cache_pairs: match records;
    cache_fundamentals: F of fundamental pairs kept for focal_estimate(), and as many H of homography pairs for
    focal_estimate_rotating() (LRU, independent of release()). rotation_span: a pair's rotation is blended (weight
    wide_weight) with that of the pair (the frame processed rotation_span frames earlier, this frame) where that
    one is valid (1: the pair's own only; default 8, wide_rotation.py says why and what was measured);
    max_disagreement_deg: a wide rotation further than this from the pair's own is not taken; wide_model: which of
    the wide pair's models gives its rotation ("fundamental" or "selected", wide_rotation.py)."""

    features: FeatureParams = field(default_factory=FeatureParams)
    ransac: RansacParams = field(default_factory=RansacParams)
    selection: SelectionParams = field(default_factory=SelectionParams)
    vfov_deg: float = DEFAULT_VFOV_DEG
    focal_px: Optional[float] = None
    cache_frames: int = DEFAULT_CACHE_PAIRS + 1
    cache_pairs: int = DEFAULT_CACHE_PAIRS
    cache_fundamentals: int = DEFAULT_CACHE_FUNDAMENTALS
    rotation_span: int = DEFAULT_ROTATION_SPAN
    max_disagreement_deg: float = DEFAULT_MAX_DISAGREEMENT_DEG
    wide_weight: float = DEFAULT_WIDE_WEIGHT
    wide_model: str = DEFAULT_WIDE_MODEL
    ground_plane: GroundPlaneParams = field(default_factory=GroundPlaneParams)

    def __post_init__(self):
        if not 1 <= int(self.rotation_span) < int(self.cache_frames):
            raise ValueError(f"rotation_span must be in [1, cache_frames - 1 = {int(self.cache_frames) - 1}], "
                             f"got {self.rotation_span}")
        if not 0.0 <= self.wide_weight <= 1.0:
            raise ValueError(f"wide_weight must be in [0, 1], got {self.wide_weight}")
        if self.wide_model not in WIDE_MODELS:
            raise ValueError(f"wide_model {self.wide_model!r}: one of {', '.join(WIDE_MODELS)}")
        if not self.max_disagreement_deg > 0:
            raise ValueError(f"max_disagreement_deg must be > 0, got {self.max_disagreement_deg}")


@dataclass
class _PairRecord:
    matches: Matches
    cls: PairClassification
    stamp_a: Any
    stamp_b: Any


def _pair_seed(a: int, b: int) -> int:
    return (int(a) * 1000003 + int(b)) % (2 ** 31)


class VisualOdometry:
    """SIFT + (biased) RANSAC odometry over a stream of grey images. Not thread-safe; one per node."""

    def __init__(self, params: Optional[OdometryParams] = None):
        self.params = params or OdometryParams()
        self._extractor = FeatureExtractor(self.params.features)
        self._frames = LRUCache(self.params.cache_frames)     # index -> (Features, stamp)
        self._pairs = LRUCache(self.params.cache_pairs)       # (a, b) -> _PairRecord
        self._focal: Optional[float] = self.params.focal_px
        self._image_size: Optional[tuple] = None
        self._last: Optional[int] = None
        self._counts: Dict[str, int] = {name: 0 for name in MODEL_NAMES.values()}
        #: (a, b) -> (F (3, 3), inliers, design conditioning, image size) of every pair classified fundamental
        #: (self-calibration input).
        self._fundamentals = LRUCache(self.params.cache_fundamentals)
        #: (a, b) -> (H (3, 3), inliers, nan, image size) of every pair classified homography (rotating-camera
        #: self-calibration input).
        self._homographies = LRUCache(self.params.cache_fundamentals)
        #: last per-frame timings in seconds: detect, match, ransac (model selection incl. both RANSACs), wide
        #: (matching and classifying the wide-baseline pair).
        self.last_timing: Dict[str, float] = {}
        #: index -> (3, 3) chained orientation A_i of camera i (p_i = A_i p_0, wide_rotation.py); the gauge is
        #: the first frame after a (re)start of the stream.
        self._orientation = LRUCache(self.params.cache_frames)
        #: processed frame indices, newest last (at most rotation_span): the wide pair's earlier frame.
        self._recent: List[int] = []
        #: (earlier, later) -> _PairRecord of the wide-baseline pairs, for biased re-runs.
        self._wide_pairs = LRUCache(self.params.cache_pairs)

    # ----------------------------------------------------------------------------------------------- focal
    @property
    def focal_px(self) -> Optional[float]:
        """Current focal in px (None before the first image when only a FoV guess is configured)."""
        return self._focal

    def set_focal(self, f_px: float) -> None:
        """Set the focal (px) used for E = C^T F C and R from H from now on (e.g. the estimator's estimate)."""
        if not (f_px > 0 and math.isfinite(f_px)):
            raise ValueError(f"focal must be positive and finite, got {f_px}")
        self._focal = float(f_px)

    def _C(self, focal: Optional[float] = None) -> np.ndarray:
        f = focal if focal is not None else self._focal
        return intrinsics(f, self._image_size)

    # -------------------------------------------------------------------------------------------- process
    def add_features(self, frame_index: int, stamp: Any, image_gray: np.ndarray) -> Features:
        """Detect and cache one frame's features without pairing it (no Delta, no chained orientation); process()
        does this first. Alone, for passes that need only chosen pairs (match_pair), such as the focal
        self-calibration over a whole recording. image_gray: (H, W) uint8."""
        img = np.asarray(image_gray)
        size = (int(img.shape[1]), int(img.shape[0]))
        if self._image_size != size:
            if self._image_size is not None:
                self._last = None  # resolution change: do not match across it
                self._recent = []
            self._image_size = size
        if self._focal is None:
            self._focal = focal_from_vfov(self.params.vfov_deg, size[1])
        feats = self._extractor.detect(img)
        self._frames.put(int(frame_index), (feats, stamp))
        return feats

    def process(self, frame_index: int, stamp: Any, image_gray: np.ndarray) -> Optional[Delta]:
        """Add one frame; returns the Delta of (previous processed frame -> this frame), None for the first.

        image_gray: (H, W) uint8 (or anything FeatureExtractor.detect accepts). Never raises on bad content:
        a textureless image yields an invalid Delta with a reason.
        """
        import time
        frame_index = int(frame_index)
        t0 = time.perf_counter()
        feats = self.add_features(frame_index, stamp, image_gray)
        t1 = time.perf_counter()
        prev, self._last = self._last, frame_index
        self.last_timing = {"detect": t1 - t0, "match": 0.0, "ransac": 0.0, "wide": 0.0}
        if prev is None or prev == frame_index:
            if prev is None:  # a (re)start: the orientation gauge is this frame
                self._orientation.put(frame_index, np.eye(3))
                self._recent = [frame_index]
            return None
        fa, stamp_a = self._frames.get(prev)
        delta, rec = self._pair(prev, frame_index, fa, feats, stamp_a, stamp)
        t2 = time.perf_counter()
        span = self.params.rotation_span
        partner = self._recent[-span] if len(self._recent) >= span else self._recent[0]
        R_wide, wide = None, None
        if span > 1 and partner != prev:
            wide = self._wide_record(partner, frame_index)
            R_wide = _rotation_of(*self._wide_rotation(wide.cls)) if wide is not None else None
        self.last_timing["wide"] = time.perf_counter() - t2
        t3 = time.perf_counter()
        ground_from, ground_rec = (partner, wide) if wide is not None else (prev, rec)
        delta.ground = self._ground_plane(ground_from, frame_index, ground_rec)
        self.last_timing["ground"] = time.perf_counter() - t3
        A = self._orient(delta, self._orientation.get(prev), self._orientation.get(partner), R_wide,
                         len(self._recent) - self._recent.index(partner))
        self._orientation.put(frame_index, A)
        self._recent = (self._recent + [frame_index])[-span:]
        self._counts[delta.model_name] += 1
        return delta

    def _wide_record(self, a: int, b: int) -> Optional[_PairRecord]:
        """The (cached, else matched and classified, unbiased) record of the wide pair (a, b); None when a
        frame's features are no longer cached. Not kept for the focal self-calibration (match_pair keeps the
        pairs asked for, at the spans asked for)."""
        rec = self._wide_pairs.get((a, b))
        if rec is not None:
            return rec
        fa, fb = self._frames.get(a), self._frames.get(b)
        if fa is None or fb is None or fa[0].image_size != fb[0].image_size:
            return None
        m, cls = self._match_and_classify(a, b, fa[0], fb[0])
        rec = _PairRecord(m, cls, fa[1], fb[1])
        self._wide_pairs.put((a, b), rec)
        return rec

    def _ground_plane(self, a: int, b: int, rec: _PairRecord) -> GroundPlane:
        """The ground's up in camera b from the scene points of pair (a, b): the inliers of its unbiased F,
        decomposed with the current focal (ground_plane.py). The F is used whatever model the selection chose: a
        camera that moves over a textured floor is often a homography pair, and its F still has the parallax."""
        f = rec.cls.fundamental
        if f is None:
            return GroundPlane(a, b, False, f"no fundamental matrix: {rec.cls.reason}")
        if f.t is None or f.n_inliers < self.params.selection.min_inliers:
            return GroundPlane(a, b, False, f"no usable fundamental matrix ({f.n_inliers} inliers)")
        m = rec.matches
        return ground_plane_from_pair(a, b, m.pts_a[f.inliers], m.pts_b[f.inliers], self._C(), f.R, f.t,
                                      self.params.ground_plane, _pair_seed(a, b))

    def _wide_rotation(self, cls: PairClassification) -> tuple[int, Optional[RansacResult]]:
        """The model whose rotation a wide pair contributes and its unbiased RANSAC: the selected one, or its F
        where the selection chose H (OdometryParams.wide_model, wide_rotation.py)."""
        f = cls.fundamental
        if (self.params.wide_model == "fundamental" and cls.model == MODEL_HOMOGRAPHY and f is not None
                and f.n_inliers >= self.params.selection.min_inliers):
            return MODEL_FUNDAMENTAL, f
        return cls.model, cls.result

    def _orient(self, d: Delta, A_prev: Optional[np.ndarray], A_partner: Optional[np.ndarray],
                R_wide: Optional[np.ndarray], span: int) -> np.ndarray:
        """Blend the wide pair's rotation into ``d`` (in place) where both are valid and agree, and return the
        orientation of d's later camera (wide_rotation.py). A_prev / A_partner: orientations of d's earlier
        frame and of the wide pair's earlier frame (None: unknown); R_wide: the wide pair's R_{b <- partner}
        (None: no usable wide pair); span: frames between the wide pair's frames."""
        rotates = d.valid and d.model in (MODEL_FUNDAMENTAL, MODEL_HOMOGRAPHY)
        if A_prev is None:  # no chain to continue (cannot happen for the latest frame): restart the gauge
            return np.eye(3)
        if R_wide is not None and A_partner is not None:
            A_wide = R_wide @ A_partner
            if not d.valid:  # the pair itself failed: the wide pair still places this camera
                return A_wide
            if rotates and rotation_angle_deg(delta_from_orientations(A_wide, A_prev), d.R) <= \
                    self.params.max_disagreement_deg:
                A = blend_orientations(d.R @ A_prev, A_wide, self.params.wide_weight)
                # t stays the pair's own: re-fitted to the new R it was worse (README, twelfth session)
                d.R, d.rotation_span = delta_from_orientations(A, A_prev), int(span)
                return A
        # static pairs stay static; invalid ones without a wide pair add no rotation (as a chained path does)
        return (d.R if rotates else np.eye(3)) @ A_prev

    def _pair(self, a: int, b: int, fa: Features, fb: Features, stamp_a, stamp_b):
        import time
        t0 = time.perf_counter()
        m = self._extractor.match(fa, fb)
        t1 = time.perf_counter()
        cls = classify_pair(m.pts_a, m.pts_b, self._C(), self.params.ransac, self.params.selection,
                            _pair_seed(a, b))
        t2 = time.perf_counter()
        self.last_timing.update(match=t1 - t0, ransac=t2 - t1)
        rec = _PairRecord(m, cls, stamp_a, stamp_b)
        self._pairs.put((a, b), rec)
        self._keep_for_focal(a, b, cls, m)
        return self._delta(a, b, rec, cls.result, self._focal), rec

    def _match_and_classify(self, a: int, b: int, fa: Features, fb: Features) -> tuple:
        """Match and classify (unbiased) the pair (a, b): (Matches, PairClassification)."""
        m = self._extractor.match(fa, fb)
        return m, classify_pair(m.pts_a, m.pts_b, self._C(), self.params.ransac, self.params.selection,
                                _pair_seed(a, b))

    def _delta(self, a: int, b: int, rec: _PairRecord, res: Optional[RansacResult], focal: float,
               bias: float = 0.0, target: Optional[PoseTarget] = None) -> Delta:
        cls = rec.cls
        d = Delta(a, b, rec.stamp_a, rec.stamp_b, cls.model, False, False, cls.reason,
                  num_matches=cls.num_matches, median_shift_px=cls.median_shift_px, focal_px=float(focal),
                  bias_weight=float(bias))
        if cls.model == MODEL_STATIC:
            d.valid = True
            d.num_inliers = cls.num_matches
            d.d_rep = 0.0
            # The static decision is data-driven and not re-opened by the bias; report the distance only.
            d.d_cvae = float(pose_distance(np.eye(3), None, target, self.params.ransac.s_rt)) if target else 0.0
            d.score = bias * d.d_cvae if target else 0.0
        elif cls.model in (MODEL_FUNDAMENTAL, MODEL_HOMOGRAPHY) and res is not None:
            d.valid = True
            d.R = res.R
            d.translation_known = res.t is not None
            d.t = res.t if res.t is not None else np.zeros(3)
            d.num_inliers = res.n_inliers
            sh = np.linalg.norm(rec.matches.pts_b[res.inliers] - rec.matches.pts_a[res.inliers], axis=1)
            d.median_shift_px = float(np.median(sh)) if len(sh) else float("nan")
            d.score, d.d_rep, d.d_cvae = res.score, res.d_rep, res.d_cvae
        return d

    # ------------------------------------------------------------------------------------------ biased
    def rerun_biased(self, frame_indices: Sequence[int], camera_poses_world: np.ndarray, bias_weight: float,
                     focal_px: Optional[float] = None, window_id: int = 0, iteration: int = 0) -> List[Delta]:
        """Biased RANSAC (eq. 5.23) for each consecutive pair of a window, on cached matches.

        frame_indices: (M,) increasing frame indices; camera_poses_world: (M, 4, 4) T_world_camera of the
        target (cVAE) path; bias_weight: b_cVAE >= 0; focal_px: focal for E / R-from-H (default: current).
        The pair's model (F / H / static / invalid) is the one chosen unbiased; a pair without cached matches
        is matched from cached features when both frames' features are still cached, else invalid.
        Returns M - 1 Deltas (window_id / iteration copied in).
        """
        idx = [int(i) for i in frame_indices]
        poses = np.asarray(camera_poses_world, dtype=float)
        if poses.shape != (len(idx), 4, 4):
            raise ValueError(f"camera_poses_world must be ({len(idx)}, 4, 4), got {poses.shape}")
        focal = float(focal_px) if focal_px is not None else self._focal
        span = self.params.rotation_span
        # Orientations chained inside the window (gauge: its first frame); the wide pair of the k-th frame is
        # (frame k - span, frame k) of the window, clipped at the window's first frame.
        orientation: Dict[int, np.ndarray] = {idx[0]: np.eye(3)} if idx else {}
        out: List[Delta] = []
        for k in range(len(idx) - 1):
            a, b = idx[k], idx[k + 1]
            R_t, t_t = delta_from_poses(poses[k], poses[k + 1])
            target = PoseTarget(R_t, t_t)
            rec = self._pairs.get((a, b))
            if rec is None:
                fa, fb = self._frames.get(a), self._frames.get(b)
                if fa is None or fb is None or self._image_size is None:
                    out.append(Delta(a, b, None, None, MODEL_NONE, False, False,
                                     "no cached matches or features for this pair", focal_px=float(focal or 0),
                                     window_id=window_id, iteration=iteration, bias_weight=float(bias_weight)))
                    continue
                _, rec = self._pair(a, b, fa[0], fb[0], fa[1], fb[1])
            res = self._biased(rec, a, b, focal, target, bias_weight)
            d = self._delta(a, b, rec, res, focal, float(bias_weight), target)
            d.window_id, d.iteration = int(window_id), int(iteration)
            j = max(0, k + 1 - span)
            R_wide = None
            if span > 1 and j < k:
                wide = self._wide_record(idx[j], b)
                if wide is not None:
                    R_w, t_w = delta_from_poses(poses[j], poses[k + 1])
                    model, _ = self._wide_rotation(wide.cls)
                    R_wide = _rotation_of(model, self._biased(wide, idx[j], b, focal, PoseTarget(R_w, t_w),
                                                              bias_weight, model))
            if a in orientation:
                orientation[b] = self._orient(d, orientation[a], orientation.get(idx[j]), R_wide, k + 1 - j)
            out.append(d)
        return out

    def _biased(self, rec: _PairRecord, a: int, b: int, focal: float, target: PoseTarget,
                bias_weight: float, model: Optional[int] = None) -> Optional[RansacResult]:
        """The biased RANSAC (eq. 5.23) of a cached pair in its unbiased model (or ``model``); None for static /
        invalid."""
        model = rec.cls.model if model is None else model
        if model not in (MODEL_FUNDAMENTAL, MODEL_HOMOGRAPHY):
            return None
        kind = MODEL_F if model == MODEL_FUNDAMENTAL else MODEL_H
        return run_ransac(kind, rec.matches.pts_a, rec.matches.pts_b, self._C(focal), self.params.ransac,
                          model_seed(self.params.ransac.seed, kind, _pair_seed(a, b)), target, float(bias_weight))

    # ------------------------------------------------------------------------------- focal self-calibration
    def _keep_for_focal(self, a: int, b: int, cls: PairClassification, m: Matches) -> None:
        if cls.result is None:
            return
        if cls.model == MODEL_FUNDAMENTAL:
            inl = cls.result.inliers
            cond = design_conditioning(m.pts_a[inl], m.pts_b[inl]) if inl.sum() >= 9 else float("nan")
            self._fundamentals.put((int(a), int(b)), (np.array(cls.result.M, dtype=float), cls.result.n_inliers,
                                                      cond, self._image_size))
        elif cls.model == MODEL_HOMOGRAPHY:
            self._homographies.put((int(a), int(b)), (np.array(cls.result.M, dtype=float), cls.result.n_inliers,
                                                      float("nan"), self._image_size))

    def match_pair(self, a: int, b: int) -> Optional[PairClassification]:
        """Match and classify any pair (a, b) of frames whose features are still cached (e.g. b - a = 8 for a
        wider baseline than consecutive frames) and keep its F for focal_estimate() when it is fundamental, its H
        for focal_estimate_rotating() when it is a homography.

        Does not touch the per-pair match cache, the summary() counts or last_timing, so the odometry's
        outputs are unchanged. Returns the classification (unbiased RANSAC result in .result), or None when a
        frame's features are not cached (never processed, or released)."""
        a, b = int(a), int(b)
        fa, fb = self._frames.get(a), self._frames.get(b)
        if fa is None or fb is None or self._image_size is None or a == b:
            return None
        if fa[0].image_size != fb[0].image_size:
            return None
        wide = self._wide_pairs.get((a, b))  # the wide pair of process(): matched and classified already
        m, cls = (wide.matches, wide.cls) if wide is not None else self._match_and_classify(a, b, fa[0], fb[0])
        self._keep_for_focal(a, b, cls, m)
        return cls

    def fundamental_pairs(self, min_span: int = 1, max_span: Optional[int] = None) -> List[tuple]:
        """Kept fundamental pairs of the current image size as (a, b, F (3, 3) px, inliers, conditioning), oldest
        first, with b - a within [min_span, max_span]. conditioning: design_conditioning() of the inliers."""
        return self._kept_pairs(self._fundamentals, min_span, max_span)

    def homography_pairs(self, min_span: int = 1, max_span: Optional[int] = None) -> List[tuple]:
        """Kept homography pairs, as fundamental_pairs() (conditioning nan)."""
        return self._kept_pairs(self._homographies, min_span, max_span)

    def _kept_pairs(self, cache: LRUCache, min_span: int, max_span: Optional[int]) -> List[tuple]:
        out = []
        for (a, b) in cache.keys():
            span = abs(b - a)
            if span >= min_span and (max_span is None or span <= max_span):
                M, n_inl, cond, size = cache.get((a, b))   # gets in key order keep the LRU order
                if size == self._image_size:
                    out.append((a, b, M, n_inl, cond))
        return out

    def focal_estimate(self, params: Optional[SelfCalibParams] = None, min_span: int = 1,
                       max_span: Optional[int] = None) -> FocalEstimate:
        """Focal self-calibration (self_calibration.estimate_focal) from the kept fundamental pairs with span
        b - a in [min_span, max_span], weighted by their inlier counts, bootstrapped in time blocks of the
        largest span used (pairs whose later frames b fall in one block share frames: one group), pairs with
        an ill-conditioned F (design conditioning < params.min_conditioning) dropped. Reads no camera info:
        only images.
        Returns a FocalEstimate (focal_px, vfov_deg, confidence, well_posed, pairs_used, rel_std, ...);
        focal_px is nan before any fundamental pair. Does not call set_focal(): the caller decides."""
        pairs = self.fundamental_pairs(min_span, max_span)
        if self._image_size is None or not pairs:
            return FocalEstimate(float("nan"), float("nan"), float("inf"), 0.0, False, 0,
                                 reason="no fundamental pairs yet")
        Fs, w, groups = _self_calibration_inputs(pairs)
        cond = np.array([p[4] for p in pairs], dtype=float)
        return _focal_from_fundamentals(Fs, self._image_size, w, params, groups=groups, conditioning=cond)

    def focal_estimate_rotating(self, params: Optional[SelfCalibParams] = None, min_span: int = 1,
                                max_span: Optional[int] = None) -> FocalEstimate:
        """Focal self-calibration of a camera that turns but hardly moves (self_calibration.
        estimate_focal_rotating) from the kept homography pairs, weighted and grouped as focal_estimate().
        focal_px is nan before any homography pair. Does not call set_focal()."""
        pairs = self.homography_pairs(min_span, max_span)
        if self._image_size is None or not pairs:
            return FocalEstimate(float("nan"), float("nan"), float("inf"), 0.0, False, 0,
                                 reason="no homography pairs yet")
        Hs, w, groups = _self_calibration_inputs(pairs)
        return _focal_from_homographies(Hs, self._image_size, w, params, groups=groups)

    # ---------------------------------------------------------------------------------------- housekeeping
    def release(self, frame_indices: Sequence[int]) -> None:
        """Forget matches of pairs inside frame_indices and those frames' features (a window became final).
        The latest processed frame's features are kept, the next frame is matched against them."""
        s = {int(i) for i in frame_indices}
        for cache in (self._pairs, self._wide_pairs):
            for key in cache.keys():
                if key[0] in s and key[1] in s:
                    cache.pop(key)
        for i in s:
            if i != self._last:
                self._frames.pop(i)

    def release_before(self, frame_index: int) -> int:
        """Forget every cached pair and frame older than ``frame_index`` (the estimator's windows only move
        forward, so frames before the first frame of its latest bias target are final). Returns how many
        frames were released."""
        old = {i for key in list(self._pairs.keys()) for i in key if i < int(frame_index)}
        old |= {i for i in list(self._frames.keys()) if i < int(frame_index)}
        for cache in (self._pairs, self._wide_pairs):
            for k in [k for k in cache.keys() if k[0] < int(frame_index)]:
                cache.pop(k)
        for i in old:
            if i != self._last:
                self._frames.pop(i)
        return len(old)

    def cached_pairs(self) -> List[tuple]:
        return self._pairs.keys()

    def summary(self) -> Dict[str, Any]:
        """Per-sequence counts of pairs processed by process(): fundamental / homography / static / invalid."""
        total = sum(self._counts.values())
        return {"pairs": total, **self._counts,
                "fractions": {k: (v / total if total else 0.0) for k, v in self._counts.items()}}


def _rotation_of(model: int, res: Optional[RansacResult]) -> Optional[np.ndarray]:
    """R_ba of a classified pair: its RANSAC's for F / H, the identity for static, None for invalid."""
    if model == MODEL_STATIC:
        return np.eye(3)
    if model in (MODEL_FUNDAMENTAL, MODEL_HOMOGRAPHY) and res is not None:
        return np.asarray(res.R)
    return None


def _self_calibration_inputs(pairs: List[tuple]):
    """Kept pairs (a, b, M, inliers, conditioning) -> matrices (N, 3, 3), inlier weights (N,) and bootstrap groups
    (N,): time blocks of the largest span (pairs whose later frames b fall in one block share frames)."""
    Ms = np.stack([p[2] for p in pairs])
    w = np.array([p[3] for p in pairs], dtype=float)
    block = max(abs(p[1] - p[0]) for p in pairs)
    return Ms, w, np.array([p[1] // block for p in pairs])


def answer_bias_target(vo: VisualOdometry, frame_indices: Sequence[int], camera_poses_world: np.ndarray,
                       bias_weight: float, focal_px: float, window_id: int = 0, iteration: int = 0, *,
                       adopt_focal: bool = True, own_focal_well_posed: bool = False) -> List[Delta]:
    """What the odometry does with one bias target of the estimator (gm_msgs/BiasTarget): the biased re-run
    of its window, shared by the odometry node and gm-estimate (gm_eval.offline).

    focal_px: the estimator's focal (<= 0 or NaN: none). It is used for this re-run, and adopted for the
    stream from now on when ``adopt_focal``, unless ``own_focal_well_posed`` (the odometry's own focal
    self-calibration is well posed: then it is kept for E and R-from-H and the estimator's is ignored).
    Afterwards every cached frame before the window's first frame is released (the estimator's windows only
    move forward; issue 6). Returns the M - 1 Deltas of VisualOdometry.rerun_biased (stamps as cached).
    """
    focal = float(focal_px) if focal_px > 0 else None
    if own_focal_well_posed:
        focal = None
    if focal is not None and adopt_focal:
        vo.set_focal(focal)
    idx = [int(i) for i in frame_indices]
    deltas = vo.rerun_biased(idx, camera_poses_world, float(bias_weight), focal, int(window_id), int(iteration))
    if idx:
        vo.release_before(idx[0])
    return deltas


def estimate_focal_from_images(images, spans: Sequence[int] = DEFAULT_FOCAL_SPANS,
                               stride: int = DEFAULT_FOCAL_STRIDE,
                               odometry: Optional[OdometryParams] = None,
                               calibration: Optional[SelfCalibParams] = None,
                               include_consecutive: bool = False) -> FocalEstimate:
    """Offline focal self-calibration of a clip: images is an iterable of (H, W) uint8 grey frames (30 fps).

    Every frame goes through VisualOdometry.process(); pairs (i - s, i) for every span s in spans (frames,
    each < odometry.cache_frames) and every stride-th i are matched with match_pair(); the estimate uses those
    (plus the consecutive pairs when include_consecutive). The images are the only input (no camera info)."""
    spans = sorted({int(s) for s in spans})
    if not spans or spans[0] < 1 or stride < 1:
        raise ValueError(f"spans and stride must be >= 1, got {spans}, {stride}")
    vo = VisualOdometry(odometry or OdometryParams())
    if spans[-1] >= vo.params.cache_frames:
        raise ValueError(f"span {spans[-1]} needs cache_frames > {spans[-1]}, got {vo.params.cache_frames}")
    for i, img in enumerate(images):
        vo.process(i, None, img)
        for s in spans:
            if s > 1 and i >= s and i % stride == 0:
                vo.match_pair(i - s, i)
    # Only spans 1 (process) and `spans` were matched, so a span range selects exactly the wanted pairs.
    return vo.focal_estimate(calibration, min_span=1 if include_consecutive else spans[0], max_span=spans[-1])
