"""Estimator core (thesis 5.4.3 / 5.5.2): camera geometry, initialisation, bias schedule, sanitising."""
import math

import numpy as np
import pytest
import torch

from gm_estimator.estimator import initialisation as init
from gm_estimator.estimator.camera import gravity_aligned_rotation, project, relative_motion
from gm_estimator.estimator.config import EstimatorConfig
from gm_estimator.estimator.observations import FrameObservation
from gm_estimator.estimator.pairing import FramePairer
from gm_estimator.estimator.refinement import BiasSchedule, path_agreement
from gm_estimator.estimator.window import WindowOdometry
from gm_estimator.body.rotations import axis_angle_to_matrix
from gm_estimator.estimator.observations import OdometryDelta


def _random_path(T=6, seed=0):
    g = torch.Generator().manual_seed(seed)
    R = axis_angle_to_matrix(0.3 * torch.randn(T, 3, generator=g, dtype=torch.float64))
    c = torch.randn(T, 3, generator=g, dtype=torch.float64)
    return R, c


def test_relative_motion_follows_the_camera_delta_convention():
    """p_b = R_ba p_a + t_ba for the same world point seen from consecutive cameras."""
    R, c = _random_path()
    X = torch.tensor([0.3, -0.2, 4.0], dtype=torch.float64)
    p = [(X - c[t]) @ R[t] for t in range(len(c))]
    R_ba, t_ba = relative_motion(R, c)
    for k in range(len(c) - 1):
        assert torch.allclose(R_ba[k] @ p[k] + t_ba[k], p[k + 1], atol=1e-10)


def test_projection_puts_the_optical_axis_at_the_image_centre():
    R = torch.eye(3)[None]
    c = torch.zeros(1, 3)
    uv, depth = project(torch.tensor([[[0.0, 0.0, 5.0], [1.0, 0.0, 5.0]]]), R, c, torch.tensor(500.0), (640, 480))
    assert torch.allclose(uv[0, 0], torch.tensor([320.0, 240.0]))
    assert torch.allclose(uv[0, 1], torch.tensor([420.0, 240.0]))
    assert torch.allclose(depth, torch.tensor([[5.0, 5.0]]))


def test_gravity_aligned_rotation_maps_the_measured_up_to_world_z_with_zero_yaw():
    up_cam = torch.tensor([0.05, -0.97, -0.2])
    R_wc = gravity_aligned_rotation(up_cam)
    assert torch.allclose(R_wc @ (up_cam / up_cam.norm()), torch.tensor([0.0, 0.0, 1.0]), atol=1e-6)
    fwd = R_wc @ torch.tensor([0.0, 0.0, 1.0])
    assert abs(float(fwd[0])) < 1e-6 and float(fwd[1]) > 0  # optical axis points along +y on the ground
    assert torch.allclose(R_wc @ R_wc.T, torch.eye(3), atol=1e-6)


def test_lift_translation_recovers_the_pelvis_position_from_noise_free_detections():
    g = np.random.default_rng(0)
    local = g.normal(0, 0.3, (2, 33, 3))
    tau = np.array([[0.2, -0.1, 3.0], [-0.4, 0.3, 5.5]])
    f, size = 600.0, (640, 480)
    pc = local + tau[:, None]
    uv = np.stack([f * pc[..., 0] / pc[..., 2] + 320, f * pc[..., 1] / pc[..., 2] + 240], -1)
    conf = np.ones((2, 33))
    est, ok = init.lift_translation(uv, conf, local, conf, f, size)
    assert ok.all()
    assert np.allclose(est, tau, atol=1e-9)


def _leaning_walker_local3d(lean_deg: float, facing_cam: np.ndarray, T: int = 6) -> np.ndarray:
    """(T, 33, 3) camera-axes landmarks (x right, y down, z forward) of a body whose torso and legs both lean
    ``lean_deg`` forward, facing ``facing_cam`` (a horizontal camera-axes direction); only hips, shoulders
    and ankles are set (up_in_camera's landmarks)."""
    up = np.array([0.0, -1.0, 0.0])
    fwd = facing_cam / np.linalg.norm(facing_cam)
    left = np.cross(up, fwd)  # forward = left x up
    a = math.radians(lean_deg)
    axis = math.cos(a) * up + math.sin(a) * fwd  # the leaning body's long axis
    p = np.zeros((T, 33, 3))
    for t in range(T):
        p[t, init.L_HIP], p[t, init.R_HIP] = 0.1 * left, -0.1 * left
        p[t, init.L_SHO], p[t, init.R_SHO] = 0.5 * axis + 0.2 * left, 0.5 * axis - 0.2 * left
        p[t, init.L_ANK], p[t, init.R_ANK] = -0.85 * axis + 0.1 * left, -0.85 * axis - 0.1 * left
    return p


@pytest.mark.parametrize("facing", [(0.0, 0.0, 1.0), (0.0, 0.0, -1.0), (1.0, 0.0, 1.0)])
def test_up_cue_turns_the_walking_lean_back_to_the_vertical(facing):
    """initialisation step 2: torso and legs lean forward in walking; turned back by up_lean_deg, the first
    window's world up is the true vertical whichever way the person faces (camera level, -y up)."""
    l3 = _leaning_walker_local3d(2.5, np.array(facing))
    conf = np.ones(l3.shape[:2])
    det = np.ones(l3.shape[0], bool)
    up_true = np.array([0.0, -1.0, 0.0])
    raw = init.up_in_camera(l3, conf, det)
    corrected = init.up_in_camera(l3, conf, det, lean_deg=2.5)
    assert math.degrees(math.acos(raw @ up_true)) == pytest.approx(2.5, abs=1e-6)
    assert math.degrees(math.acos(min(1.0, corrected @ up_true))) < 1e-6


def test_lean_back_leaves_up_alone_at_zero_lean():
    up = np.array([0.1, -0.99, 0.05]) / np.linalg.norm([0.1, -0.99, 0.05])
    assert np.array_equal(init.lean_back(up, np.array([1.0, 0.0, 0.0]), 0.0), up)


def test_config_rejects_an_up_lean_beyond_a_posture():
    with pytest.raises(ValueError, match="up_lean_deg"):
        EstimatorConfig(up_lean_deg=45.0)


def test_config_rejects_a_root_smooth_vertical_factor_outside_zero_to_one():
    for bad in (-0.1, 1.5):
        with pytest.raises(ValueError, match="root_smooth_vertical_factor"):
            EstimatorConfig(root_smooth_vertical_factor=bad)


def test_stance_foot_path_recovers_a_camera_moving_past_a_static_foot():
    """A foot that stays put in the world fixes the camera's translation (initialisation step 3)."""
    T = 20
    foot_w = np.array([0.0, 3.0, 0.0])
    centres = np.stack([np.linspace(0, 1.0, T), np.zeros(T), np.full(T, 1.5)], 1)
    R = np.repeat(np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]])[None], T, 0)  # looking along +y, upright
    lm = np.zeros((T, 33, 3))
    for ids in init.FOOT_LANDMARKS:
        for i in ids:
            lm[:, i] = np.einsum("tji,tj->ti", R, foot_w - centres)  # both feet on the same spot
    lm[:, :] = np.where(lm == 0, np.einsum("tji,tj->ti", R, foot_w + [0, 0, 1.0] - centres)[:, None], lm)
    est = init.stance_foot_camera_path(lm, R, np.ones(T, bool), smooth_frames=1)
    assert np.allclose(est - est[0], centres - centres[0], atol=1e-9)
    assert abs(est[0, 2] - 1.5) < 1e-9  # the foot defines ground height 0


def test_stance_foot_is_the_one_moving_back_against_the_hips_even_when_the_swing_foot_is_lower():
    """Initialisation step 3 while walking: the planted foot moves backwards relative to the hips, the
    swinging one forwards. A swing foot that looks lower (detector noise) must not be taken for the
    stance foot, or the camera path comes out too short (the earlier lower-foot rule)."""
    T, v = 20, 0.03  # m per frame, along +x (the body faces +x: its left hip is at +y)
    t = np.arange(T)[:, None]
    hips_w = np.concatenate([v * t, np.zeros((T, 1)), np.full((T, 1), 0.9)], 1)
    right_w = np.repeat(np.array([[0.1, -0.1, 0.0]]), T, 0)                          # planted
    left_w = np.concatenate([2 * v * t - 0.1, np.full((T, 1), 0.1), np.full((T, 1), -0.02)], 1)  # swinging, "lower"
    centres = np.concatenate([v * t, np.full((T, 1), -3.0), np.full((T, 1), 1.5)], 1)  # following camera
    R = np.repeat(np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]])[None], T, 0)
    to_cam = lambda p: np.einsum("tji,tj->ti", R, p - centres)  # noqa: E731
    lm = np.zeros((T, 33, 3))
    lm[:] = to_cam(hips_w + [0.0, 0.0, 0.5])[:, None]
    lm[:, init.L_HIP], lm[:, init.R_HIP] = to_cam(hips_w + [0, 0.1, 0]), to_cam(hips_w - [0, 0.1, 0])
    for side, foot in ((0, left_w), (1, right_w)):
        for i in init.FOOT_LANDMARKS[side]:
            lm[:, i] = to_cam(foot)
    assert (init.stance_foot_by_hip_motion(lm, R) == 1).all()
    est = init.stance_foot_camera_path(lm, R, np.ones(T, bool), smooth_frames=1, rule="hip_motion")
    assert np.allclose(est[:, :2] - est[0, :2], centres[:, :2] - centres[0, :2], atol=1e-9)
    lower = init.stance_foot_camera_path(lm, R, np.ones(T, bool), smooth_frames=1, rule="lower_foot")
    assert lower[-1, 0] - lower[0, 0] < 0  # the lower-foot rule follows the swing foot: the camera goes backwards


def test_stance_rule_auto_uses_hip_motion_with_a_known_focal_or_observed_contacts():
    assert EstimatorConfig().resolved_stance_rule == "hip_motion"
    assert EstimatorConfig(observed_contacts=False).resolved_stance_rule == "lower_foot"
    assert EstimatorConfig(focal_px=480.0, observed_contacts=False).resolved_stance_rule == "hip_motion"
    assert EstimatorConfig(focal_px=480.0, stance_rule="lower_foot").resolved_stance_rule == "lower_foot"
    with pytest.raises(ValueError, match="stance_rule"):
        EstimatorConfig(stance_rule="highest_foot")


@pytest.mark.parametrize("kind,expected", [("zero", [0, 0, 0]), ("constant", [20, 20, 20]), ("linear", [20, 40, 60])])
def test_bias_schedules_of_table_5_2(kind, expected):
    s = BiasSchedule(kind, 20.0)
    assert [s.weight(i) for i in (1, 2, 3)] == expected


def test_bias_schedule_rejects_unknown_kinds():
    with pytest.raises(ValueError, match="bias schedule"):
        BiasSchedule("exponential", 2.0)


def test_path_agreement_is_zero_for_the_odometry_of_the_same_path():
    R, c = _random_path(T=8, seed=3)
    R_ba, t_ba = relative_motion(R, c)
    deltas = [OdometryDelta(k, k + 1, R_ba[k].numpy(), (t_ba[k] / t_ba[k].norm()).numpy(), True, True)
              for k in range(7)]
    odo = WindowOdometry.from_deltas(list(range(8)), deltas)
    a = path_agreement(R, c, odo)
    assert a.pairs == 7 and a.rotation_deg < 0.02 and a.translation_deg < 0.02  # float32 storage
    assert a.within(0.5, 10.0)
    R2 = R.clone()
    R2[4:] = R2[4:] @ axis_angle_to_matrix(torch.tensor([0.0, 0.1, 0.0], dtype=torch.float64))
    assert not path_agreement(R2, c, odo).within(0.5, 10.0)


def test_nan_keypoints_get_zero_confidence_and_are_counted():
    kp = np.full((33, 2), 100.0)
    kp[3] = np.nan
    conf = np.ones(33)
    conf[5] = np.inf
    f = FrameObservation.make(7, 0, (640, 480), kp, conf, np.zeros((33, 3)), np.ones(33))
    assert f.keypoint_conf[3] == 0 and f.keypoint_conf[5] == 0
    assert np.isfinite(f.keypoints_px).all()
    assert f.repaired_values == 2 and f.person_detected


def test_a_wrong_landmark_count_is_a_frame_without_a_person():
    f = FrameObservation.make(1, 0, (640, 480), np.zeros((17, 2)), np.ones(17))
    assert not f.person_detected


class _Msg:
    def __init__(self, person=True):
        self.person_detected = person


def test_pairer_releases_frames_in_order_and_drops_late_and_duplicate_ones():
    p = FramePairer()
    assert p.add_keypoints(0, _Msg()) == []
    assert [f.frame_index for f in p.add_pose(0, "pose0")] == [0]
    assert p.add_keypoints(0, _Msg()) == [] and p.counts["late"] == 1
    p.add_keypoints(2, _Msg())
    p.add_keypoints(2, _Msg())
    assert p.counts["duplicate"] == 1
    out = p.add_keypoints(5, _Msg())  # frame 2 waited 3 frames for its pose: released without it
    assert [f.frame_index for f in out] == [2] and out[0].pose is None and p.counts["without_pose"] == 1
    assert [f.frame_index for f in p.add_keypoints(6, _Msg(person=False))] == []  # 5 still waits
    assert [f.frame_index for f in p.flush()] == [5, 6]


def test_config_rejects_a_stride_as_long_as_the_window():
    with pytest.raises(ValueError, match="stride_frames"):
        EstimatorConfig(window_frames=10, stride_frames=10)


def test_variants_switch_the_components_of_table_5_1():
    c = EstimatorConfig.for_variant("cvae")
    assert not c.use_step_planes and not c.use_odometry and not c.fixed_ground
    c = EstimatorConfig.for_variant("complete")
    assert c.use_step_planes and c.use_odometry
    with pytest.raises(ValueError, match="unknown variant"):
        EstimatorConfig.for_variant("odometry")


def test_a_delta_spanning_skipped_frames_fills_the_pairs_inside_it():
    """Live odometry decimates (issue 10): it pairs the newest image with the last one it processed. Such a
    delta over g frames gives each consecutive pair inside it R^(1/g) and its translation direction, so the
    window still gets odometry; pairs with a delta of their own keep it."""
    R3 = axis_angle_to_matrix(torch.tensor([0.0, 0.3, 0.0], dtype=torch.float64)).numpy()
    t = np.array([1.0, 0.0, 0.0])
    own = OdometryDelta(4, 5, np.eye(3), np.array([0.0, 1.0, 0.0]), True, True, 1)
    odo = WindowOdometry.from_deltas(list(range(3, 7)), [OdometryDelta(3, 6, R3, t, True, True, 1), own])
    assert bool(odo.rot_valid.all()) and bool(odo.trans_known.all())
    chained = odo.rotation[2] @ odo.rotation[0]  # pairs (3,4) and (5,6) are thirds of the span
    third = axis_angle_to_matrix(torch.tensor([0.0, 0.1, 0.0])).float()
    assert torch.allclose(odo.rotation[0], third, atol=1e-5) and torch.allclose(chained, third @ third, atol=1e-5)
    assert torch.allclose(odo.translation[0], torch.tensor([1.0, 0.0, 0.0]))
    assert torch.allclose(odo.translation[1], torch.tensor([0.0, 1.0, 0.0]))  # (4,5) had its own delta


def test_homography_pairs_mark_a_window_rotation_only():
    """A window whose pairs odometry explained by homographies (no parallax) counts as rotation-only; the
    share is over the valid pairs, so a missing delta neither adds nor dilutes."""
    H, F = 2, 1
    deltas = [OdometryDelta(k, k + 1, np.eye(3), np.zeros(3), True, False, H) for k in range(3)]
    deltas.append(OdometryDelta(3, 4, np.eye(3), np.array([1.0, 0.0, 0.0]), True, True, F))
    odo = WindowOdometry.from_deltas(list(range(6)), deltas)  # pair (4, 5) has no delta
    assert odo.rotation_only.tolist() == [True, True, True, False, False]
    assert odo.rotation_only_fraction() == pytest.approx(0.75)


def test_camera_speed_loss_is_the_mean_squared_centre_step():
    from gm_estimator.estimator.losses import camera_speed_loss
    still = torch.zeros(5, 3)
    moving = torch.stack([torch.tensor([0.02 * k, 0.0, 0.0]) for k in range(5)])
    assert camera_speed_loss(still).item() == 0.0
    assert camera_speed_loss(moving).item() == pytest.approx(0.02 ** 2)
    assert camera_speed_loss(torch.zeros(1, 3)).item() == 0.0
