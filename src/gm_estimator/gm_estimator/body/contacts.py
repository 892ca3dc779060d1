"""Foot contacts, step-plane labels, same-plane contact streaks and the step-plane loss L_S.

Thesis 5.4.2. Labels (kappa, kappa_L/R, S_i, P(i)) are non-differentiable and computed with numpy from
one sequence of joints (T, 24, 3), metres, world z up. L_S (eq. 5.13) is a differentiable torch
function of joint positions given those labels.

Definitions used here (thesis equation in brackets):

* foot speed ``j_i = |J_{i+1} - J_i| * fps`` in m/s (5.5; per second, not per frame, so the threshold
  is fps-independent). The last frame repeats the previous speed.
* a foot is in contact at frame i when ``j_i < c_fc`` (5.6).
* contact onset of a foot at frame i: ``j_{i-1} > c_fc and j_i < c_fc`` (5.9, 5.10). With
  ``include_initial`` a foot already in contact at frame 0 counts as an onset at 0, so that a clip that
  starts standing has a reference contact for its first plane.
* ``kappa(i)``: the first onset frame > i, -1 if none (5.6).
* step-plane label ``S_i = 1`` when the next contact (kappa(i)) is on the same height plane as the last
  or current one (latest onset <= i), within ``plane_tol``; 0 when they differ or no contact happened
  yet (the first contact opens a plane); 1 when no contact follows (nothing changes).
* contact "events" are (frame, foot) onsets; a same-plane streak P (5.7-5.8) starts at an event whose
  preceding frame has S = 0 and continues to the next event while S at the current event's frame is 1.
  Events in the same frame are always in the same streak (S is per frame). If a predicted S is
  inconsistent (S_{o-1} = 1 but the previous event does not link), the event opens a new streak
  instead of being dropped.
* contact height (5.11-5.12): z of the contacting foot joint at the onset frame, or the mean over the
  first ``stance_frames`` frames of the contact (1 = thesis).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional, Sequence

import numpy as np
import torch

from .topology import ANKLE_JOINTS, FOOT_JOINTS

C_FC = 0.3
"""Default contact speed threshold c_fc, m/s (1 cm per frame at 30 fps). Above mocap/retargeting jitter
of a planted foot (~0.05-0.1 m/s) and far below the swing-phase foot speed of walking (1.5-4 m/s), so a
landing foot crosses it within 1-2 frames of touchdown."""

PLANE_TOL = 0.075
"""Default height tolerance for "same step plane", m: half of a low stair riser (0.15 m), and above the
few-cm spread of foot-joint heights of flat-ground contacts."""

LEFT, RIGHT = 0, 1


def _np(x) -> np.ndarray:
    if isinstance(x, torch.Tensor):
        return x.detach().cpu().double().numpy()
    return np.asarray(x, dtype=np.float64)


def foot_speeds(joints, fps: float = 30.0, use_ankles: bool = False) -> np.ndarray:
    """Per-frame speed of the left/right foot, m/s (eq. 5.5 times fps).

    Args:
        joints: (T, 24, 3) m.
        use_ankles: a side's speed is the minimum of its foot and ankle joint speeds (heel strike
            registers as contact before the toe settles).
    Returns:
        (T, 2) float64, [:, 0] left, [:, 1] right.
    """
    j = _np(joints)
    if j.shape[0] < 2:
        return np.zeros((j.shape[0], 2))
    idx = list(FOOT_JOINTS) + (list(ANKLE_JOINTS) if use_ankles else [])
    v = np.linalg.norm(j[1:, idx] - j[:-1, idx], axis=-1) * fps  # (T-1, n)
    v = np.concatenate([v, v[-1:]], axis=0)
    return np.minimum(v[:, :2], v[:, 2:]) if use_ankles else v


def contact_mask(speed: np.ndarray, threshold: float = C_FC) -> np.ndarray:
    """(T, 2) speeds m/s -> (T, 2) bool, foot in contact (eq. 5.6 condition)."""
    return np.asarray(speed) < threshold


def contact_onsets(in_contact: np.ndarray, include_initial: bool = True) -> np.ndarray:
    """(T, 2) contact mask -> (T, 2) bool onsets kappa_L, kappa_R (eq. 5.9-5.10)."""
    c = np.asarray(in_contact, dtype=bool)
    on = np.zeros_like(c)
    on[1:] = c[1:] & ~c[:-1]
    if include_initial:
        on[0] = c[0]
    return on


def next_contact(onset: np.ndarray) -> np.ndarray:
    """(T, 2) onsets -> (T,) int kappa(i): first onset frame > i, -1 if none (eq. 5.6)."""
    any_on = np.asarray(onset).any(axis=1)
    T = len(any_on)
    kappa = np.full(T, -1, dtype=np.int64)
    nxt = -1
    for i in range(T - 1, -1, -1):  # backwards: kappa(i) = i+1 if onset at i+1 else kappa(i+1)
        kappa[i] = nxt
        if any_on[i]:
            nxt = i
    return kappa


def _events(onset: np.ndarray) -> list[tuple[int, int]]:
    fr, ft = np.nonzero(np.asarray(onset))
    return sorted(zip(fr.tolist(), ft.tolist()))


def _contact_end(in_contact: np.ndarray, frame: int, foot: int) -> int:
    """First frame after ``frame`` where the foot is no longer in contact (exclusive end)."""
    col = np.asarray(in_contact)[frame:, foot]
    off = np.nonzero(~col)[0]
    return frame + (int(off[0]) if len(off) else len(col))


def event_heights(joints, events: Sequence[tuple[int, int]], in_contact: Optional[np.ndarray] = None,
                  stance_frames: int = 1) -> np.ndarray:
    """Contact height (m) of each (frame, foot) event: foot-joint z (eq. 5.11-5.12), optionally averaged
    over the first ``stance_frames`` frames of the contact (needs ``in_contact``)."""
    j = _np(joints)
    out = []
    for f, s in events:
        end = f + 1
        if stance_frames > 1 and in_contact is not None:
            end = min(_contact_end(in_contact, f, s), f + stance_frames)
        out.append(j[f:max(end, f + 1), FOOT_JOINTS[s], 2].mean())
    return np.asarray(out)


def step_plane_labels(joints, onset: np.ndarray, plane_tol: float = PLANE_TOL,
                      in_contact: Optional[np.ndarray] = None, stance_frames: int = 1) -> np.ndarray:
    """Ground-truth step-plane label S_i per frame, (T,) bool (5.4.2; see module docstring)."""
    onset = np.asarray(onset, dtype=bool)
    T = onset.shape[0]
    ev = _events(onset)
    h = event_heights(joints, ev, in_contact, stance_frames)
    frame_h = {}
    for (f, _), z in zip(ev, h):
        frame_h.setdefault(f, []).append(z)
    frames = sorted(frame_h)
    zf = {f: float(np.mean(v)) for f, v in frame_h.items()}
    S = np.ones(T, dtype=bool)
    k = 0  # index into frames of the next onset frame > i
    last = None
    for i in range(T):
        while k < len(frames) and frames[k] <= i:
            last = frames[k]
            k += 1
        nxt = frames[k] if k < len(frames) else None
        if nxt is None:
            S[i] = True
        elif last is None:
            S[i] = False
        else:
            S[i] = abs(zf[nxt] - zf[last]) < plane_tol
    return S


def same_plane_streaks(onset: np.ndarray, step_plane: np.ndarray) -> list[list[tuple[int, int]]]:
    """Same-plane contact streaks P (eq. 5.7-5.8) as lists of (frame, foot) events.

    Streaks with a single contact are kept (they add zero to L_S but mark a plane).
    """
    S = np.asarray(step_plane, dtype=bool)
    streaks: list[list[tuple[int, int]]] = []
    prev_frame = None
    for f, s in _events(onset):
        if prev_frame is not None and (f == prev_frame or S[prev_frame]):
            streaks[-1].append((f, s))
        else:
            streaks.append([(f, s)])
        prev_frame = f
    return streaks


def step_plane_loss(joints: torch.Tensor, streaks: Sequence[Sequence[tuple[int, int]]],
                    reduction: str = "sum", stance_frames: int = 1,
                    in_contact: Optional[np.ndarray] = None) -> torch.Tensor:
    """L_S (eq. 5.13): sum over streaks of |z_j - mean_k z_k| over the streak's contacts.

    Args:
        joints: (..., T, 24, 3) m, differentiable.
        streaks: from :func:`same_plane_streaks` (labels are constants).
        reduction: "sum" (thesis) or "mean" (divided by the number of contacts).
        stance_frames, in_contact: average each contact height over its first frames (1 = thesis).
    Returns:
        (...) loss in m.
    """
    total = joints.new_zeros(joints.shape[:-3])
    n = 0
    for streak in streaks:
        if len(streak) < 2:
            continue
        zs = []
        for f, s in streak:
            end = f + 1
            if stance_frames > 1 and in_contact is not None:
                end = max(min(_contact_end(in_contact, f, s), f + stance_frames), f + 1)
            zs.append(joints[..., f:end, FOOT_JOINTS[s], 2].mean(-1))
        z = torch.stack(zs, dim=-1)
        total = total + (z - z.mean(-1, keepdim=True)).abs().sum(-1)
        n += len(streak)
    if reduction == "mean":
        return total / max(n, 1)
    if reduction != "sum":
        raise ValueError(f"reduction {reduction!r}")
    return total


@dataclass
class ContactLabels:
    """All 5.4.2 labels of one sequence of T frames."""

    fps: float
    threshold: float
    speed: np.ndarray          # (T, 2) m/s
    in_contact: np.ndarray     # (T, 2) bool
    onset: np.ndarray          # (T, 2) bool, kappa_L / kappa_R
    next_contact: np.ndarray   # (T,) int, kappa(i), -1 = none
    step_plane: np.ndarray     # (T,) bool, S_i
    events: list = field(default_factory=list)    # [(frame, foot)], foot 0 = left
    heights: np.ndarray = None  # (n_events,) m
    streaks: list = field(default_factory=list)   # P, lists of (frame, foot)


def detect_contacts(joints, fps: float = 30.0, threshold: float = C_FC, plane_tol: float = PLANE_TOL,
                    use_ankles: bool = False, include_initial: bool = True,
                    stance_frames: int = 1) -> ContactLabels:
    """Contacts, onsets, kappa, S and streaks of one sequence (T, 24, 3) m at ``fps`` Hz."""
    speed = foot_speeds(joints, fps, use_ankles)
    c = contact_mask(speed, threshold)
    on = contact_onsets(c, include_initial)
    S = step_plane_labels(joints, on, plane_tol, c, stance_frames)
    ev = _events(on)
    return ContactLabels(fps=float(fps), threshold=threshold, speed=speed, in_contact=c, onset=on,
                         next_contact=next_contact(on), step_plane=S, events=ev,
                         heights=event_heights(joints, ev, c, stance_frames),
                         streaks=same_plane_streaks(on, S))


@dataclass
class PlaneSegment:
    """One same-plane streak turned into geometry (for building terrain that agrees with a motion)."""

    height: float              # mean foot-joint z of the streak's contacts, m
    first_frame: int
    last_frame: int            # last frame any of its contacts is still planted
    events: list               # [(frame, foot)]
    footprint_xy: np.ndarray   # (N, 2) xy of the foot and ankle joints over the planted frames, m


def plane_segments(joints, labels: ContactLabels) -> list[PlaneSegment]:
    """Group the contacts of ``labels`` into plane segments, one per same-plane streak."""
    j = _np(joints)
    ev_h = dict(zip(labels.events, labels.heights))
    out = []
    for streak in labels.streaks:
        pts, last = [], streak[0][0]
        for f, s in streak:
            end = _contact_end(labels.in_contact, f, s)
            last = max(last, end - 1)
            pts.append(j[f:end, [FOOT_JOINTS[s], ANKLE_JOINTS[s]], :2].reshape(-1, 2))
        out.append(PlaneSegment(height=float(np.mean([ev_h[e] for e in streak])), first_frame=streak[0][0],
                                last_frame=last, events=list(streak), footprint_xy=np.concatenate(pts)))
    return out


def height_levels(segments: Sequence[PlaneSegment], plane_tol: float = PLANE_TOL) -> list[tuple[float, list[int]]]:
    """Cluster segments into distinct height levels (1-D, greedy in height order).

    Returns [(level height m, [segment indices])], sorted by height; a segment joins a level when it is
    within ``plane_tol`` of the level's running mean.
    """
    order = sorted(range(len(segments)), key=lambda i: segments[i].height)
    levels: list[tuple[float, list[int]]] = []
    for i in order:
        h = segments[i].height
        if levels and abs(h - levels[-1][0]) < plane_tol:
            idx = levels[-1][1] + [i]
            levels[-1] = (float(np.mean([segments[k].height for k in idx])), idx)
        else:
            levels.append((h, [i]))
    return levels
