"""BVH (Biovision hierarchy) reader and forward kinematics (numpy).

``read_bvh(path) -> Bvh``; ``bvh_fk(bvh) -> (positions (F, J, 3), rotations (F, J, 3, 3))``
in the file's own units and axes. End Sites become joints named ``<parent>_End`` with no
channels, so a mapping can refer to them. Rotation channels are applied in the listed
order, e.g. ``Zrotation Yrotation Xrotation`` gives ``R = Rz @ Ry @ Rx`` acting on the
child's offset (degrees). Position channels are added to the joint's OFFSET. Lines may end
in LF or CRLF (mixed is fine). Every problem raises :class:`BvhError` naming the file.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

END_SITE_SUFFIX = "_End"
_AXES = {"X": 0, "Y": 1, "Z": 2}
_VALID_CHANNELS = {a + k for a in "XYZ" for k in ("position", "rotation")}


class BvhError(ValueError):
    """A BVH file could not be read; the message names the file and the problem."""


@dataclass
class BvhJoint:
    """One joint. ``offset`` (3,) from the parent in file units; ``channels`` e.g. ('Zrotation', ...)."""

    name: str
    parent: int
    offset: np.ndarray
    channels: tuple[str, ...] = ()
    is_end_site: bool = False


@dataclass
class Bvh:
    """A parsed BVH clip. ``motion`` (F, C) raw channel values, columns in joint order."""

    path: str
    joints: list[BvhJoint]
    frame_time: float
    motion: np.ndarray
    channel_start: list[int] = field(default_factory=list)  # first motion column of each joint

    @property
    def names(self) -> list[str]:
        return [j.name for j in self.joints]

    @property
    def parents(self) -> np.ndarray:
        return np.array([j.parent for j in self.joints], dtype=np.int64)

    @property
    def offsets(self) -> np.ndarray:
        """(J, 3) rest offsets in file units."""
        return np.stack([j.offset for j in self.joints])

    @property
    def num_frames(self) -> int:
        return int(self.motion.shape[0])

    @property
    def fps(self) -> float:
        return 1.0 / self.frame_time

    def index(self, name: str) -> int:
        """Joint index by name; BvhError if absent."""
        for i, j in enumerate(self.joints):
            if j.name == name:
                return i
        raise BvhError(f"{self.path}: no joint named {name!r}")

    def select_frames(self, idx: np.ndarray) -> "Bvh":
        """A copy with only the motion rows ``idx``."""
        return Bvh(self.path, self.joints, self.frame_time, self.motion[idx], list(self.channel_start))


class _Tokens:
    def __init__(self, tokens: list[str], path: str):
        self.t, self.i, self.path = tokens, 0, path

    def next(self, what: str) -> str:
        if self.i >= len(self.t):
            raise BvhError(f"{self.path}: truncated file (expected {what} in HIERARCHY)")
        tok = self.t[self.i]
        self.i += 1
        return tok

    def expect(self, word: str) -> None:
        tok = self.next(repr(word))
        if tok.upper() != word.upper():
            raise BvhError(f"{self.path}: expected {word!r}, found {tok!r}")

    def number(self, what: str) -> float:
        tok = self.next(what)
        try:
            v = float(tok)
        except ValueError:
            raise BvhError(f"{self.path}: expected a number for {what}, found {tok!r}") from None
        if not math.isfinite(v):
            raise BvhError(f"{self.path}: non-finite value {tok!r} in {what}")
        return v


def _parse_joint(tk: _Tokens, name: str, parent: int, joints: list[BvhJoint]) -> None:
    tk.expect("{")
    tk.expect("OFFSET")
    offset = np.array([tk.number(f"OFFSET of {name}") for _ in range(3)])
    me = len(joints)
    joints.append(BvhJoint(name, parent, offset))
    word = tk.next("CHANNELS or '}'")
    if word.upper() == "CHANNELS":
        n_tok = tk.next("channel count")
        if not n_tok.isdigit():
            raise BvhError(f"{tk.path}: bad channel count {n_tok!r} for joint {name}")
        chans = tuple(tk.next(f"channel name of {name}") for _ in range(int(n_tok)))
        for c in chans:
            if c not in _VALID_CHANNELS:
                raise BvhError(f"{tk.path}: unknown channel {c!r} for joint {name}")
        joints[me].channels = chans
        word = tk.next("JOINT, End Site or '}'")
    while word != "}":
        if word.upper() == "JOINT":
            _parse_joint(tk, tk.next("joint name"), me, joints)
        elif word.upper() == "END":
            tk.expect("Site")
            tk.expect("{")
            tk.expect("OFFSET")
            off = np.array([tk.number(f"End Site OFFSET of {name}") for _ in range(3)])
            tk.expect("}")
            joints.append(BvhJoint(name + END_SITE_SUFFIX, me, off, (), True))
        else:
            raise BvhError(f"{tk.path}: unexpected {word!r} inside joint {name}")
        word = tk.next("'}' closing joint " + name)


def read_bvh(path: str | Path) -> Bvh:
    """Parse a BVH file. Raises BvhError (a ValueError) on any problem, naming the file."""
    path = str(path)
    try:
        with open(path, "rb") as f:
            raw = f.read()
    except OSError as e:
        raise BvhError(f"{path}: cannot read ({e})") from e
    try:
        text = raw.decode("ascii")
    except UnicodeDecodeError:
        raise BvhError(f"{path}: not a BVH file (not ASCII text)") from None
    lines = text.splitlines()  # handles LF, CRLF and a mix
    first = next((ln.strip() for ln in lines if ln.strip()), "")
    if first.upper() != "HIERARCHY":
        raise BvhError(f"{path}: not a BVH file (first line is {first[:40]!r}, expected 'HIERARCHY')")
    motion_line = next((i for i, ln in enumerate(lines) if ln.strip().upper() == "MOTION"), None)
    if motion_line is None:
        raise BvhError(f"{path}: truncated file (no MOTION section)")
    tk = _Tokens(" ".join(lines[:motion_line]).split()[1:], path)
    tk.expect("ROOT")
    joints: list[BvhJoint] = []
    _parse_joint(tk, tk.next("root name"), -1, joints)
    if tk.i != len(tk.t):
        raise BvhError(f"{path}: unexpected {tk.t[tk.i]!r} after the root joint")

    header = [ln for ln in lines[motion_line + 1: motion_line + 3]]
    if len(header) < 2:
        raise BvhError(f"{path}: truncated file (MOTION header incomplete)")
    try:
        k0, v0 = header[0].split(":")
        k1, v1 = header[1].split(":")
        assert k0.strip().lower() == "frames" and k1.strip().lower() == "frame time"
        n_frames, frame_time = int(v0), float(v1)
    except (ValueError, AssertionError):
        raise BvhError(f"{path}: bad MOTION header {header!r} (expected 'Frames:' and 'Frame Time:')") from None
    if not (frame_time > 0 and math.isfinite(frame_time)):
        raise BvhError(f"{path}: bad Frame Time {frame_time}")

    starts, c = [], 0
    for j in joints:
        starts.append(c)
        c += len(j.channels)
    rows = [ln for ln in lines[motion_line + 3:] if ln.strip()]
    if len(rows) < n_frames:
        raise BvhError(f"{path}: truncated file ({len(rows)} motion rows, header says Frames: {n_frames})")
    if len(rows) > n_frames:
        raise BvhError(f"{path}: {len(rows)} motion rows, header says Frames: {n_frames}")
    data = np.empty((n_frames, c), dtype=np.float64)
    for r, ln in enumerate(rows):
        vals = ln.split()
        if len(vals) != c:
            raise BvhError(f"{path}: motion row {r} has {len(vals)} values, expected {c} channels")
        try:
            data[r] = np.asarray(vals, dtype=np.float64)
        except ValueError:
            raise BvhError(f"{path}: motion row {r} holds a non-number") from None
    if not np.isfinite(data).all():
        bad = int(np.argwhere(~np.isfinite(data))[0, 0])
        raise BvhError(f"{path}: non-finite value in motion row {bad}")
    return Bvh(path, joints, frame_time, data, starts)


def _axis_rotation(axis: int, angle_rad: np.ndarray) -> np.ndarray:
    """(F,) -> (F, 3, 3) rotation about a coordinate axis."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    R = np.zeros(angle_rad.shape + (3, 3))
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    R[..., axis, axis] = 1.0
    R[..., i, i] = c
    R[..., j, j] = c
    R[..., i, j] = -s
    R[..., j, i] = s
    return R


def local_transforms(bvh: Bvh) -> tuple[np.ndarray, np.ndarray]:
    """Per-joint local rotation (F, J, 3, 3) and translation (F, J, 3) from the channels."""
    F, J = bvh.num_frames, len(bvh.joints)
    rot = np.broadcast_to(np.eye(3), (F, J, 3, 3)).copy()
    trans = np.broadcast_to(bvh.offsets, (F, J, 3)).copy()
    for ji, j in enumerate(bvh.joints):
        R = None
        for k, ch in enumerate(j.channels):
            col = bvh.motion[:, bvh.channel_start[ji] + k]
            ax = _AXES[ch[0]]
            if ch.endswith("position"):
                trans[:, ji, ax] += col
            else:
                Rk = _axis_rotation(ax, np.deg2rad(col))
                R = Rk if R is None else R @ Rk
        if R is not None:
            rot[:, ji] = R
    return rot, trans


def bvh_fk(bvh: Bvh) -> tuple[np.ndarray, np.ndarray]:
    """Forward kinematics. Returns global positions (F, J, 3) [file units] and global rotations (F, J, 3, 3)."""
    rot, trans = local_transforms(bvh)
    F, J = rot.shape[:2]
    grot = np.empty_like(rot)
    gpos = np.empty_like(trans)
    for ji, j in enumerate(bvh.joints):
        p = j.parent
        if p < 0:
            grot[:, ji] = rot[:, ji]
            gpos[:, ji] = trans[:, ji]
        else:
            grot[:, ji] = grot[:, p] @ rot[:, ji]
            gpos[:, ji] = gpos[:, p] + np.einsum("fij,fj->fi", grot[:, p], trans[:, ji])
    return gpos, grot
