"""`gm-score`: score an estimate bag against a PFST-style ground-truth bag (thesis 5.6.1).

    gm-score --gt BAG --est BAG [--topic /estimator/global] [--json FILE] [--markdown FILE] [--plots DIR]

Ground truth (the bag written by gm-synth): /gt/body (gm_msgs/GroundTruthBody, frame_index,
24 world joints, root pose), /gt/camera_pose (geometry_msgs/PoseStamped, T_world_camera, matched
to a frame by its header stamp = the body's stamp), /camera/camera_info (the true K; vertical FoV).

Estimate (the bag gm-run records): /estimator/global (gm_msgs/GlobalEstimate). A frame may be
published several times while it is refined: per frame_index the message with final=True wins,
otherwise the one of the latest window, then the highest iteration, then the last received.
A bag without /estimator/global but with /odometry/delta (the `odometry` variant) is scored on
the camera path alone (the deltas chained by gm_eval.run.odometry_path); the subject, FoV and
MPJPE metrics are then NaN, with a note saying why.

Frames are matched by frame_index (metrics.match_by_frame_index). Printed: the four metrics
of 5.6.1 and per-frame counts (frames scored, frames without an estimate). --json and
--markdown write the same; --plots writes PNGs: a bird's-eye view of subject root and camera
paths (estimate after the metric's own alignment vs ground truth) and the error over time.

The scoring core (`score_run`) and the message collector (`RunCollector`) are pure python and
numpy; the evaluator node (gm_eval.evaluator_node) feeds the same collector from live topics.
Errors a user can cause (no such bag, a missing topic, a topic of the wrong type) are one line
``gm-score: error: ...`` and exit code 2.
"""
from __future__ import annotations

import argparse
import json
import math
import pathlib
import sys
from dataclasses import dataclass, field

import numpy as np

from gm_detect.bag import BagError, BagReader, ns_from_stamp
from gm_estimator.body.topology import NUM_JOINTS
from gm_estimator.geometry import vfov_from_focal
from gm_eval import metrics

ESTIMATE_TOPIC = "/estimator/global"
ODOMETRY_TOPIC = "/odometry/delta"
GT_BODY_TOPIC = "/gt/body"
GT_CAMERA_TOPIC = "/gt/camera_pose"
CAMERA_INFO_TOPIC = "/camera/camera_info"
GT_SCENE_TOPIC = "/gt/scene"

ESTIMATE_TYPE = "gm_msgs/msg/GlobalEstimate"
ODOMETRY_TYPE = "gm_msgs/msg/CameraDelta"
GT_TOPIC_TYPES = {
    GT_BODY_TOPIC: "gm_msgs/msg/GroundTruthBody",
    GT_CAMERA_TOPIC: "geometry_msgs/msg/PoseStamped",
    CAMERA_INFO_TOPIC: "sensor_msgs/msg/CameraInfo",
}
"""Topics a ground-truth bag must carry, with their types."""
GT_SCENE_TYPE = "std_msgs/msg/String"

ODOMETRY_VARIANT = "odometry"
CAMERA_ONLY_NOTE = ("camera path only: the estimate is visual odometry alone (no body, no focal "
                    "estimate), so subject error, FoV error and MPJPE are NaN")

METRIC_KEYS = ("subject_mean_position_error_mm", "camera_path_position_error_mm", "fov_error_deg",
               "root_relative_mpjpe_mm")
"""The four metrics of thesis 5.6.1, named as in gm_msgs/EvaluationReport."""

METRIC_LABELS = {
    "subject_mean_position_error_mm": ("subject mean position error", "mm"),
    "camera_path_position_error_mm": ("camera path position error", "mm"),
    "fov_error_deg": ("field-of-view error", "deg"),
    "root_relative_mpjpe_mm": ("root-relative MPJPE", "mm"),
}

COUNT_LABELS = {
    "frames_gt": "ground-truth frames",
    "frames_estimated": "estimated frames",
    "frames_scored": "frames scored (matched by frame_index)",
    "frames_without_estimate": "ground-truth frames without an estimate",
    "frames_estimate_without_gt": "estimated frames without ground truth",
    "frames_without_detection": "estimated frames without a detection",
}

JOINT_FLOATS = NUM_JOINTS * 3
"""Length of a flat joints array (24 joints x 3 coordinates)."""


class ScoreError(ValueError):
    """Inputs cannot be scored; the message is one line naming the bag and the problem."""


# --- the data scored -------------------------------------------------------------------------

@dataclass(frozen=True)
class GroundTruth:
    """Ground truth of one sequence, one row per frame, increasing frame_index.

    frame_index: (T,) int64, unique, increasing.
    root: (T, 3) pelvis positions (the messages' root_pose.position), metres, world z up.
    joints: (T, 24, 3) joints, metres, world z up (SMPL order, docs/CONVENTIONS.md).
    camera_centres: (T, 3) camera centres (translation of T_world_camera), metres; NaN rows
        where the frame had no camera pose.
    vfov_deg: (T,) true vertical FoV, degrees; NaN where no CameraInfo was known.
    sequence: name of the sequence (the bag's folder name).
    scene: the /gt/scene JSON of gm-synth (terrain, path, vfov_deg, seed, fps), {} if absent.
    """

    frame_index: np.ndarray
    root: np.ndarray
    joints: np.ndarray
    camera_centres: np.ndarray
    vfov_deg: np.ndarray
    sequence: str = ""
    scene: dict = field(default_factory=dict)

    @property
    def fps(self) -> float | None:
        fps = self.scene.get("fps")
        return float(fps) if isinstance(fps, (int, float)) and fps > 0 else None


@dataclass(frozen=True)
class Estimate:
    """An estimate of one sequence, one row per frame (refinements already resolved).

    frame_index: (N,) int64, unique, increasing.
    root: (N, 3) estimated pelvis positions (root_pose.position), metres, the estimate's world
        (z up); NaN if none.
    joints: (N, 24, 3) estimated joints, metres, the estimate's world; NaN if none.
    camera_centres: (N, 3) camera centres, metres (unit-free for odometry: one unknown scale).
    vfov_deg: (N,) estimated vertical FoV, degrees; NaN if none.
    camera_only: True for visual odometry alone: only the camera path can be scored.
    variant, detector: as published by the estimator ("odometry" for camera-only).
    frames_without_detection: frames whose estimate had person_detected = False.
    notes: remarks to carry into the score (e.g. how refinements were resolved).
    """

    frame_index: np.ndarray
    root: np.ndarray
    joints: np.ndarray
    camera_centres: np.ndarray
    vfov_deg: np.ndarray
    camera_only: bool = False
    variant: str = ""
    detector: str = ""
    frames_without_detection: int = 0
    notes: tuple[str, ...] = ()


@dataclass(frozen=True)
class ScoreResult:
    """Scores of one estimate against its ground truth (thesis 5.6.1). NaN where a metric does not apply.

    Metrics (named as gm_msgs/EvaluationReport): subject_mean_position_error_mm (root path,
    limited Procrustes: yaw + one scale + translation), camera_path_position_error_mm (full
    similarity), fov_error_deg (|vertical FoV estimate - truth|), root_relative_mpjpe_mm.
    Counts: frames_gt (ground-truth frames), frames_estimated (estimate rows),
    frames_scored (matched by frame_index), frames_without_estimate (ground-truth frames with
    no estimate), frames_estimate_without_gt, frames_without_detection, fov_frames_used.
    Per matched frame (K = frames_scored, increasing frame index): frame_index (K,),
    gt_root (K, 3) and gt_camera (K, 3) metres; subject / camera (metrics.AlignmentResult) and
    mpjpe (metrics.MpjpeResult) hold the aligned estimates and per-frame errors, or None where
    the metric could not be computed (see notes).
    """

    sequence: str
    variant: str
    detector: str
    camera_only: bool
    subject_mean_position_error_mm: float
    camera_path_position_error_mm: float
    fov_error_deg: float
    root_relative_mpjpe_mm: float
    frames_gt: int
    frames_estimated: int
    frames_scored: int
    frames_without_estimate: int
    frames_estimate_without_gt: int
    frames_without_detection: int
    fov_frames_used: int
    notes: tuple[str, ...]
    frame_index: np.ndarray
    gt_root: np.ndarray
    gt_camera: np.ndarray
    subject: metrics.AlignmentResult | None = None
    camera: metrics.AlignmentResult | None = None
    mpjpe: metrics.MpjpeResult | None = None
    fps: float | None = None

    def metric_values(self) -> dict[str, float]:
        """The four metrics, keyed as METRIC_KEYS (NaN where not applicable)."""
        return {k: float(getattr(self, k)) for k in METRIC_KEYS}

    def counts(self) -> dict[str, int]:
        return {k: int(getattr(self, k)) for k in (
            "frames_gt", "frames_estimated", "frames_scored", "frames_without_estimate",
            "frames_estimate_without_gt", "frames_without_detection")}

    def extras(self) -> dict[str, float]:
        """Extra numbers for EvaluationReport.extra_names/extra_values (counts, fitted scales)."""
        out = {k: float(v) for k, v in self.counts().items() if k != "frames_scored"}
        out["camera_only"] = float(self.camera_only)
        out.update({f"frames_used_{k}": float(v) for k, v in _frames_used(self).items()})
        out["subject_scale"] = self.subject.scale if self.subject else math.nan
        out["camera_scale"] = self.camera.scale if self.camera else math.nan
        return out

    def summary(self) -> dict:
        """JSON-ready dict (NaN written as null) of metrics, counts, scales and notes."""
        out = {"sequence": self.sequence, "variant": self.variant, "detector": self.detector,
               "camera_only": self.camera_only}
        out.update({k: _json_float(v) for k, v in self.metric_values().items()})
        out.update(self.counts())
        out["frames_used"] = _frames_used(self)
        out["subject_scale"] = _json_float(self.subject.scale if self.subject else math.nan)
        out["camera_scale"] = _json_float(self.camera.scale if self.camera else math.nan)
        out["notes"] = list(self.notes)
        return out


def _json_float(x: float):
    x = float(x)
    return x if math.isfinite(x) else None


def _json_list(a) -> list:
    return [_json_float(v) for v in np.asarray(a, dtype=float).ravel()]


# --- scoring core ----------------------------------------------------------------------------

def _attempt(fn, notes: list[str], name: str, *args):
    """Call a metric; a degenerate input (ValueError) becomes None plus a note."""
    try:
        return fn(*args)
    except ValueError as exc:
        notes.append(f"{name}: not scored ({exc})")
        return None


def score_run(gt: GroundTruth, est: Estimate) -> ScoreResult:
    """Score `est` against `gt` with the four metrics of thesis 5.6.1 (gm_eval.metrics).

    Frames are matched by frame_index. A camera-only estimate (odometry) gets the camera path
    error alone. A metric whose input is degenerate (too few valid frames, a path without
    spread) is NaN with a note; this function raises nothing for such input, so a live
    evaluator can call it at any time.
    """
    notes = list(est.notes)
    ie, ig = metrics.match_by_frame_index(est.frame_index, gt.frame_index)
    k = len(ie)
    gt_root, gt_cam = gt.root[ig], gt.camera_centres[ig]
    subject = camera = mpjpe = None
    fov = math.nan
    fov_used = 0
    if k == 0:
        notes.append("no estimated frame matches a ground-truth frame by frame_index: nothing scored")
    else:
        camera = _attempt(metrics.camera_path_error, notes, "camera path error", est.camera_centres[ie], gt_cam)
    if est.camera_only:
        notes.append(CAMERA_ONLY_NOTE)
    elif k:
        subject = _attempt(metrics.subject_position_error, notes, "subject position error", est.root[ie], gt_root)
        # Root-relative joints are compared in the world frame the subject alignment found: an
        # estimate's world yaw is arbitrary (its first camera fixes it), and comparing joints across
        # unrelated yaws would measure that choice, not the pose. The MPJPE itself then fits one scale
        # and no rotation, as 5.6.1 says.
        joints = est.joints[ie]
        if subject is not None:
            joints = joints @ subject.rotation.T
        mpjpe = _attempt(metrics.root_relative_mpjpe, notes, "MPJPE", joints, gt.joints[ig])
        est_fov, gt_fov = est.vfov_deg[ie], gt.vfov_deg[ig]
        fov_used = int((np.isfinite(est_fov) & np.isfinite(gt_fov)).sum())
        fov = _attempt(metrics.fov_error, notes, "FoV error", est_fov, gt_fov)
        fov = math.nan if fov is None else fov
    return ScoreResult(
        sequence=gt.sequence, variant=est.variant, detector=est.detector, camera_only=est.camera_only,
        subject_mean_position_error_mm=subject.error_mm if subject else math.nan,
        camera_path_position_error_mm=camera.error_mm if camera else math.nan,
        fov_error_deg=float(fov),
        root_relative_mpjpe_mm=mpjpe.error_mm if mpjpe else math.nan,
        frames_gt=len(gt.frame_index), frames_estimated=len(est.frame_index), frames_scored=k,
        frames_without_estimate=len(gt.frame_index) - k, frames_estimate_without_gt=len(est.frame_index) - k,
        frames_without_detection=int(est.frames_without_detection), fov_frames_used=fov_used,
        notes=tuple(notes), frame_index=gt.frame_index[ig], gt_root=gt_root, gt_camera=gt_cam,
        subject=subject, camera=camera, mpjpe=mpjpe, fps=gt.fps)


# --- messages -> GroundTruth / Estimate ------------------------------------------------------

def _vec(p) -> np.ndarray:
    return np.array([p.x, p.y, p.z], dtype=float)


def _joints(flat) -> np.ndarray:
    a = np.asarray(flat, dtype=float).ravel()
    if a.size != JOINT_FLOATS:
        return np.full((NUM_JOINTS, 3), np.nan)
    return a.reshape(NUM_JOINTS, 3)


def _estimate_vfov(msg) -> float:
    """vfov_deg of a GlobalEstimate, or from focal_px and image_height when vfov_deg is unset."""
    v = float(msg.vfov_deg)
    if math.isfinite(v) and v > 0:
        return v
    f, h = float(msg.focal_px), int(msg.image_height)
    if math.isfinite(f) and f > 0 and h > 0:
        return vfov_from_focal(f, h)
    return math.nan


def estimate_rank(msg, arrival: int) -> tuple:
    """How a GlobalEstimate ranks among the messages of its frame (refinements): the highest is the
    frame's estimate. A final message first, then the latest window, then the highest iteration, then
    the last received (``arrival``: a count that grows with every message read). gm-score, the
    evaluator node and gm-report all select by this."""
    return bool(msg.final), int(msg.window_id), int(msg.iteration), int(arrival)


class RunCollector:
    """Collects ground-truth and estimate messages of one sequence, in any order.

    Works on rosbags dataclasses (bags) and rclpy messages (live topics) alike: it reads only
    fields both share. `ground_truth()` and `estimate()` build the arrays `score_run` takes.
    """

    def __init__(self, sequence: str = ""):
        self.sequence = sequence
        self.scene: dict = {}
        self._body: dict[int, tuple[int, np.ndarray, np.ndarray]] = {}  # frame -> (stamp ns, root, joints)
        self.duplicate_gt_frames = 0
        self._camera: dict[int, np.ndarray] = {}  # stamp ns -> camera centre (3,)
        self._vfov: dict[int, float] = {}  # stamp ns -> true vertical FoV, deg
        self._est: dict[int, tuple[tuple, tuple]] = {}  # frame -> (selection key, row)
        self._arrivals = 0
        self.estimate_messages = 0
        self._deltas: list = []

    # ground truth
    def add_gt_body(self, msg) -> None:
        """gm_msgs/GroundTruthBody: frame_index, header stamp, root_pose, 72 joints."""
        k = int(msg.frame_index)
        if k in self._body:
            self.duplicate_gt_frames += 1
        self._body[k] = (ns_from_stamp(msg.header.stamp), _vec(msg.root_pose.position), _joints(msg.joints))

    def add_gt_camera_pose(self, msg) -> None:
        """geometry_msgs/PoseStamped T_world_camera; its frame is the body with the same stamp."""
        self._camera[ns_from_stamp(msg.header.stamp)] = _vec(msg.pose.position)

    def add_camera_info(self, msg) -> None:
        """sensor_msgs/CameraInfo with the true K; valid from its stamp until the next one."""
        k = np.asarray(msg.k, dtype=float).reshape(3, 3)
        if int(msg.height) > 0 and k[1, 1] > 0:
            self._vfov[ns_from_stamp(msg.header.stamp)] = metrics.vfov_deg_from_K(k, int(msg.height))

    def add_scene(self, msg) -> None:
        """std_msgs/String with gm-synth's scene JSON (ignored when not JSON)."""
        try:
            data = json.loads(msg.data)
        except (TypeError, ValueError):
            return
        if isinstance(data, dict):
            self.scene = data

    # estimates
    def add_estimate(self, msg) -> None:
        """gm_msgs/GlobalEstimate. Per frame the best message wins: final, then the latest
        window, then the highest iteration, then the last received."""
        self._arrivals += 1
        self.estimate_messages += 1
        k = int(msg.frame_index)
        key = estimate_rank(msg, self._arrivals)
        old = self._est.get(k)
        if old is not None and old[0] > key:
            return
        has_body = len(msg.joints) > 0  # a frame published without a body has no root either
        root = _vec(msg.root_pose.position) if has_body else np.full(3, np.nan)
        row = (root, _joints(msg.joints), _vec(msg.camera_pose.position),
               _estimate_vfov(msg), str(msg.variant), str(msg.detector), bool(msg.person_detected))
        self._est[k] = (key, row)

    def add_delta(self, msg) -> None:
        """gm_msgs/CameraDelta of the unbiased odometry stream (camera-only scoring)."""
        self._deltas.append(msg)

    @property
    def has_ground_truth(self) -> bool:
        return bool(self._body)

    def ground_truth(self) -> GroundTruth:
        """GroundTruth of every body frame seen so far (camera pose and FoV matched by stamp)."""
        frames = np.array(sorted(self._body), dtype=np.int64)
        n = len(frames)
        root = np.full((n, 3), np.nan)
        joints = np.full((n, NUM_JOINTS, 3), np.nan)
        cams = np.full((n, 3), np.nan)
        stamps = np.zeros(n, dtype=np.int64)
        for i, f in enumerate(frames):
            stamps[i], root[i], joints[i] = self._body[int(f)]
            cam = self._camera.get(int(stamps[i]))
            if cam is not None:
                cams[i] = cam
        return GroundTruth(frames, root, joints, cams, self.true_vfov_at(stamps), sequence=self.sequence,
                           scene=dict(self.scene))

    def true_vfov_at(self, stamps_ns) -> np.ndarray:
        """(N,) true vertical FoV [deg] at stamps (N,) ns: each CameraInfo holds from its stamp until the
        next one; before the first, the first holds. NaN when no CameraInfo was seen."""
        stamps = np.asarray(stamps_ns, dtype=np.int64).reshape(-1)
        if not self._vfov:
            return np.full(len(stamps), np.nan)
        info_stamps = np.array(sorted(self._vfov), dtype=np.int64)
        info_values = np.array([self._vfov[s] for s in info_stamps])
        j = np.searchsorted(info_stamps, stamps, side="right") - 1
        return info_values[np.maximum(j, 0)]

    def estimate(self) -> Estimate:
        """The estimate so far: GlobalEstimates if any arrived, else the odometry path."""
        if not self._est and self._deltas:
            return self._odometry_estimate()
        frames = np.array(sorted(self._est), dtype=np.int64)
        rows = [self._est[int(f)][1] for f in frames]
        n = len(frames)
        root = np.array([r[0] for r in rows]).reshape(n, 3)
        joints = np.array([r[1] for r in rows]).reshape(n, NUM_JOINTS, 3)
        cams = np.array([r[2] for r in rows]).reshape(n, 3)
        vfov = np.array([r[3] for r in rows], dtype=float).reshape(n)
        variant = _joined(r[4] for r in rows)
        detector = _joined(r[5] for r in rows)
        notes = ()
        if self.estimate_messages > n:
            notes = (f"{self.estimate_messages} estimate messages for {n} frames: refinements resolved "
                     "per frame (final, then latest window, then highest iteration, then last received)",)
        return Estimate(frames, root, joints, cams, vfov, camera_only=False, variant=variant, detector=detector,
                        frames_without_detection=sum(not r[6] for r in rows), notes=notes)

    def _odometry_estimate(self) -> Estimate:
        from gm_eval.run import odometry_path  # imports the graph runner; only needed here

        idx, centres = odometry_path(self._deltas)
        idx = np.asarray(idx, dtype=np.int64)
        order = np.argsort(idx, kind="stable")
        idx, centres = idx[order], centres[order]
        n = len(idx)
        nan3 = np.full((n, 3), np.nan)
        return Estimate(idx, nan3, np.full((n, NUM_JOINTS, 3), np.nan), centres, np.full(n, np.nan),
                        camera_only=True, variant=ODOMETRY_VARIANT, detector="")


def _joined(values) -> str:
    """The distinct non-empty strings in first-seen order, joined with '+' (normally just one)."""
    seen: list[str] = []
    for v in values:
        if v and v not in seen:
            seen.append(v)
    return "+".join(seen)


# --- bag loaders -----------------------------------------------------------------------------

def _check_type(path, topics: dict, topic: str, expected: str) -> None:
    got = topics[topic].msgtype
    if got != expected:
        raise ScoreError(f"{path}: topic {topic} has type {got}, expected {expected}")


def read_ground_truth(bag, *, strict: bool = True) -> RunCollector:
    """The ground-truth messages of a bag, collected (RunCollector). Raises ScoreError / BagError (one line).

    strict (gm-score): a PFST-style bag (gm-synth) with every topic of GT_TOPIC_TYPES, at least one body
    and no repeated frame index. Not strict (gm-report, on any input bag): whichever of those topics the
    bag has are read (none, e.g. a camera bag with CameraInfo alone, is not an error). Either way a
    topic of the wrong type is an error."""
    path = pathlib.Path(bag)
    col = RunCollector(sequence=path.name)
    with BagReader(path) as r:
        topics = r.topics()
        missing = [t for t in GT_TOPIC_TYPES if t not in topics]
        if missing and strict:
            raise ScoreError(f"{path}: not a ground-truth bag: missing topic(s) {', '.join(missing)} "
                             f"(bag has {', '.join(sorted(topics)) or 'none'})")
        wanted = [t for t in GT_TOPIC_TYPES if t in topics]
        for t in wanted:
            _check_type(path, topics, t, GT_TOPIC_TYPES[t])
        if GT_SCENE_TOPIC in topics and topics[GT_SCENE_TOPIC].msgtype == GT_SCENE_TYPE:
            wanted.append(GT_SCENE_TOPIC)
        handlers = {GT_BODY_TOPIC: col.add_gt_body, GT_CAMERA_TOPIC: col.add_gt_camera_pose,
                    CAMERA_INFO_TOPIC: col.add_camera_info, GT_SCENE_TOPIC: col.add_scene}
        if wanted:
            for topic, _, msg in r.messages(wanted):
                handlers[topic](msg)
    if strict and col.duplicate_gt_frames:
        raise ScoreError(f"{path}: {GT_BODY_TOPIC} repeats {col.duplicate_gt_frames} frame index(es): corrupt bag")
    if strict and not col.has_ground_truth:
        raise ScoreError(f"{path}: {GT_BODY_TOPIC} has no messages")
    return col


def load_ground_truth(bag) -> GroundTruth:
    """GroundTruth from a PFST-style bag (gm-synth). Raises ScoreError / BagError (one line)."""
    return read_ground_truth(bag).ground_truth()


def load_estimate(bag, topic: str = ESTIMATE_TOPIC) -> Estimate:
    """Estimate from a bag holding `topic` (GlobalEstimate) or else /odometry/delta (camera only)."""
    path = pathlib.Path(bag)
    col = RunCollector(sequence=path.name)
    with BagReader(path) as r:
        topics = r.topics()
        if topic in topics:
            _check_type(path, topics, topic, ESTIMATE_TYPE)
            use, add = topic, col.add_estimate
        elif ODOMETRY_TOPIC in topics:
            _check_type(path, topics, ODOMETRY_TOPIC, ODOMETRY_TYPE)
            use, add = ODOMETRY_TOPIC, col.add_delta
        else:
            raise ScoreError(f"{path}: no estimate: missing topic {topic} (and no {ODOMETRY_TOPIC} for a "
                             f"camera-only score; bag has {', '.join(sorted(topics)) or 'none'})")
        for _, _, msg in r.messages([use]):
            add(msg)
    est = col.estimate()
    if not len(est.frame_index):
        raise ScoreError(f"{path}: {use} has no messages")
    return est


# --- reports ---------------------------------------------------------------------------------

def _fmt(x: float, digits: int = 1) -> str:
    return f"{x:.{digits}f}" if math.isfinite(x) else "n/a"


def _frames_used(result: ScoreResult) -> dict[str, int]:
    return {"subject_mean_position_error_mm": result.subject.frames_used if result.subject else 0,
            "camera_path_position_error_mm": result.camera.frames_used if result.camera else 0,
            "fov_error_deg": result.fov_frames_used,
            "root_relative_mpjpe_mm": result.mpjpe.frames_used if result.mpjpe else 0}


def format_table(result: ScoreResult) -> str:
    """Plain-text table of the metrics and counts, for a terminal."""
    used = _frames_used(result)
    lines = [f"sequence {result.sequence or '?'}, variant {result.variant or '?'}"
             + (f", detector {result.detector}" if result.detector else ""),
             f"{'metric':<30} {'value':>10} {'unit':<4} {'frames used':>11}"]
    for k in METRIC_KEYS:
        label, unit = METRIC_LABELS[k]
        lines.append(f"{label:<30} {_fmt(getattr(result, k)):>10} {unit:<4} {used[k]:>11d}")
    lines.append(f"frames: {result.frames_gt} ground truth, {result.frames_estimated} estimated, "
                 f"{result.frames_scored} scored, {result.frames_without_estimate} without an estimate, "
                 f"{result.frames_without_detection} without a detection")
    lines += [f"note: {n}" for n in result.notes]
    return "\n".join(lines)


def format_markdown(result: ScoreResult) -> str:
    """Markdown report: metric table, frame counts, notes."""
    used = _frames_used(result)
    out = [f"# Score of {result.sequence or 'sequence'}", "",
           f"Variant `{result.variant or '?'}`" + (f", detector `{result.detector}`" if result.detector else "")
           + ". Metrics of thesis 5.6.1; frames matched by `frame_index`.", "",
           "| metric | value | unit | frames used |", "|---|---:|---|---:|"]
    for k in METRIC_KEYS:
        label, unit = METRIC_LABELS[k]
        out.append(f"| {label} | {_fmt(getattr(result, k))} | {unit} | {used[k]} |")
    out += ["", "| frames | count |", "|---|---:|"]
    out += [f"| {COUNT_LABELS[k]} | {v} |" for k, v in result.counts().items()]
    if result.notes:
        out += ["", "Notes:", ""] + [f"- {n}" for n in result.notes]
    return "\n".join(out) + "\n"


def result_json(result: ScoreResult) -> dict:
    """summary() plus per-frame errors (null where a frame has none)."""
    n = result.frames_scored
    nan = np.full(n, np.nan)
    return {**result.summary(), "per_frame": {
        "frame_index": [int(f) for f in result.frame_index],
        "subject_error_mm": _json_list(result.subject.per_frame_mm if result.subject else nan),
        "camera_error_mm": _json_list(result.camera.per_frame_mm if result.camera else nan),
        "mpjpe_mm": _json_list(result.mpjpe.per_frame_mm if result.mpjpe else nan),
    }}


BIRDS_EYE_PNG = "birds_eye.png"
ERROR_PNG = "error_over_time.png"
GT_STYLE = {"linestyle": "-"}
EST_STYLE = {"linestyle": "--"}
SUBJECT_COLOUR, CAMERA_COLOUR = "tab:blue", "tab:orange"


def write_plots(result: ScoreResult, out_dir) -> list[pathlib.Path]:
    """Bird's-eye view and error-over-time PNGs of `result` into `out_dir`; returns the paths.

    The estimates are drawn after the alignment of their metric (limited Procrustes for the
    subject root, full similarity for the camera), i.e. in the ground-truth world frame.
    """
    from gm_eval import plots

    out_dir = pathlib.Path(out_dir)
    tracks, styles = {}, {}

    def add(label, pts, colour, style):
        tracks[label] = pts
        styles[label] = {"color": colour, **style}

    add("subject root, ground truth", result.gt_root, SUBJECT_COLOUR, GT_STYLE)
    if result.subject is not None:
        add("subject root, estimate (yaw + scale aligned)", result.subject.aligned, SUBJECT_COLOUR, EST_STYLE)
    add("camera, ground truth", result.gt_camera, CAMERA_COLOUR, GT_STYLE)
    if result.camera is not None:
        add("camera, estimate (similarity aligned)", result.camera.aligned, CAMERA_COLOUR, EST_STYLE)
    title = f"{result.sequence} / {result.variant}: bird's-eye view (dot: first frame)"
    written = [plots.plot_birds_eye(out_dir / BIRDS_EYE_PNG, tracks, title=title, styles=styles)]
    n = result.frames_scored
    nan = np.full(n, np.nan)
    series = {"subject position error (limited Procrustes)": result.subject.per_frame_mm if result.subject else nan,
              "camera position error (similarity)": result.camera.per_frame_mm if result.camera else nan}
    written.append(plots.plot_error_over_time(
        out_dir / ERROR_PNG, result.frame_index, series, fps=result.fps,
        title=f"{result.sequence} / {result.variant}: per-frame position error after alignment"))
    return written


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="gm-score", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--gt", required=True, help="ground-truth bag (gm-synth)")
    ap.add_argument("--est", required=True, help="estimate bag (gm-run output)")
    ap.add_argument("--topic", default=ESTIMATE_TOPIC, help="GlobalEstimate topic in the estimate bag")
    ap.add_argument("--json", help="write the scores (and per-frame errors) as JSON here")
    ap.add_argument("--markdown", help="write a Markdown report here")
    ap.add_argument("--plots", help="write PNG plots into this folder")
    args = ap.parse_args(argv)
    try:
        result = score_run(load_ground_truth(args.gt), load_estimate(args.est, args.topic))
        print(format_table(result))
        if args.json:
            pathlib.Path(args.json).parent.mkdir(parents=True, exist_ok=True)
            pathlib.Path(args.json).write_text(json.dumps(result_json(result), indent=2) + "\n")
        if args.markdown:
            pathlib.Path(args.markdown).parent.mkdir(parents=True, exist_ok=True)
            pathlib.Path(args.markdown).write_text(format_markdown(result))
        if args.plots:
            for p in write_plots(result, args.plots):
                print(f"wrote {p}")
    except (ScoreError, BagError) as exc:
        print(f"gm-score: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"gm-score: error: cannot write output ({exc.strerror}: {exc.filename})", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
