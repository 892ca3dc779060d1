"""Homography estimation (normalised 4-point DLT, batched) and rotation recovery from H = C R C^-1.

Convention: x_b ~ H x_a (homogeneous pixels). For a pure rotation p_b = R_ba p_a, H = C R_ba C^-1.
"""
from __future__ import annotations

from typing import Optional

import numpy as np

from .eight_point import hartley_normalise, project_to_so3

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
