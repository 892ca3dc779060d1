"""Plausibility of an estimate without ground truth, in pure numpy (no ROS).

Measures of one run's global body and camera motion that need no reference:

* **foot skating** [cm]: horizontal displacement of a foot joint from one frame to the next while
  that foot is in contact in both frames;
* **ground penetration** [cm]: how far the foot joints go below the lowest contact plane (the
  median height of the foot joints over the lowest cluster of contacts: the estimated ground);
* **joint jitter** [m/s^2]: mean magnitude of the joints' acceleration (second differences);
* **bone length constancy** [mm]: standard deviation over time of each bone's length (a rigid
  skeleton gives zero; a method that places joints freely does not);
* **camera path smoothness**: mean camera-centre acceleration [m/s^2] and mean angular
  acceleration [rad/s^2];
* **camera translation extent** [m]: the largest distance of a camera centre from the mean
  centre (near zero for a tripod video).

Inputs are world coordinates (z up, metres, docs/CONVENTIONS.md), one row per video frame at a
constant ``fps``. A frame without an estimate is a row of NaN: every measure skips the
differences that touch it, so gaps never produce fake motion. Functions return NaN when nothing
is left to measure (e.g. no contact at all), never raise for that; bad shapes raise ValueError.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from gm_estimator.body.contacts import C_FC, PLANE_TOL, contact_mask, foot_speeds
from gm_estimator.body.topology import FOOT_JOINTS, NUM_JOINTS, PARENTS
from gm_estimator.geometry import matrix_to_quat

M_TO_CM = 100.0
M_TO_MM = 1000.0
NOMINAL_FPS = 30.0
"""Nominal video rate (docs/CONVENTIONS.md), used when a caller has no measured rate."""

CONTACT_PROBABILITY = 0.5
"""An estimator's foot-contact probability above this means the foot is planted."""

PLANE_GAP_M = 0.5 * PLANE_TOL
"""Sorted contact heights further apart than this start a new contact plane (half the contacts
module's same-plane tolerance, so a 0.15 m step is always split and flat-ground noise never is)."""

MIN_PLANE_SAMPLES = 5
"""A contact plane needs this many (frame, foot) contact samples; fewer are outliers."""

PENETRATION_TOL_M = 0.01
"""Depth below the ground plane [m] that counts a foot sample as penetrating (for the fraction)."""


def _as_joints(joints) -> np.ndarray:
    j = np.asarray(joints, dtype=np.float64)
    if j.ndim != 3 or j.shape[1:] != (NUM_JOINTS, 3):
        raise ValueError(f"joints must have shape (T, {NUM_JOINTS}, 3), got {j.shape}")
    return j


def _as_points(x, name: str) -> np.ndarray:
    p = np.asarray(x, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"{name} must have shape (T, 3), got {p.shape}")
    return p


def _nanmean(x) -> float:
    x = np.asarray(x, dtype=np.float64)
    x = x[np.isfinite(x)]
    return float(x.mean()) if x.size else float("nan")


def _nanmax(x) -> float:
    x = np.asarray(x, dtype=np.float64)
    x = x[np.isfinite(x)]
    return float(x.max()) if x.size else float("nan")


# --------------------------------------------------------------------------- derivatives
def velocity(x, fps: float) -> np.ndarray:
    """(T, ...) positions -> (T - 1, ...) forward differences times fps (units per second).

    Rows next to a NaN row are NaN."""
    x = np.asarray(x, dtype=np.float64)
    return (x[1:] - x[:-1]) * fps


def acceleration(x, fps: float) -> np.ndarray:
    """(T, ...) positions -> (T - 2, ...) central second differences times fps^2 (per s^2).

    Row i is the acceleration at frame i + 1; rows touching a NaN frame are NaN."""
    x = np.asarray(x, dtype=np.float64)
    return (x[2:] - 2.0 * x[1:-1] + x[:-2]) * fps * fps


# --------------------------------------------------------------------------- body
def horizontal_speed(root, fps: float) -> np.ndarray:
    """(T, 3) root positions [m] -> (T,) horizontal (xy) speed [m/s] per frame.

    Speed at frame i is |xy_{i+1} - xy_i| * fps; the last frame repeats the previous value
    (T = 1: zero). NaN where a neighbouring frame is missing."""
    r = _as_points(root, "root")
    if len(r) < 2:
        return np.zeros(len(r))
    v = np.linalg.norm(velocity(r[:, :2], fps), axis=-1)
    return np.concatenate([v, v[-1:]])


def path_length(points) -> float:
    """(T, 3) positions [m] -> horizontal (xy) length [m] of the path, summed over consecutive
    frames that both have a value (a gap contributes nothing)."""
    p = _as_points(points, "points")
    if len(p) < 2:
        return 0.0
    step = np.linalg.norm(p[1:, :2] - p[:-1, :2], axis=-1)
    return float(step[np.isfinite(step)].sum())


def joint_jitter(joints, fps: float) -> float:
    """Mean acceleration magnitude [m/s^2] over all joints and frames with both neighbours.

    joints: (T, 24, 3) m. NaN with fewer than three consecutive frames."""
    j = _as_joints(joints)
    if len(j) < 3:
        return float("nan")
    return _nanmean(np.linalg.norm(acceleration(j, fps), axis=-1))


@dataclass(frozen=True)
class BoneLengths:
    """std_mm: (24,) std over time of the bone PARENTS[j] -> j [mm], NaN for the root (no bone);
    mean_std_mm / max_std_mm over the 23 bones; mean_length_m: (24,) mean length [m]."""

    std_mm: np.ndarray
    mean_std_mm: float
    max_std_mm: float
    mean_length_m: np.ndarray


def bone_length_constancy(joints) -> BoneLengths:
    """Std of every bone's length over the frames where both of its joints are finite.

    joints: (T, 24, 3) m. Population std (ddof 0): a constant bone gives exactly 0."""
    j = _as_joints(joints)
    child = np.arange(1, NUM_JOINTS)
    parent = np.asarray(PARENTS[1:])
    lengths = np.linalg.norm(j[:, child] - j[:, parent], axis=-1)  # (T, 23)
    std = np.full(NUM_JOINTS, np.nan)
    mean = np.full(NUM_JOINTS, np.nan)
    for k, c in enumerate(child):
        col = lengths[:, k][np.isfinite(lengths[:, k])]
        if col.size:
            std[c] = col.std() * M_TO_MM
            mean[c] = col.mean()
    return BoneLengths(std_mm=std, mean_std_mm=_nanmean(std), max_std_mm=_nanmax(std), mean_length_m=mean)


def contact_from_probability(prob, threshold: float = CONTACT_PROBABILITY) -> np.ndarray:
    """(T, 2) foot-contact probabilities (left, right) -> (T, 2) bool (NaN -> not in contact)."""
    p = np.asarray(prob, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 2:
        raise ValueError(f"contact probabilities must have shape (T, 2), got {p.shape}")
    return np.nan_to_num(p, nan=0.0) > threshold


def contact_from_speed(joints, fps: float, threshold: float = C_FC) -> np.ndarray:
    """(T, 24, 3) m -> (T, 2) bool: foot joint slower than ``threshold`` m/s (thesis eq. 5.6).

    Note: skating measured on these contacts is bounded by threshold / fps per frame; prefer the
    estimator's own contact labels where it publishes them."""
    return contact_mask(foot_speeds(_as_joints(joints), fps), threshold)


@dataclass(frozen=True)
class FootSkating:
    """mean_cm / max_cm: horizontal displacement per frame of a foot in contact [cm] over all
    (frame pair, foot) samples; per_foot_mean_cm: (2,) left, right; samples: how many pairs."""

    mean_cm: float
    max_cm: float
    per_foot_mean_cm: np.ndarray
    samples: int


def foot_skating(joints, in_contact) -> FootSkating:
    """Foot skating during contacts.

    joints: (T, 24, 3) m; in_contact: (T, 2) bool, left / right foot planted. A sample is a pair
    of consecutive frames (i, i + 1) where the foot is in contact in both and both positions are
    finite; its value is |xy_{i+1} - xy_i| of the foot joint (FOOT_JOINTS), in cm.
    """
    j = _as_joints(joints)
    c = np.asarray(in_contact, dtype=bool)
    if c.shape != (len(j), 2):
        raise ValueError(f"in_contact must have shape ({len(j)}, 2), got {c.shape}")
    feet = j[:, list(FOOT_JOINTS), :2]  # (T, 2, 2)
    if len(j) < 2:
        return FootSkating(float("nan"), float("nan"), np.full(2, np.nan), 0)
    disp = np.linalg.norm(feet[1:] - feet[:-1], axis=-1) * M_TO_CM  # (T-1, 2)
    use = c[1:] & c[:-1] & np.isfinite(disp)
    per_foot = np.array([_nanmean(disp[use[:, f], f]) for f in range(2)])
    vals = disp[use]
    return FootSkating(_nanmean(vals), _nanmax(vals), per_foot, int(use.sum()))


def ground_plane_height(joints, in_contact, gap: float = PLANE_GAP_M,
                        min_samples: int = MIN_PLANE_SAMPLES) -> float:
    """Height [m] of the lowest contact plane: the estimated ground.

    joints (T, 24, 3) m; in_contact (T, 2) bool. The foot-joint heights of all contact samples are
    sorted and split into clusters wherever two consecutive heights differ by more than ``gap``;
    the lowest cluster with at least ``min_samples`` samples gives the plane (its median).
    NaN when no cluster qualifies.
    """
    j = _as_joints(joints)
    c = np.asarray(in_contact, dtype=bool)
    if c.shape != (len(j), 2):
        raise ValueError(f"in_contact must have shape ({len(j)}, 2), got {c.shape}")
    z = j[:, list(FOOT_JOINTS), 2][c]
    z = np.sort(z[np.isfinite(z)])
    if z.size == 0:
        return float("nan")
    splits = np.nonzero(np.diff(z) > gap)[0] + 1
    for cluster in np.split(z, splits):
        if cluster.size >= min_samples:
            return float(np.median(cluster))
    return float("nan")


@dataclass(frozen=True)
class GroundPenetration:
    """ground_height_m: the plane used; mean_cm: mean depth below it over all finite foot samples
    (0 for a sample above the plane); max_cm: deepest sample; fraction: share of samples deeper
    than PENETRATION_TOL_M."""

    ground_height_m: float
    mean_cm: float
    max_cm: float
    fraction: float


def ground_penetration(joints, ground_height: float, tol: float = PENETRATION_TOL_M) -> GroundPenetration:
    """Depth of the foot joints (FOOT_JOINTS, every frame, both feet) below ``ground_height`` [m].

    joints (T, 24, 3) m. All NaN when the ground height is NaN or no foot sample is finite."""
    j = _as_joints(joints)
    z = j[:, list(FOOT_JOINTS), 2].reshape(-1)
    z = z[np.isfinite(z)]
    if not np.isfinite(ground_height) or z.size == 0:
        nan = float("nan")
        return GroundPenetration(float(ground_height), nan, nan, nan)
    depth = np.maximum(ground_height - z, 0.0)
    return GroundPenetration(float(ground_height), float(depth.mean() * M_TO_CM), float(depth.max() * M_TO_CM),
                             float((depth > tol).mean()))


# --------------------------------------------------------------------------- camera
def rotation_log(R) -> np.ndarray:
    """(..., 3, 3) rotations -> (..., 3) rotation vectors [rad] (axis * angle, angle in [0, pi]).

    NaN matrices give NaN vectors."""
    R = np.asarray(R, dtype=np.float64)
    flat = R.reshape(-1, 3, 3)
    out = np.full((len(flat), 3), np.nan)
    ok = np.isfinite(flat).all(axis=(1, 2))
    if ok.any():
        q = matrix_to_quat(flat[ok])  # (x, y, z, w), w >= 0
        v = q[:, :3]
        s = np.linalg.norm(v, axis=1)
        angle = 2.0 * np.arctan2(s, q[:, 3])
        # angle / sin(angle / 2) -> 2 as the angle goes to zero
        factor = np.where(s > 0, angle / np.where(s > 0, s, 1.0), 2.0)
        out[ok] = v * factor[:, None]
    return out.reshape(R.shape[:-2] + (3,))


def angular_velocity(rotations, fps: float) -> np.ndarray:
    """(T, 3, 3) world-from-camera rotations -> (T - 1, 3) angular velocity [rad/s] in world axes:
    log(R_{i+1} R_i^T) * fps."""
    R = np.asarray(rotations, dtype=np.float64)
    if R.ndim != 3 or R.shape[1:] != (3, 3):
        raise ValueError(f"rotations must have shape (T, 3, 3), got {R.shape}")
    return rotation_log(R[1:] @ np.swapaxes(R[:-1], -1, -2)) * fps


@dataclass(frozen=True)
class CameraSmoothness:
    """mean_acceleration_m_s2: mean |d2c/dt2| of the centre; mean_angular_acceleration_rad_s2:
    mean |d omega / dt| (omega from consecutive rotations)."""

    mean_acceleration_m_s2: float
    mean_angular_acceleration_rad_s2: float


def camera_smoothness(centres, rotations, fps: float) -> CameraSmoothness:
    """centres (T, 3) m and rotations (T, 3, 3) of T_world_camera at ``fps`` Hz."""
    c = _as_points(centres, "camera centres")
    lin = np.linalg.norm(acceleration(c, fps), axis=-1) if len(c) >= 3 else np.zeros(0)
    if len(c) >= 3:
        w = angular_velocity(rotations, fps)
        ang = np.linalg.norm(velocity(w, fps), axis=-1)
    else:
        ang = np.zeros(0)
    return CameraSmoothness(_nanmean(lin), _nanmean(ang))


def camera_translation_extent(centres) -> float:
    """Largest distance [m] of a camera centre (T, 3) from the mean of the finite centres.

    A static (tripod) video should give nearly 0. NaN with no finite centre."""
    c = _as_points(centres, "camera centres")
    c = c[np.isfinite(c).all(axis=1)]
    if len(c) == 0:
        return float("nan")
    return float(np.linalg.norm(c - c.mean(axis=0), axis=1).max())


# --------------------------------------------------------------------------- all together
@dataclass(frozen=True)
class Plausibility:
    """Every measure of this module for one run (units in the field names; NaN = not measurable).

    contact_source: "estimator" (contact probabilities given) or "speed" (foot speed < C_FC)."""

    foot_skating_mean_cm: float
    foot_skating_max_cm: float
    foot_skating_samples: int
    ground_height_m: float
    ground_penetration_mean_cm: float
    ground_penetration_max_cm: float
    ground_penetration_fraction: float
    joint_jitter_m_s2: float
    bone_length_std_mean_mm: float
    bone_length_std_max_mm: float
    camera_acceleration_m_s2: float
    camera_angular_acceleration_rad_s2: float
    camera_translation_extent_m: float
    contact_source: str

    def to_dict(self) -> dict:
        return asdict(self)


def plausibility(joints, fps: float = NOMINAL_FPS, camera_centres=None, camera_rotations=None,
                 contact_prob=None) -> Plausibility:
    """All measures at once.

    joints: (T, 24, 3) m world; camera_centres (T, 3) m and camera_rotations (T, 3, 3) of
    T_world_camera (None: camera measures NaN); contact_prob: (T, 2) foot-contact probabilities
    from the estimator (None or all NaN: contacts from the foot speed, :func:`contact_from_speed`).
    """
    j = _as_joints(joints)
    prob = None if contact_prob is None else np.asarray(contact_prob, dtype=np.float64)
    if prob is not None and np.isfinite(prob).any():
        contact, source = contact_from_probability(prob), "estimator"
    else:
        contact, source = contact_from_speed(j, fps), "speed"
    skate = foot_skating(j, contact)
    pen = ground_penetration(j, ground_plane_height(j, contact))
    bones = bone_length_constancy(j)
    nan = float("nan")
    if camera_centres is not None and camera_rotations is not None:
        cam = camera_smoothness(camera_centres, camera_rotations, fps)
        extent = camera_translation_extent(camera_centres)
    else:
        cam, extent = CameraSmoothness(nan, nan), nan
    return Plausibility(
        foot_skating_mean_cm=skate.mean_cm, foot_skating_max_cm=skate.max_cm, foot_skating_samples=skate.samples,
        ground_height_m=pen.ground_height_m, ground_penetration_mean_cm=pen.mean_cm,
        ground_penetration_max_cm=pen.max_cm, ground_penetration_fraction=pen.fraction,
        joint_jitter_m_s2=joint_jitter(j, fps), bone_length_std_mean_mm=bones.mean_std_mm,
        bone_length_std_max_mm=bones.max_std_mm, camera_acceleration_m_s2=cam.mean_acceleration_m_s2,
        camera_angular_acceleration_rad_s2=cam.mean_angular_acceleration_rad_s2,
        camera_translation_extent_m=extent, contact_source=source)


__all__ = ["Plausibility", "plausibility", "foot_skating", "FootSkating", "ground_plane_height",
           "ground_penetration", "GroundPenetration", "joint_jitter", "bone_length_constancy", "BoneLengths",
           "camera_smoothness", "CameraSmoothness", "camera_translation_extent", "contact_from_probability",
           "contact_from_speed", "horizontal_speed", "path_length", "velocity", "acceleration",
           "rotation_log", "angular_velocity", "NOMINAL_FPS", "CONTACT_PROBABILITY"]
