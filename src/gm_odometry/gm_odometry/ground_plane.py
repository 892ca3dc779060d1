"""The ground's up direction in a camera, from the scene points of a wide-baseline pair.

Tilting the camera and the body together changes no image of the person, so the estimator's camera pitch and
roll are set by a posture prior (the upright term's lean) unless the scene says where "up" is. Here it does: the
inliers of the pair's essential matrix are triangulated (up to scale) and the dominant plane among them whose
normal lies within ``max_tilt_deg`` of the camera's own up (-y, OpenCV optical frame: x right, y down, z
forward) is taken as the ground. Walls (normals near the horizontal) and the person (not a plane) are left out
by that cone and by RANSAC; box tops are parallel to the ground and agree with it.

The cue needs parallax: with a camera that hardly moves against the scene's depth (a radial or tripod shot)
the triangulated points are noise, and ``min_parallax_deg`` turns the pair down with a reason.

Frames: ``up`` is a unit vector in the optical frame of the pair's *later* camera b. Where the ground is
level, it equals R_wc(b)^T e_z (world z up).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from .eight_point import rays, triangulated_depths

CAMERA_UP = np.array([0.0, -1.0, 0.0])
"""The camera's own up in its optical frame (y points down in the image)."""


@dataclass
class GroundPlaneParams:
    """min_parallax_deg: median angle between the two rays of the triangulated points below which the pair
    gives no plane; min_points: triangulated points needed; min_inlier_fraction: share of the points on the
    plane needed; max_tilt_deg: largest angle between the plane's normal and the camera's up (a camera held
    within this pitch / roll of upright; walls are further off); inlier_depth_fraction: plane inlier distance as
    a fraction of the points' median depth (scale-free); iterations: 3-point RANSAC samples."""

    min_parallax_deg: float = 0.75
    min_points: int = 20
    min_inlier_fraction: float = 0.3
    max_tilt_deg: float = 35.0
    inlier_depth_fraction: float = 0.01
    iterations: int = 300

    def __post_init__(self):
        if not 0.0 < self.max_tilt_deg < 90.0:
            raise ValueError(f"max_tilt_deg must be in (0, 90), got {self.max_tilt_deg}")
        if not 0.0 <= self.min_inlier_fraction <= 1.0:
            raise ValueError(f"min_inlier_fraction must be in [0, 1], got {self.min_inlier_fraction}")
        if self.min_points < 3 or self.iterations < 1:
            raise ValueError("min_points must be >= 3 and iterations >= 1")
        if not self.inlier_depth_fraction > 0 or self.min_parallax_deg < 0:
            raise ValueError("inlier_depth_fraction must be > 0 and min_parallax_deg >= 0")


@dataclass
class GroundPlane:
    """One pair's verdict. up: (3,) unit ground normal pointing up, optical frame of camera b (zeros when not
    valid); parallax_deg: median ray angle of the triangulated points; num_points / num_inliers: triangulated
    points in front of both cameras / on the plane; reason: why not valid ("" when valid)."""

    frame_index_a: int
    frame_index_b: int
    valid: bool
    reason: str = ""
    up: np.ndarray = field(default_factory=lambda: np.zeros(3))
    parallax_deg: float = float("nan")
    num_points: int = 0
    num_inliers: int = 0

    @property
    def inlier_fraction(self) -> float:
        return self.num_inliers / self.num_points if self.num_points else 0.0


def triangulate(pts_a: np.ndarray, pts_b: np.ndarray, C: np.ndarray, R_ba: np.ndarray,
                t_ba: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Scene points of matches under p_b = R_ba p_a + t_ba: (X_a (N, 3) in camera a, in units of |t_ba|;
    parallax (N,) degrees between each point's two rays). Points behind either camera are NaN rows."""
    ra, rb = rays(pts_a, C), rays(pts_b, C)
    za, zb = triangulated_depths(R_ba, t_ba, ra, rb)
    X = ra * za[:, None]
    X[(za <= 0) | (zb <= 0)] = np.nan
    centre_b = -R_ba.T @ t_ba                      # camera b's centre in camera a's frame
    ua = X / np.linalg.norm(X, axis=1, keepdims=True)
    ub = X - centre_b
    ub = ub / np.linalg.norm(ub, axis=1, keepdims=True)
    parallax = np.degrees(np.arccos(np.clip((ua * ub).sum(1), -1.0, 1.0)))
    return X, parallax


def fit_up_plane(X: np.ndarray, up_hint: np.ndarray, params: GroundPlaneParams,
                 rng: np.random.Generator) -> tuple[Optional[np.ndarray], np.ndarray]:
    """RANSAC plane through points X (N, 3) whose normal lies within params.max_tilt_deg of ``up_hint`` (3,)
    unit; refined by least squares on its inliers. Returns (normal (3,) unit, oriented towards up_hint, or None;
    inlier mask (N,))."""
    n = len(X)
    cos_cone = math.cos(math.radians(params.max_tilt_deg))
    thr = params.inlier_depth_fraction * float(np.median(X[:, 2]))
    best_mask = np.zeros(n, bool)
    samples = rng.integers(0, n, size=(params.iterations, 3))
    samples = samples[(samples[:, 0] != samples[:, 1]) & (samples[:, 1] != samples[:, 2]) & (samples[:, 0] != samples[:, 2])]
    p0, p1, p2 = X[samples[:, 0]], X[samples[:, 1]], X[samples[:, 2]]
    normals = np.cross(p1 - p0, p2 - p0)
    norm = np.linalg.norm(normals, axis=1)
    ok = norm > 1e-12
    normals[ok] /= norm[ok, None]
    ok &= np.abs(normals @ up_hint) >= cos_cone
    if not ok.any():
        return None, best_mask
    dist = np.abs(np.einsum("sj,nj->sn", normals[ok], X) - (normals[ok] * p0[ok]).sum(1, keepdims=True))
    counts = (dist < thr).sum(1)
    best = int(np.argmax(counts))
    best_count, best_mask = int(counts[best]), dist[best] < thr
    if best_count < 3:
        return None, best_mask
    P = X[best_mask]
    normal = np.linalg.svd(P - P.mean(0))[2][2]
    if normal @ up_hint < 0:
        normal = -normal
    if normal @ up_hint < cos_cone:
        return None, best_mask
    return normal, best_mask


def ground_plane_from_pair(frame_a: int, frame_b: int, pts_a: np.ndarray, pts_b: np.ndarray, C: np.ndarray,
                           R_ba: np.ndarray, t_ba: np.ndarray, params: Optional[GroundPlaneParams] = None,
                           seed: int = 0) -> GroundPlane:
    """The ground's up in camera b from the inlier matches (pts_a, pts_b: (N, 2) px) of a pair with relative
    pose (R_ba, unit t_ba) and intrinsics C (3, 3). Never raises on bad input: an invalid GroundPlane with a
    reason instead."""
    params = params or GroundPlaneParams()
    if t_ba is None or not np.isfinite(t_ba).all() or np.linalg.norm(t_ba) < 1e-9:
        return GroundPlane(frame_a, frame_b, False, "no translation (rotation-only or static pair)")
    X, parallax = triangulate(np.asarray(pts_a, float), np.asarray(pts_b, float), C, R_ba, np.asarray(t_ba, float))
    keep = np.isfinite(X).all(1)
    X, parallax = X[keep], parallax[keep]
    if len(X) < params.min_points:
        return GroundPlane(frame_a, frame_b, False, f"too few points in front ({len(X)} < {params.min_points})",
                           num_points=len(X))
    med_par = float(np.median(parallax))
    if med_par < params.min_parallax_deg:
        return GroundPlane(frame_a, frame_b, False, f"parallax {med_par:.2f} deg < {params.min_parallax_deg}",
                           parallax_deg=med_par, num_points=len(X))
    normal, inl = fit_up_plane(X, CAMERA_UP, params, np.random.default_rng(seed))
    if normal is None:
        return GroundPlane(frame_a, frame_b, False, f"no plane within {params.max_tilt_deg} deg of the camera's up",
                           parallax_deg=med_par, num_points=len(X), num_inliers=int(inl.sum()))
    fraction = float(inl.sum()) / len(X)
    if fraction < params.min_inlier_fraction:
        return GroundPlane(frame_a, frame_b, False, f"plane holds {fraction:.2f} of the points < "
                           f"{params.min_inlier_fraction}", parallax_deg=med_par, num_points=len(X),
                           num_inliers=int(inl.sum()))
    # the plane's normal is found in camera a; R_ba turns it into camera b (still unit)
    return GroundPlane(frame_a, frame_b, True, "", R_ba @ normal, med_par, len(X), int(inl.sum()))
