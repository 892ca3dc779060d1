"""The ground remembered across windows (estimator/ground_memory.py, losses.ground_memory_loss): planted feet
of the emitted frames make ground levels, and later windows' planted feet are held to them robustly, so that
a level walk does not climb from window to window while a step onto a box stays free (complements L_S,
thesis 5.4.2, and the sliding window of 5.4.3)."""
import numpy as np
import pytest
import torch

from gm_estimator.body.topology import FOOT_JOINTS
from gm_estimator.cvae.rollout import load_pretrained
from gm_estimator.estimator import losses as L
from gm_estimator.estimator.config import EstimatorConfig
from gm_estimator.estimator.ground_memory import MIN_LEVEL_SAMPLES, GroundMemory
from gm_estimator.estimator.observations import WindowObservations
from gm_estimator.estimator.sliding import SlidingWindowEstimator
from gm_estimator.estimator.window import WindowOdometry, WindowOptimizer

from .synthetic_window import walk_scene

torch.set_num_threads(1)
SCALE = 0.03


def _steps(n: int, planted_z: float, swing_z: float = 0.12, seed: int = 0):
    """n frames of alternating steps: (n, 2) foot heights, planted ones near planted_z, and contacts."""
    rng = np.random.default_rng(seed)
    left = np.arange(n) % 30 < 15
    z = np.where(np.stack([left, ~left], 1), planted_z + rng.normal(0, 0.005, (n, 2)), swing_z + planted_z)
    return z, np.stack([left, ~left], 1).astype(float)


def test_planted_feet_make_one_level_and_swinging_feet_none():
    mem = GroundMemory(SCALE, memory_frames=300)
    mem.remember(*_steps(30, 0.02))
    assert mem.heights() == pytest.approx([0.02], abs=0.003)


def test_a_step_onto_a_box_becomes_a_level_of_its_own_and_the_floor_stays():
    mem = GroundMemory(SCALE, memory_frames=300)
    mem.remember(*_steps(30, 0.0))
    mem.remember(*_steps(30, 0.2, seed=1))
    assert sorted(mem.heights()) == pytest.approx([0.0, 0.2], abs=0.003)


def test_a_few_samples_off_every_level_are_no_level():
    mem = GroundMemory(SCALE, memory_frames=300)
    mem.remember(*_steps(30, 0.0))
    z, c = _steps(30, 0.0)
    c[:] = 0.0
    c[: MIN_LEVEL_SAMPLES - 2, 0] = 1.0
    z[: MIN_LEVEL_SAMPLES - 2, 0] = 0.15  # a foot caught mid-step for a few frames
    mem.remember(z, c)
    assert mem.heights() == pytest.approx([0.0], abs=0.003)


def test_a_short_memory_follows_a_gentle_real_slope_and_a_long_one_holds_its_level():
    """Forgetting (ground_memory_s): with a time constant of a second the level follows a ramp rising 1 cm per
    window (0 to 7 cm); with a minute's it stays at the mean of what it has seen (3.5 cm), which is what it pulls
    a climbing estimate back to."""
    short, long_ = GroundMemory(SCALE, memory_frames=30), GroundMemory(SCALE, memory_frames=1800)
    for k in range(8):
        for mem in (short, long_):
            mem.remember(*_steps(30, 0.01 * k, seed=k))
    assert short.heights()[0] > 0.055
    assert long_.heights()[0] < 0.04


def test_remember_rejects_mismatched_shapes_and_skips_nan():
    mem = GroundMemory(SCALE, memory_frames=300)
    with pytest.raises(ValueError):
        mem.remember(np.zeros((10, 2)), np.ones((10, 1)))
    z, c = _steps(30, 0.0)
    z[3] = np.nan
    mem.remember(z, c)
    assert np.isfinite(mem.heights()).all()


def _feet(z_left: float, z_right: float, n: int = 10) -> torch.Tensor:
    j = torch.zeros(n, 24, 3)
    j[:, FOOT_JOINTS[0], 2] = z_left
    j[:, FOOT_JOINTS[1], 2] = z_right
    return j


def test_feet_are_assigned_to_the_nearest_level_or_to_new_ground():
    target, on = L.assign_ground_levels(_feet(0.02, 0.21), torch.tensor([0.0, 0.2]), gate_m=0.06)
    assert torch.allclose(target[0], torch.tensor([0.0, 0.2]))
    assert bool(on.all())
    target, on = L.assign_ground_levels(_feet(0.02, -0.15), torch.tensor([0.0]), gate_m=0.06)
    assert on[0].tolist() == [True, False]  # a step down 15 cm is new ground


def test_the_memory_term_pulls_a_foot_a_few_cm_off_its_level_and_leaves_new_ground_alone():
    levels = torch.tensor([0.0])
    contact = torch.tensor([[1.0, 1.0]]).repeat(10, 1)
    j = _feet(0.03, -0.15).requires_grad_(True)
    target, on = L.assign_ground_levels(j, levels, gate_m=2 * SCALE)
    L.ground_memory_loss(j, contact, target, on, SCALE).backward()
    assert float(j.grad[:, FOOT_JOINTS[0], 2].min()) > 0  # pulled down onto the level
    assert float(j.grad[:, FOOT_JOINTS[1], 2].abs().sum()) == 0.0  # the foot on new ground is free


def test_the_quadratic_kernel_pulls_back_a_foot_that_overshot_its_level():
    """A foot assigned to a level but thrown 15 cm past it: the Welsch pull has faded, the quadratic one has not;
    near the level both pull alike."""
    contact = torch.ones(10, 2)
    pulls = {}
    for kernel in ("welsch", "quadratic"):
        for off in (0.005, -0.15):
            j = _feet(off, off).requires_grad_(True)
            target, on = torch.zeros(10, 2), torch.ones(10, 2, dtype=torch.bool)
            L.ground_memory_loss(j, contact, target, on, SCALE, kernel).backward()
            pulls[kernel, off] = float(j.grad[:, FOOT_JOINTS[0], 2].sum())
    assert pulls["welsch", 0.005] == pytest.approx(pulls["quadratic", 0.005], rel=0.02)
    assert pulls["quadratic", -0.15] < 0 and abs(pulls["welsch", -0.15]) < 0.01 * abs(pulls["quadratic", -0.15])
    with pytest.raises(ValueError):
        L.ground_memory_loss(_feet(0.0, 0.0), contact, target, on, SCALE, "cauchy")


def test_the_root_variant_lowers_the_pelvis_and_leaves_the_feet_to_the_pose():
    """ground_memory_moves root: the same value, but the pull reaches only the pelvis height, so the body comes
    down as a whole instead of the legs stretching."""
    contact = torch.ones(10, 2)
    target, on = torch.zeros(10, 2), torch.ones(10, 2, dtype=torch.bool)
    values, grads = {}, {}
    for moves in ("feet", "root"):
        j = _feet(0.03, 0.03).requires_grad_(True)
        loss = L.ground_memory_loss(j, contact, target, on, SCALE, "quadratic", moves)
        loss.backward()
        values[moves], grads[moves] = float(loss.detach()), j.grad
    assert values["root"] == pytest.approx(values["feet"])
    assert float(grads["root"][:, list(FOOT_JOINTS)].abs().sum()) == 0.0
    assert float(grads["root"][:, L.PELVIS, 2].min()) > 0  # pulled down
    assert float(grads["root"][:, L.PELVIS, 2].sum()) == pytest.approx(float(grads["feet"][..., 2].sum()))
    assert float(grads["feet"][:, L.PELVIS].abs().sum()) == 0.0
    with pytest.raises(ValueError):
        L.ground_memory_loss(j, contact, target, on, SCALE, "quadratic", "knees")


def test_a_swinging_foot_is_not_pulled():
    j = _feet(0.03, 0.03).requires_grad_(True)
    contact = torch.tensor([[1.0, 0.0]]).repeat(10, 1)
    target, on = L.assign_ground_levels(j, torch.tensor([0.0]), gate_m=2 * SCALE)
    L.ground_memory_loss(j, contact, target, on, SCALE).backward()
    assert float(j.grad[:, FOOT_JOINTS[1], 2].abs().sum()) == 0.0
    assert float(j.grad[:, FOOT_JOINTS[0], 2].abs().sum()) > 0.0


@pytest.fixture(scope="module")
def model():
    return load_pretrained()


def _planted_offset_m(model, w_ground_memory: float) -> float:
    """A window is optimised against a ground level 4 cm below its initial guess' planted feet; returns the
    median |planted foot z - level| after the optimisation, m."""
    frames, deltas, _ = walk_scene(30)
    torch.manual_seed(0)
    cfg = EstimatorConfig.for_variant("cvae_ransac", window_frames=30, stride_frames=15,
                                      w_ground_memory=w_ground_memory, ground_memory_start_iteration=0)
    opt = WindowOptimizer(model, cfg)
    obs = WindowObservations.stack(frames)
    odo = WindowOdometry.from_deltas(obs.frame_indices, deltas)
    probe = opt.initialise(obs, odo)
    feet = probe.guess_joints[:, list(FOOT_JOINTS), 2]
    level = float(feet.min(1).values.median()) - 0.04
    state = opt.initialise(obs, odo, ground_levels=np.array([level]))
    r = opt.optimise(state, 60, odo)
    c = L.contact_weights(r.joints, r.contact_prob, cfg.fps, cfg.kinematic_contacts)
    z = r.joints[:, list(FOOT_JOINTS), 2]
    return float((z[c > 0.5] - level).abs().median())


def test_a_window_holds_its_planted_feet_to_the_remembered_ground(model):
    """With w_ground_memory the optimisation brings the planted feet down onto a remembered level a few cm
    below them; without it they stay where the images put them."""
    off = _planted_offset_m(model, 0.0)
    on = _planted_offset_m(model, 3.0)
    assert on < 0.6 * off, (off, on)


def test_sliding_windows_remember_the_emitted_ground_and_forget_it_on_a_cold_start(model):
    """Every emitted frame's feet reach the memory, each warm window starts from the levels remembered so far,
    and a cold window starts from none. (Whether 3 Adam steps leave enough planted feet at one height to make a
    level is not the point here, so a level is also added by hand.)"""
    frames, deltas, _ = walk_scene(40, seed=1)
    cfg = EstimatorConfig.for_variant("cvae_ransac", window_frames=16, stride_frames=8, iterations=3,
                                      refine_iterations=1, cold_focal_wait_frames=0, w_ground_memory=1.0,
                                      w_root_smooth=0.0)  # 3 steps: only the memory's plumbing is tested here
    est = SlidingWindowEstimator(model, cfg, None, lambda f: None)
    for d in deltas:
        est.add_delta(d)
    seen, remembered = [], []
    real_initialise, real_remember = est.optimizer.initialise, est.ground_memory.remember

    def spy(obs, odo, prev, offset, ground_levels=None):
        seen.append((prev is None, None if ground_levels is None else len(ground_levels),
                     len(est.ground_memory.heights())))
        return real_initialise(obs, odo, prev, offset, ground_levels=ground_levels)

    def spy_remember(foot_z, contact):
        remembered.append(foot_z.shape[0])
        return real_remember(foot_z, contact)

    est.optimizer.initialise, est.ground_memory.remember = spy, spy_remember
    for f in frames[:24]:
        est.add_frame(f)
    assert seen[0] == (True, 0, 0)  # the first window has nothing to remember
    assert remembered and all(n > 0 for n in remembered)
    est.ground_memory.remember(*_steps(30, 0.5))
    for f in frames[24:]:
        est.add_frame(f)
    assert not any(cold for cold, _, _ in seen[1:]), seen
    assert all(passed == held for _, passed, held in seen), seen  # each window gets the levels held at its start
    assert seen[-1][1] >= 1, seen  # the level added by hand reached the later windows
    est.prev = None  # as after a window without a person: the next one is cold
    est._run_window(est._window_start(), cfg.window_frames)
    assert seen[-1][:2] == (True, 0)


def test_the_feet_are_assigned_to_levels_once_at_the_start_iteration(model):
    """The first iterations continue the kept frames' ground into the new ones; only from
    ground_memory_start_iteration, when the window's steps have formed, is each foot given its level."""
    frames, deltas, _ = walk_scene(30)
    cfg = EstimatorConfig.for_variant("cvae_ransac", window_frames=30, stride_frames=15, w_ground_memory=1.0,
                                      ground_memory_start_iteration=3)
    opt = WindowOptimizer(model, cfg)
    obs = WindowObservations.stack(frames)
    odo = WindowOdometry.from_deltas(obs.frame_indices, deltas)
    state = opt.initialise(obs, odo, ground_levels=np.array([0.0]))
    r = opt.optimise(state, 2, odo)
    assert state.ground_target is None and "ground_memory" not in r.losses
    r = opt.optimise(state, 2, odo)
    target, _ = state.ground_target
    assert "ground_memory" in r.losses
    opt.optimise(state, 2, odo)
    assert state.ground_target[0] is target  # not re-assigned later
