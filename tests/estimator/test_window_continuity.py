"""Continuity between sliding windows (thesis 5.5: warm start and overlap) and the body-shape bound: the
overlap-orientation term keeps a warm-started window from tilting its whole camera path, and ``shape_bound``
keeps the shape coefficients within the shape space's range."""
import numpy as np
import pytest
import torch

from gm_estimator.body.rotations import axis_angle_to_matrix
from gm_estimator.cvae.rollout import load_pretrained
from gm_estimator.estimator import losses as L
from gm_estimator.estimator.config import EstimatorConfig
from gm_estimator.estimator.observations import WindowObservations
from gm_estimator.estimator.window import WindowOdometry, WindowOptimizer

from .synthetic_window import walk_scene

torch.set_num_threads(1)
WINDOW, STRIDE = 16, 10


@pytest.fixture(scope="module")
def model():
    return load_pretrained()


@pytest.fixture(scope="module")
def scene():
    return walk_scene(WINDOW + STRIDE, seed=2)


def _pitch(deg: float, n: int) -> torch.Tensor:
    return axis_angle_to_matrix(torch.tensor([[np.radians(deg), 0.0, 0.0]] * n, dtype=torch.float32))


def test_overlap_orientation_is_free_without_an_overlap_and_on_the_previous_path():
    R = _pitch(3.0, 8) @ _pitch(-10.0, 8)
    assert float(L.overlap_orientation_loss(R, None)) == 0.0
    assert float(L.overlap_orientation_loss(R, R[:0])) == 0.0
    assert float(L.overlap_orientation_loss(R, R[:5].clone())) < 1e-12


def test_overlap_orientation_costs_a_whole_window_tilt_its_angle():
    """Tilting the window by theta against the previous window's overlap costs |R(theta) - I|_F^2 =
    8 sin^2(theta / 2) on every overlap frame, however the frames after the overlap turn."""
    prev = _pitch(-12.0, 5)
    for theta in (1.0, 7.8):
        tilted = _pitch(theta, 8) @ torch.cat([prev, _pitch(-20.0, 3)])
        expected = 8 * np.sin(np.radians(theta) / 2) ** 2
        assert float(L.overlap_orientation_loss(tilted, prev)) == pytest.approx(expected, rel=1e-4)


def _two_windows(model, scene, **kw):
    """First window over frames [0, WINDOW), then the state of the window STRIDE frames later, warm-started
    from it with the first window's camera tilted 5 deg (a stand-in for a window that tilted)."""
    frames, deltas, _ = scene
    cfg = EstimatorConfig.for_variant("cvae_ransac", window_frames=WINDOW, stride_frames=STRIDE, **kw)
    opt = WindowOptimizer(model, cfg)
    obs1 = WindowObservations.stack(frames[:WINDOW])
    first = opt.optimise(opt.initialise(obs1, WindowOdometry.from_deltas(obs1.frame_indices, deltas)), 3)
    obs2 = WindowObservations.stack(frames[STRIDE:STRIDE + WINDOW])
    odo2 = WindowOdometry.from_deltas(obs2.frame_indices, deltas)
    first.R_wc = _pitch(5.0, WINDOW) @ first.R_wc
    return opt, opt.initialise(obs2, odo2, first, STRIDE), odo2, first


def test_a_warm_started_window_holds_the_previous_orientations_on_its_overlap(model, scene):
    opt, state, odo, first = _two_windows(model, scene, w_overlap_orientation=1000.0)
    n = WINDOW - STRIDE
    assert torch.allclose(state.prev_R_wc, first.R_wc[STRIDE:])
    with torch.no_grad():  # the warm start begins on the previous path; tilt every frame away from it
        state.omega[:] = torch.tensor([0.02, 0.0, 0.0])
    _, terms, _, R_wc, _, _ = opt._evaluate(state, odo, 0.0)
    expected = float(L.overlap_orientation_loss(R_wc.detach(), first.R_wc[STRIDE:]))
    assert float(terms["overlap_orientation"].detach()) == pytest.approx(expected, rel=1e-6) and expected > 1e-4
    # its pull reaches the camera's rotation offsets of the overlap frames only
    state.omega.grad = None
    terms["overlap_orientation"].backward()
    g = state.omega.grad.norm(dim=-1)
    assert bool((g[:n] > 0).all()) and float(g[n:].abs().max()) == 0.0


def test_the_overlap_orientation_term_is_off_by_default(model, scene):
    opt, state, odo, _ = _two_windows(model, scene)
    _, terms, *_ = opt._evaluate(state, odo, 0.0)
    assert "overlap_orientation" not in terms


def test_shape_bound_keeps_every_shape_coefficient_within_it(model, scene):
    frames, deltas, _ = scene
    cfg = EstimatorConfig.for_variant("cvae_ransac", window_frames=WINDOW, stride_frames=STRIDE, shape_bound=0.05,
                                      w_shape=0.0)
    opt = WindowOptimizer(model, cfg)
    obs = WindowObservations.stack(frames[:WINDOW])
    r = opt.optimise(opt.initialise(obs, WindowOdometry.from_deltas(obs.frame_indices, deltas)), 5)
    assert float(r.beta.abs().max()) <= 0.05 + 1e-7


def test_a_negative_shape_bound_is_refused():
    with pytest.raises(ValueError, match="shape_bound"):
        EstimatorConfig(shape_bound=-1.0)
