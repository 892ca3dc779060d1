"""Normalised eight-point fundamental matrix, Sampson distance, E = C^T F C and E -> (R, t) decomposition.

Pure numpy, vectorised over a leading batch axis S (many RANSAC minimal samples at once).
Convention (CameraDelta.msg): p_b = R_ba p_a + t_ba, so x_b^T F x_a = 0 with homogeneous pixels x, and
E = [t]_x R, F = C^-T E C^-1  =>  E = C^T F C (thesis eq. 5.20), C = [[f, 0, cx], [0, f, cy], [0, 0, 1]].
"""
from __future__ import annotations

from typing import Optional, Tuple

import numpy as np

#: Smallest allowed mean distance in Hartley normalisation (guards coincident points).
_EPS = 1e-12


def intrinsics(focal_px: float, image_size: Tuple[int, int]) -> np.ndarray:
    """(3, 3) intrinsic matrix C, square pixels, principal point at the image centre.

    image_size: (width, height) in px. Pixel centres at integer coordinates (OpenCV), so the centre of a W-wide
    image is (W - 1) / 2.
    """
    w, h = image_size
    return np.array([[focal_px, 0.0, (w - 1) / 2.0], [0.0, focal_px, (h - 1) / 2.0], [0.0, 0.0, 1.0]])


def hartley_normalise(pts: np.ndarray, weights: Optional[np.ndarray] = None) -> Tuple[np.ndarray, np.ndarray]:
    """Hartley normalisation: translate to the centroid, scale to mean distance sqrt(2).

    pts: (..., N, 2). weights: optional (..., N) non-negative. Returns (pts_n (..., N, 2), T (..., 3, 3)) with
    [pts_n, 1]^T = T [pts, 1]^T.
    """
    if weights is None:
        c = pts.mean(axis=-2, keepdims=True)
        d = np.linalg.norm(pts - c, axis=-1).mean(axis=-1)
    else:
        wsum = np.maximum(weights.sum(axis=-1, keepdims=True), _EPS)
        c = (pts * weights[..., None]).sum(axis=-2, keepdims=True) / wsum[..., None]
        d = (np.linalg.norm(pts - c, axis=-1) * weights).sum(axis=-1) / wsum[..., 0]
    s = np.sqrt(2.0) / np.maximum(d, _EPS)
    T = np.zeros(pts.shape[:-2] + (3, 3))
    T[..., 0, 0] = s
    T[..., 1, 1] = s
    T[..., 0, 2] = -s * c[..., 0, 0]
    T[..., 1, 2] = -s * c[..., 0, 1]
    T[..., 2, 2] = 1.0
    return (pts - c) * s[..., None, None], T


def _epipolar_rows(xa: np.ndarray, xb: np.ndarray) -> np.ndarray:
    """Rows of the linear system A f = 0 for x_b^T F x_a = 0 with f = F.ravel(). (..., N, 2) -> (..., N, 9)."""
    ua, va = xa[..., 0], xa[..., 1]
    ub, vb = xb[..., 0], xb[..., 1]
    one = np.ones_like(ua)
    return np.stack([ub * ua, ub * va, ub, vb * ua, vb * va, vb, ua, va, one], axis=-1)


def enforce_rank2(F: np.ndarray) -> np.ndarray:
    """Closest rank-2 matrix (Frobenius) of each (..., 3, 3) F."""
    U, s, Vt = np.linalg.svd(F)
    s[..., 2] = 0.0
    return U @ (s[..., :, None] * Vt)


def eight_point(pts_a: np.ndarray, pts_b: np.ndarray, weights: Optional[np.ndarray] = None) -> np.ndarray:
    """Normalised eight-point F (Hartley & Zisserman alg. 11.1), batched.

    pts_a, pts_b: (..., N, 2) pixels, N >= 8 (N = 8: minimal samples; N > 8: least squares on inliers).
    weights: optional (..., N) row weights (e.g. inverse Sampson gradient norms for IRLS).
    Returns F (..., 3, 3), rank 2, scaled to unit Frobenius norm, with x_b^T F x_a = 0.
    """
    xa, Ta = hartley_normalise(pts_a, weights)
    xb, Tb = hartley_normalise(pts_b, weights)
    A = _epipolar_rows(xa, xb)
    if weights is not None:
        A = A * weights[..., None]
    if A.shape[-2] == 8:
        # Exact null vector of the 8 x 9 system: last right-singular vector.
        _, _, Vt = np.linalg.svd(A, full_matrices=True)
        f = Vt[..., -1, :]
    else:
        # Least squares: eigenvector of A^T A with the smallest eigenvalue (9 x 9, cheap for large N).
        _, V = np.linalg.eigh(np.swapaxes(A, -1, -2) @ A)
        f = V[..., :, 0]
    Fn = enforce_rank2(f.reshape(f.shape[:-1] + (3, 3)))
    F = np.swapaxes(Tb, -1, -2) @ Fn @ Ta
    return F / np.maximum(np.linalg.norm(F, axis=(-2, -1), keepdims=True), _EPS)


def sampson_sq(F: np.ndarray, pts_a: np.ndarray, pts_b: np.ndarray) -> np.ndarray:
    """Squared Sampson distance (px^2), first-order geometric error of x_b^T F x_a = 0.

    F: (S, 3, 3) or (3, 3); pts_a, pts_b: (N, 2). Returns (S, N) or (N,).
    """
    single = F.ndim == 2
    Fb = F[None] if single else F
    xa = np.concatenate([pts_a, np.ones((len(pts_a), 1))], axis=1).T   # (3, N)
    xb = np.concatenate([pts_b, np.ones((len(pts_b), 1))], axis=1).T
    # matmul (BLAS) instead of einsum: ~10x faster for S x N of a few hundred each.
    Fxa = Fb @ xa                                # (S, 3, N) epipolar lines in b
    Ftxb = np.swapaxes(Fb, -1, -2) @ xb          # (S, 3, N) epipolar lines in a
    num = (xb[None] * Fxa).sum(axis=1) ** 2
    den = Fxa[:, 0] ** 2 + Fxa[:, 1] ** 2 + Ftxb[:, 0] ** 2 + Ftxb[:, 1] ** 2
    d = num / np.maximum(den, _EPS)
    return d[0] if single else d


def sampson_weights(F: np.ndarray, pts_a: np.ndarray, pts_b: np.ndarray) -> np.ndarray:
    """IRLS row weights 1 / |grad| so that the weighted algebraic error approximates the Sampson error. (N,)."""
    xa = np.concatenate([pts_a, np.ones((len(pts_a), 1))], axis=1)
    xb = np.concatenate([pts_b, np.ones((len(pts_b), 1))], axis=1)
    Fxa = xa @ F.T
    Ftxb = xb @ F
    den = Fxa[:, 0] ** 2 + Fxa[:, 1] ** 2 + Ftxb[:, 0] ** 2 + Ftxb[:, 1] ** 2
    w = 1.0 / np.sqrt(np.maximum(den, _EPS))
    return w / w.mean()


def essential_from_fundamental(F: np.ndarray, C: np.ndarray) -> np.ndarray:
    """E = C^T F C (eq. 5.20), projected onto the essential manifold (singular values (1, 1, 0)). (..., 3, 3)."""
    E = np.swapaxes(C, -1, -2) @ F @ C
    U, _, Vt = np.linalg.svd(E)
    return U @ (np.array([1.0, 1.0, 0.0])[:, None] * Vt)


def _skew(t: np.ndarray) -> np.ndarray:
    z = np.zeros(t.shape[:-1])
    return np.stack([np.stack([z, -t[..., 2], t[..., 1]], -1),
                     np.stack([t[..., 2], z, -t[..., 0]], -1),
                     np.stack([-t[..., 1], t[..., 0], z], -1)], -2)


def essential_from_pose(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """E = [t]_x R for p_b = R p_a + t. R: (..., 3, 3), t: (..., 3)."""
    return _skew(t) @ R


def triangulated_depths(R: np.ndarray, t: np.ndarray, ra: np.ndarray, rb: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """Depths (z_a, z_b) minimising |z_b rb - (z_a R ra + t)| per correspondence (midpoint-style, 2x2 solve).

    R: (..., 3, 3), t: (..., 3); ra, rb: (N, 3) normalised rays (z = 1). Returns two (..., N) arrays.
    """
    Rra = np.swapaxes(R @ ra.T, -1, -2)                       # (..., N, 3)
    rbb = np.broadcast_to(rb, Rra.shape)
    # Solve [Rra, -rb] [za, zb]^T = -t in least squares via the normal equations.
    a11 = (Rra * Rra).sum(-1)
    a12 = -(Rra * rbb).sum(-1)
    a22 = (rbb * rbb).sum(-1)
    tt = t[..., None, :]
    b1 = -(Rra * tt).sum(-1)
    b2 = (rbb * tt).sum(-1)
    det = a11 * a22 - a12 * a12
    det = np.where(np.abs(det) < _EPS, _EPS, det)
    za = (a22 * b1 - a12 * b2) / det
    zb = (a11 * b2 - a12 * b1) / det
    return za, zb


def decompose_essential(E: np.ndarray, ra: np.ndarray, rb: np.ndarray,
                        mask: Optional[np.ndarray] = None) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Decompose E into the (R, unit t) with the most points in front of both cameras (cheirality).

    E: (S, 3, 3); ra, rb: (N, 3) rays C^-1 [u, v, 1] of the correspondences used for the check;
    mask: optional (S, N) bool, only those correspondences vote (e.g. each hypothesis' inliers).
    Returns R (S, 3, 3) in SO(3), t (S, 3) unit, n_front (S,) number of voting points in front of both.
    """
    S = E.shape[0]
    U, _, Vt = np.linalg.svd(E)
    # Make U, V proper rotations; E is defined up to sign so flipping columns is harmless.
    U = U * np.where(np.linalg.det(U) < 0, -1.0, 1.0)[:, None, None]
    Vt = Vt * np.where(np.linalg.det(Vt) < 0, -1.0, 1.0)[:, None, None]
    W = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    R1 = U @ W @ Vt
    R2 = U @ W.T @ Vt
    u3 = U[:, :, 2]
    cands_R = np.stack([R1, R1, R2, R2], axis=1)              # (S, 4, 3, 3)
    cands_t = np.stack([u3, -u3, u3, -u3], axis=1)            # (S, 4, 3)
    za, zb = triangulated_depths(cands_R, cands_t, ra, rb)    # (S, 4, N)
    front = (za > 0) & (zb > 0)
    n_all = front.sum(-1)                                     # (S, 4)
    n_front = (front & mask[:, None, :]).sum(-1) if mask is not None else n_all
    # Votes of the masked (inlier) points decide; all points break ties. Without the tie-break a hypothesis
    # with no inliers (e.g. a bias target that the data contradict) would get an arbitrary candidate.
    best = np.argmax(n_front * (ra.shape[0] + 1) + n_all, axis=1)
    idx = np.arange(S)
    return cands_R[idx, best], cands_t[idx, best], n_front[idx, best]


def rays(pts: np.ndarray, C: np.ndarray) -> np.ndarray:
    """Normalised rays C^-1 [u, v, 1]^T, (N, 2) px -> (N, 3) with z = 1."""
    f = C[0, 0]
    return np.stack([(pts[:, 0] - C[0, 2]) / f, (pts[:, 1] - C[1, 2]) / f, np.ones(len(pts))], axis=1)


def project_to_so3(M: np.ndarray) -> np.ndarray:
    """Closest rotation (Frobenius) to each (..., 3, 3) M."""
    U, _, Vt = np.linalg.svd(M)
    d = np.sign(np.linalg.det(U @ Vt))
    D = np.ones(M.shape[:-2] + (3,))
    D[..., 2] = d
    return U @ (D[..., :, None] * Vt)
