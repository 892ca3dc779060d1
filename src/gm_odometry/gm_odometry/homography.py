"""Homography estimation (normalised 4-point DLT, batched) and rotation recovery from H = C R C^-1.

Convention: x_b ~ H x_a (homogeneous pixels). For a pure rotation p_b = R_ba p_a, H = C R_ba C^-1.
"""
from __future__ import annotations

from typing import Optional

import numpy as np

from .eight_point import hartley_normalise, project_to_so3, rays

_EPS = 1e-12
_SINGULAR_REL_DET = 1e-12  # |det H| below this x max|H_ij|^3: H is singular (rank < 3)


def homography_dlt(pts_a: np.ndarray, pts_b: np.ndarray, weights: Optional[np.ndarray] = None) -> np.ndarray:
    """Normalised DLT homography, batched. pts_a, pts_b: (..., N, 2), N >= 4. Returns H (..., 3, 3),
    scale normalised to unit Frobenius norm, with x_b ~ H x_a."""
    xa, Ta = hartley_normalise(pts_a, weights)
    xb, Tb = hartley_normalise(pts_b, weights)
    ua, va = xa[..., 0], xa[..., 1]
    ub, vb = xb[..., 0], xb[..., 1]
    z, o = np.zeros_like(ua), np.ones_like(ua)
    r1 = np.stack([-ua, -va, -o, z, z, z, ub * ua, ub * va, ub], -1)
    r2 = np.stack([z, z, z, -ua, -va, -o, vb * ua, vb * va, vb], -1)
    A = np.concatenate([r1, r2], axis=-2)                      # (..., 2N, 9)
    if weights is not None:
        A = A * np.concatenate([weights, weights], axis=-1)[..., None]
    if A.shape[-2] <= 9:
        _, _, Vt = np.linalg.svd(A, full_matrices=True)
        h = Vt[..., -1, :]
    else:
        _, V = np.linalg.eigh(np.swapaxes(A, -1, -2) @ A)
        h = V[..., :, 0]
    Hn = h.reshape(h.shape[:-1] + (3, 3))
    H = np.linalg.inv(Tb) @ Hn @ Ta
    return H / np.maximum(np.linalg.norm(H, axis=(-2, -1), keepdims=True), _EPS)


def transfer_sq(H: np.ndarray, pts_a: np.ndarray, pts_b: np.ndarray) -> np.ndarray:
    """Squared 4D geometric error approximation in px^2: (|H x_a - x_b|^2 + |H^-1 x_b - x_a|^2) / 4.

    For a correspondence displaced by a one-way transfer error e, the distance in the joint (x_a, x_b) space to
    the H variety is ~e / sqrt(2), i.e. e^2 / 2 squared; averaging both directions gives the /4. This puts H
    on the same per-point scale as the Sampson distance of F (also a 4D distance), so one inlier threshold and
    GRIC compare like with like. H: (S, 3, 3) or (3, 3);
    pts: (N, 2). Returns (S, N) or (N,).
    """
    single = H.ndim == 2
    Hb = H[None] if single else H
    # A degenerate minimal sample (e.g. collinear points) gives a singular H: such a hypothesis
    # explains nothing, so its error is infinite instead of an exception in the middle of RANSAC.
    scale = np.abs(Hb).reshape(len(Hb), -1).max(axis=1)
    regular = np.abs(np.linalg.det(Hb)) > _SINGULAR_REL_DET * np.maximum(scale, _EPS) ** 3
    Hinv = np.zeros_like(Hb)
    Hinv[regular] = np.linalg.inv(Hb[regular])
    xa = np.concatenate([pts_a, np.ones((len(pts_a), 1))], axis=1).T   # (3, N)
    xb = np.concatenate([pts_b, np.ones((len(pts_b), 1))], axis=1).T

    def _err(M, x, y):
        p = M @ x                                                   # (S, 3, N), BLAS matmul
        w = p[:, 2]
        w = np.where(np.abs(w) < _EPS, _EPS, w)
        return (p[:, 0] / w - y[:, 0]) ** 2 + (p[:, 1] / w - y[:, 1]) ** 2

    d = 0.25 * (_err(Hb, xa, pts_b) + _err(Hinv, xb, pts_a))
    d[~regular] = np.inf
    return d[0] if single else d


def rotation_from_homography(H: np.ndarray, C: np.ndarray) -> np.ndarray:
    """R_ba from H ~ C R C^-1: M = C^-1 H C, sign fixed to det > 0, projected to SO(3). (..., 3, 3)."""
    M = np.linalg.inv(C) @ H @ C
    det = np.linalg.det(M)
    M = M * np.sign(det)[..., None, None]
    return project_to_so3(M)


PLANAR_MIN_EXCESS = 0.005
"""Default for :func:`planar_rotation_from_homography`: the smallest sigma_1 / sigma_3 - 1 of C^-1 H C taken for a
plane seen by a translating camera (a pure rotation has 1 exactly; on mocap bag mo1, a floor seen by a camera
walking beside the subject, the median was 1.016, and 1.008 on mo2)."""
PLANAR_MIN_IN_FRONT = 0.9
"""Share of a homography's inliers a decomposition must put in front of both cameras (noise may flip a few)."""
PLANAR_MAX_TILT_DEG = 35.0
"""Default cone: the plane's normal must lie within this of camera a's down (+y), i.e. the plane is the floor."""


def planar_rotation_from_homography(H: np.ndarray, C: np.ndarray, pts_a: np.ndarray, pts_b: np.ndarray,
                                    min_excess: float = PLANAR_MIN_EXCESS,
                                    max_tilt_deg: float = PLANAR_MAX_TILT_DEG) -> tuple[np.ndarray, bool]:
    """R_ba of a homography that may be a floor seen by a translating camera: (R (3, 3), planar).

    A pure rotation gives C^-1 H C = s R, whose singular values are equal; a plane with normal n at distance
    d seen across a translation t gives R + t n^T / d, whose are not. Reading such an H as a rotation folds the
    translation into it (a roll and pitch bias: 0.46 deg a pair on mo1, against 0.09 deg for the plane's own
    rotation). So when sigma_1 / sigma_3 - 1 exceeds ``min_excess`` the H is decomposed (OpenCV's
    decomposeHomographyMat), the solutions that put the inliers pts_a / pts_b (N, 2) px in front of both
    cameras (a share PLANAR_MIN_IN_FRONT) are kept, and the one whose plane lies below camera a (normal within
    ``max_tilt_deg`` of its down, +y) gives R (planar True). Otherwise, or when no solution passes, R is the rotation reading
    (:func:`rotation_from_homography`, planar False)."""
    import cv2

    R_rot = rotation_from_homography(H, C)
    s = np.linalg.svd(np.linalg.inv(C) @ H @ C, compute_uv=False)
    if s[2] <= 0 or s[0] / s[2] - 1.0 < min_excess or len(pts_a) < 4:
        return R_rot, False
    n_sol, Rs, _, normals = cv2.decomposeHomographyMat(np.asarray(H, np.float64), np.asarray(C, np.float64))
    ray_a, ray_b = rays(pts_a, C), rays(pts_b, C)
    cos_min = np.cos(np.radians(max_tilt_deg))
    best, best_up = None, cos_min
    for i in range(n_sol):
        n = np.asarray(normals[i], float).ravel()
        # the plane n.X = d (d > 0) holds the inliers in front of both cameras (OpenCV's visibility test)
        front = (ray_a @ n > 0) & (ray_b @ (np.asarray(Rs[i], float) @ n) > 0)
        if front.mean() < PLANAR_MIN_IN_FRONT:
            continue
        # OpenCV's normal points from the camera towards the plane: down (+y, camera y points down) for a floor
        down = n[1] / max(np.linalg.norm(n), 1e-12)
        if down >= best_up:
            best, best_up = i, down
    if best is None:
        return R_rot, False
    return project_to_so3(np.asarray(Rs[best], float)), True
