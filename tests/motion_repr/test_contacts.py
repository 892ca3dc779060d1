"""Foot contacts, step-plane labels, streaks and L_S (thesis 5.4.2, eq. 5.6-5.13)."""
import numpy as np
import pytest
import torch

from gm_estimator.body import contacts as C
from gm_estimator.body import procedural as P

STEP = 0.2


@pytest.fixture(scope="module")
def box_clip():
    clip = P.box_step(STEP, seed=1)
    return clip, C.detect_contacts(clip.joints, clip.fps)


def test_onsets_match_construction(box_clip):
    """eq. 5.9-5.10: one onset per planned footstep, between heel strike and foot flat (+-1 frame),
    on the planned foot, and none elsewhere."""
    clip, lab = box_clip
    planned = [(f.land_frame, f.flat_frame, f.side) for f in clip.footsteps if f.land_frame < clip.num_frames - 1]
    assert len(lab.events) == len(planned)
    for (fr, side), (land, flat, pside) in zip(lab.events, planned):
        assert side == pside
        assert land - 1 <= fr <= flat + 1


def test_contact_heights_on_box(box_clip):
    """Feet at the box top while on the box: contact height = terrain + sole offset (2 cm tolerance)."""
    clip, lab = box_clip
    for (fr, side), h in zip(lab.events, lab.heights):
        xy = clip.joints[fr, C.FOOT_JOINTS[side], :2]
        expect = clip.terrain_height(xy) + clip.foot_ground_offset
        assert abs(h - expect) < 0.02
    assert sum(h > STEP for h in lab.heights) == 3  # box_steps on top


def test_step_plane_labels_and_streaks(box_clip):
    """S_i and P (eq. 5.7-5.8): three same-plane streaks (ground, box top, ground); S = 0 exactly in
    the frames whose next contact changes level."""
    clip, lab = box_clip
    assert len(lab.streaks) == 3
    levels = [np.mean([lab.heights[lab.events.index(e)] for e in st]) for st in lab.streaks]
    assert levels[0] < 0.05 and abs(levels[1] - STEP - 0.02) < 0.02 and levels[2] < 0.05
    ev_frames = sorted({f for f, _ in lab.events})
    up = lab.streaks[1][0][0]
    down = lab.streaks[2][0][0]
    prev_up = max(f for f in ev_frames if f < up)
    prev_down = max(f for f in ev_frames if f < down)
    zero = set(np.nonzero(~lab.step_plane)[0].tolist())
    assert zero == set(range(prev_up, up)) | set(range(prev_down, down))
    # kappa (eq. 5.6): next onset after i
    assert lab.next_contact[up - 1] == up and lab.next_contact[ev_frames[-1]] == -1


def test_step_plane_loss_zero_when_level_positive_otherwise(box_clip):
    """eq. 5.13: L_S = 0 for level contacts in each streak, > 0 (and differentiable) when a contact is
    moved off its streak's plane."""
    clip, lab = box_clip
    j = torch.tensor(clip.joints, dtype=torch.float64)
    flat = j.clone()
    for (f, s), h in zip(lab.events, lab.heights):  # make streak heights exactly level
        st = next(st for st in lab.streaks if (f, s) in st)
        flat[f, C.FOOT_JOINTS[s], 2] = float(np.mean([lab.heights[lab.events.index(e)] for e in st]))
    assert C.step_plane_loss(flat, lab.streaks).item() == pytest.approx(0.0, abs=1e-12)
    bumped = flat.clone().requires_grad_()
    f, s = lab.streaks[1][1]
    loss = C.step_plane_loss(bumped + 0.0, lab.streaks)
    assert loss.item() == 0.0
    moved = flat.clone()
    moved[f, C.FOOT_JOINTS[s], 2] += 0.05
    moved.requires_grad_()
    loss = C.step_plane_loss(moved, lab.streaks)
    assert loss.item() > 0.05
    loss.backward()
    assert moved.grad[f, C.FOOT_JOINTS[s], 2] > 0
    # batched: (B, T, 24, 3) -> (B,)
    assert C.step_plane_loss(torch.stack([flat, moved.detach()]), lab.streaks).shape == (2,)


def test_fps_independent_threshold():
    """c_fc is in m/s: the same motion sampled at 30 and 60 fps gives the same contact times."""
    a = P.walk(duration=3.0, fps=30, seed=2)
    b = P.walk(duration=3.0, fps=60, seed=2)
    la = C.detect_contacts(a.joints, a.fps)
    lb = C.detect_contacts(b.joints, b.fps)
    ta = np.array([f / 30 for f, _ in la.events])
    tb = np.array([f / 60 for f, _ in lb.events])
    assert len(ta) == len(tb) and np.abs(ta - tb).max() <= 1.5 / 30


def test_plane_segments_and_levels(box_clip):
    """Plane segments: one per streak, footprints on the box inside it; two height levels."""
    clip, lab = box_clip
    segs = C.plane_segments(clip.joints, lab)
    assert len(segs) == 3
    box = clip.boxes[0]
    assert box.contains_xy(segs[1].footprint_xy, margin=0.01).all()
    levels = C.height_levels(segs)
    assert len(levels) == 2 and sorted(levels[0][1]) == [0, 2] and levels[1][1] == [1]
