"""BVH (Biovision hierarchy) writer for the 24-joint skeleton (numpy; no ROS, no torch needed
when rest offsets are given).

``write_bvh(path, local_rot (T, 24, 3, 3), root_trans (T, 3), body, fps, units)`` writes the
skeleton's hierarchy (:data:`~.topology.JOINT_NAMES` / :data:`~.topology.PARENTS`, rest offsets
from ``SkeletonModel.rest_offsets`` when ``body`` is a beta vector) and one motion row per frame.

Axes. gm's world is z up, metres, and the rest body faces +y with its left side at -x
(docs/CONVENTIONS.md). The BVH is y up and the rest body faces +Z, the usual BVH convention.
The mapping is the proper rotation (det +1) ``p_bvh = scale * WORLD_TO_BVH @ p_world``:

    BVH X = -world x,   BVH Y = world z (up),   BVH Z = world y (the body's forward)

which is the inverse of the project's BVH importer (``retarget.BVH_TO_WORLD``), so an exported
clip re-imports onto the same world. Rotations are conjugated: ``R_bvh = M R_world M^T``.

Channels (what Blender's BVH importer and most tools expect):

* ROOT ``pelvis``: ``OFFSET 0 0 0`` and ``CHANNELS 6 Xposition Yposition Zposition Zrotation
  Xrotation Yrotation``. The position channels carry the full pelvis position: readers that add
  them to the root OFFSET (gm's ``bvh.read_bvh``) and readers that take them as absolute
  (Blender) agree because the root OFFSET is zero.
* every other joint: ``CHANNELS 3 Zrotation Xrotation Yrotation``, i.e. the local rotation
  ``R = Rz(a) @ Rx(b) @ Ry(c)`` (degrees), acting on the child's offset exactly like the
  skeleton's FK: ``p_j = p_parent + G_parent @ offset_j``, ``G_j = G_parent @ R_j``.
* leaves (head, feet, hands) end in an ``End Site`` (head top, toe tip, finger tips; see
  :data:`END_SITE_EXTENSION`) so that tools can draw their last bone.

Blender: File > Import > Motion Capture (.bvh). With the importer's default axes (Forward -Z,
Up Y) the motion appears turned 180 deg about the vertical relative to gm's world (the body
faces the front view); choose Forward Z, Up Y to get gm's world axes exactly. Scale 1.0 with
``units="m"`` gives real size in Blender units (metres); ``units="cm"`` suits tools that expect
centimetres (set the importer's scale to 0.01 in Blender).
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from .topology import JOINT_NAMES, NUM_JOINTS, PARENTS

WORLD_TO_BVH = np.array([[-1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]])
"""p_bvh (before unit scaling) = WORLD_TO_BVH @ p_world; a rotation (det +1), its own inverse."""

UNIT_SCALE = {"m": 1.0, "cm": 100.0}
"""BVH file units per metre."""

ROOT_CHANNELS = ("Xposition", "Yposition", "Zposition", "Zrotation", "Xrotation", "Yrotation")
JOINT_CHANNELS = ("Zrotation", "Xrotation", "Yrotation")
"""Rotation channel order: R = Rz @ Rx @ Ry (in the listed order, as BVH readers compose them)."""

END_SITE_EXTENSION = {
    "head": 2.0,        # neck->head bone (~0.1 m) doubled: about the head top above the skull base
    "left_foot": 0.4,   # ankle->foot (ball) bone extended by 40 %: the toe tip (as BlazePose foot_index)
    "right_foot": 0.4,
    "left_hand": 1.0,   # wrist->hand (knuckles) bone once more: about the finger tips
    "right_hand": 1.0,
}
"""End Site offset of each leaf joint = factor * the leaf's own rest offset (from its parent)."""

DEFAULT_FPS = 30.0
GIMBAL_EPS = 1e-9
"""|cos(b)| under which the Z-X-Y decomposition is at gimbal lock (b = +-90 deg): c is set to 0."""

ANGLE_DECIMALS = 6   # degrees: 1e-6 deg changes a 1 m bone by ~2e-8 m
LENGTH_DECIMALS = 6  # file units: 1e-6 m (units "m") or 1e-6 cm
FRAME_TIME_DECIMALS = 10  # s: 30 fps reads back as 30.0000000003

_CHILDREN = [[c for c in range(NUM_JOINTS) if PARENTS[c] == j] for j in range(NUM_JOINTS)]


def _depth_first(j: int = 0) -> list[int]:
    out = [j]
    for c in _CHILDREN[j]:
        out += _depth_first(c)
    return out


HIERARCHY_ORDER: tuple[int, ...] = tuple(_depth_first())
"""Joint indices in the order the HIERARCHY lists them (depth first, children by index); the
motion columns follow this order, as BVH requires."""


class BvhExportError(ValueError):
    """The motion cannot be written; the message says which input is wrong."""


def unit_scale(units: str) -> float:
    """File units per metre for ``units`` ("m" or "cm")."""
    try:
        return UNIT_SCALE[units]
    except KeyError:
        raise BvhExportError(f"units must be one of {', '.join(UNIT_SCALE)}, got {units!r}") from None


def world_to_bvh_points(p, units: str = "m") -> np.ndarray:
    """(..., 3) world points [m, z up] -> BVH points [file units, y up]."""
    return unit_scale(units) * np.asarray(p, dtype=np.float64) @ WORLD_TO_BVH.T


def bvh_to_world_points(p, units: str = "m") -> np.ndarray:
    """(..., 3) BVH points [file units, y up] (e.g. from ``bvh.bvh_fk``) -> world points [m, z up]."""
    return np.asarray(p, dtype=np.float64) @ WORLD_TO_BVH / unit_scale(units)


def world_to_bvh_rotations(R) -> np.ndarray:
    """(..., 3, 3) rotations in world axes -> the same rotations in BVH axes (M R M^T)."""
    return WORLD_TO_BVH @ np.asarray(R, dtype=np.float64) @ WORLD_TO_BVH.T


def matrix_to_euler_zxy(R) -> np.ndarray:
    """(..., 3, 3) rotations -> (..., 3) angles (a, b, c) [rad] with R = Rz(a) @ Rx(b) @ Ry(c).

    b in [-pi/2, pi/2]. At gimbal lock (cos b ~ 0) c = 0 and a absorbs the remaining freedom, so
    the angles still reproduce R exactly.
    """
    R = np.asarray(R, dtype=np.float64)
    b = np.arcsin(np.clip(R[..., 2, 1], -1.0, 1.0))
    lock = np.abs(np.cos(b)) < GIMBAL_EPS
    a = np.where(lock, np.arctan2(R[..., 1, 0], R[..., 0, 0]), np.arctan2(-R[..., 0, 1], R[..., 1, 1]))
    c = np.where(lock, 0.0, np.arctan2(-R[..., 2, 0], R[..., 2, 2]))
    return np.stack([a, b, c], axis=-1)


def end_site_offsets(offsets) -> dict[int, np.ndarray]:
    """{leaf joint index: (3,) End Site offset} in the axes and units of ``offsets`` (24, 3)."""
    off = np.asarray(offsets, dtype=np.float64)
    return {j: END_SITE_EXTENSION[JOINT_NAMES[j]] * off[j] for j in range(NUM_JOINTS) if not _CHILDREN[j]}


def offsets_from_beta(beta, height: float | None = None) -> np.ndarray:
    """(K,) shape coefficients -> (24, 3) rest offsets [m, world axes] of ``SkeletonModel`` (torch).

    ``height`` [m]: stature the body is scaled to (None: the model's default, 1.72 m).
    """
    import torch

    from .skeleton import SkeletonModel

    model = SkeletonModel(dtype=torch.float64)
    b = np.asarray(beta, dtype=np.float64).reshape(-1)
    if b.size != model.num_betas:
        raise BvhExportError(f"beta has {b.size} coefficients, the skeleton model has {model.num_betas}")
    with torch.no_grad():
        off = model.rest_offsets(torch.from_numpy(b)[None], height)[0]
    return off.numpy()


def _resolve_offsets(body, height: float | None) -> np.ndarray:
    arr = np.asarray(body, dtype=np.float64)
    if arr.shape == (NUM_JOINTS, 3):
        if height is not None:
            raise BvhExportError("height applies to a beta vector, not to explicit rest offsets")
        off = arr.copy()
    elif arr.ndim == 1:
        off = offsets_from_beta(arr, height)
    else:
        raise BvhExportError(f"body must be rest offsets (24, 3) or a beta vector (K,), got shape {arr.shape}")
    if not np.isfinite(off).all():
        raise BvhExportError("rest offsets contain non-finite values")
    return off


def motion_channels(local_rot, root_trans, units: str = "m") -> np.ndarray:
    """The BVH motion block: (T, 6 + 3 * 23) channel values in :data:`HIERARCHY_ORDER`.

    local_rot (T, 24, 3, 3) parent-relative rotations, joint 0 = pelvis orientation in world;
    root_trans (T, 3) pelvis position [m, world]. Columns: root Xposition Yposition Zposition
    [file units], then per joint Zrotation Xrotation Yrotation [deg]. Angles are unwrapped over
    time (each channel continuous; 360 deg jumps removed), which leaves every rotation unchanged.
    """
    R = np.asarray(local_rot, dtype=np.float64)
    t = np.asarray(root_trans, dtype=np.float64)
    if R.ndim != 4 or R.shape[1:] != (NUM_JOINTS, 3, 3):
        raise BvhExportError(f"local_rot must have shape (T, 24, 3, 3), got {R.shape}")
    if t.shape != (R.shape[0], 3):
        raise BvhExportError(f"root_trans must have shape ({R.shape[0]}, 3), got {t.shape}")
    if R.shape[0] == 0:
        raise BvhExportError("no frames to write")
    if not (np.isfinite(R).all() and np.isfinite(t).all()):
        raise BvhExportError("local_rot / root_trans contain non-finite values (fill missing frames first)")
    euler = np.unwrap(matrix_to_euler_zxy(world_to_bvh_rotations(R)), axis=0)  # (T, 24, 3) rad
    euler = euler[:, list(HIERARCHY_ORDER)]
    return np.concatenate([world_to_bvh_points(t, units), np.degrees(euler).reshape(len(R), -1)], axis=1)


def hierarchy_text(offsets, units: str = "m") -> str:
    """The HIERARCHY section for rest offsets (24, 3) [m, world axes]."""
    off = world_to_bvh_points(offsets, units)
    ends = end_site_offsets(off)
    fmt = f"{{:.{LENGTH_DECIMALS}f}}"
    lines = ["HIERARCHY"]

    def vec(v) -> str:
        return " ".join(fmt.format(float(x) + 0.0) for x in v)  # + 0.0: no "-0.000000"

    def emit(j: int, depth: int) -> None:
        ind = "\t" * depth
        if j == 0:
            lines.append(f"ROOT {JOINT_NAMES[j]}")
            lines.append("{")
            lines.append(f"\tOFFSET {vec(np.zeros(3))}")
            lines.append(f"\tCHANNELS {len(ROOT_CHANNELS)} {' '.join(ROOT_CHANNELS)}")
        else:
            lines.append(f"{ind}JOINT {JOINT_NAMES[j]}")
            lines.append(f"{ind}{{")
            lines.append(f"{ind}\tOFFSET {vec(off[j])}")
            lines.append(f"{ind}\tCHANNELS {len(JOINT_CHANNELS)} {' '.join(JOINT_CHANNELS)}")
        for c in _CHILDREN[j]:
            emit(c, depth + 1)
        if j in ends:
            lines.append(f"{ind}\tEnd Site")
            lines.append(f"{ind}\t{{")
            lines.append(f"{ind}\t\tOFFSET {vec(ends[j])}")
            lines.append(f"{ind}\t}}")
        lines.append(f"{ind}}}")

    emit(0, 0)
    return "\n".join(lines) + "\n"


def write_bvh(path: str | os.PathLike, local_rot, root_trans, body, fps: float = DEFAULT_FPS,
              units: str = "m", height: float | None = None) -> Path:
    """Write a BVH file of the 24-joint skeleton.

    Args:
        path: output file (parent folders are created).
        local_rot: (T, 24, 3, 3) parent-relative rotations; joint 0 = pelvis orientation in world
            (z up), the ``Motion`` / ``SkeletonModel.forward_kinematics`` convention.
        root_trans: (T, 3) pelvis position in world [m].
        body: rest offsets (24, 3) [m, world axes, joint from its parent, row 0 ignored] or a
            beta vector (K,) of the skeleton model (then ``SkeletonModel.rest_offsets(beta, height)``).
        fps: frame rate [Hz] (Frame Time = 1 / fps).
        units: "m" or "cm": the file's length unit (offsets and root positions).
        height: stature [m] for a beta body (None: 1.72 m); not allowed with explicit offsets.
    Returns: the path written. Raises BvhExportError on bad input.
    """
    if not (np.isfinite(fps) and fps > 0):
        raise BvhExportError(f"fps must be positive, got {fps}")
    offsets = _resolve_offsets(body, height)
    motion = motion_channels(local_rot, root_trans, units)
    text = [hierarchy_text(offsets, units), "MOTION\n", f"Frames: {len(motion)}\n",
            f"Frame Time: {1.0 / float(fps):.{FRAME_TIME_DECIMALS}f}\n"]
    pos_cols = len(ROOT_CHANNELS) - len(JOINT_CHANNELS)
    row_fmt = " ".join([f"{{:.{LENGTH_DECIMALS}f}}"] * pos_cols + [f"{{:.{ANGLE_DECIMALS}f}}"] * (motion.shape[1] - pos_cols))
    text.extend(row_fmt.format(*(row + 0.0)) + "\n" for row in motion)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("".join(text))
    return path


__all__ = ["WORLD_TO_BVH", "HIERARCHY_ORDER", "UNIT_SCALE", "ROOT_CHANNELS", "JOINT_CHANNELS", "END_SITE_EXTENSION",
           "BvhExportError", "write_bvh", "motion_channels", "hierarchy_text", "matrix_to_euler_zxy",
           "world_to_bvh_points", "bvh_to_world_points", "world_to_bvh_rotations", "end_site_offsets",
           "offsets_from_beta", "unit_scale"]
