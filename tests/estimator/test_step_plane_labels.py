"""Where L_S (eq. 5.13) takes its step-plane labels from in the estimator (``step_plane_labels``, 5.4.2)."""
import numpy as np
import pytest
import torch

from gm_estimator.body import contacts as C
from gm_estimator.body import procedural as P
from gm_estimator.estimator import losses as L
from gm_estimator.estimator.config import EstimatorConfig

STEP_M = 0.2


@pytest.fixture(scope="module")
def box():
    """A walk onto a 20 cm box and off again, its contacts as probabilities, and a step-plane head that
    wrongly says "same plane" at every frame."""
    clip = P.box_step(STEP_M, seed=1)
    lab = C.detect_contacts(clip.joints, clip.fps)
    joints = torch.tensor(clip.joints, dtype=torch.float32)
    contact = torch.tensor(lab.in_contact, dtype=torch.float32)
    always_same = torch.ones(clip.num_frames)
    return joints, contact, always_same


def test_cvae_labels_that_miss_a_step_pull_box_and_ground_together(box):
    """Three of the walk's contacts are on the box: one streak over all of them costs centimetres per contact."""
    joints, contact, always_same = box
    assert L.step_plane_term(joints, contact, always_same, "cvae").item() > STEP_M / 8


def test_geometry_labels_keep_a_real_step(box):
    """The estimate's own contact heights split the streaks at the box edges, so the true motion costs
    (almost) nothing, whatever the head says."""
    joints, contact, always_same = box
    assert L.step_plane_term(joints, contact, always_same, "geometry").item() < 0.01


def test_geometry_labels_still_level_a_contact_off_its_plane(box):
    """A contact 4 cm above its neighbours (within the label tolerance) is pulled back down."""
    joints, contact, always_same = box
    lab = C.detect_contacts(joints.numpy(), 30.0)
    f, s = lab.streaks[0][1]
    moved = joints.clone()
    moved[f, C.FOOT_JOINTS[s], 2] += 0.04
    moved.requires_grad_()
    loss = L.step_plane_term(moved, contact, always_same, "geometry")
    loss.backward()
    assert loss.item() > L.step_plane_term(joints, contact, always_same, "geometry").item()
    assert moved.grad[f, C.FOOT_JOINTS[s], 2] > 0


def test_both_needs_the_head_and_the_geometry_to_agree(box):
    joints, contact, always_same = box
    assert L.step_plane_term(joints, contact, torch.zeros_like(always_same), "both").item() == 0.0
    both = L.step_plane_term(joints, contact, always_same, "both").item()
    assert both == pytest.approx(L.step_plane_term(joints, contact, always_same, "geometry").item())


def test_unknown_label_source_is_refused():
    with pytest.raises(ValueError, match="step_plane_labels"):
        EstimatorConfig(step_plane_labels="oracle")
