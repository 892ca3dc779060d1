"""Terrain of PFST-style scenes: a ground plane plus yaw-rotated boxes (gm_msgs/Terrain).

Two directions:
* `terrain_from_contacts`: a recorded motion's feet step up somewhere -> put boxes exactly
  there, sized to the footprint, never intersecting the feet. A clip whose feet stay on one
  level gets flat terrain and a reason saying so.
* `obstacle_layout`: a requested single-step / double-step layout along a straight walk,
  for the procedural motion generator to walk over.

Units: metres, world z up. A box is given by its centre (the box stands on the ground, so
centre z = ground + height / 2), its full extents (x, y, z) in the box frame and its yaw
about world z (radians).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from gm_estimator.geometry import Box

TERRAIN_KINDS = ("flat", "single-step", "double-step")

DEFAULT_STEP_TOLERANCE_M = 0.05
"""A stance higher than the ground contact level by more than this is a step up (mocap foot
heights jitter by ~1-2 cm, real PFST obstacles are 15-30 cm)."""

GROUND_LEVEL_PERCENTILE = 5.0
"""Ground contact level = this percentile of all contact foot heights (robust to a few
mislabelled contacts below the true level)."""

FOOT_BACK_M = 0.18
"""How far the sole reaches behind the SMPL foot joint (ball of the foot) towards the heel."""
FOOT_FRONT_M = 0.08
"""How far the toes reach in front of the foot joint."""
FOOT_HALF_WIDTH_M = 0.06
"""Half width of a sole."""
FOOTPRINT_MARGIN_M = 0.05
"""Extra box border around the stance footprint so a foot is not on the very edge."""
MERGE_DISTANCE_M = 0.45
"""Step-up stances closer than this (and at the same height) share one box: feet side by side."""
MERGE_CONSECUTIVE_M = 1.2
"""Step-up stances at the same height that follow each other with no ground stance in between
(both feet arrive on the obstacle: double step) share one box if within this distance (about a
long stride). Stepping stones have a ground stance between them, so they stay separate boxes."""
DIRECTION_WINDOW_FRAMES = 15
"""Frames either side of a stance used to estimate the local walking direction (box yaw)."""
MIN_STANCE_FRAMES = 3
"""Contact runs shorter than this are label noise, not a stance."""


@dataclass(frozen=True)
class TerrainScene:
    """Ground plane at `ground_height` plus boxes; `kind` in TERRAIN_KINDS; `reason` says why."""

    kind: str
    ground_height: float = 0.0
    boxes: tuple[Box, ...] = field(default_factory=tuple)
    reason: str = ""

    def height_at(self, xy) -> np.ndarray:
        """(N, 2) world xy -> (N,) height of the walkable surface (ground or highest box top)."""
        xy = np.atleast_2d(np.asarray(xy, dtype=float))
        h = np.full(len(xy), float(self.ground_height))
        for b in self.boxes:
            inside = b.contains_xy(xy)
            h[inside] = np.maximum(h[inside], b.top)
        return h

    def box_arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(centres (N, 3), sizes (N, 3), yaws (N,)) for message building."""
        if not self.boxes:
            return np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0)
        return (np.array([b.centre for b in self.boxes]), np.array([b.size for b in self.boxes]),
                np.array([b.yaw for b in self.boxes]))


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """[start, end) index pairs of the True runs of a 1-D bool array."""
    m = np.concatenate([[False], mask.astype(bool), [False]])
    d = np.diff(m.astype(np.int8))
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1)))


def _walking_yaw(feet_xy: np.ndarray, lo: int, hi: int, fallback: float) -> float:
    """Direction of travel of the mean foot position between frames lo and hi (clamped)."""
    T = len(feet_xy)
    a, b = max(0, lo), min(T - 1, hi)
    d = feet_xy[b] - feet_xy[a]
    if np.linalg.norm(d) < 0.1:  # standing still: the local direction is meaningless
        return fallback
    return float(np.arctan2(d[1], d[0]))


MAX_FLOOR_TILT_DEG = 2.0
"""A fitted floor steeper than this is taken for real terrain, not for a mis-levelled capture floor (CMU's is
off by about 1 deg: subjects 07 and 36)."""
MIN_WALK_FOR_TILT_M = 0.5
"""floor_tilt: a clip whose feet move less than this has no direction along which to fit a slope."""
FLOOR_FIT_ROUNDS = 3
"""floor_tilt: least-squares rounds, each dropping the contacts above the last round's fit (steps)."""


def floor_tilt(foot_positions, foot_contact, step_tolerance: float = DEFAULT_STEP_TOLERANCE_M
               ) -> tuple[np.ndarray, float]:
    """The rotation that levels a capture floor that rises along the walk, and its tilt in degrees.

    foot_positions: (T, 2, 3) left/right foot joints, metres, world (z up); foot_contact: (T, 2) bool.
    The contact heights are fitted as z = a s + c_foot by least squares, s the distance along the walk (the
    feet's mean displacement from the first to the last frame), one intercept per foot (each foot joint has
    its own height above its sole). Across the walk the slope is not fitted: the two feet's offsets hide it.
    Each of FLOOR_FIT_ROUNDS rounds drops the contacts more than step_tolerance / 2 above the last fit
    (stances on a step). Returns (R (3, 3), tilt_deg): R tilts the fitted line level (a rotation about the
    horizontal axis across the walk); the identity with tilt 0 for a walk shorter than 0.5 m or too few
    contacts. Example: CMU subject 07's walks rise 1-2 cm per metre, which read as a slab on level ground.
    """
    feet = np.asarray(foot_positions, dtype=float)
    contact = np.asarray(foot_contact, dtype=bool)
    t_idx, f_idx = np.nonzero(contact)
    mean_xy = feet[:, :, :2].mean(axis=1)
    walk = mean_xy[-1] - mean_xy[0]
    if len(t_idx) < 4 or np.linalg.norm(walk) < MIN_WALK_FOR_TILT_M:
        return np.eye(3), 0.0
    u = walk / np.linalg.norm(walk)
    p = feet[t_idx, f_idx]
    A = np.column_stack([p[:, :2] @ u, f_idx == 0, f_idx == 1]).astype(float)
    keep = np.ones(len(p), dtype=bool)
    coef = np.zeros(3)
    for _ in range(FLOOR_FIT_ROUNDS):
        if keep.sum() < 4 or np.linalg.matrix_rank(A[keep]) < 3:
            break
        coef, *_ = np.linalg.lstsq(A[keep], p[keep, 2], rcond=None)
        keep = p[:, 2] - A @ coef < 0.5 * step_tolerance  # steps lie above the floor, never below it
    tilt = float(np.degrees(np.arctan(coef[0])))
    axis = np.array([-u[1], u[0], 0.0])  # horizontal, across the walk: a positive turn lowers the far end
    R, _ = cv2.Rodrigues(axis * np.radians(tilt))
    return R, abs(tilt)


def terrain_from_contacts(foot_positions, foot_contact, ground_height: float = 0.0,
                          step_tolerance: float = DEFAULT_STEP_TOLERANCE_M) -> TerrainScene:
    """Boxes exactly where a motion's feet step up.

    foot_positions: (T, 2, 3) left/right foot joint positions, metres, world (z up).
    foot_contact: (T, 2) bool contact labels.
    ground_height: z of the ground plane, metres.
    step_tolerance: metres a stance must be above the ground contact level to count as a step.

    The foot joint floats above the sole by an offset, estimated as (ground contact level -
    ground_height). A box's top is the lowest sole height (foot z - offset) of every foot
    sample over its footprint, so no foot, stance or swing, is ever inside a box. Returns a
    TerrainScene whose `reason` explains the decision (e.g. why the clip is flat).
    """
    feet = np.asarray(foot_positions, dtype=float)
    contact = np.asarray(foot_contact, dtype=bool)
    if feet.ndim != 3 or feet.shape[1:] != (2, 3) or contact.shape != feet.shape[:2]:
        raise ValueError(f"need foot_positions (T, 2, 3) and foot_contact (T, 2), got {feet.shape}, {contact.shape}")
    if not np.isfinite(feet).all():
        raise ValueError("foot positions contain NaN")
    if not contact.any():
        return TerrainScene("flat", ground_height, (), "no foot contact labelled: flat terrain only")
    level = float(np.percentile(feet[..., 2][contact], GROUND_LEVEL_PERCENTILE))
    sole = max(0.0, level - ground_height)

    feet_xy_mean = feet[:, :, :2].mean(axis=1)
    d_all = feet_xy_mean[-1] - feet_xy_mean[0]
    global_yaw = float(np.arctan2(d_all[1], d_all[0])) if np.linalg.norm(d_all) > 0.1 else 0.0

    stances = []  # step-ups: (foot, start, end, median z, centroid xy)
    sequence = []  # every stance in time order: (start, index into stances or -1 for ground level)
    max_rise = 0.0
    for f in range(2):
        for s, e in _runs(contact[:, f]):
            if e - s < MIN_STANCE_FRAMES:
                continue
            z = float(np.median(feet[s:e, f, 2]))
            max_rise = max(max_rise, z - level)
            if z > level + step_tolerance:
                sequence.append((s, len(stances)))
                stances.append((f, s, e, z, feet[s:e, f, :2].mean(axis=0)))
            else:
                sequence.append((s, -1))
    sequence.sort()
    if not stances:
        return TerrainScene("flat", ground_height, (),
                            f"feet never leave one level: highest stance {max_rise:.3f} m above the ground "
                            f"contact level (tolerance {step_tolerance:.3f} m): flat terrain only")

    # Cluster step-up stances: same height and close together -> one box (union-find).
    parent = list(range(len(stances)))

    def find(i):
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    def same_box(i, j, max_dist):
        return (abs(stances[i][3] - stances[j][3]) < step_tolerance
                and np.linalg.norm(stances[i][4] - stances[j][4]) < max_dist)

    for i in range(len(stances)):
        for j in range(i + 1, len(stances)):
            if same_box(i, j, MERGE_DISTANCE_M):
                parent[find(i)] = find(j)
    for (_, i), (_, j) in zip(sequence[:-1], sequence[1:]):
        if i >= 0 and j >= 0 and same_box(i, j, MERGE_CONSECUTIVE_M):
            parent[find(i)] = find(j)
    clusters: dict[int, list[int]] = {}
    for i in range(len(stances)):
        clusters.setdefault(find(i), []).append(i)

    all_xy = feet[:, :, :2].reshape(-1, 2)
    all_sole = feet[:, :, 2].reshape(-1) - sole
    boxes, notes, both_feet = [], [], False
    for members in sorted(clusters.values(), key=lambda m: min(stances[i][1] for i in m)):
        lo = min(stances[i][1] for i in members)
        hi = max(stances[i][2] for i in members)
        yaw = _walking_yaw(feet_xy_mean, lo - DIRECTION_WINDOW_FRAMES, hi + DIRECTION_WINDOW_FRAMES, global_yaw)
        c, s = np.cos(yaw), np.sin(yaw)
        pts = np.concatenate([feet[stances[i][1]:stances[i][2], stances[i][0], :2] for i in members])
        origin = pts.mean(axis=0)
        local = (pts - origin) @ np.array([[c, -s], [s, c]])  # columns: along, across
        a0 = local[:, 0].min() - FOOT_BACK_M - FOOTPRINT_MARGIN_M
        a1 = local[:, 0].max() + FOOT_FRONT_M + FOOTPRINT_MARGIN_M
        b0 = local[:, 1].min() - FOOT_HALF_WIDTH_M - FOOTPRINT_MARGIN_M
        b1 = local[:, 1].max() + FOOT_HALF_WIDTH_M + FOOTPRINT_MARGIN_M
        centre_xy = origin + np.array([c, s]) * 0.5 * (a0 + a1) + np.array([-s, c]) * 0.5 * (b0 + b1)
        probe = Box(np.r_[centre_xy, 0.0], np.array([a1 - a0, b1 - b0, 0.0]), yaw)
        # The top never rises above any sole over the footprint: no foot inside the box.
        top = float(all_sole[probe.contains_xy(all_xy)].min())
        height = top - ground_height
        if height <= 0.5 * step_tolerance:
            notes.append(f"stance at frames {lo}-{hi} dropped: a foot passes its footprint at ground level")
            continue
        boxes.append(Box(np.r_[centre_xy, ground_height + 0.5 * height], np.array([a1 - a0, b1 - b0, height]), yaw))
        both_feet |= len({stances[i][0] for i in members}) == 2
    if not boxes:
        return TerrainScene("flat", ground_height, (), "; ".join(notes) + ": flat terrain only")
    kind = "double-step" if both_feet else "single-step"
    reason = (f"{len(boxes)} box(es) where the feet step up (sole offset {sole:.3f} m); "
              f"{'both feet' if both_feet else 'one foot'} on an obstacle")
    if notes:
        reason += "; " + "; ".join(notes)
    return TerrainScene(kind, ground_height, tuple(boxes), reason)


SINGLE_STEP_SIZE_M = (0.40, 0.35)
"""(along, across) of a single-step obstacle: room for one foot (PFST: one foot on each obstacle)."""
DOUBLE_STEP_SIZE_M = (0.70, 1.00)
"""(along, across) of a double-step obstacle: both feet arrive on it."""
DEFAULT_STEP_HEIGHT_M = 0.20
SINGLE_STEP_LATERAL_M = 0.10
"""Single-step boxes sit off the walking line by about half a stride width, alternating sides."""


def obstacle_layout(kind: str, start_xy, heading_rad: float, *, n_obstacles: int = 2,
                    first_distance: float = 2.5, spacing: float = 3.0,
                    step_height: float = DEFAULT_STEP_HEIGHT_M, height_jitter: float = 0.05,
                    ground_height: float = 0.0, seed: int = 0) -> TerrainScene:
    """A requested obstacle layout for a procedural straight walk.

    kind: "flat", "single-step" or "double-step".
    start_xy: (2,) start of the walk, metres; heading_rad: walking direction about z.
    Obstacles are placed along the path at first_distance + k * spacing metres from the
    start (box centres); heights step_height +- height_jitter (uniform, seeded).
    Single-step boxes are one foot wide and alternate left/right of the walking line;
    double-step boxes span the path so both feet land on them.
    """
    if kind not in TERRAIN_KINDS:
        raise ValueError(f"unknown terrain kind {kind!r}, expected one of {TERRAIN_KINDS}")
    if kind == "flat" or n_obstacles <= 0:
        return TerrainScene("flat", ground_height, (), "flat layout requested")
    rng = np.random.default_rng(seed)
    start = np.asarray(start_xy, dtype=float)[:2]
    fwd = np.array([np.cos(heading_rad), np.sin(heading_rad)])
    left = np.array([-fwd[1], fwd[0]])
    along, across = SINGLE_STEP_SIZE_M if kind == "single-step" else DOUBLE_STEP_SIZE_M
    boxes = []
    for k in range(n_obstacles):
        h = step_height + rng.uniform(-height_jitter, height_jitter)
        lateral = (SINGLE_STEP_LATERAL_M * (1 if k % 2 == 0 else -1)) if kind == "single-step" else 0.0
        xy = start + fwd * (first_distance + k * spacing) + left * lateral
        boxes.append(Box(np.r_[xy, ground_height + 0.5 * h], np.array([along, across, h]), float(heading_rad)))
    return TerrainScene(kind, ground_height, tuple(boxes),
                        f"{n_obstacles} {kind} obstacle(s) along the walk every {spacing:.2f} m")
