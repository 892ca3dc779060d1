"""The body-shape target of L_B (thesis eq. 5.18) from the detector's local 3D pose.

The thesis sets L_B's target to the mean body shape an off-the-shelf estimator (HMR) gives over the
frames. Our detectors give no shape coefficients, but their local 3D pose (33 landmarks, metres,
camera axes, hip-centred) carries the body's proportions. This module turns those into a shape in
the skeleton's height-normalised space:

1. ``landmark_pair_distances``: per frame, the distances between landmark groups that one rigid body
   part (or a short chain that walking hardly bends) joins: shoulders and hips across, each trunk
   side, upper and lower arms and legs, the foot, and the ears above the shoulders (the neck and head
   proportions, which no 2D landmark pins: the "fold" of docs/ESTIMATOR_LOG.md, twenty-eighth session).
2. ``ShapeTarget`` keeps those per frame (confident landmarks only) and ``fit_shape_to_distances``
   fits beta (K,) and one free scale to their medians on the rest-pose body, least squares in
   relative length, with a weak pull to the mean body for the directions the distances do not fix.

A free scale, because the shape space is height-normalised (1.72 m) while the detector's pose is
metric: the ratios carry the shape, the scale is the subject's size, which the estimator does not use.
"""
from __future__ import annotations

import copy
import math
from collections import deque
from typing import Optional

import numpy as np
import torch

from ..body.keypoints import blazepose_from_skeleton
from ..body.skeleton import DEFAULT_HEIGHT_M, SkeletonModel
from ..body.topology import BLAZEPOSE_INDEX, NUM_BLAZEPOSE

_B = BLAZEPOSE_INDEX


def _group(*names: str) -> tuple[int, ...]:
    return tuple(_B[n] for n in names)


SHAPE_PAIRS: tuple[tuple[tuple[int, ...], tuple[int, ...]], ...] = (
    (_group("left_shoulder"), _group("right_shoulder")),
    (_group("left_hip"), _group("right_hip")),
    (_group("left_shoulder"), _group("left_hip")),
    (_group("right_shoulder"), _group("right_hip")),
    (_group("left_shoulder"), _group("left_elbow")),
    (_group("right_shoulder"), _group("right_elbow")),
    (_group("left_elbow"), _group("left_wrist")),
    (_group("right_elbow"), _group("right_wrist")),
    (_group("left_hip"), _group("left_knee")),
    (_group("right_hip"), _group("right_knee")),
    (_group("left_knee"), _group("left_ankle")),
    (_group("right_knee"), _group("right_ankle")),
    (_group("left_ankle"), _group("left_foot_index")),
    (_group("right_ankle"), _group("right_foot_index")),
    (_group("left_ear", "right_ear"), _group("left_shoulder", "right_shoulder")),
)
"""(landmark group a, landmark group b): the distance between the groups' mean points."""

MIN_LANDMARK_CONF = 0.5
"""Landmarks below this confidence are left out of a frame's distances."""
MIN_TARGET_FRAMES = 15
"""Frames (with every landmark of a pair confident) a pair needs before it enters the fit."""
MIN_TARGET_PAIRS = 10
"""Pairs the fit needs; with fewer, there is no target (L_B pulls to the mean body)."""
SHAPE_FIT_PRIOR = 1e-3
"""Weight of |beta|^2 in the fit, against squared relative length errors: fixes the directions of the
shape space the distances do not see, and hardly moves the others (a 1 % length error weighs 1e-4)."""
SHAPE_FIT_ITERATIONS = 10
SHAPE_FIT_TOLERANCE = 1e-4
"""Gauss-Newton stops when no coefficient (nor the log scale) moved by more than this."""
MAX_TARGET_FRAMES = 9000
"""The target keeps the distances of the latest this many frames (5 min at 30 fps): bounded memory live."""


def _group_means(points: np.ndarray | torch.Tensor, groups) -> list:
    return [points[..., list(g), :].mean(-2) for g in groups]


def landmark_pair_distances(local3d: np.ndarray, conf: np.ndarray,
                            min_conf: float = MIN_LANDMARK_CONF) -> np.ndarray:
    """(T, 33, 3) m and (T, 33) -> (T, P) distances of ``SHAPE_PAIRS`` in metres, NaN where a landmark
    of the pair is below ``min_conf`` (or not finite)."""
    x = np.asarray(local3d, dtype=np.float64).reshape(-1, NUM_BLAZEPOSE, 3)
    c = np.asarray(conf, dtype=np.float64).reshape(-1, NUM_BLAZEPOSE)
    ok = (c >= min_conf) & np.isfinite(x).all(-1)
    out = np.full((x.shape[0], len(SHAPE_PAIRS)), np.nan)
    for k, (a, b) in enumerate(SHAPE_PAIRS):
        good = ok[:, list(a)].all(1) & ok[:, list(b)].all(1)
        d = np.linalg.norm(x[:, list(a)].mean(1) - x[:, list(b)].mean(1), axis=-1)
        out[good, k] = d[good]
    return out


def model_pair_distances(skeleton: SkeletonModel, beta: torch.Tensor) -> torch.Tensor:
    """(B, K) -> (B, P) the ``SHAPE_PAIRS`` distances on the rest-pose body, 1.72 m, metres."""
    joints = skeleton.rest_joints(beta)
    eye = torch.eye(3, dtype=joints.dtype).expand(joints.shape[:-1] + (3, 3))
    lm = blazepose_from_skeleton(joints, eye, DEFAULT_HEIGHT_M)
    return torch.stack([(pa - pb).norm(dim=-1) for pa, pb in
                        zip(_group_means(lm, [a for a, _ in SHAPE_PAIRS]), _group_means(lm, [b for _, b in SHAPE_PAIRS]))],
                       -1)


def fit_shape_to_distances(skeleton: SkeletonModel, distances_m: np.ndarray,
                           prior: float = SHAPE_FIT_PRIOR) -> tuple[np.ndarray, float]:
    """beta (K,) and scale (metric size / 1.72 m body) whose rest-pose distances best match
    ``distances_m`` (P,) (NaN = not observed): min sum_k (s d_k(beta) / D_k - 1)^2 + prior |beta|^2."""
    D = torch.as_tensor(np.asarray(distances_m, dtype=np.float64))
    seen = torch.isfinite(D) & (D > 0)
    if int(seen.sum()) == 0:
        raise ValueError("no observed distance to fit a body shape to")
    D = torch.where(seen, D, torch.ones_like(D))
    dt = skeleton.mean_offsets.dtype
    D = D.to(dt)
    K = skeleton.num_betas

    def residuals(p: torch.Tensor) -> torch.Tensor:  # p = (beta (K), log scale)
        r = torch.exp(p[K]) * model_pair_distances(skeleton, p[None, :K])[0] / D - 1.0
        return torch.cat([r[seen], math.sqrt(prior) * p[:K]])

    p = torch.zeros(K + 1, dtype=dt)
    with torch.no_grad():
        d0 = model_pair_distances(skeleton, p[None, :K])[0]
        p[K] = torch.log((D[seen] / d0[seen]).median())
    # Gauss-Newton: the rest distances are nearly linear in beta, so a few steps converge.
    for _ in range(SHAPE_FIT_ITERATIONS):
        r = residuals(p)
        J = torch.autograd.functional.jacobian(residuals, p)
        # Normal equations of a (K + 1)-unknown problem: small, and free of LAPACK's thread-dependent rounding,
        # so that gm-estimate stays deterministic (its test runs twice and compares).
        step = torch.linalg.solve(J.T @ J, -(J.T @ r))
        p = p + step
        if float(step.abs().max()) < SHAPE_FIT_TOLERANCE:
            break
    beta, log_s = p[None, :K], p[K]
    return beta.detach()[0].numpy().copy(), float(torch.exp(log_s.detach()))


class ShapeTarget:
    """Running L_B target: the pair distances of every frame seen so far, fitted on demand.

    ``add(local3d, conf)`` per frame; ``beta()`` -> (K,) float32 tensor, or None while too few frames or
    pairs are confident. The fit is redone only when frames were added since the last one.
    """

    def __init__(self, skeleton: SkeletonModel, min_frames: int = MIN_TARGET_FRAMES,
                 min_pairs: int = MIN_TARGET_PAIRS):
        # The fit runs in float64 on its own copy of the skeleton: its coefficients then agree to the last float32
        # digit from run to run (float32 fits differed in the 7th digit between processes, which the window
        # optimisation amplified).
        self.skeleton = copy.deepcopy(skeleton).double()
        self.min_frames = int(min_frames)
        self.min_pairs = int(min_pairs)
        self._rows: deque = deque(maxlen=MAX_TARGET_FRAMES)
        self._cached: Optional[torch.Tensor] = None
        self._cached_n = -1  # frames added when the cache was fitted
        self._added = 0
        self.scale: float = float("nan")

    def __len__(self) -> int:
        return len(self._rows)

    def add(self, local3d: np.ndarray, conf: np.ndarray) -> None:
        self._rows.append(landmark_pair_distances(local3d[None], conf[None])[0])
        self._added += 1

    def reset(self) -> None:
        self._rows.clear()
        self._cached, self._cached_n, self._added = None, -1, 0

    def median_distances(self) -> np.ndarray:
        """(P,) median of each pair over the frames it was seen in; NaN for pairs seen in too few frames."""
        if not self._rows:
            return np.full(len(SHAPE_PAIRS), np.nan)
        a = np.stack(self._rows)
        counts = np.isfinite(a).sum(0)
        med = np.full(a.shape[1], np.nan)
        seen = counts > 0  # nanmedian warns on a column without a value
        med[seen] = np.nanmedian(a[:, seen], axis=0)
        return np.where(counts >= self.min_frames, med, np.nan)

    def beta(self) -> Optional[torch.Tensor]:
        if self._cached_n == self._added:
            return self._cached
        self._cached_n = self._added
        d = self.median_distances()
        if int(np.isfinite(d).sum()) < self.min_pairs:
            self._cached = None
            return None
        b, self.scale = fit_shape_to_distances(self.skeleton, d)
        self._cached = torch.as_tensor(b, dtype=torch.float32)
        return self._cached


__all__ = ["SHAPE_PAIRS", "ShapeTarget", "fit_shape_to_distances", "landmark_pair_distances",
           "model_pair_distances", "MIN_LANDMARK_CONF", "MIN_TARGET_FRAMES", "MIN_TARGET_PAIRS"]
