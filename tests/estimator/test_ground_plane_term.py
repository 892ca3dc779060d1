"""The ground-plane term: odometry's up of the scene's level plane in each camera fixes the window's camera tilt,
the gauge the person's image leaves free (README, the tilt gauge). Only the window's mean tilt is held, robustly."""
import math

import numpy as np
import pytest
import torch

from gm_estimator.body.rotations import axis_angle_to_matrix
from gm_estimator.estimator import losses as L
from gm_estimator.estimator.observations import OdometryDelta
from gm_estimator.estimator.ros_messages import ground_up_from_msg
from gm_estimator.estimator.window import WindowOdometry

T = 20
ROBUST = 0.05


def _cameras(pitch_deg, turn_deg_per_frame=0.5) -> torch.Tensor:
    """(T, 3, 3) R_wc: optical frame looking along world +y (z up), pitched by pitch_deg (negative: down),
    turning about world z."""
    look = torch.tensor([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]])
    out = []
    for k in range(T):
        yaw = axis_angle_to_matrix(torch.tensor([0.0, 0.0, math.radians(turn_deg_per_frame * k)]))
        pitch = axis_angle_to_matrix(torch.tensor([math.radians(pitch_deg), 0.0, 0.0]))
        out.append(yaw @ look @ pitch)
    return torch.stack(out)


def _ups(R_wc: torch.Tensor) -> torch.Tensor:
    """The world up seen from each camera: (T, 3) = R_wc^T e_z."""
    return R_wc[:, 2, :].clone()


def test_the_true_tilt_costs_nothing_and_a_wrong_one_its_squared_angle():
    truth = _cameras(-12.0)
    up, valid = _ups(truth), torch.ones(T, dtype=torch.bool)
    assert float(L.ground_plane_loss(truth, up, valid, ROBUST)) < 1e-10
    off = float(L.ground_plane_loss(_cameras(-10.0), up, valid, ROBUST))
    assert off == pytest.approx(math.sin(math.radians(2.0)) ** 2, rel=0.05)


def test_roll_only_leaves_the_pitch_free_and_holds_the_roll():
    """``ground_plane_axes`` roll: a wrong focal moves the floor's pitch, not its roll, so the pitch is left to the
    posture prior."""
    truth = _cameras(-12.0)
    up, valid = _ups(truth), torch.ones(T, dtype=torch.bool)
    assert float(L.ground_plane_loss(_cameras(-10.0), up, valid, ROBUST, "roll")) < 1e-10
    rolled = truth @ axis_angle_to_matrix(torch.tensor([0.0, 0.0, math.radians(2.0)]))  # about the optical axis
    roll_cost = float(L.ground_plane_loss(rolled, up, valid, ROBUST, "roll"))
    assert roll_cost == pytest.approx(float(L.ground_plane_loss(rolled, up, valid, ROBUST, "tilt")), rel=1e-3)
    assert roll_cost == pytest.approx(math.sin(math.radians(2.0)) ** 2, rel=0.1)
    with pytest.raises(ValueError, match="axes"):
        L.ground_plane_loss(truth, up, valid, ROBUST, "yaw")


def test_no_valid_frame_means_no_term():
    R = _cameras(-12.0)
    assert float(L.ground_plane_loss(R, _ups(R), torch.zeros(T, dtype=torch.bool), ROBUST)) == 0.0


def test_its_gradient_turns_the_camera_towards_the_scenes_tilt():
    up, valid = _ups(_cameras(-12.0)), torch.ones(T, dtype=torch.bool)
    pitch = torch.tensor(-8.0, requires_grad=True)
    opt = torch.optim.Adam([pitch], lr=0.2)
    base = _cameras(0.0)
    for _ in range(200):
        R = base @ axis_angle_to_matrix(torch.stack([torch.deg2rad(pitch), torch.zeros(()), torch.zeros(())]))
        opt.zero_grad()
        L.ground_plane_loss(R, up, valid, ROBUST).backward()
        opt.step()
    assert float(pitch.detach()) == pytest.approx(-12.0, abs=0.2)


def test_a_wrong_plane_in_a_few_frames_barely_moves_the_window_tilt():
    """Geman-McClure weights: three frames whose 'ground' is a 30 deg ramp shift the robust mean by little,
    where a plain mean would move by 30 * 3 / 20 = 4.5 deg."""
    truth = _cameras(-12.0)
    up = _ups(truth)
    ramp = axis_angle_to_matrix(torch.tensor([math.radians(30.0), 0.0, 0.0]))
    up[[3, 9, 15]] = (ramp @ up[[3, 9, 15]].unsqueeze(-1)).squeeze(-1)
    valid = torch.ones(T, dtype=torch.bool)
    at_truth = float(L.ground_plane_loss(truth, up, valid, ROBUST))
    assert math.degrees(math.asin(math.sqrt(at_truth))) < 0.2


def test_the_window_gets_each_frames_ground_up_by_frame_index():
    deltas = [OdometryDelta(k, k + 1, np.eye(3), np.zeros(3), True, False) for k in range(5, 9)]
    ups = {6: (np.array([0.0, -1.0, 0.0]), 480.0), 8: (np.array([0.0, -0.98, 0.2]) / np.hypot(0.98, 0.2), 0.0),
           42: (np.ones(3), 480.0)}
    odo = WindowOdometry.from_deltas([5, 6, 7, 8, 9], deltas, ups)
    assert odo.ground_valid.tolist() == [False, True, False, True, False]
    assert torch.allclose(odo.ground_up[1], torch.tensor([0.0, -1.0, 0.0]))
    assert odo.ground_focal.tolist() == [0.0, 480.0, 0.0, 0.0, 0.0]
    assert WindowOdometry.from_deltas([5, 6], deltas).ground_valid.tolist() == [False, False]


def test_a_ground_formed_at_a_short_focal_is_levelled_at_the_estimates_focal():
    """Rays formed with too short a focal stretch the scene across the view and steepen the floor's normal; at the
    estimate's focal the normal's forward part shrinks by f_odometry / f_estimate; an unknown focal is left alone."""
    up = torch.tensor([[0.0, -math.cos(0.3), math.sin(0.3)], [0.0, -math.cos(0.3), math.sin(0.3)]])
    out = L.ground_up_at_focal(up, torch.tensor([400.0, 0.0]), torch.tensor(500.0))
    assert math.atan2(float(out[0, 2]), -float(out[0, 1])) == pytest.approx(math.atan(0.8 * math.tan(0.3)), rel=1e-4)
    assert torch.allclose(out[1], up[1]) and torch.allclose(out.norm(dim=-1), torch.ones(2))


class _Vec:
    def __init__(self, x, y, z):
        self.x, self.y, self.z = x, y, z


class _GroundMsg:
    def __init__(self, valid, x, y, z):
        self.valid, self.up = valid, _Vec(x, y, z)


@pytest.mark.parametrize("valid,vec", [(False, (0.0, -1.0, 0.0)), (True, (np.nan, -1.0, 0.0)), (True, (0.0, 0.0, 0.0))])
def test_an_invalid_or_broken_ground_message_is_not_used(valid, vec):
    assert ground_up_from_msg(_GroundMsg(valid, *vec)) is None


def test_a_ground_message_gives_a_unit_up():
    u = ground_up_from_msg(_GroundMsg(True, 0.0, -2.0, 0.0))
    assert np.allclose(u, [0.0, -1.0, 0.0])


# --- in the window optimisation ------------------------------------------------------------------------------

from gm_estimator.cvae.rollout import load_pretrained  # noqa: E402
from gm_estimator.estimator.config import EstimatorConfig  # noqa: E402
from gm_estimator.estimator.window import WindowObservations, WindowOptimizer  # noqa: E402

from .synthetic_window import walk_scene  # noqa: E402


@pytest.fixture(scope="module")
def window_scene():
    return load_pretrained(), walk_scene(30)


def _optimised_pitch_deg(window_scene, ups, steps=60, **kw):
    """Mean pitch (deg, elevation of the optical axis) of the window's cameras after ``steps`` Adam steps."""
    model, (frames, deltas, truth) = window_scene
    cfg = EstimatorConfig.for_variant("cvae_ransac", window_frames=len(frames), stride_frames=len(frames) - 1, **kw)
    opt = WindowOptimizer(model, cfg)
    obs = WindowObservations.stack(frames)
    odo = WindowOdometry.from_deltas(obs.frame_indices, deltas, ups)
    state = opt.initialise(obs, odo)
    r = opt.optimise(state, steps, odo)
    axis = r.R_wc[:, :, 2]
    return float(torch.rad2deg(torch.asin(axis[:, 2])).mean())


def _scene_ups(truth, extra_pitch_deg=0.0):
    """Each true camera's view of world up, as a scene tilted by extra_pitch_deg about the camera's x would give."""
    turn = axis_angle_to_matrix(torch.tensor([math.radians(extra_pitch_deg), 0.0, 0.0])).numpy()
    return {k: (turn @ (R.T @ np.array([0.0, 0.0, 1.0])), 0.0) for k, R in enumerate(truth["R_wc"])}


def test_the_term_enters_the_window_loss_only_when_weighted(window_scene):
    model, (frames, deltas, truth) = window_scene
    for w, present in ((0.0, False), (1e4, True)):
        cfg = EstimatorConfig.for_variant("complete", window_frames=len(frames), stride_frames=len(frames) - 1,
                                          w_ground_plane=w)
        opt = WindowOptimizer(model, cfg)
        obs = WindowObservations.stack(frames)
        odo = WindowOdometry.from_deltas(obs.frame_indices, deltas, _scene_ups(truth))
        state = opt.initialise(obs, odo)
        total, terms, *_ = opt._evaluate(state, odo, 1.0)
        assert ("ground_plane" in terms) == present
        if present:
            total.backward()
            assert state.omega.grad is not None and state.omega.grad.abs().sum() > 0


def test_a_tilted_scene_tilts_the_estimated_cameras_with_it(window_scene):
    """The scene is the tilt gauge: ups turned by +4 deg about each camera's x axis are level only for cameras
    turned by -4 deg about it (R_wc Rx(-4 deg)), whose optical axes point 4 deg further down; the optimised
    cameras follow, against the same window with the true ups."""
    _, (_, _, truth) = window_scene
    level = _optimised_pitch_deg(window_scene, _scene_ups(truth), steps=40, w_ground_plane=1e4)
    tilted = _optimised_pitch_deg(window_scene, _scene_ups(truth, 4.0), steps=40, w_ground_plane=1e4)
    assert -6.0 < tilted - level < -2.0, (level, tilted)
