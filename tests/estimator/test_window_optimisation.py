"""The window optimisation and the sliding-window driver (thesis 5.4.3, 5.5.2) on a synthetic walk
filmed by a following camera, with the simulated detector's noise."""
import numpy as np
import pytest
import torch

from gm_estimator.cvae.rollout import load_pretrained
from gm_estimator.estimator.config import EstimatorConfig
from gm_estimator.estimator.observations import WindowObservations
from gm_estimator.estimator.sliding import (FOCAL_PRIOR_MIN_PAIRS, WEAK_FOCAL_PRIOR_MIN_REL_STD, SlidingWindowEstimator,
                                            focal_prior_rel_std)
from gm_estimator.estimator.window import WindowOdometry, WindowOptimizer, pass_lr_factor
from gm_estimator.geometry import focal_from_vfov
from gm_eval.metrics import camera_path_error, subject_position_error

from .synthetic_window import walk_scene

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def model():
    return load_pretrained()


@pytest.fixture(scope="module")
def scene():
    return walk_scene(30)


def _window(model, scene, variant="cvae_ransac", **kw):
    frames, deltas, truth = scene
    cfg = EstimatorConfig.for_variant(variant, window_frames=len(frames), stride_frames=len(frames) - 1, **kw)
    opt = WindowOptimizer(model, cfg)
    obs = WindowObservations.stack(frames)
    odo = WindowOdometry.from_deltas(obs.frame_indices, deltas)
    return opt, opt.initialise(obs, odo), odo, truth


def test_optimisation_lowers_the_reprojection_error_of_the_initial_guess(model, scene):
    opt, state, odo, truth = _window(model, scene)
    """One first pass as configured (``iterations``): the regularisers (prior, camera smoothness, support
    plane) slow the fit, so fewer steps than the configured pass need not reach the bound."""
    before = np.nanmean(opt.optimise(state, 0, odo).reprojection_px.numpy())
    n = opt.config.iterations
    after = opt.optimise(state, n, odo)
    err = np.nanmean(after.reprojection_px.numpy())
    assert err < 0.6 * before and err < 20.0, (before, err)
    assert after.iterations == n and np.isfinite(after.joints.numpy()).all()


def test_estimated_subject_and_camera_paths_follow_the_truth(model, scene):
    """Global estimate within bounds a broken optimiser (or a static-camera answer) cannot meet."""
    opt, state, odo, truth = _window(model, scene)
    r = opt.optimise(state, 30, odo)
    subj = subject_position_error(r.root_trans.numpy(), truth["root"]).error_mm
    cam = camera_path_error(r.centre.numpy(), truth["centres"]).error_mm
    assert subj < 150 and cam < 150, (subj, cam)
    travelled = np.linalg.norm(truth["centres"][-1] - truth["centres"][0])
    est = np.linalg.norm((r.centre[-1] - r.centre[0]).numpy())
    assert 0.5 * travelled < est < 2.0 * travelled  # the camera moves with the walker, metric scale


def test_pass_learning_rate_is_constant_then_falls_along_a_cosine_to_the_final_factor():
    steps = [pass_lr_factor(i, 100, 0.4, 0.1) for i in range(100)]
    assert steps[:60] == [1.0] * 60
    tail = np.array(steps[60:])
    assert np.all(np.diff(tail) < 0) and tail[0] < 1.0
    assert steps[-1] == pytest.approx(0.1)
    assert [pass_lr_factor(i, 50, 0.0, 0.1) for i in range(50)] == [1.0] * 50  # off: constant


def test_every_pass_decays_its_learning_rates_and_the_next_pass_starts_from_the_configured_ones(model, scene):
    opt, state, odo, _ = _window(model, scene, lr_decay_fraction=0.5, lr_final_factor=0.2)
    cfg = opt.config
    opt.optimise(state, 4, odo)
    lrs = [g["lr"] for g in state.optimizer.param_groups]
    assert lrs == pytest.approx([0.2 * cfg.lr, 0.2 * cfg.camera_lr, 0.2 * cfg.focal_lr])
    opt.optimise(state, 1, odo)  # too short for a decay (round(0.5) = 0 steps): the configured rates again
    assert [g["lr"] for g in state.optimizer.param_groups] == pytest.approx([cfg.lr, cfg.camera_lr, cfg.focal_lr])
    assert state.iterations == 5


def test_adam_beta2_sets_the_second_moment_decay_and_a_faster_one_fits_further_in_the_same_steps(model, scene):
    """At torch's 0.999 the step size of a short pass stays set by the large gradients of its first steps; at 0.9 it
    follows the current ones, so the same 60 steps end lower (2.65 against 2.84 on this window when written)."""
    ends = {}
    for beta2 in (0.999, 0.9):
        opt, state, odo, _ = _window(model, scene, adam_beta2=beta2)
        ends[beta2] = opt.optimise(state, 60, odo).losses["total"]
        assert all(g["betas"] == (0.9, beta2) for g in state.optimizer.param_groups)
    assert ends[0.9] < 0.97 * ends[0.999], ends
    with pytest.raises(ValueError, match="adam_beta2"):
        EstimatorConfig(adam_beta2=1.0)


def test_gradients_reach_latents_camera_and_focal(model, scene):
    opt, state, odo, _ = _window(model, scene, variant="complete")
    total, terms, *_ = opt._evaluate(state, odo, 1.0)
    total.backward()
    for name in ("z", "x0", "omega", "centre", "log_f", "beta"):
        g = getattr(state, name).grad
        assert g is not None and torch.isfinite(g).all() and g.abs().sum() > 0, name
    assert {"rep", "pose", "prior", "bias", "step_plane", "upright", "odometry_orientation"} <= set(terms)


def test_fixed_ground_variant_needs_a_model_trained_for_it(model):
    with pytest.raises(ValueError, match="fixed_ground"):
        WindowOptimizer(model, EstimatorConfig.for_variant("fixed_ground"))


def _run_sliding(model, frames, deltas, request=None, **kw):
    kw.setdefault("cold_focal_wait_frames", 0)  # no focal self-calibration comes in these tests
    cfg = EstimatorConfig.for_variant(kw.pop("variant", "cvae_ransac"), **kw)
    out, reports = [], []
    est = SlidingWindowEstimator(model, cfg, request, out.append, reports.append)
    for d in deltas:
        est.add_delta(d)
    peak = 0
    for f in frames:
        est.add_frame(f)
        peak = max(peak, len(est.frames))
    est.finish()
    return out, reports, peak


def test_sliding_windows_emit_every_frame_once_in_order_and_bounded(model):
    frames, deltas, _ = walk_scene(40, seed=1)
    out, reports, peak = _run_sliding(model, frames, deltas, window_frames=16, stride_frames=8, iterations=3,
                                      refine_iterations=1)
    assert [o.frame_index for o in out] == list(range(40))
    assert all(o.final for o in out)
    assert len(reports) >= 4 and peak <= 16 + 8  # memory: one window plus one stride of frames
    J = np.array([o.joints for o in out if o.has_body])
    step = np.linalg.norm(np.diff(J[:, 0], axis=0), axis=-1)
    assert step.max() < 0.25  # blended across window boundaries: no jumps (walking moves ~4 cm/frame)


def test_a_cold_window_gets_a_longer_first_pass_than_a_warm_started_one(model):
    """Only the first window starts from the IK fit and a default camera; the ones after it are warm-started."""
    frames, deltas, _ = walk_scene(24, seed=1)
    _, reports, _ = _run_sliding(model, frames, deltas, variant="cvae", window_frames=12, stride_frames=8,
                                 iterations=3, cold_start_factor=2.0, extend_tolerance=0.0)  # fixed-length passes
    assert [r.iterations for r in reports[:2]] == [6, 3]


def _cold_start_with_focal_prior(model, prior_at, focal_px: float, rel_std: float, pairs_used: int):
    """A 30-frame walk through a 12-frame window that waits up to 6 more frames for a focal prior, which
    arrives before frame ``prior_at`` (never if None). Returns (frame at which the first window ran, the
    first frame's estimate, the estimator, the image height in px)."""
    frames, deltas, _ = walk_scene(30, seed=1)
    cfg = EstimatorConfig.for_variant("cvae_ransac", window_frames=12, stride_frames=8, iterations=1,
                                      refine_iterations=0, max_refinements=0, cold_focal_wait_frames=6,
                                      extend_tolerance=0.0)  # the focal must stay near its start: no extra steps
    out = []
    est = SlidingWindowEstimator(model, cfg, None, out.append, None)
    for d in deltas:
        est.add_delta(d)
    ran_at = None
    for k, f in enumerate(frames):
        if k == prior_at:
            est.set_focal_prior(focal_px, rel_std, pairs_used)
        est.add_frame(f)
        if ran_at is None and est.reports:
            ran_at = k
    return ran_at, out[0], est, frames[0].image_size[1]


def test_a_cold_window_waits_a_bounded_time_for_the_focal_self_calibration(model):
    """The first window's focal sets the depth scale the later windows keep, so it waits (at most
    cold_focal_wait_frames more frames) for odometry's self-calibration, and starts from it."""
    ran_at, first, est, height = _cold_start_with_focal_prior(model, None, 500.0, 0.1, FOCAL_PRIOR_MIN_PAIRS)
    assert ran_at == 17  # without a prior: the full window (12) plus the 6-frame wait
    # one Adam step moves log f by about focal_lr (1 %): the window starts from the default
    assert first.focal_px == pytest.approx(focal_from_vfov(est.config.initial_vfov_deg, height), rel=0.03)
    ran_at, first, _, _ = _cold_start_with_focal_prior(model, 14, 500.0, 0.1, FOCAL_PRIOR_MIN_PAIRS)
    assert ran_at == 14  # a prior from enough pairs, arriving at frame 14: at once, and from it
    assert first.focal_px == pytest.approx(500.0, rel=0.03)


def test_a_weak_focal_prior_does_not_end_the_wait_but_is_used_when_it_ends(model):
    """A self-calibration from 2-4 frame pairs (short clips) is a weak prior: the cold window still waits its
    cold_focal_wait_frames for a better one, then starts from it rather than from initial_vfov_deg."""
    ran_at, first, est, _ = _cold_start_with_focal_prior(model, 12, 500.0, 0.02, pairs_used=2)
    assert ran_at == 17  # the full wait, as without a prior
    assert first.focal_px == pytest.approx(500.0, rel=0.03)
    assert est.optimizer.focal_prior == (500.0, WEAK_FOCAL_PRIOR_MIN_REL_STD)  # its 2 % is not trusted


def test_focal_priors_by_the_pairs_behind_them(model):
    """Enough pairs: odometry's own std; 2-4 pairs: at least WEAK_FOCAL_PRIOR_MIN_REL_STD; 1 pair, or a std
    over FOCAL_PRIOR_MAX_REL_STD: none. A weak estimate never replaces one from enough pairs."""
    assert focal_prior_rel_std(500.0, 0.05, FOCAL_PRIOR_MIN_PAIRS) == 0.05
    assert focal_prior_rel_std(500.0, 0.05, 3) == WEAK_FOCAL_PRIOR_MIN_REL_STD
    assert focal_prior_rel_std(500.0, 0.3, 3) == 0.3
    assert focal_prior_rel_std(500.0, 0.05, 1) is None
    assert focal_prior_rel_std(500.0, 0.6, 50) is None
    assert focal_prior_rel_std(float("nan"), 0.05, 50) is None
    est = SlidingWindowEstimator(model, EstimatorConfig.for_variant("complete"), None, None, None)
    est.set_focal_prior(600.0, 0.05, pairs_used=10)
    est.set_focal_prior(400.0, 0.05, pairs_used=2)
    assert est.optimizer.focal_prior == (600.0, 0.05)
    est.set_focal_prior(550.0, 0.04, pairs_used=12)
    assert est.optimizer.focal_prior == (550.0, 0.04)


def test_refinement_sends_growing_biases_and_uses_the_answers(model):
    """5.5.2: b_i = i * k to odometry, matched by window id and iteration; answers enter the loss."""
    frames, deltas, _ = walk_scene(24, seed=2)
    requests = []

    def odometry(req):
        requests.append((req.window_id, req.iteration, req.bias_weight, len(req.frame_indices)))
        return [d for d in deltas if d.frame_a in set(req.frame_indices.tolist())]

    out, reports, _ = _run_sliding(model, frames, deltas, odometry, window_frames=24, stride_frames=12,
                                   iterations=2, refine_iterations=1, max_refinements=3,
                                   converge_rotation_deg=-1.0)  # never converged: every iteration runs
    assert [r[:3] for r in requests] == [(1, 1, 20.0), (1, 2, 40.0), (1, 3, 60.0)]
    assert requests[0][3] == 24
    assert reports[0].refinements == 3 and reports[0].odometry == "used"
    assert {o.iteration for o in out} == {3}


def test_a_missing_odometry_answer_degrades_to_cvae_only(model):
    frames, deltas, _ = walk_scene(20, seed=3)
    out, reports, _ = _run_sliding(model, frames, deltas, lambda req: None, window_frames=20, stride_frames=10,
                                   iterations=2)
    assert reports[0].odometry == "timeout" and reports[0].refinements == 0
    assert len(out) == 20 and all(o.has_body for o in out)


def test_frames_without_a_person_still_come_out(model):
    frames, deltas, _ = walk_scene(24, seed=4)
    from gm_estimator.estimator.observations import FrameObservation
    for k in range(8, 11):
        frames[k] = FrameObservation.empty(k, frames[k].stamp_ns, frames[k].image_size)
    out, _, _ = _run_sliding(model, frames, deltas, window_frames=24, stride_frames=12, iterations=2,
                             refine_iterations=1)
    assert [o.frame_index for o in out] == list(range(24))
    assert [o.person_detected for o in out[8:11]] == [False] * 3
    assert all(o.has_body for o in out)  # the motion prior carries the body through the gap


def test_a_window_without_any_person_is_emitted_without_a_body_and_restarts(model):
    from gm_estimator.estimator.observations import FrameObservation
    frames = [FrameObservation.empty(k, k, (540, 960)) for k in range(12)]
    out, reports, _ = _run_sliding(model, frames, [], window_frames=8, stride_frames=4, iterations=1)
    assert [o.frame_index for o in out] == list(range(12))
    assert not any(o.has_body for o in out) and reports == []
    assert out[0].restart


def test_a_frame_no_window_reaches_is_final_with_a_window_id_not_zero(model):
    """Window id 0 marks the node's provisional estimates (live mode); a lone frame the chain ends on
    (a stream of one frame, or a frame before a restart) is final in an unoptimised window of its own."""
    frames, deltas, _ = walk_scene(24, seed=4)
    out, reports, _ = _run_sliding(model, frames[:1], deltas, window_frames=8, stride_frames=4, iterations=1)
    assert [o.frame_index for o in out] == [0] and reports == []
    assert out[0].final and out[0].window_id >= 1


def test_static_known_camera_keeps_the_given_extrinsic_and_focal(model):
    """HuMoR's setting (issue 8 item 7): camera fixed from CameraInfo and a given extrinsic."""
    from gm_estimator.geometry import matrix_to_quat
    frames, deltas, truth = walk_scene(30, seed=8, static_camera=True)
    R, c = truth["R_wc"][0], truth["centres"][0]
    pose = tuple(float(v) for v in list(c) + list(matrix_to_quat(R)))
    cfg = EstimatorConfig.for_variant("cvae_spe", window_frames=30, stride_frames=29, fixed_camera=True,
                                      camera_pose=pose, focal_px=truth["focal_px"])
    opt = WindowOptimizer(model, cfg)
    r = opt.optimise(opt.initialise(WindowObservations.stack(frames)), 30)
    assert np.allclose(r.centre.numpy(), c, atol=1e-5) and np.allclose(r.R_wc.numpy(), R, atol=1e-5)
    assert r.focal_px == pytest.approx(truth["focal_px"], rel=1e-5)
    # with the camera known the world frame is the true one: no alignment needed for the root
    err = np.linalg.norm(r.root_trans.numpy() - truth["root"], axis=-1).mean()
    assert err < 0.12, err


def test_fixed_ground_variant_runs_on_its_own_weights(scene):
    """Table 5.1's HuMoR-ground ablation: the cVAE trained with --fixed-ground (absolute root height)."""
    frames, deltas, truth = scene
    cfg = EstimatorConfig.for_variant("fixed_ground", window_frames=len(frames), stride_frames=len(frames) - 1)
    opt = WindowOptimizer(load_pretrained(fixed_ground=True), cfg)
    state = opt.initialise(WindowObservations.stack(frames))
    before = np.nanmean(opt.optimise(state, 0).reprojection_px.numpy())
    after = opt.optimise(state, 30)
    # 0.67 when written: holding the observed stance foot still trades a little reprojection for the path
    # (0.57 and subject 45 mm without observed contacts, 33 mm with them)
    assert np.nanmean(after.reprojection_px.numpy()) < 0.75 * before
    assert subject_position_error(after.root_trans.numpy(), truth["root"]).error_mm < 150



@pytest.mark.parametrize("verdict", [True, False])
def test_a_camera_odometry_calls_static_is_reported_static(model, verdict):
    """Issue 8 (real videos): a static camera must come out static. With odometry's static verdicts
    (CameraDelta.MODEL_STATIC) the estimated centre stays within 2 cm; the same rotations without the
    verdict (homography pairs: rotation only) let it wander past that bound, so the bound is the
    verdict's doing. (0.3 against 4.4 cm when written; the wander was 5.3 cm before the camera-height term
    held its vertical part to 1.1 cm; 0.06 against 3.2 cm with the trunk held vertical, 0.1 against 2.8 cm
    with the ankles-to-neck line, twenty-fifth session.)"""
    from dataclasses import replace
    frames, deltas, truth = walk_scene(30, seed=8, static_camera=True)
    if not verdict:
        deltas = [replace(d, model=2) for d in deltas]
    cfg = EstimatorConfig.for_variant("cvae_ransac", window_frames=30, stride_frames=29)
    opt = WindowOptimizer(model, cfg)
    obs = WindowObservations.stack(frames)
    odo = WindowOdometry.from_deltas(obs.frame_indices, deltas)
    assert bool(odo.static.all()) == verdict
    r = opt.optimise(opt.initialise(obs, odo), cfg.iterations, odo)
    extent = float(np.ptp(r.centre.numpy(), axis=0).max())
    assert (extent < 0.02) if verdict else (extent > 0.02), extent


def _true_single_support(truth) -> np.ndarray:
    """(T, 2) bool: frame t's foot is planted (moved < c_fc since t-1) while the other one swings."""
    from gm_estimator.body.contacts import C_FC
    from gm_estimator.estimator.losses import FOOT_JOINTS

    feet = truth["joints"][:, list(FOOT_JOINTS)]
    speed = np.r_[np.zeros((1, 2)), np.linalg.norm(np.diff(feet, axis=0), axis=-1) * 30.0]  # walk_scene: 30 Hz
    planted = speed < C_FC
    return planted & ~planted[:, ::-1]


def test_observed_contacts_mark_the_planted_foot_of_the_walk(model):
    """The skating term's observed contacts (5.4.3, HuMoR's contact term): one foot per frame pair, the
    one the detections show moving back against the hips, which is the truly planted foot in single support."""
    scene = walk_scene(45, seed=3)
    opt, state, _, truth = _window(model, scene, observed_contacts=True)
    sc = state.stance_contact.numpy()
    assert sc.shape == (45, 2) and sc[0].sum() == 0 and (sc[1:].sum(1) == 1).all()
    single = _true_single_support(truth)
    frames = single.any(1)
    agree = (sc[frames] * single[frames]).sum(1)
    assert frames.sum() >= 10 and agree.mean() >= 0.8, (frames.sum(), agree.mean())
    _, plain, _, _ = _window(model, scene, observed_contacts=False)
    assert plain.stance_contact is None


def test_an_observed_contact_margin_leaves_out_the_frames_whose_feet_move_alike(model):
    """``observed_contact_margin_mps``: where the two feet move back against the hips at nearly the same speed
    (double support, a turn, standing) neither is marked; in single support the planted foot still is."""
    scene = walk_scene(45, seed=3)
    _, every, _, truth = _window(model, scene, observed_contacts=True)
    _, gated, _, _ = _window(model, scene, observed_contacts=True, observed_contact_margin_mps=0.5)
    _, none, _, _ = _window(model, scene, observed_contacts=True, observed_contact_margin_mps=10.0)
    assert float(none.stance_contact.sum()) == 0.0  # no walk moves its feet 10 m/s apart
    kept = gated.stance_contact.numpy()
    assert (kept <= every.stance_contact.numpy()).all()  # the gate only removes marks
    assert 0 < kept[1:].sum() < 44
    single = _true_single_support(truth)
    frames = single.any(1) & (kept.sum(1) > 0)
    assert frames.sum() >= 10 and (kept[frames] * single[frames]).sum(1).mean() >= 0.8


def test_a_negative_observed_contact_margin_is_refused():
    with pytest.raises(ValueError, match="observed_contact_margin_mps"):
        EstimatorConfig(observed_contact_margin_mps=-0.1)


def test_observed_contacts_keep_the_planted_foot_still(model):
    """With the observed stance foot in a strong skating term the estimate's planted foot slides less.
    Both runs start from the same guess (stance_rule pinned), so only the skating term's contacts differ. L_P is
    held at the weight the test was written with (w_pose 100): at the default 300 the local pose holds the feet
    more and the effect is smaller (1.71 -> 1.40 cm/frame, twenty-eighth session)."""
    from gm_estimator.estimator.losses import FOOT_JOINTS

    scene = walk_scene(45, seed=3)
    single = _true_single_support(scene[2])
    slides = []
    for observed in (False, True):
        opt, state, odo, _ = _window(model, scene, observed_contacts=observed, stance_rule="hip_motion",
                                     w_skate=1000.0, w_pose=100.0)
        torch.manual_seed(0)
        r = opt.optimise(state, 80, odo)
        feet = r.joints[:, list(FOOT_JOINTS)].numpy()
        step = np.r_[np.zeros((1, 2)), np.linalg.norm(np.diff(feet, axis=0), axis=-1)]
        slides.append(float(step[single].mean()))
    assert slides[1] < 0.8 * slides[0], slides  # 1.64 -> 1.07 cm/frame when written (seed 1: 1.77 -> 1.12)


def test_the_camera_height_term_levels_a_sinking_initial_camera_path(model, scene):
    """A camera path that starts sinking (the tilt gauge: camera and body tilted together fit the images) ends
    level with ``w_camera_level`` and keeps more of its sink without it. The truth is level (1.5 m)."""
    sinks = {}
    for w in (0.0, 100.0):
        # up_lean_deg 0: the procedural walker's uncorrected cue is the closest to vertical (mean pitch error
        # -0.1 deg on the dev bags, bench/estimator/up_cue_fit.py); the test is about the camera term
        opt, state, odo, truth = _window(model, scene, w_camera_level=w, up_lean_deg=0.0)
        with torch.no_grad():
            state.centre[:, 2] -= 0.15 * torch.arange(state.centre.shape[0]) / opt.config.fps  # 0.15 m/s down
        torch.manual_seed(0)
        r = opt.optimise(state, 40, odo)
        z = r.centre[:, 2].numpy()
        sinks[w] = float(z[0] - z[-1])
    assert abs(sinks[100.0]) < 0.5 * abs(sinks[0.0]) and abs(sinks[100.0]) < 0.05, sinks  # 0.166 -> 0.037 m when written


@pytest.mark.parametrize("homography_pairs, expected", [(30, True), (20, False)])
def test_the_rotation_only_camera_prior_applies_to_windows_without_parallax(model, homography_pairs, expected):
    """``w_rotation_only_camera``: the camera-speed prior enters the objective only where at least
    ``rotation_only_min_fraction`` of the window's odometry pairs were homographies."""
    from dataclasses import replace
    frames, deltas, _ = walk_scene(30, seed=8, static_camera=True)
    deltas = [replace(d, model=2 if k < homography_pairs else 1) for k, d in enumerate(deltas)]
    cfg = EstimatorConfig.for_variant("cvae_ransac", window_frames=30, stride_frames=29, w_rotation_only_camera=100.0)
    opt = WindowOptimizer(model, cfg)
    obs = WindowObservations.stack(frames)
    odo = WindowOdometry.from_deltas(obs.frame_indices, deltas)
    r = opt.optimise(opt.initialise(obs, odo), 0, odo)
    assert ("rotation_only_camera" in r.losses) == expected


def _seam_jump_m(model, continue_kept_root: bool) -> tuple[float, float]:
    """(jump at the seam, median jump elsewhere), m: the change of the root's step across the first new frame of
    a warm window's initial guess (15 frames kept from the previous window), and elsewhere in the new frames."""
    root = _warm_guess_root(model, 60, continue_kept_root=continue_kept_root)
    jump = lambda k: float(np.linalg.norm((root[k + 1] - root[k]) - (root[k] - root[k - 1])))  # noqa: E731
    return jump(14), float(np.median([jump(k) for k in range(16, 28)]))


def test_a_warm_window_guess_continues_the_kept_frames_root(model):
    """Thesis 5.4.3 sliding windows, warm start: the new frames' initial guess is moved by what the previous
    window's optimisation corrected on the last kept frame, so the window does not start with a jump at the seam;
    the mocap estimates jumped 27-104 mm there (log, twentieth session)."""
    off, _ = _seam_jump_m(model, False)
    on, elsewhere = _seam_jump_m(model, True)
    assert on < 0.5 * off, (off, on)
    assert on < 3.0 * elsewhere, (on, elsewhere)


def _warm_guess_root(model, first_iterations: int = 20, **kw) -> np.ndarray:
    """(30, 3) root of a warm window's initial guess (15 frames kept from the previous window, which had
    ``first_iterations`` Adam steps), m."""
    frames, deltas, _ = walk_scene(45, seed=4)
    torch.manual_seed(0)
    opt = WindowOptimizer(model, EstimatorConfig.for_variant("cvae_ransac", window_frames=30, stride_frames=15, **kw))
    first = WindowObservations.stack(frames[:30])
    odo1 = WindowOdometry.from_deltas(first.frame_indices, deltas)
    prev = opt.optimise(opt.initialise(first, odo1), first_iterations, odo1)
    second = WindowObservations.stack(frames[15:45])
    return opt.initialise(second, WindowOdometry.from_deltas(second.frame_indices, deltas), prev, 15).guess_joints[:, 0].numpy()


def test_a_faded_seam_offset_starts_at_the_kept_root_and_ends_where_the_detections_put_the_body(model):
    """``seam_offset_fade``: the offset that continues the kept root falls linearly to zero over the new frames."""
    moved = _warm_guess_root(model, continue_kept_root=True)
    faded = _warm_guess_root(model, continue_kept_root=True, seam_offset_fade=True)
    np.testing.assert_allclose(faded[:15], moved[:15])  # the kept frames are the previous window's
    # moved = detections' root + offset, faded = detections' root + offset * (1 - (k + 1) / 15) at new frame k
    removed = moved[15:] - faded[15:]
    offset = removed[-1]
    assert np.linalg.norm(offset) > 0.01  # the previous window did move its root away from its guess
    np.testing.assert_allclose(removed, offset * (np.arange(1, 16) / 15.0)[:, None], atol=1e-5)


def test_root_smoothness_term_is_zero_for_steady_motion_and_grows_with_jitter():
    from gm_estimator.estimator.losses import root_smoothness_loss

    t = torch.arange(20, dtype=torch.float32)[:, None, None]
    steady = torch.zeros(20, 24, 3) + t * torch.tensor([0.04, 0.01, 0.0])  # 1.2 m/s, constant velocity
    jitter = steady.clone()
    jitter[1::2, 0, 2] += 0.005  # a 5 mm up-down at every other frame
    assert float(root_smoothness_loss(steady)) < 1e-12
    assert float(root_smoothness_loss(jitter)) == pytest.approx((2 * 0.005) ** 2, rel=0.05)


def test_root_smoothness_weight_calms_the_fitted_pelvis(model, scene):
    """w_root_smooth: the same window fitted with the term has a smoother pelvis path."""
    from gm_estimator.estimator.losses import root_smoothness_loss

    acc = []
    for w in (0.0, 5000.0):
        torch.manual_seed(0)
        opt, state, odo, _ = _window(model, scene, w_root_smooth=w)
        acc.append(float(root_smoothness_loss(opt.optimise(state, 60, odo).joints)))
    assert acc[1] < 0.7 * acc[0], acc


def test_root_smoothness_vertical_factor_leaves_vertical_shake_out():
    from gm_estimator.estimator.losses import root_smoothness_loss

    j = torch.zeros(20, 24, 3)
    j[1::2, 0, 2] += 0.005  # vertical shake only
    assert float(root_smoothness_loss(j, vertical_factor=0.0)) == 0.0
    assert float(root_smoothness_loss(j, vertical_factor=0.5)) == pytest.approx(0.5 * float(root_smoothness_loss(j)))


def test_robust_vertical_smoothness_bounds_a_landing_and_keeps_jitter_at_its_quadratic_cost():
    """root_smooth_vertical_robust_m: a step down's landing (one 20 mm/frame^2 kink) costs at most s^2, while a 1 mm
    shake costs nearly what the quadratic term charges, and the horizontal part is untouched."""
    from gm_estimator.estimator.losses import root_smoothness_loss

    s = 0.005
    landing = torch.zeros(20, 24, 3)
    landing[10:, 0, 2] = -0.02 * torch.arange(1, 11, dtype=torch.float32)  # falls at 2 cm/frame from frame 10 on
    per_frame = 18  # second differences over 20 frames
    assert float(root_smoothness_loss(landing)) == pytest.approx(0.02 ** 2 / per_frame, rel=1e-4)
    assert float(root_smoothness_loss(landing, vertical_robust_m=s)) < s ** 2 / per_frame
    shake = torch.zeros(20, 24, 3)
    shake[1::2, 0, 2] += 0.0005
    quad, robust = float(root_smoothness_loss(shake)), float(root_smoothness_loss(shake, vertical_robust_m=s))
    assert 0.9 * quad < robust <= quad
    sideways = torch.zeros(20, 24, 3)
    sideways[10:, 0, 0] = 0.02 * torch.arange(1, 11, dtype=torch.float32)
    assert float(root_smoothness_loss(sideways, vertical_robust_m=s)) == float(root_smoothness_loss(sideways))
    with pytest.raises(ValueError, match="root_smooth_vertical_robust_m"):
        EstimatorConfig(root_smooth_vertical_robust_m=-1.0)


def test_upright_warm_factor_scales_the_upright_term_in_warm_windows_only(model):
    """upright_warm_factor: a warm window's kept frames hold the tilt gauge, so its upright prior can be weaker; a
    cold window (no previous window) keeps the full weight."""
    frames, deltas, _ = walk_scene(40)
    obs_a = WindowObservations.stack(frames[:30])
    obs_b = WindowObservations.stack(frames[20:40])
    totals = {}
    for factor in (1.0, 0.0):
        cfg = EstimatorConfig.for_variant("cvae_ransac", window_frames=30, stride_frames=20, upright_warm_factor=factor)
        opt = WindowOptimizer(model, cfg)
        cold = opt.initialise(obs_a, WindowOdometry.from_deltas(obs_a.frame_indices, deltas))
        first = opt.optimise(cold, 3, WindowOdometry.from_deltas(obs_a.frame_indices, deltas))
        warm = opt.initialise(obs_b, WindowOdometry.from_deltas(obs_b.frame_indices, deltas), prev=first,
                              prev_offset=20)
        with torch.no_grad():
            for name, st in (("cold", cold), ("warm", warm)):
                total, terms, *_ = opt._evaluate(st, None, 0.0)
                totals[name, factor] = (float(total), float(terms["upright"]))
    assert totals["cold", 1.0] == totals["cold", 0.0]
    (full, up), (none, up0) = totals["warm", 1.0], totals["warm", 0.0]
    assert up == pytest.approx(up0) and up > 0
    assert full - none == pytest.approx(EstimatorConfig().w_upright * up, rel=1e-3)
