"""Configuration of the moving-camera estimator: loss weights, optimiser, windows and the ablation
variants of thesis table 5.1. One dataclass; the node declares each field as a ROS parameter and the
offline tools mirror them as flags (``EstimatorConfig.describe`` gives the descriptions)."""
from __future__ import annotations

from dataclasses import dataclass, fields, replace

VARIANTS: dict[str, dict] = {
    # name: switches (thesis table 5.1). "odometry" (camera path from odometry alone) is not an
    # estimator variant: gm-run runs it without the estimator.
    "fixed_ground": dict(fixed_ground=True, use_step_planes=False, use_odometry=False),
    "cvae": dict(fixed_ground=False, use_step_planes=False, use_odometry=False),
    "cvae_spe": dict(fixed_ground=False, use_step_planes=True, use_odometry=False),
    "cvae_ransac": dict(fixed_ground=False, use_step_planes=False, use_odometry=True),
    "complete": dict(fixed_ground=False, use_step_planes=True, use_odometry=True),
}
SCHEDULES = ("zero", "constant", "linear")
STANCE_RULE_CHOICES = ("auto", "lower_foot", "hip_motion")
STEP_PLANE_LABEL_CHOICES = ("cvae", "geometry", "both")
MAX_UP_LEAN_DEG = 30.0  # up_lean_deg beyond this is not a posture but a mistake
SUPPORT_KERNEL_CHOICES = ("geman_mcclure", "welsch")  # robust kernels of losses.support_plane_loss
UPRIGHT_AXIS_CHOICES = ("trunk", "ankles_neck")  # body axes losses.upright_loss holds vertical
GROUND_MEMORY_KERNEL_CHOICES = ("welsch", "quadratic")  # kernels of losses.ground_memory_loss
GROUND_MEMORY_MOVES_CHOICES = ("feet", "root")  # what losses.ground_memory_loss's gradient moves
GROUND_PLANE_AXES_CHOICES = ("tilt", "roll")  # what losses.ground_plane_loss holds of the camera's tilt


@dataclass
class EstimatorConfig:
    # windows (5.4.3 sliding window)
    window_frames: int = 45
    stride_frames: int = 30
    cold_focal_wait_frames: int = 30  # dev d1-d10: subject 93.2 -> 90.3 mm (d8 127.6 -> 85.8); held-out unchanged
    fps: float = 30.0
    # initialisation
    initial_vfov_deg: float = 80.0
    # 0 -> 2.5 (nineteenth session; chosen on the first window's up cue against the true up on the mocap_dev
    # bags, bench/estimator/up_cue_fit.py): mocap m1-m14 subject flat 39.0 -> 39.2, obstacle 142.1 -> 124.6 mm;
    # mocap_dev 49.2 -> 45.5 / 79.8 -> 62.8; procedural dev 40.3 -> 50.5 / 44.6 -> 51.9 (its walker leaned back;
    # upright since the twentieth session: 43.0 / 43.9)
    up_lean_deg: float = 2.5
    stance_rule: str = "auto"
    continue_kept_root: bool = True
    seam_offset_fade: bool = False
    # optimisation
    # dev d1-d10: 60/20 -> 90/30 lowered subject error 105 -> 93 mm at ~1.1x the time (fifth session); 90/30 ->
    # 120/40 lowered it 68.9 -> 63.7 mm and MPJPE 39.2 -> 35.9 mm at 1.33x the Adam steps (ninth session); 120/40 ->
    # 240/80 (fourteenth session, paid for by the fused NumPy chain): dev 69.8 -> 63.2 mm, MPJPE 34.5 -> 30.9 mm,
    # held out h1-h10 77.1 -> 66.9 mm, MPJPE 36.9 -> 31.7 mm
    iterations: int = 240
    refine_iterations: int = 80
    cold_start_factor: float = 2.0
    lost_guess_m: float = 0.0
    # 0 -> 0.02 (twenty-ninth session; windows were stopped unconverged, and on mo4 the body folded): mocap_obstacle
    # mo1-mo15 subject 101.1 -> 93.3 mm, MPJPE 54.1 -> 38.9 (better on 15 of 15); mocap m1-m14 flat / obstacle subject
    # 28.3 / 92.0 -> 29.6 / 79.7, MPJPE 27.8 / 42.9 -> 26.8 / 34.5; Adam steps per window +20 % (docs/ESTIMATOR_LOG.md)
    extend_tolerance: float = 0.02
    extend_max_factor: float = 2.0
    lr: float = 0.02
    camera_lr: float = 0.01
    focal_lr: float = 0.01
    lr_decay_fraction: float = 0.0  # 0.5 (to 0.1) at 120/40, dev d1-d10: subject 69.8 -> 73.5 mm, MPJPE 34.5 -> 38.0
    lr_final_factor: float = 0.1
    # Adam's second-moment decay. At 0.999 (torch's default) the step size of a 240-step pass stays set by the large
    # gradients of its first steps (a time constant of 1000 steps); docs/ESTIMATOR_LOG.md, thirty-second session
    adam_beta2: float = 0.999
    # loss weights (eq. 5.19 plus the prior and regularisers)
    w_rep: float = 1.0
    # 40 -> 100 (eleventh session): MPJPE dev d1-d10 38.1 -> 35.4 mm, held out h1-h10 40.4 -> 36.5 (subject 76.5 -> 74.3);
    # the held-out four 90-degree bags are mixed (complete flat 52.5 -> 46.4, obstacle 86.5 -> 92.2 mm); 200: dev subject 71.7
    # 100 -> 300 (twenty-eighth session): held-out obstacle walks mo1-mo15 subject 133.1 -> 101.1 mm (11 of 15 better;
    # mo4 583.6 -> 170.0), MPJPE 56.8 -> 54.1 (12 of 15); mocap m1-m14 in docs/ESTIMATOR_LOG.md
    w_pose: float = 300.0
    w_lifted_depth: float = 0.0
    lifted_depth_robust: float = 0.1
    w_shape: float = 0.01
    # thirtieth session: mo1-mo15 subject 93.3 -> 92.4 mm, MPJPE 38.9 -> 32.7 (12 of 15 better); mocap m1-m14 flat
    # 29.6 -> 27.1, obstacle 79.7 -> 92.7, MPJPE 27.9 -> 26.5; procedural dev d1-d10 35.3 -> 36.5, MPJPE 24.7 -> 24.8;
    # held-out h1-h10 (confirmation) 41.3 -> 39.1, MPJPE 26.4 -> 26.9
    shape_from_local_pose: bool = True
    shape_bound: float = 0.0
    w_prior: float = 0.03
    w_skate: float = 1000.0  # dev d1-d10 with the camera-level term, 200 / 1000: subject 75.6 / 68.2 mm
    w_step_plane: float = 1.0
    # cvae -> geometry (fifteenth session, with the chained odometry orientation and w_support 0): the head says
    # "same plane" across real steps (model card), and with its labels L_S flattened d5's box; dev d1-d10,
    # L_S off / geometry labels: subject 48.2 / 50.2 mm (flat 50.6 / 45.3, obstacle 46.5 / 53.4)
    step_plane_labels: str = "geometry"
    w_camera_smooth: float = 500.0
    # 0 -> 3000 (twenty-third session): the fitted pelvis had about twice the truth's acceleration. Subject flat /
    # obstacle mm, 0 / 1000 / 3000 / 10000: mocap_dev 42.4 / 71.3, 37.9 / 63.8, 36.6 / 71.4, 32.0 / 71.7; dev d1-d10
    # 43.3 / 43.8, 32.1 / 46.5, 30.0 / 40.9, 34.4 / 42.5. 10000 was as good on the means but smoother than real
    # walks (their pelvis bob); 3000 leaves the estimate's high-frequency motion just under the truth's
    w_root_smooth: float = 3000.0
    root_smooth_vertical_factor: float = 1.0
    root_smooth_vertical_robust_m: float = 0.0
    w_overlap: float = 10.0
    w_overlap_orientation: float = 0.0
    w_focal_prior: float = 0.05
    w_upright: float = 100.0
    upright_warm_factor: float = 1.0
    # trunk, 0 -> ankles_neck, 2.5 (twenty-fifth session; 2.5 is near the 2.3 deg mean lean of that line over the
    # windows of both development sets): people lean their trunk by -3 to +10 deg, and the term made the estimate's
    # trunk vertical, the pose and the camera pitch taking the difference. Subject flat / obstacle mm (MPJPE):
    # mocap m1-m14 31.8 / 130.4 -> 29.1 / 116.9 (32.8 / 44.3 -> 31.7 / 44.2); held-out h1-h10 44.6 / 51.9 ->
    # 43.0 / 43.4 (26.6 / 29.8 -> 25.4 / 27.4); mocap_dev 36.8 / 68.0 -> 34.9 / 69.5 (37.3 / 38.8 -> 32.6 / 33.2);
    # dev 28.8 / 44.0 -> 33.2 / 44.7 (27.6 / 26.6 -> 26.3 / 26.6)
    upright_axis: str = "ankles_neck"
    upright_lean_deg: float = 2.5
    w_guess: float = 10.0
    # 1.0 flattened real steps once the camera no longer sank (camera-level term); 0.3 -> 0 with the chained
    # odometry orientation (fifteenth session, dev d1-d10 with L_S off): obstacle 67.4 -> 46.5 mm, flat 41.2 -> 50.6 mm
    w_support: float = 0.0
    w_static_camera: float = 1e4
    # 0 -> 1000 with odometry rotation_span 8 (fifteenth session): the camera's pitch follows odometry, so a
    # step the subject climbs is not absorbed by a pitching camera (dev d5, with w_support 0 and L_S off: pelvis
    # height error on the box -174 -> -37 mm)
    w_odometry_orientation: float = 1000.0
    # off (twenty-sixth session): odometry's ground plane sets the window's tilt from the scene, but the plane's
    # tilt follows odometry's focal error (m6, 9 % short: floor -2.2 deg; -0.9 after ground_up_at_focal) and the flat
    # walks lost; see the README, "A tilt gauge from the scene", for the numbers
    w_ground_plane: float = 0.0
    ground_plane_robust: float = 0.05
    ground_plane_axes: str = "tilt"
    w_rotation_only_camera: float = 0.0
    rotation_only_min_fraction: float = 0.95
    w_camera_level: float = 100.0  # dev d1-d10 (with w_support 0.3): subject 81.1 -> 75.6 mm, camera 49.4 -> 42.8
    support_lag_frames: int = 15
    support_robust_m: float = 0.03
    support_kernel: str = "geman_mcclure"
    # ground memory (twenty-first session; off: it flattens boxes whose step forms late in the optimisation).
    # mocap_dev md1-md14 flat / obstacle subject mm, off 42.4 / 71.3; w 1 from iteration 60: 38.2 / 80.6 (the flat
    # walks stop climbing); from 240 (the refinement passes only): 42.5 / 74.0; dev d1-d10 single-step d5 34.1 ->
    # 74.0 (from 60) and 67.8 mm (from 120): the box frames were held on the floor (docs/ESTIMATOR_LOG.md)
    w_ground_memory: float = 0.0
    ground_memory_s: float = 10.0
    ground_memory_robust_m: float = 0.03
    # The first iterations start from the guess, whose new frames continue the kept ones' ground: a step down
    # (mocap_dev md12, 20 cm) was a few cm at iteration 30 and held there by the memory; formed by 60. From 240 the
    # term's sudden start in a refinement pass threw md10's feet 10 cm below the level (42.5 flat mean above)
    ground_memory_start_iteration: int = 120
    # quadratic from iteration 240 (subsets): md5 58.1, md6 44.3, md10 40.5, d2 43.0, d5 27.7 mm (off: 44.4, 80.3,
    # 37.2, 58.2, 34.1): the gate leaves new ground free, and the quadratic pulls an overshooting foot back; on all
    # of mocap_dev no better (43.4 / 78.7 mm): the legs stretch instead of the body coming down
    ground_memory_kernel: str = "welsch"
    # root (twenty-second session; quadratic from 240): the pelvis no longer rises (mocap_dev 2.6 -> -1.1 cm), but
    # subject 44.8 / 83.5 mm and dev MPJPE 27.8 -> 37.5 mm: the latents that lower the pelvis change the pose too
    ground_memory_moves: str = "feet"
    guess_iterations: int = 30
    robust_scale: float = 0.05
    kinematic_contacts: bool = True
    observed_contact_margin_mps: float = 0.0
    observed_contacts: bool = True  # dev d1-d10 (w_skate 200, hip_motion): subject 90.3 -> 81.8 mm, camera 54.2 -> 49.3
    # iterative refinement with odometry (5.5.2)
    schedule: str = "linear"
    bias_k: float = 20.0
    bias_scale: float = 0.03  # dev d1-d10 (w_skate 1000) 0.01 / 0.03: camera 43.0 / 40.3 mm; held out 49.4-51.8 / 44.3
    s_rt: float = 2.0
    max_refinements: int = 3
    converge_rotation_deg: float = 0.5
    converge_translation_deg: float = 10.0
    odometry_timeout_s: float = 5.0
    # static known camera (HuMoR's setting, chapter 3 comparisons) and known intrinsics
    fixed_camera: bool = False
    camera_pose: tuple = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0)
    focal_px: float = 0.0
    # variant switches
    variant: str = "complete"
    fixed_ground: bool = False
    use_step_planes: bool = True
    use_odometry: bool = True

    def __post_init__(self):
        if self.window_frames < 4:
            raise ValueError(f"window_frames must be >= 4, got {self.window_frames}")
        if self.extend_tolerance < 0:
            raise ValueError(f"extend_tolerance must be >= 0 (0 = off), got {self.extend_tolerance}")
        if not self.observed_contact_margin_mps >= 0.0:
            raise ValueError(f"observed_contact_margin_mps must be >= 0 (0 = off), got {self.observed_contact_margin_mps}")
        if not self.extend_max_factor >= 1.0:
            raise ValueError(f"extend_max_factor must be >= 1, got {self.extend_max_factor}")
        if self.lost_guess_m < 0:
            raise ValueError(f"lost_guess_m must be >= 0 (0 = never), got {self.lost_guess_m}")
        if not self.cold_start_factor >= 1.0:
            raise ValueError(f"cold_start_factor must be >= 1, got {self.cold_start_factor}")
        if self.cold_focal_wait_frames < 0:
            raise ValueError(f"cold_focal_wait_frames must be >= 0, got {self.cold_focal_wait_frames}")
        if not 1 <= self.stride_frames <= self.window_frames - 1:
            raise ValueError(f"stride_frames must be in [1, window_frames - 1], got {self.stride_frames}")
        if self.schedule not in SCHEDULES:
            raise ValueError(f"schedule {self.schedule!r}: one of {', '.join(SCHEDULES)}")
        if self.fixed_camera and len(tuple(self.camera_pose)) != 7:
            raise ValueError("camera_pose needs 7 numbers (x, y, z, qx, qy, qz, qw)")
        if not self.lifted_depth_robust > 0:
            raise ValueError(f"lifted_depth_robust must be > 0, got {self.lifted_depth_robust}")
        if self.shape_bound < 0:
            raise ValueError(f"shape_bound must be >= 0 (0 = unbounded), got {self.shape_bound}")
        if self.focal_px < 0:
            raise ValueError(f"focal_px must be >= 0 (0 = estimate), got {self.focal_px}")
        if not 1.0 <= self.initial_vfov_deg <= 170.0:
            raise ValueError(f"initial_vfov_deg {self.initial_vfov_deg} outside [1, 170]")
        if not -MAX_UP_LEAN_DEG <= self.up_lean_deg <= MAX_UP_LEAN_DEG:
            raise ValueError(f"up_lean_deg {self.up_lean_deg} outside [-{MAX_UP_LEAN_DEG:g}, {MAX_UP_LEAN_DEG:g}]")
        if self.step_plane_labels not in STEP_PLANE_LABEL_CHOICES:
            raise ValueError(f"step_plane_labels {self.step_plane_labels!r}: one of {', '.join(STEP_PLANE_LABEL_CHOICES)}")
        if not -MAX_UP_LEAN_DEG <= self.upright_lean_deg <= MAX_UP_LEAN_DEG:
            raise ValueError(f"upright_lean_deg {self.upright_lean_deg} outside [-{MAX_UP_LEAN_DEG:g}, {MAX_UP_LEAN_DEG:g}]")
        if self.upright_axis not in UPRIGHT_AXIS_CHOICES:
            raise ValueError(f"upright_axis {self.upright_axis!r}: one of {', '.join(UPRIGHT_AXIS_CHOICES)}")
        if self.support_kernel not in SUPPORT_KERNEL_CHOICES:
            raise ValueError(f"support_kernel {self.support_kernel!r}: one of {', '.join(SUPPORT_KERNEL_CHOICES)}")
        if not self.ground_memory_s > 0:
            raise ValueError(f"ground_memory_s must be > 0, got {self.ground_memory_s}")
        if self.ground_memory_start_iteration < 0:
            raise ValueError(f"ground_memory_start_iteration must be >= 0, got {self.ground_memory_start_iteration}")
        if not self.ground_memory_robust_m > 0:
            raise ValueError(f"ground_memory_robust_m must be > 0, got {self.ground_memory_robust_m}")
        if self.ground_plane_axes not in GROUND_PLANE_AXES_CHOICES:
            raise ValueError(f"ground_plane_axes {self.ground_plane_axes!r}: one of {', '.join(GROUND_PLANE_AXES_CHOICES)}")
        if not self.ground_plane_robust > 0:
            raise ValueError(f"ground_plane_robust must be > 0, got {self.ground_plane_robust}")
        if self.ground_memory_moves not in GROUND_MEMORY_MOVES_CHOICES:
            raise ValueError(f"ground_memory_moves {self.ground_memory_moves!r}: one of "
                             f"{', '.join(GROUND_MEMORY_MOVES_CHOICES)}")
        if self.ground_memory_kernel not in GROUND_MEMORY_KERNEL_CHOICES:
            raise ValueError(f"ground_memory_kernel {self.ground_memory_kernel!r}: one of "
                             f"{', '.join(GROUND_MEMORY_KERNEL_CHOICES)}")
        if not 0.0 <= self.upright_warm_factor <= 1.0:
            raise ValueError(f"upright_warm_factor must be in [0, 1], got {self.upright_warm_factor}")
        if self.root_smooth_vertical_robust_m < 0:
            raise ValueError(f"root_smooth_vertical_robust_m must be >= 0 (0 = quadratic), got "
                             f"{self.root_smooth_vertical_robust_m}")
        if not 0.0 <= self.root_smooth_vertical_factor <= 1.0:
            raise ValueError(f"root_smooth_vertical_factor must be in [0, 1], got {self.root_smooth_vertical_factor}")
        if not 0.0 <= self.rotation_only_min_fraction <= 1.0:
            raise ValueError(f"rotation_only_min_fraction must be in [0, 1], got {self.rotation_only_min_fraction}")
        if not 0.0 <= self.lr_decay_fraction <= 1.0:
            raise ValueError(f"lr_decay_fraction must be in [0, 1], got {self.lr_decay_fraction}")
        if not 0.0 < self.lr_final_factor <= 1.0:
            raise ValueError(f"lr_final_factor must be in (0, 1], got {self.lr_final_factor}")
        if not 0.0 < self.adam_beta2 < 1.0:
            raise ValueError(f"adam_beta2 must be in (0, 1), got {self.adam_beta2}")
        if self.stance_rule not in STANCE_RULE_CHOICES:
            raise ValueError(f"stance_rule {self.stance_rule!r}: one of {', '.join(STANCE_RULE_CHOICES)}")

    @property
    def resolved_stance_rule(self) -> str:
        """The initialisation's stance-foot rule. ``auto`` takes ``hip_motion`` when the focal length is known
        (dev bags d1-d10 at their true focal: subject error 100.5 -> 85.8 mm) or the skating term holds the
        observed stance foot (``observed_contacts``; dev d1-d10 with w_skate 200: 86.2 -> 81.8 mm), and
        ``lower_foot`` otherwise: with an estimated focal and only the estimate's own contacts, ``hip_motion``'s
        faster camera path overshoots the too-long first focal (dev d1-d10: 93.2 -> 112.9 mm), while
        ``lower_foot``'s short one happens to cancel it."""
        if self.stance_rule != "auto":
            return self.stance_rule
        return "hip_motion" if self.focal_px > 0 or self.observed_contacts else "lower_foot"

    @classmethod
    def for_variant(cls, variant: str, **overrides) -> "EstimatorConfig":
        if variant not in VARIANTS:
            raise ValueError(f"unknown variant {variant!r} (one of {', '.join(VARIANTS)})")
        return cls(variant=variant, **{**VARIANTS[variant], **overrides})

    def with_(self, **kw) -> "EstimatorConfig":
        return replace(self, **kw)


DESCRIPTIONS: dict[str, str] = {
    "window_frames": "frames per optimisation window (sliding window, 5.4.3)",
    "stride_frames": "frames between window starts; window_frames - stride_frames overlap and are blended",
    "cold_focal_wait_frames": "a cold window (the first, or after a restart) waits up to this many more frames for "
                              "odometry's focal self-calibration before it starts (0 = never waits)",
    "fps": "frame rate of the input, Hz (the cVAE runs at 30 Hz)",
    "initial_vfov_deg": "vertical field of view the focal length starts from, deg",
    "up_lean_deg": "forward lean (deg) of the mean torso and leg directions in walking people; the first "
                   "window's world up is that mean turned back by it (0 = take it as vertical)",
    "continue_kept_root": "a warm window's initial guess of its new frames is moved by the offset between the guess "
                          "and the optimised root at the last frame it keeps from the previous window (no jump at "
                          "the seam)",
    "seam_offset_fade": "with continue_kept_root, the offset fades linearly from the seam to zero at the window's "
                        "last frame, so the new frames end where the detections put them (the offset is the previous "
                        "window's departure from its data, mostly in depth); off: the whole guess moves by it",
    "stance_rule": "how the initial camera path picks the stance foot: lower_foot, hip_motion, or auto (hip_motion "
                   "when the focal length is known or observed_contacts is on, else lower_foot)",
    "iterations": "Adam iterations of the first pass over a window",
    "refine_iterations": "Adam iterations after each odometry answer (5.5.2)",
    "lost_guess_m": "a warm window whose initial latents, decoded, run further than this from its initial guess "
                    "(RMS over joints and frames, m) gets a cold window's first pass (cold_start_factor x "
                    "iterations): the encoding lost the guess, so the window starts no nearer than a cold one "
                    "(0 = never)",
    "extend_tolerance": "a window's first pass goes on, a sixth of its iterations at a time, while the last such "
                        "chunk still lowered the objective by more than this fraction (0 = a fixed first pass)",
    "extend_max_factor": "most iterations an extended first pass (extend_tolerance) may take, as a multiple of "
                         "its planned iterations",
    "cold_start_factor": "first-pass iterations of a window with no previous window to start from (the first "
                         "one, or after a restart), as a multiple of iterations: it starts from the IK fit and a "
                         "default camera, not from a converged neighbour",
    "lr": "Adam learning rate of latents, initial state and shape",
    "camera_lr": "Adam learning rate of the camera rotations and centres",
    "focal_lr": "Adam learning rate of log unit focal",
    "lr_decay_fraction": "last share of every pass (first pass and each refinement) over which the learning rates "
                         "fall along a cosine to lr_final_factor times their value (0 = constant rates)",
    "lr_final_factor": "learning rates at the end of a pass, as a multiple of lr, camera_lr and focal_lr "
                       "(with lr_decay_fraction > 0)",
    "adam_beta2": "decay of Adam's running mean of squared gradients (its second moment): lower values let the "
                  "step size follow the current gradients instead of the first steps' larger ones",
    "w_rep": "weight of L_rep, robust reprojection (eq. 5.15)",
    "w_pose": "weight of L_P, local 3D pose (eq. 5.17, joint form), per m^2",
    "w_lifted_depth": "weight of the mid-hip's depth against the depth at which the detector's local 3D pose "
                      "reprojects onto its 2D keypoints at the current focal (robust, per frame): the local pose "
                      "has metric proportions, so this holds the person's distance where a body with folded, "
                      "unobserved spine and neck bones could come closer and shrink (0 = off)",
    "lifted_depth_robust": "scale of w_lifted_depth's Geman-McClure kernel on log(depth / lifted depth)",
    "w_shape": "weight of L_B, body shape (eq. 5.18)",
    "shape_from_local_pose": "L_B's target is the body shape the detector's local 3D pose implies (its bone and "
                             "trunk proportions over every frame so far, shape_target.py), and the first window starts "
                             "from it; off: the mean body",
    "w_prior": "weight of the latents' -log prior per latent dim",
    "w_skate": "weight of the contact foot velocity term, per (m/frame)^2",
    "w_step_plane": "weight of L_S, step planes (eq. 5.13), per m",
    "w_camera_smooth": "weight of the camera acceleration penalty",
    "w_root_smooth": "weight of the pelvis' acceleration in the world, per (m/frame^2)^2: the subject's "
                     "centre of mass moves smoothly, where a root fitted to noisy keypoints jitters (0 = off)",
    "root_smooth_vertical_robust_m": "Geman-McClure scale of the pelvis' vertical acceleration in the smoothness term, "
                                     "m/frame^2: jitter below it is smoothed as before, a real step's landing costs "
                                     "at most its square (0 = quadratic)",
    "root_smooth_vertical_factor": "share of w_root_smooth on the pelvis' vertical acceleration (0-1; 0 leaves "
                                   "steps up and down to the prior)",
    "upright_warm_factor": "share of w_upright in a warm window, whose kept frames already hold the tilt gauge "
                           "(0-1; 1 = the same weight in every window): a walker who really leans, e.g. stepping "
                           "onto an obstacle, is then not stood upright by turning the camera",
    "w_upright": "weight of the mean verticality of a body axis (upright_axis; fixes the world tilt gauge)",
    "upright_axis": "the body axis w_upright holds upright on average over a window: trunk (pelvis -> neck) or "
                    "ankles_neck (the ankles' midpoint -> neck)",
    "upright_lean_deg": "forward lean (deg) that w_upright gives the mean upright_axis (0 = vertical)",
    "w_focal_prior": "weight of odometry's self-calibrated focal (per squared std of log f), variants with odometry",
    "shape_bound": "largest |beta_k| the body shape may take (the shape space is N(0, I) over the training "
                   "subjects, whose |beta_k| reach 2.6); the weak L_B alone let a far, small person's "
                   "proportions run to |beta| 11 with a 6-cm trunk; 0 = unbounded",
    "w_overlap": "weight of continuity with the previous window on overlapping frames, per m^2",
    "w_overlap_orientation": "weight of the camera's orientation on the overlapping frames against the previous "
                             "window's, per squared Frobenius norm: odometry's chained rotations fix the camera's "
                             "turning only within a window, so without it each window may tilt the whole camera "
                             "path anew; 0 = off",
    "w_guess": "weight of the initial guess (IK fit) the first guess_iterations fit, per m^2",
    "w_support": "weight of the piecewise-flat ground term on the lagged support height (support_kernel); 0 = off "
                 "(the default: it flattened real steps)",
    "w_camera_level": "weight of the camera's vertical speed over support_lag_frames, per (m/s)^2: a handheld or "
                      "robot camera keeps its height (fixes the tilt gauge); 0 = off (drones, cranes)",
    "w_rotation_only_camera": "weight of the camera's squared speed (per (m/frame)^2) in windows where odometry saw no "
                              "parallax (rotation_only_min_fraction of the pairs homographies; variants with odometry)",
    "rotation_only_min_fraction": "share of a window's valid odometry pairs that must be homographies for the "
                                  "rotation-only camera prior (0-1)",
    "w_odometry_orientation": "weight of the camera's orientation relative to the window's first frame against "
                              "odometry's chained rotations, per squared Frobenius norm, in every pass (the "
                              "per-pair bias leaves slow pitch drift nearly free; variants with odometry); 0 = off",
    "w_ground_plane": "weight of the window's mean camera tilt against the ground plane odometry triangulates from "
                      "the scene (gm_msgs/GroundPlane: the up of the dominant level plane in each camera, at the "
                      "estimate's focal), per squared radian; variants with odometry; 0 = off (the default: the "
                      "posture prior alone sets the tilt)",
    "ground_plane_robust": "Geman-McClure scale of a frame's distance between the scene's up (turned into the "
                           "world by the estimated camera) and the vertical, about radians: frames well beyond it "
                           "hardly count in the window's mean",
    "ground_plane_axes": "what the ground-plane term holds: tilt (pitch and roll) or roll (only the sideways "
                         "tilt, which a wrong focal does not move; the pitch is left to w_upright)",
    "w_static_camera": "weight of the camera staying put over pairs odometry found static, per m^2 (variants with odometry)",
    "support_lag_frames": "lag of the support-height and camera-height differences, frames (about one step at 30 Hz)",
    "support_robust_m": "robust scale of the support-height difference, m (steps well above it cost a bounded "
                        "amount)",
    "support_kernel": "robust kernel of the support term: geman_mcclure or welsch (whose pull on a step well "
                      "above support_robust_m vanishes)",
    "w_ground_memory": "weight of the planted feet against the ground levels remembered from the frames already "
                       "emitted (estimator/ground_memory.py; a foot on new ground, e.g. a box, is left alone); "
                       "0 = off (nothing is remembered)",
    "ground_memory_s": "time constant over which remembered ground levels fade, s (a long walk on a gentle real "
                       "slope follows it)",
    "ground_memory_robust_m": "scale of a planted foot's height off its remembered level, m (of the Welsch kernel, "
                              "or the quadratic's curvature); levels closer than twice this are one, and a foot "
                              "farther than twice this from every level is on new ground",
    "ground_memory_start_iteration": "Adam iteration of a window from which the ground-memory term applies; "
                                     "which level each foot stands on, or none (new ground), is decided then "
                                     "from the estimate, once its steps have formed",
    "ground_memory_kernel": "kernel of a planted foot's height off its level: welsch (its pull fades beyond about "
                            "3 x ground_memory_robust_m) or quadratic (the same curvature at the level, and it "
                            "pulls back a foot that overshoots; feet on new ground are free either way)",
    "ground_memory_moves": "what the ground-memory pull moves: feet (the foot joints, so the legs may stretch or "
                           "bend) or root (the pelvis height, so the whole body comes down onto the level with "
                           "its pose unchanged by this term)",
    "guess_iterations": "iterations that also fit the initial guess (the latents start from its encoding)",
    "kinematic_contacts": "contacts for the skating term and L_S also from the estimate's slow feet, not only the cVAE head",
    "observed_contact_margin_mps": "observed_contacts holds a foot only where the two feet's backward speeds against "
                                   "the hips differ by at least this (m/s): in a turn or while standing the rule "
                                   "cannot tell the stance foot from the swing foot (0 = every frame)",
    "observed_contacts": "the skating term also holds still the stance foot the detections show (the foot moving "
                         "back against the hips, initialisation.stance_foot_by_hip_motion): the cVAE's contact head "
                         "rarely fires on the optimised motion, and its jittery feet are rarely slow enough to count",
    "robust_scale": "Geman-McClure scale of the reprojection residual, fraction of image height",
    "schedule": "bias schedule b_i: zero, constant (k) or linear (i * k) (5.5.2, table 5.2)",
    "bias_k": "k of the bias schedule (thesis default 20)",
    "bias_scale": "b_RANSAC = bias_scale * b_i: the cVAE side's loss scale for the odometry bias",
    "s_rt": "s_R/T, rotation vs translation weight in d_cVAE (eq. 5.22)",
    "max_refinements": "maximum odometry round trips per window",
    "converge_rotation_deg": "paths agree when the mean rotation difference per pair is below this, deg",
    "converge_translation_deg": "... and the mean translation direction difference is below this, deg",
    "odometry_timeout_s": "how long to wait for odometry's biased re-run before going on without it, s",
    "fixed_camera": "static camera with the extrinsic camera_pose (HuMoR's setting): camera not optimised",
    "camera_pose": "with fixed_camera: T_world_camera as x, y, z, qx, qy, qz, qw (world z up, metres)",
    "focal_px": "known focal length in px (from CameraInfo); 0 = estimate it (eq. 5.14)",
    "variant": "ablation variant (thesis table 5.1): " + ", ".join(VARIANTS),
    "fixed_ground": "HuMoR ground (no z-traversal); needs cVAE weights trained with --fixed-ground",
    "use_step_planes": "add L_S (step plane estimation, 5.4.2)",
    "step_plane_labels": "which consecutive contacts L_S holds on one plane: cvae (the step-plane head S, 5.4.2), "
                         "geometry (the estimate's own contact heights within the label tolerance), or both",
    "use_odometry": "fuse biased SIFT/RANSAC odometry (5.5)",
}
assert set(DESCRIPTIONS) == {f.name for f in fields(EstimatorConfig)}
