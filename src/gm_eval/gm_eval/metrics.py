"""The four evaluation metrics of thesis section 5.6.1, in pure numpy.

* Subject's mean position error: root trajectories aligned by a *limited* Procrustes,
  rotation about the up axis (world z) only, one all-dimensional scale and a translation.
  Tilting about the ground-plane axes is not allowed because the estimator estimates the
  ground plane itself; a pitch error must therefore stay in the score.
* Camera path position error: camera centres aligned by a full similarity (Umeyama:
  3D rotation, translation, one scale), because plain odometry has no ground plane.
* Field-of-view error: |vertical FoV estimate - truth| in degrees (portrait video, so the
  vertical FoV is the larger one).
* Root-relative MPJPE: every frame centred on its root joint, one global scale fitted
  over the whole sequence, no rotation, mean joint distance.

All position inputs are metres (world, z up, docs/CONVENTIONS.md); errors are returned
in millimetres. Rows containing NaN (a frame without an estimate) are dropped before the
fit and counted in the result; the aligned trajectory keeps NaN in those rows so it lines
up with the input for plots. Degenerate input raises ValueError with a reason.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

M_TO_MM = 1000.0
"""Metres -> millimetres, the unit every position metric is reported in."""

MIN_FRAMES_LIMITED = 2
"""Limited Procrustes needs two valid frames: one for translation, one more for yaw+scale."""

MIN_FRAMES_SIMILARITY = 3
"""A full 3D similarity needs three frames (two only fix a line, leaving a free roll)."""

MIN_FRAMES_MPJPE = 1
"""The MPJPE scale fit is defined from a single frame."""

MIN_RAY_M = 1e-3
"""split_by_view: a camera horizontally closer than this to the subject gives no line of sight."""

ZERO_VARIANCE_M2 = 1e-12
"""Mean squared spread (m^2) under which a path counts as a single point: its scale is undefined."""

ROOT_JOINT = 0
"""Index of the root (pelvis) joint, SMPL order."""


@dataclass(frozen=True)
class AlignmentResult:
    """Result of aligning an estimated trajectory to ground truth.

    error_mm: mean Euclidean distance after alignment over the valid frames, mm.
    per_frame_mm: (T,) distance per input frame after alignment, mm; NaN for dropped rows.
    aligned: (T, 3) estimate after alignment, metres (NaN rows stay NaN), for plots.
    scale: the one scale factor applied to the estimate.
    rotation: (3, 3) rotation applied to the estimate (about z only for the limited fit).
    translation: (3,) translation applied after rotation and scale, metres:
        aligned = scale * rotation @ est + translation.
    frames_used: number of valid frames in the fit.
    frames_dropped: rows dropped because the estimate or the truth contained NaN.
    """

    error_mm: float
    per_frame_mm: np.ndarray
    aligned: np.ndarray
    scale: float
    rotation: np.ndarray
    translation: np.ndarray
    frames_used: int
    frames_dropped: int


@dataclass(frozen=True)
class MpjpeResult:
    """Root-relative MPJPE.

    error_mm: mean joint distance over valid frames and all joints, mm.
    per_frame_mm: (T,) mean joint distance per frame, mm (NaN for dropped frames).
    aligned: (T, J, 3) root-centred estimate times the fitted scale, metres.
    gt_centred: (T, J, 3) root-centred ground truth, metres.
    scale: the one global scale factor.
    frames_used / frames_dropped: as in AlignmentResult.
    """

    error_mm: float
    per_frame_mm: np.ndarray
    aligned: np.ndarray
    gt_centred: np.ndarray
    scale: float
    frames_used: int
    frames_dropped: int


def _paired_points(est, gt, name: str, min_frames: int):
    """Validate two (T, 3) trajectories; return them as float arrays and the valid-row mask."""
    est = np.asarray(est, dtype=float)
    gt = np.asarray(gt, dtype=float)
    if est.ndim != 2 or est.shape[1] != 3:
        raise ValueError(f"{name}: estimate must have shape (T, 3), got {est.shape}")
    if gt.shape != est.shape:
        raise ValueError(f"{name}: estimate {est.shape} and ground truth {gt.shape} differ in shape; "
                         "match frames first (match_by_frame_index)")
    valid = np.isfinite(est).all(axis=1) & np.isfinite(gt).all(axis=1)
    n_valid = int(valid.sum())
    if n_valid < min_frames:
        raise ValueError(f"{name}: {n_valid} valid frames ({len(est) - n_valid} dropped for NaN), "
                         f"need at least {min_frames}")
    return est, gt, valid


def _check_spread(centred: np.ndarray, name: str, which: str) -> float:
    var = float((centred ** 2).sum(axis=1).mean())
    if var < ZERO_VARIANCE_M2:
        raise ValueError(f"{name}: the {which} path has zero variance (all frames at one point); "
                         "its scale and rotation are undefined")
    return var


def _finish(est, gt, valid, scale, R, t, n_dropped) -> AlignmentResult:
    aligned = scale * est @ R.T + t  # NaN rows stay NaN
    dist = np.linalg.norm(aligned - gt, axis=1) * M_TO_MM
    dist[~valid] = np.nan
    return AlignmentResult(
        error_mm=float(np.nanmean(dist[valid])), per_frame_mm=dist, aligned=aligned,
        scale=float(scale), rotation=R, translation=t,
        frames_used=int(valid.sum()), frames_dropped=int(n_dropped))


def limited_procrustes(est, gt) -> tuple[float, np.ndarray, np.ndarray]:
    """Closed-form yaw + scale + translation fit of `est` (N, 3) onto `gt` (N, 3), no NaN.

    Minimises sum ||s Rz(theta) x_i + t - y_i||^2 with s >= 0. With both centred, the best
    yaw does not depend on s: it maximises sum y.Rz x, whose xy part is
    A cos(theta) + B sin(theta) (A = sum x.y in the plane, B = sum of the planar cross
    products), so theta = atan2(B, A); the z part is rotation-invariant. Then
    s = sum y.Rz x / sum |x|^2, clamped at 0 (a negative s would be a reflection).
    Returns (scale, R (3, 3), t (3,)).
    """
    mx, my = est.mean(axis=0), gt.mean(axis=0)
    x, y = est - mx, gt - my
    _check_spread(x, "limited Procrustes", "estimated")
    _check_spread(y, "limited Procrustes", "ground-truth")
    a = float((x[:, 0] * y[:, 0] + x[:, 1] * y[:, 1]).sum())
    b = float((x[:, 0] * y[:, 1] - x[:, 1] * y[:, 0]).sum())
    theta = np.arctan2(b, a)
    c, s_ = np.cos(theta), np.sin(theta)
    R = np.array([[c, -s_, 0.0], [s_, c, 0.0], [0.0, 0.0, 1.0]])
    scale = max(0.0, float((y * (x @ R.T)).sum() / (x ** 2).sum()))
    t = my - scale * R @ mx
    return scale, R, t


def umeyama(est, gt) -> tuple[float, np.ndarray, np.ndarray]:
    """Umeyama (1991) similarity of `est` (N, 3) onto `gt` (N, 3), no NaN: (scale, R, t)."""
    mx, my = est.mean(axis=0), gt.mean(axis=0)
    x, y = est - mx, gt - my
    var_x = _check_spread(x, "similarity alignment", "estimated")
    _check_spread(y, "similarity alignment", "ground-truth")
    cov = y.T @ x / len(x)
    U, D, Vt = np.linalg.svd(cov)
    S = np.eye(3)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:  # the best orthogonal fit is a reflection
        S[2, 2] = -1.0
    R = U @ S @ Vt
    scale = float(np.trace(np.diag(D) @ S) / var_x)
    t = my - scale * R @ mx
    return scale, R, t


def subject_position_error(est_root, gt_root) -> AlignmentResult:
    """Subject's mean position error (thesis 5.6.1), mm.

    est_root, gt_root: (T, 3) root (pelvis) positions in metres, frames already matched.
    Alignment: rotation about world z, one global scale and a translation (closed form).
    """
    est, gt, valid = _paired_points(est_root, gt_root, "subject position error", MIN_FRAMES_LIMITED)
    s, R, t = limited_procrustes(est[valid], gt[valid])
    return _finish(est, gt, valid, s, R, t, len(est) - valid.sum())


def camera_path_error(est_centres, gt_centres) -> AlignmentResult:
    """Camera path position error (thesis 5.6.1), mm.

    est_centres, gt_centres: (T, 3) camera centres in metres (translation of T_world_camera).
    Alignment: full similarity (3D rotation, translation, one scale), Umeyama.
    """
    est, gt, valid = _paired_points(est_centres, gt_centres, "camera path error", MIN_FRAMES_SIMILARITY)
    s, R, t = umeyama(est[valid], gt[valid])
    return _finish(est, gt, valid, s, R, t, len(est) - valid.sum())


def vfov_deg_from_K(K, image_height: int) -> float:
    """Vertical field of view (deg) of a (3, 3) intrinsic matrix for an image `image_height` px tall."""
    K = np.asarray(K, dtype=float)
    fy = K[1, 1]
    if not np.isfinite(fy) or fy <= 0:
        raise ValueError(f"focal length fy must be positive, got {fy}")
    return float(np.degrees(2.0 * np.arctan(0.5 * image_height / fy)))


def vfov_deg_from_unit_focal(f_unit) -> np.ndarray:
    """Vertical FoV (deg) from the unit focal length f_px / H (docs/CONVENTIONS.md)."""
    f_unit = np.asarray(f_unit, dtype=float)
    return np.degrees(2.0 * np.arctan(1.0 / (2.0 * f_unit)))


def fov_error(est_vfov_deg, gt_vfov_deg) -> float:
    """Field-of-view error (thesis 5.6.1): mean |est - gt| of the vertical FoV, degrees.

    Scalars or (T,) arrays (a per-frame estimate against a constant or per-frame truth);
    NaN entries are ignored. Raises ValueError when no finite pair remains.
    """
    est = np.asarray(est_vfov_deg, dtype=float)
    gt = np.asarray(gt_vfov_deg, dtype=float)
    est, gt = np.broadcast_arrays(est, gt)
    diff = np.abs(est - gt)
    ok = np.isfinite(diff)
    if not ok.any():
        raise ValueError("fov error: no finite (estimate, truth) pair")
    return float(diff[ok].mean())


def root_relative_mpjpe(est_joints, gt_joints, root: int = ROOT_JOINT) -> MpjpeResult:
    """Root-relative MPJPE (thesis 5.6.1), mm.

    est_joints, gt_joints: (T, J, 3) joints in metres (J = 24 SMPL joints), frames matched.
    Each frame is centred on its root joint; one scale s over the whole sequence minimises
    sum ||s e - g||^2 (s = sum e.g / sum |e|^2); no rotation. The mean runs over all J
    joints (the root contributes zero after centring, as in the usual definition).
    Frames with any NaN joint in either input are dropped and counted.
    """
    est = np.asarray(est_joints, dtype=float)
    gt = np.asarray(gt_joints, dtype=float)
    if est.ndim != 3 or est.shape[2] != 3:
        raise ValueError(f"MPJPE: joints must have shape (T, J, 3), got {est.shape}")
    if gt.shape != est.shape:
        raise ValueError(f"MPJPE: estimate {est.shape} and ground truth {gt.shape} differ in shape")
    valid = np.isfinite(est).all(axis=(1, 2)) & np.isfinite(gt).all(axis=(1, 2))
    n_valid = int(valid.sum())
    if n_valid < MIN_FRAMES_MPJPE:
        raise ValueError(f"MPJPE: no valid frame ({len(est)} dropped for NaN)")
    e = est - est[:, root:root + 1]
    g = gt - gt[:, root:root + 1]
    den = float((e[valid] ** 2).sum())
    if den / (n_valid * est.shape[1]) < ZERO_VARIANCE_M2:
        raise ValueError("MPJPE: estimated pose has zero extent (all joints at the root); scale undefined")
    s = max(0.0, float((e[valid] * g[valid]).sum() / den))
    aligned = s * e
    per_joint = np.linalg.norm(aligned - g, axis=2) * M_TO_MM
    per_frame = per_joint.mean(axis=1)
    per_frame[~valid] = np.nan
    return MpjpeResult(error_mm=float(per_joint[valid].mean()), per_frame_mm=per_frame,
                       aligned=aligned, gt_centred=g, scale=s,
                       frames_used=n_valid, frames_dropped=len(est) - n_valid)


@dataclass
class ViewSplit:
    """An aligned subject error split by the true line of sight (:func:`split_by_view`), mm, per frame (T,).

    depth: signed, along the horizontal ray from the true camera centre to the true root (+ = too far);
    lateral: signed, horizontal and across that ray (+ = to the camera's left, i.e. counter-clockwise seen from
    above); vertical: signed, world z. NaN where a row had NaN. distance_m: the ray's horizontal length (T,).
    """

    depth_mm: np.ndarray
    lateral_mm: np.ndarray
    vertical_mm: np.ndarray
    distance_m: np.ndarray


def split_by_view(aligned_root, gt_root, gt_camera_centres) -> ViewSplit:
    """Split an aligned root error (e.g. ``subject_position_error(...).aligned - gt_root``) into depth,
    lateral and vertical parts with respect to the true camera, so that a depth error (the subject's size
    in the image, the focal length) can be told from an error across the view (the camera's heading).

    aligned_root, gt_root, gt_camera_centres: (T, 3) metres, world z up, frames matched. A frame whose camera
    is horizontally within 1 mm of the subject has no ray and gets NaN depth and lateral parts.
    """
    a = np.asarray(aligned_root, dtype=float)
    g = np.asarray(gt_root, dtype=float)
    c = np.asarray(gt_camera_centres, dtype=float)
    if not (a.shape == g.shape == c.shape) or a.ndim != 2 or a.shape[1] != 3:
        raise ValueError(f"split_by_view: need three (T, 3) arrays, got {a.shape}, {g.shape}, {c.shape}")
    ray = (g - c)[:, :2]
    dist = np.linalg.norm(ray, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        u = np.where(dist[:, None] > MIN_RAY_M, ray / dist[:, None], np.nan)
    d = (a - g) * M_TO_MM
    depth = d[:, 0] * u[:, 0] + d[:, 1] * u[:, 1]
    lateral = -d[:, 0] * u[:, 1] + d[:, 1] * u[:, 0]
    return ViewSplit(depth_mm=depth, lateral_mm=lateral, vertical_mm=d[:, 2], distance_m=dist)


def match_by_frame_index(est_idx, gt_idx, duplicates: str = "last") -> tuple[np.ndarray, np.ndarray]:
    """Rows of estimate and ground truth that share a frame index, sorted by frame index.

    est_idx: (N,) frame indices of the estimate rows; gt_idx: (M,) of the ground truth rows.
    Returns (est_rows, gt_rows), integer arrays of equal length K such that
    est_idx[est_rows[k]] == gt_idx[gt_rows[k]], increasing in frame index.
    duplicates: what to do with a frame index that occurs more than once in the estimate:
    "last" keeps the last row (a refined re-publication supersedes earlier ones),
    "error" raises. Duplicates in the ground truth always raise (a corrupt bag).
    """
    est_idx = np.asarray(est_idx).astype(np.int64).ravel()
    gt_idx = np.asarray(gt_idx).astype(np.int64).ravel()
    if duplicates not in ("last", "error"):
        raise ValueError(f"duplicates must be 'last' or 'error', got {duplicates!r}")
    if len(np.unique(gt_idx)) != len(gt_idx):
        raise ValueError("ground truth has repeated frame indices")
    if len(np.unique(est_idx)) != len(est_idx):
        if duplicates == "error":
            raise ValueError("estimate has repeated frame indices")
    # Keep the last occurrence of each estimate index: unique on the reversed array.
    rev_vals, rev_first = np.unique(est_idx[::-1], return_index=True)
    est_last = len(est_idx) - 1 - rev_first
    common, ie, ig = np.intersect1d(rev_vals, gt_idx, assume_unique=True, return_indices=True)
    return est_last[ie].astype(np.int64), ig.astype(np.int64)
