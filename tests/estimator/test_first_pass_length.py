"""How long a window's first pass is: a warm window whose initial latents lose their guess gets a cold window's
first pass (``lost_guess_m``), and a pass may go on while it still converges (``extend_tolerance``).

The latents of a window are the encoding of its initial guess (HuMoR's stage 1-2 followed by encoding, thesis
5.4.3 "sensible initialisation"); where the decoded chain runs far from that guess (on mocap mo4, a fast step down
from a box: 1.1-1.4 m RMS against 0.3 m elsewhere), the window starts no nearer to the answer than a cold one."""
import pytest
import torch

from gm_estimator.cvae.rollout import load_pretrained, rollout
from gm_estimator.body import egocentric as ego
from gm_estimator.body.rotations import rot6d_to_matrix
from gm_estimator.estimator.config import EstimatorConfig
from gm_estimator.estimator.observations import WindowObservations
from gm_estimator.estimator.sliding import SlidingWindowEstimator
from gm_estimator.estimator.window import WindowOptimizer

from .synthetic_window import walk_scene

torch.set_num_threads(1)
ITERATIONS, COLD_FACTOR = 3, 2.0


@pytest.fixture(scope="module")
def model():
    return load_pretrained()


def test_guess_miss_is_the_rms_distance_of_the_decoded_latents_from_the_guess(model):
    frames, _, _ = walk_scene(16, seed=3)
    opt = WindowOptimizer(model, EstimatorConfig.for_variant("cvae", window_frames=16, stride_frames=8))
    s = opt.initialise(WindowObservations.stack(frames))
    with torch.no_grad():
        ini = ego.InitialState(rot6d_to_matrix(s.root6), s.root_t, rot6d_to_matrix(s.local6))
        j = rollout(model, s.x0, ini, s.z, beta=s.beta, skeleton=opt.skeleton).joints[0]
    expected = float((j - s.guess_joints).square().sum(-1).mean().sqrt())
    assert s.guess_miss_m == pytest.approx(expected, rel=1e-5)
    assert 0.0 < s.guess_miss_m < 0.5  # a clean walk is tracked to well under the 0.6 m of a lost guess


def _first_passes(model, lost_guess_m: float = 0.0, **kw):
    frames, _, _ = walk_scene(28, seed=3)
    kw.setdefault("iterations", ITERATIONS)
    kw.setdefault("cold_start_factor", COLD_FACTOR)
    kw.setdefault("extend_tolerance", 0.0)  # fixed-length passes unless a test asks for extensions
    cfg = EstimatorConfig.for_variant("cvae", window_frames=16, stride_frames=8, cold_focal_wait_frames=0,
                                      lost_guess_m=lost_guess_m, **kw)
    reports = []
    est = SlidingWindowEstimator(model, cfg, None, lambda f: None, reports.append)
    for f in frames:
        est.add_frame(f)
    est.finish()
    return [(r.long_first_pass, r.iterations) for r in reports]


def test_only_the_cold_window_has_the_long_first_pass_by_default(model):
    passes = _first_passes(model, 0.0)
    assert len(passes) >= 2
    assert passes[0] == (True, round(COLD_FACTOR * ITERATIONS))
    assert all(p == (False, ITERATIONS) for p in passes[1:])


def test_a_warm_window_further_from_its_guess_than_lost_guess_m_gets_the_long_first_pass(model):
    passes = _first_passes(model, 1e-6)  # every chain misses its guess by more than a micrometre
    assert all(p == (True, round(COLD_FACTOR * ITERATIONS)) for p in passes)


def test_a_first_pass_that_still_converges_goes_on_up_to_extend_max_factor(model):
    """From a fresh guess a 2-step chunk nearly always lowers the objective by more than 1e-9 of itself: passes go
    on in chunks of 2 and stop at 1.5 x 12 at the latest (or earlier, at a chunk that did not lower it)."""
    its = [it for _, it in _first_passes(model, iterations=12, cold_start_factor=1.0, extend_tolerance=1e-9,
                                         extend_max_factor=1.5)]
    assert set(its) <= {12, 14, 16, 18}
    assert its[0] == 18


def test_a_first_pass_that_no_longer_converges_stops_at_its_planned_length(model):
    passes = _first_passes(model, iterations=12, cold_start_factor=1.0, extend_tolerance=0.99, extend_max_factor=3.0)
    assert [it for _, it in passes] == [12] * len(passes)
