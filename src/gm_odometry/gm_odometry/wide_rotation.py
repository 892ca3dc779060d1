"""Rotation of a consecutive pair from a wider-baseline pair: the maths, no state.

Why: at 30 fps consecutive frames of a walking carrier differ by about a pixel of parallax, so half the
pairs of a translating camera are explained by a homography, whose rotation absorbs the translation
(-0.44 deg/frame of pitch on a followed walker, 0.56 deg median error), and even fundamental pairs are
noisy (0.05 deg/frame). The pair (b - k, b), k = 8 frames apart, sees eight times the parallax: nearly
every such pair is fundamental, with 0.006 deg/frame median and mean error on the same bag (d4, at the true
focal; a throw-away script over ``VisualOdometry.match_pair``, README *Twelfth session*). So the odometry keeps a chained orientation
per frame and takes the consecutive delta's rotation from the wide pair:

    A_b = R_{b <- b-k} A_{b-k}        (A_i: rotation of camera i w.r.t. the stream's first camera, p_i = A_i p_0)
    R_{b <- b-1} = A_b A_{b-1}^T

with A_b blended (slerp, ``wide_weight``) between the wide pair's R_{b <- b-k} A_{b-k} and the consecutive
pair's R_{b <- b-1} A_{b-1}: the wide pairs alone make k interleaved chains that drift apart. The pair's
translation direction stays its own: re-fitted to the new rotation it was worse (d9: 6.9 -> 22.5 deg median),
since a small rotation change moves the direction of a short baseline a lot.
"""
from __future__ import annotations

import cv2
import numpy as np

#: Default frames between the two frames of the wide pair (1: consecutive pairs only, off). With 8 the
#: odometry's own rotations are far better (dev d1-d10: 10.1 -> 2.4 deg chained error after 4.5 s, twelfth
#: session). Off by default until the fifteenth session, when the estimator's chained-orientation term made use
#: of it: held-out obstacle bags kept their steps (docs/ESTIMATOR_LOG.md, fifteenth session).
DEFAULT_ROTATION_SPAN = 8
#: The span measured in the twelfth session.
WIDE_ROTATION_SPAN = 8
#: Default largest angle (deg) between the wide-pair and the consecutive rotation of a pair for the wide one
#: to be taken; beyond it the wide pair is a mismatch (or the chain broke) and the consecutive rotation stands.
#: Consecutive homography pairs of a translating camera are off by ~0.5 deg, so 2 deg keeps every honest case.
DEFAULT_MAX_DISAGREEMENT_DEG = 2.0
#: Which model of the wide pair gives its rotation: "fundamental" (its F RANSAC's, also where model selection
#: chose H, as long as F has enough inliers) or "selected" (the model selection's choice). Why: a translating
#: camera over a floor and walls is often explained by a homography even 8 frames apart, and the rotation of
#: that H absorbs the translation as pitch. On the mocap bag 07_08 (radial, all pairs H) the 8-frame pairs'
#: rotations from H were 0.41 deg off (median; pitch +0.042 deg/frame), from E 0.11 deg (+0.007 deg/frame; a
#: throw-away script with OpenCV's SIFT, findHomography and findEssentialMat at the true focal, eighteenth
#: session). For a camera that only turns E still fixes R (only t is free); its twisted-pair flip is caught by
#: max_disagreement_deg.
WIDE_MODELS = ("fundamental", "selected")
DEFAULT_WIDE_MODEL = "fundamental"
#: Default weight of the wide pair's orientation against the consecutive pair's (slerp between the two):
#: the wide pairs alone make span interleaved chains that drift apart, the consecutive link ties them.
DEFAULT_WIDE_WEIGHT = 0.8


def rotation_angle_deg(R_a: np.ndarray, R_b: np.ndarray) -> float:
    """Geodesic angle (deg) between two (3, 3) rotations: that of R_a R_b^T. atan2 of its sine (the
    skew part) and cosine, so small angles keep full precision (arccos of the trace loses them)."""
    D = R_a @ R_b.T
    sin = 0.5 * np.linalg.norm([D[2, 1] - D[1, 2], D[0, 2] - D[2, 0], D[1, 0] - D[0, 1]])
    return float(np.degrees(np.arctan2(sin, (np.trace(D) - 1.0) / 2.0)))


def blend_orientations(A_0: np.ndarray, A_1: np.ndarray, weight_1: float) -> np.ndarray:
    """The rotation ``weight_1`` of the way from A_0 to A_1 on the geodesic (slerp); (3, 3) each."""
    v, _ = cv2.Rodrigues(np.asarray(A_1 @ A_0.T, dtype=np.float64))
    R, _ = cv2.Rodrigues(weight_1 * v)
    return R @ A_0


def delta_from_orientations(A_b: np.ndarray, A_prev: np.ndarray) -> np.ndarray:
    """R_{b <- prev} = A_b A_prev^T for (3, 3) orientations A (p_i = A_i p_0)."""
    return A_b @ A_prev.T
