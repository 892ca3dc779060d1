"""Terrain builder and handheld camera paths of gm_eval.synth."""

import pathlib

import numpy as np
import pytest

from gm_eval.synth import terrain as tr
from gm_eval.synth.camera_paths import ALL_PATH_KINDS, PATH_KINDS, camera_path
from gm_eval.synth.render import intrinsics_from_vfov
from .synth_fixtures import FPS, stepping_feet, walking_body

SOLE = 0.05


def _assert_no_foot_below(terrain, feet):
    xy = feet[:, :, :2].reshape(-1, 2)
    sole_z = feet[:, :, 2].reshape(-1) - SOLE
    assert (sole_z >= terrain.height_at(xy) - 1e-9).all()


def test_flat_clip_gets_flat_terrain_and_a_reason():
    feet, contact = stepping_feet()
    t = tr.terrain_from_contacts(feet, contact)
    assert t.kind == "flat" and not t.boxes
    assert "never leave one level" in t.reason


def test_single_step_boxes_where_one_foot_steps_up():
    feet, contact = stepping_feet(raised=(2, 5))
    t = tr.terrain_from_contacts(feet, contact)
    assert t.kind == "single-step", t.reason
    assert len(t.boxes) == 2
    for b, k in zip(t.boxes, (2, 5)):
        land = np.array([k * 0.7, 0.1 if k % 2 == 0 else -0.1])
        assert b.contains_xy(land[None])[0]
        assert b.top == pytest.approx(0.2, abs=1e-9)  # exactly the stance's sole height
        assert b.size[0] < 0.6 and b.size[1] < 0.4  # a footprint, not a platform
    _assert_no_foot_below(t, feet)
    # Every stance on a raised step is supported at its sole height.
    for f in range(2):
        on = contact[:, f] & (feet[:, f, 2] > SOLE + 0.1)
        np.testing.assert_allclose(t.height_at(feet[on, f, :2]), feet[on, f, 2] - SOLE, atol=1e-9)


def test_double_step_one_box_for_both_feet():
    feet, contact = stepping_feet(raised=(3, 4))
    t = tr.terrain_from_contacts(feet, contact)
    assert t.kind == "double-step", t.reason
    assert len(t.boxes) == 1
    _assert_no_foot_below(t, feet)


def test_obstacle_layout_along_the_walk():
    t = tr.obstacle_layout("double-step", (1.0, 2.0), np.pi / 2, n_obstacles=3, spacing=2.0, seed=4)
    assert t.kind == "double-step" and len(t.boxes) == 3
    ys = [b.centre[1] for b in t.boxes]
    np.testing.assert_allclose(ys, [4.5, 6.5, 8.5])
    assert all(abs(b.centre[0] - 1.0) < 1e-9 for b in t.boxes)
    assert all(0.1 < b.top < 0.3 for b in t.boxes)
    assert t.height_at([[1.0, 4.5]])[0] == pytest.approx(t.boxes[0].top)
    assert t.height_at([[1.0, 3.0]])[0] == 0.0
    single = tr.obstacle_layout("single-step", (0, 0), 0.0)
    assert single.kind == "single-step" and single.boxes[0].size[1] < 0.5
    assert tr.obstacle_layout("flat", (0, 0), 0.0).boxes == ()
    with pytest.raises(ValueError):
        tr.obstacle_layout("stairs", (0, 0), 0.0)


def _project(T_wc, K, pts):
    pc = (pts - T_wc[:3, 3]) @ T_wc[:3, :3]
    return pc[:, :2] / pc[:, 2:3] @ K[:2, :2].T + K[:2, 2], pc[:, 2]


@pytest.mark.parametrize("kind", ALL_PATH_KINDS)
@pytest.mark.parametrize("turn", [0.0, 0.25])
def test_camera_paths_keep_subject_in_view(kind, turn):
    J = walking_body(T=300, turn_rate=turn)  # 10 s
    P = camera_path(kind, J[:, 0], fps=FPS, seed=7)
    assert P.shape == (300, 4, 4)
    R = P[:, :3, :3]
    np.testing.assert_allclose(R @ np.swapaxes(R, 1, 2), np.broadcast_to(np.eye(3), R.shape), atol=1e-9)
    W, H = 540, 960
    K = intrinsics_from_vfov(71.0, W, H)  # the narrowest PFST FoV
    for i in range(len(J)):
        uv, z = _project(P[i], K, J[i])
        assert (z > 0.5).all(), (kind, i)
        assert (uv[:, 0] > 0).all() and (uv[:, 0] < W).all() and (uv[:, 1] > 0).all() and (uv[:, 1] < H).all(), \
            (kind, i, uv.min(0), uv.max(0))
    h = P[:, 2, 3]
    assert 1.35 < h.min() and h.max() < 1.75


def test_camera_path_properties_per_type():
    J = walking_body(T=300)
    root = J[:, 0]
    dist = {k: np.linalg.norm(camera_path(k, root, seed=3)[:, :2, 3] - root[:, :2], axis=1) for k in PATH_KINDS}
    assert dist["follow-slow-fade"][-1] > dist["follow-slow-fade"][0] + 2.0  # falls behind
    assert dist["follow-fast"].max() < 3.0
    P = camera_path("radial", root, seed=3)
    assert np.ptp(P[:, :2, 3], axis=0).max() < 1.0  # stays near one point
    # lateral90 looks across the walk, follow-fast along it.
    fwd_l = camera_path("lateral90", root, seed=3)[60:, :3, 2]
    fwd_f = camera_path("follow-fast", root, seed=3)[60:, :3, 2]
    assert np.abs(fwd_l[:, 0]).mean() < 0.2 and np.abs(fwd_f[:, 0]).mean() > 0.8
    # Handheld shake: rotation changes frame to frame by a few tenths of a degree, not zero.
    Pl = camera_path("lateral90", root, seed=3)
    dR = np.einsum("tij,tik->tjk", Pl[:-1, :3, :3], Pl[1:, :3, :3])
    ang = np.degrees(np.arccos(np.clip((np.trace(dR, axis1=1, axis2=2) - 1) / 2, -1, 1)))
    assert 0.01 < np.median(ang) < 2.0
    # Bob: the height wobbles by about a centimetre or two.
    assert 0.005 < np.ptp(Pl[30:, 2, 3]) < 0.06


def test_camera_path_deterministic_for_seed():
    root = walking_body(T=120)[:, 0]
    a = camera_path("lateral45", root, seed=11)
    np.testing.assert_array_equal(a, camera_path("lateral45", root, seed=11))
    assert not np.allclose(a, camera_path("lateral45", root, seed=12))
    with pytest.raises(ValueError):
        camera_path("drone", root)


@pytest.mark.parametrize("T", [20, 40, 600])
def test_roll_and_shake_stay_small_for_any_clip_length(T):
    root = walking_body(T=T)[:, 0]
    for kind in PATH_KINDS:
        for seed in range(3):
            P = camera_path(kind, root, seed=seed)
            # Roll: the camera's x axis stays close to horizontal.
            assert np.abs(P[:, 2, 0]).max() < np.sin(np.radians(4.0)), (kind, seed)


def _tilted(feet, grade):
    """feet with z raised by grade * (distance along the walk)."""
    out = feet.copy()
    walk = feet[-1, :, :2].mean(0) - feet[0, :, :2].mean(0)
    u = walk / np.linalg.norm(walk)
    out[..., 2] += grade * (feet[..., :2] @ u)
    return out


def test_floor_tilt_levels_a_capture_floor_that_rises_along_the_walk():
    """CMU subject 07's floor rises ~2 cm per metre: fitted and undone, the walk is on one level again."""
    feet, contact = stepping_feet()
    tilted = _tilted(feet, 0.02)
    assert tr.terrain_from_contacts(tilted, contact).boxes  # read as steps before levelling
    R, tilt = tr.floor_tilt(tilted, contact)
    assert tilt == pytest.approx(np.degrees(np.arctan(0.02)), abs=0.02)
    levelled = tilted @ R.T
    assert tr.terrain_from_contacts(levelled, contact).kind == "flat"
    assert tr.floor_tilt(levelled, contact)[1] < 0.01


def test_floor_tilt_ignores_the_stances_on_a_step():
    """A level walk with two raised stances has no tilt: the step's contacts are dropped from the fit."""
    feet, contact = stepping_feet(raised=(3, 4))
    assert tr.floor_tilt(feet, contact)[1] < 0.05


def test_floor_tilt_of_a_clip_that_stands_still_is_none():
    """No walking direction: the identity and zero tilt."""
    feet, contact = stepping_feet()
    still = np.repeat(feet[:1], len(feet), axis=0)
    R, tilt = tr.floor_tilt(still, contact)
    assert tilt == 0.0 and np.array_equal(R, np.eye(3))


WALK_ON_A_TILTED_FLOOR = pathlib.Path("/work/shared/data/mocap/cmu-mb_chrystianosaraujo-motion-viewer/07/07_01.bvh")


@pytest.mark.skipif(not WALK_ON_A_TILTED_FLOOR.exists(), reason=f"{WALK_ON_A_TILTED_FLOOR} not present")
def test_gm_synth_levels_a_real_walk_captured_on_a_tilted_floor():
    """CMU 07_01 rises 1.1 deg along the walk: gm-synth levels it, so the walk gets flat terrain (it raised
    'the motion steps onto obstacles' before) and its contacts no longer climb."""
    from gm_estimator.body.contacts import FOOT_JOINTS, detect_contacts
    from gm_eval import synth_cli

    motion = synth_cli.bvh_motion(str(WALK_ON_A_TILTED_FLOOR), "flat", 4.0, 30.0)
    assert motion.terrain.kind == "flat" and not motion.terrain.boxes
    labels = detect_contacts(motion.joints, fps=30.0)
    assert tr.floor_tilt(motion.joints[:, list(FOOT_JOINTS)], labels.in_contact)[1] < 0.05
    # the root orientation turned with the joints, by the same constant rotation of about 1.1 deg
    from gm_estimator.body.retarget import retarget_bvh
    original, _ = retarget_bvh(str(WALK_ON_A_TILTED_FLOOR), fps=30.0)
    turn = motion.root_rot @ np.swapaxes(original.local_rot[:len(motion.root_rot), 0], 1, 2)
    angles = np.degrees(np.arccos(np.clip((np.trace(turn, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0)))
    assert 0.9 < angles.mean() < 1.3 and angles.std() < 1e-3
    np.testing.assert_allclose(turn, np.broadcast_to(turn[0], turn.shape), atol=1e-6)


@pytest.mark.skipif(not WALK_ON_A_TILTED_FLOOR.exists(), reason=f"{WALK_ON_A_TILTED_FLOOR} not present")
def test_gm_synth_start_cuts_a_real_clip_later():
    """--start S takes the clip from S seconds on: the cut's first pose is the clip's pose at S (up to the
    levelling, a rigid motion), and it holds no more than the clip has left."""
    from gm_estimator.body.retarget import retarget_bvh
    from gm_eval import synth_cli

    original, _ = retarget_bvh(str(WALK_ON_A_TILTED_FLOOR), fps=30.0)
    cut = synth_cli.bvh_motion(str(WALK_ON_A_TILTED_FLOOR), "flat", 100.0, 30.0, start_s=1.0)
    assert len(cut.joints) == original.num_frames - 30

    def pairwise(j):
        return np.linalg.norm(j[:, None] - j[None], axis=-1)

    np.testing.assert_allclose(pairwise(cut.joints[0]), pairwise(original.joints[30]), atol=1e-6)
    assert np.abs(pairwise(cut.joints[0]) - pairwise(original.joints[0])).max() > 0.01


@pytest.mark.skipif(not WALK_ON_A_TILTED_FLOOR.exists(), reason=f"{WALK_ON_A_TILTED_FLOOR} not present")
def test_gm_synth_start_past_the_clip_is_an_error():
    from gm_eval import synth_cli

    with pytest.raises(synth_cli.SynthError, match="leaves fewer than"):
        synth_cli.bvh_motion(str(WALK_ON_A_TILTED_FLOOR), "flat", 4.0, 30.0, start_s=60.0)
    with pytest.raises(synth_cli.SynthError, match="negative"):
        synth_cli.bvh_motion(str(WALK_ON_A_TILTED_FLOOR), "flat", 4.0, 30.0, start_s=-1.0)


def test_gm_synth_start_needs_a_clip(tmp_path, capsys):
    from gm_eval import synth_cli

    assert synth_cli.main(["--start", "1", "--duration", "1", "--out", str(tmp_path / "bag")]) == 2
    assert "--start needs a BVH clip" in capsys.readouterr().err
    assert not (tmp_path / "bag").exists()
