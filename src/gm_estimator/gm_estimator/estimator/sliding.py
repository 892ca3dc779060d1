"""Sliding-window driver of the moving-camera estimator (thesis 5.4.3 windows + 5.5.2 refinement).

Frames arrive one by one (``add_frame``), unbiased odometry deltas too (``add_delta``). When a
window of ``window_frames`` frames is complete it is initialised (warm-started from the previous
window's estimate at the shared frame), optimised, refined against odometry with the bias schedule,
and its first ``stride_frames`` frames are emitted as final ``FrameEstimate``s. The overlap with the
next window is blended linearly (weights ramp from the old window to the new one) so outputs are
continuous across windows. Memory is bounded: only the current window's frames, the previous
window's estimate and the deltas of those frames are kept. ``finish`` flushes the rest.

The odometry round trip is a callable (``request_biased``), so the same driver runs inside the ROS
node (publish a BiasTarget, wait for the CameraDeltaArray) and offline (call VisualOdometry).
Without one (or with ``use_odometry`` off) it runs cVAE-only and says so in ``status``.
"""
from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from typing import Callable, Optional, Sequence

import numpy as np
import torch

from ..body.rotations import project_to_rotation
from ..body.topology import FOOT_JOINTS
from ..cvae.model import MotionCVAE
from . import losses as L
from .config import EstimatorConfig
from .ground_memory import GroundMemory
from .observations import FrameObservation, OdometryDelta, WindowObservations, unit_or_none
from .refinement import BiasSchedule, path_agreement
from .shape_target import ShapeTarget
from .window import WindowOdometry, WindowOptimizer, WindowResult

MIN_DETECTED_FRAMES = 5
"""A window with fewer frames with a person is not optimised: its frames are emitted without a body
and the next window starts afresh (a new world frame; ``FrameEstimate.restart`` marks it)."""

log = logging.getLogger("gm_estimator.sliding")


@dataclass
class BiasRequest:
    """What the estimator sends to odometry (gm_msgs/BiasTarget)."""

    window_id: int
    iteration: int
    bias_weight: float
    focal_px: float
    frame_indices: np.ndarray
    stamps_ns: np.ndarray
    R_wc: np.ndarray     # (M, 3, 3)
    centre: np.ndarray   # (M, 3)


@dataclass
class FrameEstimate:
    """Output for one frame. joints (24, 3) m world; local_rot (24, 3, 3); root_trans (3,); R_wc (3, 3),
    centre (3,) T_world_camera; contact (2,) probabilities. Body fields are NaN when ``has_body`` is False."""

    frame_index: int
    stamp_ns: int
    window_id: int
    iteration: int
    converged: bool
    final: bool
    person_detected: bool
    has_body: bool
    joints: np.ndarray
    local_rot: np.ndarray
    root_trans: np.ndarray
    beta: np.ndarray
    R_wc: np.ndarray
    centre: np.ndarray
    focal_px: float
    image_size: tuple[int, int]
    contact: np.ndarray
    reprojection_px: float
    restart: bool = False


@dataclass
class WindowReport:
    """What happened in one window (for logs and diagnostics)."""

    window_id: int
    frames: int
    iterations: int
    seconds: float
    refinements: int
    converged: bool
    odometry: str          # "used", "timeout", "off", "unavailable"
    losses: dict = field(default_factory=dict)
    rotation_agreement_deg: float = float("nan")
    translation_agreement_deg: float = float("nan")
    guess_miss_m: float = float("nan")  # RMS distance of the initial latents' chain from the initial guess
    long_first_pass: bool = False  # a cold window, or a warm one whose encoding lost its guess (lost_guess_m)


EXTEND_CHUNK_FRACTION = 1.0 / 6.0
"""Length of one extension of a first pass (``extend_tolerance``), as a fraction of its iterations (40 of 240)."""
FOCAL_PRIOR_MAX_REL_STD = 0.5
FOCAL_PRIOR_MIN_PAIRS = 5
WEAK_FOCAL_PRIOR_MIN_PAIRS = 2
"""From this many frame pairs (and below FOCAL_PRIOR_MIN_PAIRS) a self-calibration is a *weak* prior: on short
clips (CMU 07's 2-4 s walks at 115 deg) odometry's first estimates rest on 2-4 pairs, are often right (116.4
against a true 115 deg), and without them the focal stays at initial_vfov_deg (80 deg, 34 deg off)."""
WEAK_FOCAL_PRIOR_MIN_REL_STD = 0.15
"""A weak prior's relative std is at least this: with under BOOTSTRAP_MIN_PAIRS pairs odometry's own std has
no bootstrap behind it, so it is not trusted below 15 %."""


def focal_prior_rel_std(focal_px: float, rel_std: float, pairs_used: int) -> Optional[float]:
    """The relative std with which an odometry focal self-calibration enters the estimator as a prior
    (its weight is 1 / rel_std^2), or None when it is not worth one: not finite, hopelessly uncertain, or
    from fewer than WEAK_FOCAL_PRIOR_MIN_PAIRS pairs. Below FOCAL_PRIOR_MIN_PAIRS the std is raised to
    WEAK_FOCAL_PRIOR_MIN_REL_STD (a weak prior, :func:`is_weak_focal_prior`)."""
    if not (math.isfinite(focal_px) and focal_px > 0 and math.isfinite(rel_std) and rel_std <= FOCAL_PRIOR_MAX_REL_STD):
        return None
    if int(pairs_used) >= FOCAL_PRIOR_MIN_PAIRS:
        return float(rel_std)
    if int(pairs_used) >= WEAK_FOCAL_PRIOR_MIN_PAIRS:
        return max(float(rel_std), WEAK_FOCAL_PRIOR_MIN_REL_STD)
    return None


def is_weak_focal_prior(pairs_used: int) -> bool:
    """A usable self-calibration from fewer than FOCAL_PRIOR_MIN_PAIRS pairs: it does not end a cold window's
    wait for a better one, and never replaces a prior from enough pairs."""
    return int(pairs_used) < FOCAL_PRIOR_MIN_PAIRS


def focal_usable_as_prior(focal_px: float, rel_std: float, pairs_used: int) -> bool:
    """Whether an odometry focal self-calibration is worth a prior, weak or not (:func:`focal_prior_rel_std`)."""
    return focal_prior_rel_std(focal_px, rel_std, pairs_used) is not None


RequestFn = Callable[[BiasRequest], Optional[Sequence[OdometryDelta]]]


class SlidingWindowEstimator:
    def __init__(self, model: MotionCVAE, config: EstimatorConfig, request_biased: Optional[RequestFn] = None,
                 emit: Optional[Callable[[FrameEstimate], None]] = None,
                 on_window: Optional[Callable[[WindowReport], None]] = None,
                 emit_first_pass: Optional[Callable[[FrameEstimate], None]] = None):
        self.config = config
        # Anytime output (live mode): called after a window's first optimisation pass, before the odometry
        # refinement, with a non-final estimate of each of its frames that is not final yet.
        self.emit_first_pass = emit_first_pass
        self.optimizer = WindowOptimizer(model, config)
        self.schedule = BiasSchedule(config.schedule, config.bias_k)
        self.request_biased = request_biased
        self.emit = emit or (lambda f: None)
        self.on_window = on_window or (lambda r: None)
        self.frames: list[FrameObservation] = []
        self.deltas: dict[tuple[int, int], OdometryDelta] = {}
        # frame index -> (the ground's up in that camera (3,), focal px odometry formed it with; 0 = unknown)
        self.ground_ups: dict[int, tuple[np.ndarray, float]] = {}
        self.prev: Optional[WindowResult] = None
        self.prev_start = 0         # index into self.frames of prev's frame 0 (after trimming)
        self.prev_meta = (0, False)  # refinement iteration and converged flag of prev
        self.pending_from = 0       # first index in self.frames not yet emitted as final
        self.window_id = 0
        self.restart = True
        self.reports: list[WindowReport] = []
        self.focal_prior_weak = False  # the focal prior rests on too few pairs (set_focal_prior)
        self.ground_memory = GroundMemory(config.ground_memory_robust_m, config.ground_memory_s * config.fps)
        self.shape_target = ShapeTarget(self.optimizer.skeleton)

    def set_focal_prior(self, focal_px: float, rel_std: float, pairs_used: int = FOCAL_PRIOR_MIN_PAIRS) -> None:
        """Odometry's focal self-calibration from ``pairs_used`` frame pairs: the next windows start from it
        and keep near it (variants with odometry only; others ignore it, as they ignore odometry). Its std
        is :func:`focal_prior_rel_std`'s; one it rejects is ignored, and so is a weak one (too few pairs)
        once a prior from enough pairs is set."""
        sigma = focal_prior_rel_std(focal_px, rel_std, pairs_used)
        weak = is_weak_focal_prior(pairs_used)
        if not self.config.use_odometry or sigma is None:
            return
        if weak and self.optimizer.focal_prior is not None and not self.focal_prior_weak:
            return
        self.optimizer.focal_prior = (float(focal_px), sigma)
        self.focal_prior_weak = weak

    def set_config(self, config: EstimatorConfig) -> None:
        """Adopt a changed configuration (e.g. a focal length that became known) for the next windows."""
        self.config = config
        self.optimizer.config = config
        self.ground_memory.configure(config.ground_memory_robust_m, config.ground_memory_s * config.fps)

    # ------------------------------------------------------------------ input
    def add_frame(self, frame: FrameObservation) -> None:
        """Append a frame (frame indices must increase; callers drop late or repeated ones)."""
        if self.frames and frame.frame_index <= self.frames[-1].frame_index:
            raise ValueError(f"frame {frame.frame_index} after {self.frames[-1].frame_index}: frames must increase")
        self.frames.append(frame)
        if frame.person_detected:
            self.shape_target.add(frame.local3d, frame.local3d_conf)
        while self._window_ready():
            self._run_window(self._window_start(), self.config.window_frames)

    def _window_ready(self) -> bool:
        """A full window is buffered; a cold one (no previous window) also waits, for at most
        ``cold_focal_wait_frames`` more frames, for odometry's focal self-calibration, because the focal it
        starts from sets the depth, hence the walking speed, that the optimisation keeps."""
        buffered = len(self.frames) - self._window_start()
        cfg = self.config
        if buffered < cfg.window_frames:
            return False
        waits = (self.prev is None and cfg.use_odometry and cfg.focal_px <= 0
                 and (self.optimizer.focal_prior is None or self.focal_prior_weak))
        return not waits or buffered >= cfg.window_frames + cfg.cold_focal_wait_frames

    def add_delta(self, delta: OdometryDelta) -> None:
        """Unbiased odometry delta (iteration 0) for a frame pair."""
        self.deltas[(int(delta.frame_a), int(delta.frame_b))] = delta

    def add_ground_up(self, frame_index: int, up, focal_px: float = 0.0) -> None:
        """Odometry's measurement of the ground's up in one frame's camera: (3,) unit, optical frame
        (gm_msgs/GroundPlane), formed with focal_px (0 = unknown). Non-finite or zero vectors are ignored."""
        u = unit_or_none(up)
        if u is not None:
            self.ground_ups[int(frame_index)] = (u, float(focal_px) if np.isfinite(focal_px) and focal_px > 0 else 0.0)

    def finish(self) -> None:
        """Optimise what is left (a shorter last window) and emit every remaining frame as final."""
        start = self._window_start()
        n = len(self.frames) - start
        if self.prev is not None and n <= self.prev.joints.shape[0] - (start - self.prev_start):
            # everything left is covered by the previous window: emit its tail
            self._emit_range(self.pending_from, len(self.frames), None, start)
        elif n >= 2:
            self._run_window(start, n, last=True)
        else:
            if self.prev is None:  # frames no window will reach: their own (unoptimised) window id, never
                self.window_id += 1  # 0, which marks the node's provisional estimates
            self._emit_range(self.pending_from, len(self.frames), None, start)
        self.frames.clear()
        self.deltas.clear()
        self.ground_ups.clear()
        self.shape_target.reset()  # the next input may show another person
        self.prev = None
        self.pending_from = self.prev_start = 0

    def finish_without_estimate(self) -> None:
        """After a failure: emit every pending frame without a body and start afresh (never loses frames)."""
        self.prev = None
        self.prev_meta = (0, False)
        self.restart = True
        self.window_id += 1  # an unoptimised window of its own (window id 0 marks provisional estimates)
        self._emit_range(self.pending_from, len(self.frames), None, self.pending_from)
        self.frames.clear()
        self.deltas.clear()
        self.ground_ups.clear()
        self.pending_from = self.prev_start = 0

    # ------------------------------------------------------------------ internals
    def _window_start(self) -> int:
        if self.prev is None:
            return self.pending_from
        return self.prev_start + self.config.stride_frames

    def _odometry(self, obs: WindowObservations) -> Optional[WindowOdometry]:
        if not self.config.use_odometry:
            return None
        return WindowOdometry.from_deltas(obs.frame_indices, list(self.deltas.values()), self.ground_ups)

    def _run_window(self, start: int, length: int, last: bool = False) -> None:
        cfg = self.config
        frames = self.frames[start:start + length]
        obs = WindowObservations.stack(frames)
        self.window_id += 1
        if int(obs.detected.sum()) < MIN_DETECTED_FRAMES:
            log.warning("window %d: only %d of %d frames with a person; not optimised, estimation restarts",
                        self.window_id, int(obs.detected.sum()), length)
            self._emit_range(self.pending_from, start + (length if last else cfg.stride_frames), None, start)
            self.prev = None
            self.prev_meta = (0, False)
            self.restart = True
            self._trim(start + (length if last else cfg.stride_frames))
            return
        odo = self._odometry(obs)
        prev, offset = (self.prev, start - self.prev_start) if self.prev is not None else (None, 0)
        if prev is None:  # a cold window starts a new world: the ground remembered in the old one does not apply
            self.ground_memory.clear()
        levels = self.ground_memory.heights() if cfg.w_ground_memory > 0 else None
        self.optimizer.shape_target = self.shape_target.beta() if cfg.shape_from_local_pose else None
        state = self.optimizer.initialise(obs, odo, prev, offset, ground_levels=levels)
        # A cold window starts from the IK fit and a default camera, not from a converged neighbour; a warm one whose
        # latents' chain runs far off its guess (a fast step down, mocap mo4) starts no better.
        lost = cfg.lost_guess_m > 0 and state.guess_miss_m > cfg.lost_guess_m
        long_pass = prev is None or lost
        first_pass = round(cfg.cold_start_factor * cfg.iterations) if long_pass else cfg.iterations
        result = self._first_pass(state, first_pass, odo)
        if self.emit_first_pass is not None:
            for idx in range(max(self.pending_from, start), start + length):
                e = self._frame_estimate(self.frames[idx], self._sample(result, idx - start), 0, False)
                e.final = False
                self.emit_first_pass(e)
        iteration, converged, status = 0, False, "off"
        agreement = None
        if cfg.use_odometry:
            status = "unavailable" if self.request_biased is None else "used"
            if self.request_biased is not None:
                for i in range(1, cfg.max_refinements + 1):
                    b = self.schedule.weight(i)
                    answer = self.request_biased(BiasRequest(
                        self.window_id, i, b, result.focal_px, obs.frame_indices.copy(), obs.stamps_ns.copy(),
                        result.R_wc.numpy().astype(np.float64), result.centre.numpy().astype(np.float64)))
                    if answer is None:
                        status = "timeout"
                        log.warning("window %d iteration %d: no biased odometry answer; going on cVAE-only",
                                    self.window_id, i)
                        break
                    odo_i = WindowOdometry.from_deltas(obs.frame_indices, list(answer), self.ground_ups)
                    result = self.optimizer.optimise(state, cfg.refine_iterations, odo_i, cfg.bias_scale * b)
                    iteration = i
                    agreement = path_agreement(result.R_wc, result.centre, odo_i)
                    if agreement.within(cfg.converge_rotation_deg, cfg.converge_translation_deg):
                        converged = True
                        break
        rep = WindowReport(self.window_id, length, result.iterations, result.seconds, iteration, converged, status,
                           result.losses,
                           agreement.rotation_deg if agreement else float("nan"),
                           agreement.translation_deg if agreement else float("nan"), state.guess_miss_m, long_pass)
        self.reports.append(rep)
        self.on_window(rep)
        end_final = start + (length if last else cfg.stride_frames)
        if cfg.w_ground_memory > 0:  # only the memory term reads it
            self._remember_ground(result, self.pending_from - start, end_final - start)
        self._emit_range(self.pending_from, end_final, (result, start, iteration, converged), start)
        self.prev, self.prev_start = result, start
        self.prev_meta = (iteration, converged)
        self.restart = False
        self._trim(end_final)

    def _first_pass(self, state, iterations: int, odo) -> WindowResult:
        """The window's first optimisation pass: ``iterations`` Adam steps, then (``extend_tolerance`` > 0) more
        chunks of EXTEND_CHUNK_FRACTION x iterations while the last chunk still lowered the objective by more than
        that fraction, up to ``extend_max_factor`` x iterations in all."""
        cfg = self.config
        chunk = max(1, round(EXTEND_CHUNK_FRACTION * iterations))
        if cfg.extend_tolerance <= 0 or iterations <= chunk:
            return self.optimizer.optimise(state, iterations, odo, 0.0)
        before = self.optimizer.optimise(state, iterations - chunk, odo, 0.0).losses["total"]
        result = self.optimizer.optimise(state, chunk, odo, 0.0)
        done, most = iterations, round(cfg.extend_max_factor * iterations)
        while done + chunk <= most and before - result.losses["total"] > cfg.extend_tolerance * abs(before):
            before = result.losses["total"]
            result = self.optimizer.optimise(state, chunk, odo, 0.0)
            done += chunk
        return result

    def _remember_ground(self, result: WindowResult, first: int, end: int) -> None:
        """The planted feet of the result's frames [first, end) (those emitted as final) into the ground memory."""
        first = max(first, 0)
        if end <= first:
            return
        contact = L.contact_weights(result.joints, result.contact_prob, self.config.fps, self.config.kinematic_contacts)
        feet_z = result.joints[:, list(FOOT_JOINTS), 2]
        self.ground_memory.remember(feet_z[first:end].numpy(), contact[first:end].numpy())

    def _trim(self, keep_from_emitted: int) -> None:
        """Drop frames (and their deltas) that no later window needs."""
        self.pending_from = keep_from_emitted
        drop = min(self.pending_from, self.prev_start if self.prev is not None else self.pending_from)
        if drop <= 0:
            return
        cutoff = self.frames[drop].frame_index if drop < len(self.frames) else None
        del self.frames[:drop]
        self.pending_from -= drop
        self.prev_start -= drop
        if cutoff is None:
            self.deltas.clear()
            self.ground_ups.clear()
        else:
            self.deltas = {k: d for k, d in self.deltas.items() if k[1] >= cutoff}
            self.ground_ups = {k: u for k, u in self.ground_ups.items() if k >= cutoff}

    def _emit_range(self, lo: int, hi: int, current, cur_start: int) -> None:
        """Emit frames [lo, hi) as final, blending the previous window's estimate into ``current``'s."""
        for idx in range(lo, min(hi, len(self.frames))):
            fr = self.frames[idx]
            old = self._sample(self.prev, idx - self.prev_start) if self.prev is not None else None
            new = self._sample(current[0], idx - cur_start) if current is not None else None
            if old is not None and new is not None:
                n_ov = self.prev.joints.shape[0] - (cur_start - self.prev_start)
                a = (idx - cur_start + 1) / (n_ov + 1)
                body = _blend(old, new, a)
            else:
                body = new if new is not None else old
            it, conv = (current[2], current[3]) if current is not None else self.prev_meta
            self.emit(self._frame_estimate(fr, body, it, conv))
            self.restart = False

    @staticmethod
    def _sample(res: Optional[WindowResult], k: int) -> Optional[dict]:
        if res is None or not 0 <= k < res.joints.shape[0]:
            return None
        return {"joints": res.joints[k].numpy(), "local_rot": res.local_rot[k].numpy(),
                "root_trans": res.root_trans[k].numpy(), "R_wc": res.R_wc[k].numpy(), "centre": res.centre[k].numpy(),
                "focal_px": res.focal_px, "contact": res.contact_prob[k].numpy(),
                "reprojection_px": float(res.reprojection_px[k]), "beta": res.beta.numpy()}

    def _frame_estimate(self, fr: FrameObservation, body: Optional[dict], iteration: int, converged: bool) -> FrameEstimate:
        nan3 = np.full(3, np.nan)
        if body is None:
            last = self.prev
            R = last.R_wc[-1].numpy() if last is not None else np.eye(3)
            c = last.centre[-1].numpy() if last is not None else nan3
            f = last.focal_px if last is not None else float("nan")
            return FrameEstimate(fr.frame_index, fr.stamp_ns, self.window_id, iteration, False, True,
                                 fr.person_detected, False, np.full((24, 3), np.nan), np.full((24, 3, 3), np.nan),
                                 nan3, np.full(0, np.nan), R, c, f, fr.image_size, np.full(2, np.nan), float("nan"),
                                 self.restart)
        return FrameEstimate(fr.frame_index, fr.stamp_ns, self.window_id, iteration, converged, True,
                             fr.person_detected, True, body["joints"], body["local_rot"], body["root_trans"],
                             body["beta"], body["R_wc"], body["centre"], body["focal_px"], fr.image_size,
                             body["contact"], body["reprojection_px"], self.restart)


def _blend(old: dict, new: dict, a: float) -> dict:
    """(1 - a) * old + a * new; rotations blended then projected back onto SO(3)."""
    out = {}
    for k in old:
        if k in ("local_rot", "R_wc"):
            m = torch.as_tensor((1 - a) * old[k] + a * new[k], dtype=torch.float64)
            out[k] = project_to_rotation(m).numpy().astype(np.float32)
        elif k == "reprojection_px":
            out[k] = new[k]
        else:
            out[k] = (1 - a) * np.asarray(old[k]) + a * np.asarray(new[k])
    return out
