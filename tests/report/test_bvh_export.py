"""BVH export (gm_estimator.body.bvh_export): round trip through the project's BVH reader,
hierarchy/channel layout for Blender, axis mapping, Euler decomposition, errors."""
import numpy as np
import pytest
import torch

from gm_estimator.body import bvh_export as E
from gm_estimator.body import procedural
from gm_estimator.body.bvh import _axis_rotation, bvh_fk, read_bvh
from gm_estimator.body.skeleton import SkeletonModel
from gm_estimator.body.topology import JOINT_NAMES, PARENTS
from gm_estimator.geometry import quat_to_matrix

TOL_M = 1e-3  # the brief's round-trip tolerance: 1 mm
LEAVES = {"head", "left_foot", "right_foot", "left_hand", "right_hand"}


@pytest.fixture(scope="module")
def clip():
    return procedural.walk(duration=1.5, turn_rate=0.6, seed=4)


def _world_joints(path, units):
    b = read_bvh(path)
    pos, _ = bvh_fk(b)
    return b, E.bvh_to_world_points(pos[:, [b.index(n) for n in JOINT_NAMES]], units)


@pytest.mark.parametrize("units", ["m", "cm"])
def test_round_trip_procedural_walk(tmp_path, clip, units):
    """write -> read_bvh + bvh_fk -> back to z-up metres == FK of the source, within 1 mm."""
    path = E.write_bvh(tmp_path / f"walk_{units}.bvh", clip.local_rot, clip.root_trans, clip.offsets,
                       fps=30.0, units=units)
    b, joints = _world_joints(path, units)
    assert b.num_frames == clip.num_frames
    assert b.fps == pytest.approx(30.0, rel=1e-6)
    err = np.linalg.norm(joints - clip.joints, axis=-1).max()
    assert err < TOL_M
    # the unit really is the unit: the raw pelvis height in the file is 0.9-ish m or 90-ish cm
    pelvis_y = bvh_fk(b)[0][0, b.index("pelvis"), 1]
    assert pelvis_y == pytest.approx(clip.root_trans[0, 2] * E.UNIT_SCALE[units], rel=1e-6)


def test_round_trip_from_beta(tmp_path):
    """A beta body: offsets from SkeletonModel.rest_offsets, joints equal the model's FK."""
    clip = procedural.walk(duration=0.6, seed=1)
    model = SkeletonModel(dtype=torch.float64)
    beta = np.linspace(-1.0, 1.0, model.num_betas)
    with torch.no_grad():
        ref, _ = model.forward_kinematics(torch.from_numpy(beta)[None], torch.from_numpy(clip.local_rot)[None],
                                          torch.from_numpy(clip.root_trans)[None])
    path = E.write_bvh(tmp_path / "beta.bvh", clip.local_rot, clip.root_trans, beta, fps=25.0, units="cm")
    b, joints = _world_joints(path, "cm")
    assert np.linalg.norm(joints - ref[0].numpy(), axis=-1).max() < TOL_M
    assert b.fps == pytest.approx(25.0, rel=1e-6)
    # a different beta really changes the skeleton (the test above is not vacuous)
    assert np.abs(E.offsets_from_beta(beta) - E.offsets_from_beta(np.zeros_like(beta))).max() > 1e-3


def test_hierarchy_layout_for_blender(tmp_path, clip):
    path = E.write_bvh(tmp_path / "layout.bvh", clip.local_rot[:3], clip.root_trans[:3], clip.offsets)
    text = path.read_text()
    assert text.startswith("HIERARCHY\nROOT pelvis\n")
    assert "CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation" in text
    b = read_bvh(path)
    assert np.all(b.joints[0].offset == 0.0)  # readers that take root positions as absolute agree
    real = [j for j in b.joints if not j.is_end_site]
    assert [j.name for j in real][0] == "pelvis" and sorted(j.name for j in real) == sorted(JOINT_NAMES)
    for j in real[1:]:
        assert j.channels == ("Zrotation", "Xrotation", "Yrotation")
        assert b.joints[j.parent].name == JOINT_NAMES[PARENTS[JOINT_NAMES.index(j.name)]]
    ends = {b.joints[j.parent].name for j in b.joints if j.is_end_site}
    assert ends == LEAVES
    assert text.count("End Site") == len(LEAVES)
    # motion rows: 6 + 3 * 23 numbers
    rows = text.split("Frame Time:")[1].strip().splitlines()[1:]
    assert len(rows) == 3 and all(len(r.split()) == 6 + 3 * 23 for r in rows)


def test_axis_mapping_y_up_facing_plus_z(tmp_path, clip):
    """Rest pose in the file: head above the pelvis (+Y), toes forward (+Z), left hip at +X
    (gm's world has the body's left at -x and BVH X = -world x)."""
    b = read_bvh(E.write_bvh(tmp_path / "rest.bvh", clip.local_rot[:1], clip.root_trans[:1], clip.offsets))
    off = {j.name: j.offset for j in b.joints}
    assert off["spine1"][1] > 0 and off["left_knee"][1] < 0
    assert off["left_foot"][2] > 0
    assert off["left_hip"][0] > 0 > off["right_hip"][0]
    # the inverse of the project's BVH importer axes, a proper rotation
    from gm_estimator.body.retarget import BVH_TO_WORLD
    assert np.allclose(E.WORLD_TO_BVH @ BVH_TO_WORLD, np.eye(3))
    assert np.linalg.det(E.WORLD_TO_BVH) == pytest.approx(1.0)


def test_euler_zxy_reproduces_rotations_including_gimbal_lock():
    rng = np.random.default_rng(0)
    R = quat_to_matrix(rng.normal(size=(500, 4)))
    half_pi = np.pi / 2
    lock = np.stack([_axis_rotation(2, np.array([0.7]))[0] @ _axis_rotation(0, np.array([s * half_pi]))[0]
                     @ _axis_rotation(1, np.array([-0.4]))[0] for s in (1.0, -1.0)])
    R = np.concatenate([R, lock])
    a = E.matrix_to_euler_zxy(R)
    back = _axis_rotation(2, a[:, 0]) @ _axis_rotation(0, a[:, 1]) @ _axis_rotation(1, a[:, 2])
    assert np.abs(back - R).max() < 1e-9


def test_motion_channels_unwrapped():
    """A root spinning 3 full turns gives a continuous Y rotation (no 360 deg jumps)."""
    T = 90
    yaw = np.linspace(0.0, 6 * np.pi, T)
    R = np.tile(np.eye(3), (T, 24, 1, 1))
    c, s = np.cos(yaw), np.sin(yaw)
    R[:, 0] = np.stack([c, -s, 0 * c, s, c, 0 * c, 0 * c, 0 * c, 1 + 0 * c], -1).reshape(T, 3, 3)  # about world z
    m = E.motion_channels(R, np.zeros((T, 3)))
    ry = m[:, 5]  # root Yrotation (world z is BVH Y)
    assert np.allclose(np.diff(ry), 3 * 360.0 / (T - 1), atol=1e-6)  # every step the same
    assert abs(ry[-1] - ry[0]) == pytest.approx(3 * 360.0, abs=1e-6)


def test_bad_input_is_rejected(tmp_path, clip):
    with pytest.raises(E.BvhExportError, match="units"):
        E.write_bvh(tmp_path / "x.bvh", clip.local_rot, clip.root_trans, clip.offsets, units="mm")
    with pytest.raises(E.BvhExportError, match="local_rot"):
        E.write_bvh(tmp_path / "x.bvh", clip.local_rot[:, :10], clip.root_trans, clip.offsets)
    with pytest.raises(E.BvhExportError, match="root_trans"):
        E.write_bvh(tmp_path / "x.bvh", clip.local_rot, clip.root_trans[:-1], clip.offsets)
    bad = clip.local_rot.copy()
    bad[3, 5] = np.nan
    with pytest.raises(E.BvhExportError, match="non-finite"):
        E.write_bvh(tmp_path / "x.bvh", bad, clip.root_trans, clip.offsets)
    with pytest.raises(E.BvhExportError, match="body"):
        E.write_bvh(tmp_path / "x.bvh", clip.local_rot, clip.root_trans, np.zeros((3, 3)))
    with pytest.raises(E.BvhExportError, match="beta"):
        E.write_bvh(tmp_path / "x.bvh", clip.local_rot, clip.root_trans, np.zeros(3))
    with pytest.raises(E.BvhExportError, match="fps"):
        E.write_bvh(tmp_path / "x.bvh", clip.local_rot, clip.root_trans, clip.offsets, fps=0.0)
