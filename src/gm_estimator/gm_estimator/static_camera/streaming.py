"""The static-camera regressor on a frame stream (the estimator node's mode ``static_unknown``; thesis 4.4).

The network of thesis 4.4.1 is one-shot: it regresses a whole sequence at once, and its global max-pooling
lets every frame see the whole sequence (that is where the camera view {pitch, roll, height, FoV} comes
from). :class:`StaticCameraSequence` turns it into an anytime stream estimator without ROS:

* **Buffer.** Frames (:class:`~gm_estimator.estimator.observations.FrameObservation`, as the node builds
  them) are buffered in frame-index order. Missing frame indices are filled with empty (undetected) frames
  so the sequence stays on the 30 fps grid the TCNN's taps assume; filled frames are never emitted. A gap
  of ``max_sequence_frames`` or more ends the sequence (everything buffered becomes final) and a new one
  starts.
* **Runs.** Every ``update_frames`` new frames the predictor runs one-shot on the whole buffer, and
  ``finish()`` runs it a last time. A run's estimates of the frames that no earlier run covered are
  emitted **provisional** (``final`` false): each received frame gets one provisional estimate, at most
  ``update_frames`` frames (plus one run) after it arrived.
* **Final estimates.** ``finish()`` (end of the stream) emits every buffered frame as final from the last
  run, so a sequence of at most ``max_sequence_frames`` frames gets exactly the thesis' one-shot result.
  Longer streams are bounded by a **horizon**: at a run, the oldest frames beyond the newest
  ``max_sequence_frames`` are emitted final from that run and dropped. A run also happens as soon as the
  buffer (filled frames included) reaches ``max_sequence_frames + update_frames`` frames, so between calls
  the buffer holds fewer than that many frames however long the stream, and every received frame comes out
  exactly once as final, in frame order.
* **World frame.** The regressor's world is fixed by the camera (:mod:`gm_estimator.static_camera`: ground
  z = 0, camera centre at (0, 0, camera height), optical axis along +y in the ground plane), so successive
  runs share one frame definition and their estimates need no alignment. The *estimated* view may still
  change from run to run (more frames pooled, or another horizon), so on long streams the camera pose
  and focal of final frames finalised by different runs can differ; each message carries the values of
  the run that produced it.
* **Frames without a person** come out like in the moving-camera path (``estimator.sliding``): with the
  sequence's camera, ``person_detected`` false, and a body interpolated between the nearest frames with a
  person (the regressor's own interpolation, ``StaticCameraEstimate.interpolated``). Frames before the
  first or after the last frame with a person in the run have no body (``has_body`` false, NaN body
  fields), and a run without any person (``NoDetectionsError``) emits frames without a body and with the
  camera of the sequence's latest run with a person (identity rotation, NaN centre and focal before any).

Emitted :class:`~gm_estimator.estimator.sliding.FrameEstimate` fields: ``window_id`` = the run number
(1-based, increasing over the stream, so "latest window wins" picks the newest provisional); ``iteration``
0 and ``converged`` false (there is no refinement loop to converge); joints, root (the pelvis) and camera
pose from the predictor in the ground-camera frame at the 1.72 m body scale; ``local_rot`` and ``beta``
derived from the joints (:mod:`.articulation`: swing-only rotations, twist inherited from the parent);
``contact`` NaN (not estimated, see :mod:`.articulation`); ``reprojection_px`` the confidence-weighted
mean pixel distance of the 33 BlazePose landmarks of the articulated body to the detections.

The predictor is any callable ``(keypoints_px (T, 33, 2) px, confidence (T, 33), image_width,
image_height) -> StaticCameraEstimate`` raising ``NoDetectionsError`` when no frame has a person;
:func:`static_unknown_predictor` wraps the chapter 4 network, and a known-camera (chapter 3) model with the
same signature plugs in unchanged.
"""
from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Callable, Optional

import numpy as np
import torch

from ..body.keypoints import blazepose_from_skeleton
from ..body.skeleton import DEFAULT_HEIGHT_M, SkeletonModel
from ..body.topology import NUM_JOINTS
from ..estimator.camera import project
from ..estimator.observations import FrameObservation
from ..estimator.sliding import FrameEstimate
from .articulation import articulate
from .inference import NoDetectionsError, StaticCameraEstimate, load_static_camera_regressor, predict

log = logging.getLogger("gm_estimator.static_camera.streaming")

Predictor = Callable[[np.ndarray, np.ndarray, int, int], StaticCameraEstimate]
"""(keypoints_px (T, 33, 2) px, confidence (T, 33) in [0, 1], image_width, image_height) -> estimate of T frames."""

DEFAULT_UPDATE_FRAMES = 30
"""1 s at the nominal 30 fps: a provisional estimate at most 1 s (+ one run) after its frame, inside the 2 s
live-latency target, while a run per second costs about a tenth of a core even at the full horizon (a run
over 1800 frames took 0.09-0.11 s on one core of the loaded 2-core machine, 0.13 s at finish)."""
DEFAULT_MAX_SEQUENCE_FRAMES = 1800
"""60 s at 30 fps: the length of the sequences the shipped regressor was validated and evaluated on
(weights/MODEL_CARD.md, evaluation sequences >= 60 s); longer windows pool more frames into the camera view
but are not evaluated. At ~2 KB of keypoints per frame the buffer stays below 4 MB."""
WARM_UP_FRAMES = 2
"""Frames of the rest-pose sequence :meth:`StaticCameraSequence.warm_up` articulates (any small number)."""
MAX_FRAMES_LIMIT = 108_000
"""Upper end of the parameter ranges: one hour at 30 fps."""


@dataclass(frozen=True)
class StaticModeConfig:
    """Parameters of the static-camera stream estimator (ROS parameters of mode ``static_unknown``)."""

    update_frames: int = DEFAULT_UPDATE_FRAMES
    max_sequence_frames: int = DEFAULT_MAX_SEQUENCE_FRAMES

    def __post_init__(self):
        if not 1 <= int(self.update_frames) <= MAX_FRAMES_LIMIT:
            raise ValueError(f"update_frames must be in [1, {MAX_FRAMES_LIMIT}], got {self.update_frames}")
        if not 1 <= int(self.max_sequence_frames) <= MAX_FRAMES_LIMIT:
            raise ValueError(f"max_sequence_frames must be in [1, {MAX_FRAMES_LIMIT}], got {self.max_sequence_frames}")


DESCRIPTIONS = {
    "update_frames": "static modes: run the regressor on the buffered sequence every this many new frames and "
                     "publish the new frames' provisional (non-final) estimates",
    "max_sequence_frames": "static modes: horizon of the one-shot regression, frames; at a run, frames older "
                           "than the newest this many are published final and dropped (bounds memory); a "
                           "stream of at most this many frames is regressed in one shot at its end",
}
RANGES = {"update_frames": (1, MAX_FRAMES_LIMIT), "max_sequence_frames": (1, MAX_FRAMES_LIMIT)}
PARAMETERS = tuple(f.name for f in fields(StaticModeConfig))


@dataclass
class RunReport:
    """One predictor run (for logs and diagnostics). ``reason``: "update", "finish", "gap" or "image_size"
    (the last two end a sequence); ``finalised`` frames emitted final, ``provisional`` emitted non-final;
    camera values NaN when ``error`` says the run had no person."""

    run_id: int
    frames: int
    detected_frames: int
    finalised: int
    provisional: int
    seconds: float
    reason: str
    vfov_deg: float = float("nan")
    focal_px: float = float("nan")
    pitch_deg: float = float("nan")
    roll_deg: float = float("nan")
    camera_height_m: float = float("nan")
    error: str = ""


@dataclass
class _Buffered:
    frame: FrameObservation
    filled: bool  # an index gap filled with an empty frame: given to the predictor, never emitted


@dataclass
class _Camera:
    R_wc: np.ndarray
    centre: np.ndarray
    focal_px: float


def static_unknown_predictor(weights: str | Path | None = None) -> tuple[Predictor, str]:
    """The chapter 4 network as a :data:`Predictor`, and a label for it (the weights file's stem, e.g.
    ``static_camera``; it becomes the messages' ``variant``). ``weights`` None = the shipped weights."""
    model = load_static_camera_regressor(weights)
    label = Path(weights).stem if weights else "static_camera"

    def run(keypoints_px, confidence, image_width, image_height):
        return predict(model, keypoints_px, confidence, image_width, image_height)

    return run, label


class StaticCameraSequence:
    """Anytime one-shot regression of a static-camera stream (rules in the module docstring).

    ``emit(FrameEstimate)`` receives every estimate (provisional and final) in the order produced;
    ``on_run(RunReport)`` one report per predictor run. Not thread-safe: one caller feeds it.
    """

    def __init__(self, predictor: Predictor, config: StaticModeConfig = StaticModeConfig(),
                 emit: Optional[Callable[[FrameEstimate], None]] = None,
                 on_run: Optional[Callable[[RunReport], None]] = None,
                 skeleton: Optional[SkeletonModel] = None):
        self.predictor = predictor
        self.config = config
        self.emit = emit or (lambda e: None)
        self.on_run = on_run or (lambda r: None)
        self.skeleton = skeleton if skeleton is not None else SkeletonModel()
        self.buffer: list[_Buffered] = []
        self.covered = 0          # buffer[:covered] already have a provisional (or final) estimate
        self.new_frames = 0       # received frames since the last run
        self.run_id = 0
        self.camera: Optional[_Camera] = None  # of this sequence's latest run with a person
        self.restart = True       # the next emitted frame starts a new sequence (a new world frame)
        self.reports: list[RunReport] = []
        self.max_buffered = 0     # the largest buffer length between calls (tests: memory stays bounded)

    def warm_up(self) -> None:
        """Run the shape fit once on the rest pose: torch loads its optimiser stack (~1 s) at the first
        L-BFGS, which would otherwise delay the first run of a live stream by that much."""
        rest = self.skeleton.rest_joints(self.skeleton.zero_beta()).double().numpy()
        articulate(np.repeat(rest, WARM_UP_FRAMES, axis=0), np.ones(WARM_UP_FRAMES, bool), self.skeleton)

    # ------------------------------------------------------------------ input
    @property
    def buffered_frames(self) -> int:
        return len(self.buffer)

    def add_frame(self, frame: FrameObservation) -> None:
        """Append a frame (frame indices must increase; callers drop late or repeated ones)."""
        if self.buffer:
            last = self.buffer[-1].frame
            if frame.frame_index <= last.frame_index:
                raise ValueError(f"frame {frame.frame_index} after {last.frame_index}: frames must increase")
            if tuple(frame.image_size) != tuple(last.image_size):
                log.warning("image size changed from %s to %s at frame %d: the static-camera sequence ends and "
                            "a new one starts", last.image_size, frame.image_size, frame.frame_index)
                self._end_sequence("image_size")
            else:
                gap = int(frame.frame_index - last.frame_index - 1)
                if gap >= self.config.max_sequence_frames:
                    log.warning("%d frames missing before frame %d (max_sequence_frames %d): the static-camera "
                                "sequence ends and a new one starts", gap, frame.frame_index,
                                self.config.max_sequence_frames)
                    self._end_sequence("gap")
                elif gap > 0:
                    step = (frame.stamp_ns - last.stamp_ns) / (gap + 1)
                    for i in range(1, gap + 1):
                        self.buffer.append(_Buffered(FrameObservation.empty(
                            last.frame_index + i, int(last.stamp_ns + i * step), last.image_size), True))
        self.buffer.append(_Buffered(frame, False))
        self.new_frames += 1
        cfg = self.config
        if self.new_frames >= cfg.update_frames or len(self.buffer) >= cfg.max_sequence_frames + cfg.update_frames:
            self._run(max(0, len(self.buffer) - cfg.max_sequence_frames), "update")
        self.max_buffered = max(self.max_buffered, len(self.buffer))

    def finish(self) -> None:
        """End of the stream: a last run on the buffer, every buffered frame emitted final, buffer cleared."""
        self._end_sequence("finish")

    def finish_without_estimate(self) -> None:
        """After a predictor failure: emit every buffered frame final without a body (with the latest known
        camera) and start afresh, so no received frame is lost."""
        self.run_id += 1
        for b in self.buffer:
            if not b.filled:
                self.emit(self._no_body(b.frame, True))
        self._clear()

    # ------------------------------------------------------------------ internals
    def _end_sequence(self, reason: str) -> None:
        if self.buffer:
            self._run(len(self.buffer), reason)
        self._clear()

    def _clear(self) -> None:
        """Start a new sequence: its camera is estimated afresh (as ``estimator.sliding`` restarts)."""
        self.buffer.clear()
        self.covered = self.new_frames = 0
        self.restart = True
        self.camera = None

    def _run(self, n_final: int, reason: str) -> None:
        """Predict the whole buffer; emit buffer[:n_final] final, new frames provisional; drop the finals."""
        t0 = time.perf_counter()
        frames = [b.frame for b in self.buffer]
        T = len(frames)
        w, h = frames[0].image_size
        kp = np.stack([f.keypoints_px for f in frames])
        conf = np.stack([f.keypoint_conf for f in frames])
        detected = np.array([f.person_detected for f in frames])
        self.run_id += 1
        self.new_frames = 0
        error = ""
        try:
            est = self.predictor(kp, conf, int(w), int(h))
        except NoDetectionsError as exc:
            est, error = None, str(exc)
        rows = [i for i in range(T) if not self.buffer[i].filled and (i < n_final or i >= self.covered)]
        body = None
        if est is not None:
            _check_estimate(est, T)
            self.camera = _Camera(np.asarray(est.T_world_camera[:3, :3], np.float64),
                                  np.asarray(est.T_world_camera[:3, 3], np.float64), float(est.focal_px))
            body = self._bodies(est, kp, conf, np.asarray(rows, np.int64))
        out: list[FrameEstimate] = []  # built first: the buffer changes only once every estimate exists
        for k, i in enumerate(rows):
            fr, final = self.buffer[i].frame, i < n_final
            out.append(self._no_body(fr, final) if body is None or not body["has_body"][k]
                       else self._estimate(fr, body, k, final))
        del self.buffer[:n_final]
        self.covered = len(self.buffer)
        emitted_final = sum(e.final for e in out)
        emitted_prov = len(out) - emitted_final
        for e in out:
            self.emit(e)
        rep = RunReport(self.run_id, T, int(detected.sum()), emitted_final, emitted_prov,
                        time.perf_counter() - t0, reason, error=error)
        if est is not None:
            rep.vfov_deg, rep.focal_px = float(est.vfov_deg), float(est.focal_px)
            rep.pitch_deg, rep.roll_deg, rep.camera_height_m = (float(est.pitch_deg), float(est.roll_deg),
                                                                float(est.camera_height_m))
        self.reports.append(rep)
        self.on_run(rep)

    def _bodies(self, est: StaticCameraEstimate, kp: np.ndarray, conf: np.ndarray, rows: np.ndarray) -> dict:
        """Body arrays of a run's frames ``rows`` (R,) (the ones it emits; rotations cost ~20 us a frame):
        has_body (R,), joints (R, 24, 3), root (R, 3), local_rot (R, 24, 3, 3), beta (K,), reprojection (R,) px.
        The shape is fitted on every valid frame of the run."""
        valid = np.asarray(est.valid, bool)
        idx = np.flatnonzero(valid)
        has_body = (rows >= idx[0]) & (rows <= idx[-1])  # interpolated inside, none before the first / after the last
        art = articulate(est.joints, valid, self.skeleton, rows)
        dt = torch.float64
        J = torch.as_tensor(np.asarray(est.joints, np.float64)[rows])
        lm = blazepose_from_skeleton(J, torch.as_tensor(art.global_rot, dtype=dt), DEFAULT_HEIGHT_M)
        R = torch.as_tensor(self.camera.R_wc, dtype=dt).expand(len(rows), 3, 3)
        c = torch.as_tensor(self.camera.centre, dtype=dt).expand(len(rows), 3)
        uv, _ = project(lm, R, c, torch.tensor(self.camera.focal_px, dtype=dt),
                        (int(est.image_width), int(est.image_height)))
        px = np.linalg.norm(uv.numpy() - kp[rows], axis=-1)
        w = conf[rows]
        cs = w.sum(-1)
        reproj = np.where(cs > 0, (px * w).sum(-1) / np.maximum(cs, 1e-12), np.nan)
        return {"has_body": has_body, "joints": J.numpy(), "root": np.asarray(est.root, np.float64)[rows],
                "local_rot": art.local_rot, "beta": art.beta, "reprojection_px": reproj}

    def _estimate(self, fr: FrameObservation, body: dict, i: int, final: bool) -> FrameEstimate:
        cam = self.camera
        e = FrameEstimate(fr.frame_index, fr.stamp_ns, self.run_id, 0, False, final, fr.person_detected, True,
                          body["joints"][i], body["local_rot"][i], body["root"][i], body["beta"], cam.R_wc.copy(),
                          cam.centre.copy(), cam.focal_px, fr.image_size, np.full(2, np.nan),
                          float(body["reprojection_px"][i]), self.restart)
        self.restart = False
        return e

    def _no_body(self, fr: FrameObservation, final: bool) -> FrameEstimate:
        nan = float("nan")
        cam = self.camera
        R = cam.R_wc.copy() if cam is not None else np.eye(3)
        c = cam.centre.copy() if cam is not None else np.full(3, nan)
        f = cam.focal_px if cam is not None else nan
        e = FrameEstimate(fr.frame_index, fr.stamp_ns, self.run_id, 0, False, final, fr.person_detected, False,
                          np.full((NUM_JOINTS, 3), nan), np.full((NUM_JOINTS, 3, 3), nan), np.full(3, nan),
                          np.full(0, nan), R, c, f, fr.image_size, np.full(2, nan), nan, self.restart)
        self.restart = False
        return e


def _check_estimate(est: StaticCameraEstimate, T: int) -> None:
    """A predictor must return T frames: refuse anything else loudly (a plug-in model with a bug)."""
    shapes = {"joints": (T, NUM_JOINTS, 3), "root": (T, 3), "T_world_camera": (4, 4), "valid": (T,)}
    for name, shape in shapes.items():
        got = np.shape(getattr(est, name))
        if got != shape:
            raise ValueError(f"predictor returned {name} of shape {got}, expected {shape}")
    if not np.asarray(est.valid, bool).any():
        raise ValueError("predictor returned no valid frame without raising NoDetectionsError")
    if not (math.isfinite(float(est.focal_px)) and est.focal_px > 0):
        raise ValueError(f"predictor returned focal_px {est.focal_px}")


__all__ = ["StaticCameraSequence", "StaticModeConfig", "RunReport", "Predictor", "static_unknown_predictor",
           "DESCRIPTIONS", "RANGES", "PARAMETERS", "DEFAULT_UPDATE_FRAMES", "DEFAULT_MAX_SEQUENCE_FRAMES"]
