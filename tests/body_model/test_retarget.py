"""Retargeting real CMU BVH onto the skeleton (DESIGN: AMASS -> CMU mocap substitution).

Error thresholds were measured on these clips (mean joint position error at the
performer's scale, 30 fps): 07_01 (cmu-mb) 7.4 mm, 35_01 (cmu-daz) < 0.01 mm. cmu-mb has
rotating joints that SMPL topology lacks (LowerBack between Hips and Spine, Neck, finger
bases), so its pelvis/spine3 bones cannot be exactly rigid: a few mm to cm are expected.
cmu-daz's bones are all rigid, so it retargets exactly. Thresholds leave ~1.6x headroom.
"""
import numpy as np
import pytest
import torch

from gm_estimator.body.motion import Motion
from gm_estimator.body.retarget import BVH_TO_WORLD, retarget_bvh
from gm_estimator.body.skeleton import DEFAULT_HEIGHT_M, SkeletonModel
from gm_estimator.body.topology import JOINT_INDEX as J, PARENTS

MB_WALK = "cmu-mb_chrystianosaraujo-motion-viewer/07/07_01.bvh"
DAZ_WALK = "cmu-daz_CeciliaZ030-PFNN-Project/35/35_01.bvh"
MB_ZERO_ROWS = "cmu-mb_chrystianosaraujo-motion-viewer/09/09_10.bvh"
MB_MAX_MEAN_ERROR_MM = 12.0
DAZ_MAX_MEAN_ERROR_MM = 2.0


@pytest.fixture(scope="module")
def model():
    return SkeletonModel()


def test_bvh_to_world_is_a_rotation():
    assert np.isclose(np.linalg.det(BVH_TO_WORLD), 1.0)
    assert np.allclose(BVH_TO_WORLD @ [0, 1, 0], [0, 0, 1])  # Y up -> Z up


def test_mb_walk_error_below_threshold(mocap, model):
    m, rep = retarget_bvh(mocap / MB_WALK, model)
    assert rep.kind == "cmu-mb" and rep.mean_error_mm < MB_MAX_MEAN_ERROR_MM
    assert m.fps == 30 and m.num_frames == (317 - 1 - 1) // 4 + 1  # T-pose dropped, 120 -> 30 Hz


def test_daz_walk_error_below_threshold(mocap, model):
    m, rep = retarget_bvh(mocap / DAZ_WALK, model)
    assert rep.kind == "cmu-daz" and rep.mean_error_mm < DAZ_MAX_MEAN_ERROR_MM


def test_zero_rows_and_tpose_dropped(mocap, model):
    _, rep = retarget_bvh(mocap / MB_ZERO_ROWS, model)
    assert "dropped T-pose row 0" in rep.notes and "dropped all-zero rows [1, 2, 3, 4]" in rep.notes


def test_retargeted_motion_is_plausible_and_consistent(mocap, model, tmp_path):
    m, _ = retarget_bvh(mocap / MB_WALK, model)
    # cached joints == FK of the stored parameters, bones constant, z-up, walking speed
    j, _ = model.forward_kinematics(torch.from_numpy(m.beta)[None], torch.from_numpy(m.local_rot)[None],
                                    torch.from_numpy(m.root_trans)[None])
    assert np.allclose(j[0].numpy(), m.joints, atol=1e-4)
    L = np.linalg.norm(m.joints[:, J["left_knee"]] - m.joints[:, J["left_hip"]], axis=-1)
    assert L.std() < 1e-5
    assert (m.joints[:, J["head"], 2] > m.joints[:, J["pelvis"], 2] + 0.3).all()
    assert m.joints[:, [J["left_foot"], J["right_foot"]], 2].min() > -0.05  # ground z = 0
    speed = np.linalg.norm(np.diff(m.root_trans[:, :2], axis=0), axis=-1).mean() * m.fps
    assert 0.8 < speed * m.height_m / DEFAULT_HEIGHT_M < 2.0  # CMU README: 1.37 m/s
    # facing: the body walks forward (pelvis +y axis along the velocity)
    v = m.root_trans[-1, :2] - m.root_trans[0, :2]
    fwd = m.local_rot[:, 0, :2, 1].mean(0)
    assert v @ fwd > 0
    m.save(tmp_path / "m.npz")
    m2 = Motion.load(tmp_path / "m.npz")
    assert m2.name == "07_01" and m2.subject == "07" and np.allclose(m2.joints, m.joints)
    assert all(PARENTS[k] < k for k in range(1, 24))
