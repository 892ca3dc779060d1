"""`gm-report`: see a run. Visual report of any output bag of `gm-run`.

    gm-report --run OUT [--bag IN] --out DIR [--stills N] [--no-video] [--no-progress]

Reads the run's `/estimator/global` stream (gm_msgs/GlobalEstimate: per frame the message gm-score
selects, `gm_eval.score.estimate_rank`: `final` set, else the latest window, else the highest
`iteration`, else the last received) and its `/detections/keypoints2d`. Writes into DIR:

* `overlay.mp4` (needs --bag): every input frame with the estimated body reprojected through the
  estimated camera (skeleton lines, orange) over the detector's 2D keypoints (cyan dots); frames
  without a person carry a red "no person detected" banner. OpenCV's `mp4v` encoder; when it is
  missing the video falls back to `overlay.avi` (MJPG), and without either it is skipped with a
  message;
* `still_NNNNN.png` (needs --bag): a few frames side by side, input | overlay;
* `birdseye.png` (`gm_eval.plots.plot_birds_eye`): the subject's root path and the camera path seen
  from above, with the camera's viewing direction; with ground truth in IN (/gt/body,
  /gt/camera_pose, read as gm-score reads them) the truth is drawn too and the estimate is aligned
  onto it (yaw + scale + translation fitted on the root path, thesis 5.6.1, applied to both
  estimated paths);
* `root_height.png`, `speed.png`, `fov.png` (focal length and vertical FoV of every refinement
  iteration), `reprojection_error.png`: plots over time; frames without a person are shaded red,
  frames without any estimate grey;
* `summary.json` and `summary.md`: duration, frames with a person, mean reprojection error,
  estimated FoV, subject path length and mean speed, the plausibility measures of
  `gm_eval.plausibility`, and with ground truth the four metrics of `gm_eval.metrics`.

The numbers run over every estimated frame, including the held/interpolated bodies of frames
without a person (they are part of the published motion); only the reprojection error is limited
to frames with a person. Frames with no estimate at all are gaps (NaN) that no measure bridges.
The path length and speed are horizontal (xy).

Without --bag the image outputs (video, stills) are skipped, and the summary says so. Errors a
user can cause (missing bag, a run without /estimator/global, ...) print one line and exit 2.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from gm_detect.bag import BagError, BagReader, ns_from_stamp
from gm_estimator.body.topology import NUM_JOINTS, PARENTS
from gm_estimator.geometry import pose_to_matrix, quat_to_matrix
from gm_eval import metrics, plausibility as plaus, score

PROG = "gm-report"
ESTIMATE_TOPIC = "/estimator/global"
KEYPOINTS_TOPIC = "/detections/keypoints2d"
IMAGE_TOPIC = "/camera/image/compressed"
RAW_IMAGE_TOPIC = "/camera/image"
CAMERA_INFO_TOPIC = score.CAMERA_INFO_TOPIC
GT_BODY_TOPIC = score.GT_BODY_TOPIC
GT_CAMERA_TOPIC = score.GT_CAMERA_TOPIC

NS_PER_S = 1_000_000_000
QUAT_SIZE = 4
FEET = 2  # foot_contact: (left_foot, right_foot)

VIDEO_FILE = "overlay.mp4"
VIDEO_FOURCC = "mp4v"
FALLBACK_VIDEO_FILE = "overlay.avi"
FALLBACK_FOURCC = "MJPG"
STILL_PATTERN = "still_{:05d}.png"
STILL_GLOB = "still_*.png"
BIRDSEYE_FILE = "birdseye.png"
ROOT_HEIGHT_FILE = "root_height.png"
SPEED_FILE = "speed.png"
FOV_FILE = "fov.png"
REPROJECTION_FILE = "reprojection_error.png"
SUMMARY_JSON = "summary.json"
SUMMARY_MD = "summary.md"

DEFAULT_STILLS = 4
KEYPOINT_MIN_CONFIDENCE = 0.3
"""Detector keypoints below this confidence are not drawn."""
SPEED_SMOOTHING_S = 0.5
"""Window [s] of the moving average drawn over the per-frame walking speed."""
CAMERA_ARROW_PERIOD_S = 1.0
"""One viewing-direction arrow per this many seconds on the bird's-eye plot."""
CAMERA_ARROW_FRACTION = 0.06
"""Arrow length as a fraction of the bird's-eye plot's extent."""
PLOT_DPI = 110
MAX_GRID_PER_ESTIMATE = 100
"""The dense frame grid may hold at most this many frames per estimated frame (a guard against a
corrupt frame_index turning into a huge allocation)."""
MIN_POSITIVE_DEPTH_M = 1e-3
"""Points closer than this in front of the camera are not projected."""

# Drawing (BGR colours; sizes relative to the image height).
ESTIMATE_BGR = (0, 140, 255)     # orange
DETECTOR_BGR = (255, 220, 0)     # cyan
NO_PERSON_BGR = (0, 0, 255)      # red
TEXT_BGR = (255, 255, 255)
TEXT_BAND_KEEP = 0.35            # brightness kept under a line of text (a dark band for contrast)
LINE_PX_PER_HEIGHT = 1.0 / 320   # line thickness per image-height pixel
FONT_SCALE_PER_HEIGHT = 1.0 / 1400
MIN_FONT_SCALE = 0.3
TEXT_LINE_SPACING = 1.5          # line pitch in multiples of the text height

# Plot colours (matplotlib).
EST_COLOUR = "tab:orange"
GT_COLOUR = "tab:blue"
CAM_COLOUR = "tab:green"
GT_CAM_COLOUR = "tab:purple"
NO_PERSON_COLOUR = "red"
NO_ESTIMATE_COLOUR = "grey"
SHADE_ALPHA = 0.15


class ReportError(RuntimeError):
    """The report cannot be made; the message is one line naming the problem."""


# =========================================================================== loading
@dataclass
class RunEstimates:
    """The selected GlobalEstimate per frame, on a dense frame grid from the first to the last
    estimated frame index (N rows). Rows without any estimate have ``present`` False and NaN
    values. World z up, metres.

    frame_index (N,) int; present, person, final (N,) bool; stamp_ns (N,) int (-1 absent);
    iteration (N,) int (-1 absent); joints (N, 24, 3) m; local_rot (N, 24, 3, 3); root (N, 3) m;
    root_rot (N, 3, 3); beta (N, K); camera (N, 4, 4) T_world_camera; focal_px, vfov_deg,
    reprojection_px (N,); image_size (N, 2) (width, height) px; foot_contact (N, 2) probability
    (NaN when not published). history: every message received, in order, as arrays
    ``frame_index``, ``iteration``, ``final``, ``focal_px``, ``vfov_deg``. keypoints: frame_index ->
    (uv (33, 2) px, confidence (33,), (width, height)) of the detector, for frames with a person.
    """

    frame_index: np.ndarray
    present: np.ndarray
    person: np.ndarray
    final: np.ndarray
    stamp_ns: np.ndarray
    iteration: np.ndarray
    joints: np.ndarray
    local_rot: np.ndarray
    root: np.ndarray
    root_rot: np.ndarray
    beta: np.ndarray
    camera: np.ndarray
    focal_px: np.ndarray
    vfov_deg: np.ndarray
    reprojection_px: np.ndarray
    image_size: np.ndarray
    foot_contact: np.ndarray
    fps: float
    messages: int
    history: dict = field(default_factory=dict)
    keypoints: dict = field(default_factory=dict)
    keypoint_frames: int = 0
    detector: str = ""
    variant: str = ""
    mode: str = ""
    known_intrinsics: bool = False

    @property
    def num_frames(self) -> int:
        return int(len(self.frame_index))

    @property
    def camera_centres(self) -> np.ndarray:
        """(N, 3) m."""
        return self.camera[:, :3, 3]

    @property
    def camera_rotations(self) -> np.ndarray:
        """(N, 3, 3) world-from-camera."""
        return self.camera[:, :3, :3]

    @property
    def time_s(self) -> np.ndarray:
        """(N,) seconds since the first estimated frame (frame index / fps)."""
        return (self.frame_index - self.frame_index[0]) / self.fps


def _vec(values, size: int) -> np.ndarray:
    """A message array as float64 of exactly ``size`` values, else NaN (missing/empty field)."""
    a = np.asarray(values, dtype=np.float64).reshape(-1)
    return a if a.size == size else np.full(size, np.nan)


def estimate_fps(frame_index, stamp_ns, default: float = plaus.NOMINAL_FPS) -> float:
    """Frame rate [Hz] from frame indices (N,) and their stamps [ns] (N,); -1 stamps are ignored.

    Median over consecutive estimated frames of (frame step / time step); ``default`` when the
    stamps do not define it (one frame, all stamps equal)."""
    f = np.asarray(frame_index, dtype=np.int64)
    s = np.asarray(stamp_ns, dtype=np.int64)  # integer: epoch nanoseconds exceed float64's 53 bits
    ok = s >= 0
    f, s = f[ok], s[ok]
    if len(f) < 2:
        return default
    df, ds = np.diff(f).astype(np.float64), np.diff(s).astype(np.float64) / NS_PER_S
    good = (df > 0) & (ds > 0)
    if not good.any():
        return default
    return float(np.median(df[good] / ds[good]))


def load_run(path) -> RunEstimates:
    """Read a run bag: per frame_index the GlobalEstimate gm-score selects (score.estimate_rank: ``final``
    set, else the latest window, else the highest ``iteration``, else the last received); every
    message also goes into ``history``. Fields a message leaves empty (e.g. no body on a frame without
    a person) become NaN.
    Raises BagError (unreadable bag) or ReportError (no estimates)."""
    with BagReader(path) as r:
        topics = r.topics()
        if ESTIMATE_TOPIC not in topics:
            raise ReportError(f"{path}: no {ESTIMATE_TOPIC} topic (bag has {', '.join(sorted(topics)) or 'none'}); "
                              "record a run with the estimator (gm-run with a cVAE variant)")
        wanted = [ESTIMATE_TOPIC] + ([KEYPOINTS_TOPIC] if KEYPOINTS_TOPIC in topics else [])
        best: dict[int, tuple] = {}
        hist = {"frame_index": [], "iteration": [], "final": [], "focal_px": [], "vfov_deg": []}
        kps: dict[int, tuple] = {}
        kp_frames = set()
        order = 0
        last = None
        for topic, _, msg in r.messages(wanted):
            if topic == KEYPOINTS_TOPIC:
                fi = int(msg.frame_index)
                kp_frames.add(fi)
                if msg.person_detected and len(msg.u) == len(msg.v) == len(msg.confidence) > 0:
                    uv = np.stack([np.asarray(msg.u, float), np.asarray(msg.v, float)], -1)
                    kps[fi] = (uv, np.asarray(msg.confidence, float), (int(msg.image_width), int(msg.image_height)),
                               list(msg.names))
                else:
                    kps.pop(fi, None)
                continue
            fi = int(msg.frame_index)
            order += 1
            last = msg
            for k, v in (("frame_index", fi), ("iteration", int(msg.iteration)), ("final", bool(msg.final)),
                         ("focal_px", float(msg.focal_px)), ("vfov_deg", float(msg.vfov_deg))):
                hist[k].append(v)
            key = score.estimate_rank(msg, order)
            if fi not in best or key > best[fi][0]:
                best[fi] = (key, msg)
    if not best:
        raise ReportError(f"{path}: {ESTIMATE_TOPIC} has no messages")
    span = max(best) - min(best) + 1
    if span > MAX_GRID_PER_ESTIMATE * len(best):
        raise ReportError(f"{path}: frame indices {min(best)}..{max(best)} span {span} frames for only {len(best)} "
                          "estimated frames; the frame_index field looks corrupt")
    frames = np.arange(min(best), max(best) + 1, dtype=np.int64)
    n = len(frames)
    k_beta = max(len(m.beta) for _, m in best.values())
    nan = np.nan
    out = dict(
        present=np.zeros(n, bool), person=np.zeros(n, bool), final=np.zeros(n, bool),
        stamp_ns=np.full(n, -1, np.int64), iteration=np.full(n, -1, np.int64),
        joints=np.full((n, NUM_JOINTS, 3), nan), local_rot=np.full((n, NUM_JOINTS, 3, 3), nan),
        root=np.full((n, 3), nan), root_rot=np.full((n, 3, 3), nan), beta=np.full((n, k_beta), nan),
        camera=np.full((n, 4, 4), nan), focal_px=np.full(n, nan), vfov_deg=np.full(n, nan),
        reprojection_px=np.full(n, nan), image_size=np.zeros((n, 2), np.int64), foot_contact=np.full((n, FEET), nan))
    for fi, (_, m) in best.items():
        i = fi - int(frames[0])
        out["present"][i] = True
        out["person"][i] = bool(m.person_detected)
        out["final"][i] = bool(m.final)
        out["stamp_ns"][i] = ns_from_stamp(m.header.stamp)
        out["iteration"][i] = int(m.iteration)
        out["joints"][i] = _vec(m.joints, NUM_JOINTS * 3).reshape(NUM_JOINTS, 3)
        q = _vec(m.local_rotations, NUM_JOINTS * QUAT_SIZE).reshape(NUM_JOINTS, QUAT_SIZE)
        if np.isfinite(q).all() and (np.linalg.norm(q, axis=1) > 0).all():
            out["local_rot"][i] = quat_to_matrix(q)
        out["beta"][i] = _vec(m.beta, k_beta)
        root = pose_to_matrix(m.root_pose)
        out["root"][i], out["root_rot"][i] = root[:3, 3], root[:3, :3]
        out["camera"][i] = pose_to_matrix(m.camera_pose)
        out["focal_px"][i] = float(m.focal_px)
        out["vfov_deg"][i] = float(m.vfov_deg)
        out["reprojection_px"][i] = float(m.reprojection_error_px)
        out["image_size"][i] = (int(m.image_width), int(m.image_height))
        out["foot_contact"][i] = _vec(m.foot_contact, FEET)
    fps = estimate_fps(frames[out["present"]], out["stamp_ns"][out["present"]])
    return RunEstimates(frame_index=frames, fps=fps, messages=order,
                        history={k: np.asarray(v) for k, v in hist.items()}, keypoints=kps,
                        keypoint_frames=len(kp_frames), detector=str(last.detector), variant=str(last.variant),
                        mode=str(last.mode), known_intrinsics=bool(last.known_intrinsics), **out)


@dataclass
class GroundTruth:
    """Ground truth of the input bag on the run's frame grid (N rows; NaN where unknown).

    root (N, 3) m, joints (N, 24, 3) m (from /gt/body by frame_index); camera_centres (N, 3) m
    (from /gt/camera_pose); vfov_deg (N,) (from /camera/camera_info K). has_*: which were found."""

    root: np.ndarray
    joints: np.ndarray
    camera_centres: np.ndarray
    vfov_deg: np.ndarray
    has_body: bool
    has_camera: bool
    has_vfov: bool

    @property
    def any(self) -> bool:
        return self.has_body or self.has_camera or self.has_vfov


def _row_lookup(run: RunEstimates):
    """(stamp ns -> row, frame index -> row) for matching input-bag messages to the grid."""
    by_stamp = {int(s): i for i, s in enumerate(run.stamp_ns) if s >= 0}
    first = int(run.frame_index[0])
    return by_stamp, (lambda k: k - first if 0 <= k - first < run.num_frames else None)


def load_ground_truth(bag, run: RunEstimates) -> GroundTruth:
    """/gt/body, /gt/camera_pose and /camera/camera_info of the input bag, on the run's grid.

    Read and matched as gm-score does (score.read_ground_truth, not strict: the topics the bag has):
    /gt/body by its frame_index; /gt/camera_pose by the body's stamp; the true FoV from the CameraInfo
    holding at the body's stamp. A bag without /gt/body (e.g. a camera bag with CameraInfo alone) gives
    the FoV of the CameraInfo holding at each estimate's stamp. Raises ReportError for a topic of the
    wrong type."""
    with BagReader(bag) as r:
        topics = r.topics()
    try:
        col = score.read_ground_truth(bag, strict=False)
    except score.ScoreError as exc:
        raise ReportError(str(exc)) from None
    n = run.num_frames
    root, joints = np.full((n, 3), np.nan), np.full((n, NUM_JOINTS, 3), np.nan)
    cams, vfov = np.full((n, 3), np.nan), np.full(n, np.nan)
    truth = col.ground_truth()
    if len(truth.frame_index):
        rows = truth.frame_index - int(run.frame_index[0])
        on_grid = (rows >= 0) & (rows < n)
        i = rows[on_grid]
        root[i], joints[i] = truth.root[on_grid], truth.joints[on_grid]
        cams[i], vfov[i] = truth.camera_centres[on_grid], truth.vfov_deg[on_grid]
    else:
        vfov = col.true_vfov_at(run.stamp_ns)
    return GroundTruth(root, joints, cams, vfov, GT_BODY_TOPIC in topics, GT_CAMERA_TOPIC in topics,
                       CAMERA_INFO_TOPIC in topics)


# =========================================================================== numbers
def _finite_or_none(x):
    if isinstance(x, dict):
        return {k: _finite_or_none(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_finite_or_none(v) for v in x]
    if isinstance(x, (np.floating, float)):
        return float(x) if math.isfinite(float(x)) else None
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    return x


def frame_ranges(frames) -> str:
    """[3, 4, 5, 9] -> "3-5, 9"; "" for none."""
    f = sorted(int(x) for x in frames)
    if not f:
        return ""
    parts, start, prev = [], f[0], f[0]
    for x in f[1:] + [None]:
        if x is not None and x == prev + 1:
            prev = x
            continue
        parts.append(str(start) if start == prev else f"{start}-{prev}")
        if x is not None:
            start = prev = x
    return ", ".join(parts)


def duration_s(run: RunEstimates) -> float:
    """Seconds from the first to the last estimated frame: their image stamps, or the frame
    count at the run's fps when stamps are missing or equal."""
    s = run.stamp_ns[run.present & (run.stamp_ns >= 0)]
    if len(s) >= 2 and s.max() > s.min():
        return float((s.max() - s.min()) / NS_PER_S)
    return float((run.frame_index[-1] - run.frame_index[0]) / run.fps)


def ground_truth_metrics(run: RunEstimates, gt: GroundTruth) -> dict:
    """The four metrics of thesis 5.6.1 (gm_eval.metrics) on the frames both have; a metric that
    cannot be computed is None with a note."""
    out: dict = {"notes": []}
    rows = np.nonzero(run.present)[0]
    out["frames_matched"] = int(np.isfinite(gt.root[rows]).all(axis=1).sum()) if gt.has_body else 0

    def attempt(name, fn):
        try:
            out[name] = fn()
        except ValueError as exc:
            out[name] = None
            out["notes"].append(f"{name}: {exc}")

    if gt.has_body:
        attempt("subject_position_error_mm", lambda: metrics.subject_position_error(run.root[rows], gt.root[rows]).error_mm)
        attempt("root_relative_mpjpe_mm", lambda: metrics.root_relative_mpjpe(run.joints[rows], gt.joints[rows]).error_mm)
    if gt.has_camera:
        attempt("camera_path_position_error_mm",
                lambda: metrics.camera_path_error(run.camera_centres[rows], gt.camera_centres[rows]).error_mm)
    if gt.has_vfov:
        attempt("fov_error_deg", lambda: metrics.fov_error(run.vfov_deg[rows], gt.vfov_deg[rows]))
        out["true_vfov_deg"] = float(np.nanmedian(gt.vfov_deg)) if np.isfinite(gt.vfov_deg).any() else None
    return out


def summarize(run: RunEstimates, gt: GroundTruth | None = None) -> dict:
    """Every number of the report (plain floats; NaN where undefined)."""
    rows = run.present
    no_person = run.frame_index[rows & ~run.person]
    missing = run.frame_index[~rows]
    dur = duration_s(run)
    length = plaus.path_length(run.root)
    reproj = run.reprojection_px[rows & run.person]
    reproj = reproj[np.isfinite(reproj)]
    p = plaus.plausibility(run.joints, run.fps, run.camera_centres, run.camera_rotations, run.foot_contact)
    summary = {
        "frames": int(rows.sum()),
        "first_frame": int(run.frame_index[0]),
        "last_frame": int(run.frame_index[-1]),
        "frames_missing": int(len(missing)),
        "frames_missing_list": frame_ranges(missing),
        "messages": int(run.messages),
        "max_iteration": int(run.history["iteration"].max()) if run.messages else 0,
        "fps": float(run.fps),
        "duration_s": dur,
        "frames_with_person": int((rows & run.person).sum()),
        "frames_without_person": int(len(no_person)),
        "frames_without_person_list": frame_ranges(no_person),
        "mean_reprojection_error_px": float(reproj.mean()) if reproj.size else float("nan"),
        "estimated_vfov_deg": float(np.nanmedian(run.vfov_deg[rows])) if np.isfinite(run.vfov_deg[rows]).any() else float("nan"),
        "estimated_focal_px": float(np.nanmedian(run.focal_px[rows])) if np.isfinite(run.focal_px[rows]).any() else float("nan"),
        "known_intrinsics": bool(run.known_intrinsics),
        "subject_path_length_m": length,
        "mean_speed_m_s": length / dur if dur > 0 else float("nan"),
        "camera_path_length_m": plaus.path_length(run.camera_centres),
        "detector": run.detector, "variant": run.variant, "mode": run.mode,
        "keypoint_messages": int(run.keypoint_frames),
        "plausibility": p.to_dict(),
    }
    if gt is not None and gt.any:
        summary["ground_truth"] = ground_truth_metrics(run, gt)
    return summary


# =========================================================================== drawing
def project(points, T_world_camera, focal_px: float, width: float, height: float):
    """World points (J, 3) -> pixels (J, 2) and a (J,) mask of points in front of the camera.

    Pinhole with square pixels and the principal point at the image centre (CONVENTIONS.md):
    p_cam = R^T (p - c); u = f x / z + W / 2; v = f y / z + H / 2."""
    P = np.asarray(points, dtype=np.float64)
    R, c = T_world_camera[:3, :3], T_world_camera[:3, 3]
    pc = (P - c) @ R
    z = pc[:, 2]
    ok = np.isfinite(pc).all(axis=1) & (z > MIN_POSITIVE_DEPTH_M) & np.isfinite(focal_px)
    zs = np.where(ok, z, 1.0)
    uv = np.stack([focal_px * pc[:, 0] / zs + 0.5 * width, focal_px * pc[:, 1] / zs + 0.5 * height], -1)
    return uv, ok


def _text(img, lines, colour=TEXT_BGR) -> None:
    """Lines of text at the top left of ``img`` (in place), each on a darkened band; an item is a
    string (drawn in ``colour``) or a (string, BGR colour) pair."""
    h = img.shape[0]
    scale = max(MIN_FONT_SCALE, h * FONT_SCALE_PER_HEIGHT)
    thick = max(1, int(round(2 * scale)))
    (_, th), base = cv2.getTextSize("Ag", cv2.FONT_HERSHEY_SIMPLEX, scale, thick)
    pitch = int(th * TEXT_LINE_SPACING)
    x0, y = int(th * 0.5), pitch
    for item in lines:
        text, col = item if isinstance(item, tuple) else (item, colour)
        (tw, _), _ = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, scale, thick)
        top, bottom = max(0, y - pitch + base), min(h, y + base)
        band = img[top:bottom, :min(img.shape[1], x0 + tw + x0)]
        band[:] = (band * TEXT_BAND_KEEP).astype(img.dtype)
        cv2.putText(img, text, (x0, y), cv2.FONT_HERSHEY_SIMPLEX, scale, col, thick, cv2.LINE_AA)
        y += pitch


def draw_overlay(img: np.ndarray, run: RunEstimates, row: int | None) -> np.ndarray:
    """A copy of BGR ``img`` with the estimate of grid row ``row`` (None: no estimate) drawn:
    skeleton lines of the reprojected joints, the detector's keypoints, a text header."""
    out = img.copy()
    h, w = out.shape[:2]
    thick = max(1, int(round(h * LINE_PX_PER_HEIGHT)))
    if row is None:
        _text(out, [("no estimate for this frame", NO_PERSON_BGR)])
        return out
    fi = int(run.frame_index[row])
    kp = run.keypoints.get(fi)
    if kp is not None:
        uv, conf, (kw, kh), _ = kp
        sx, sy = (w / kw if kw > 0 else 1.0), (h / kh if kh > 0 else 1.0)
        for (u, v), c in zip(uv, conf):
            if c >= KEYPOINT_MIN_CONFIDENCE and np.isfinite(u) and np.isfinite(v):
                cv2.circle(out, (int(round(u * sx)), int(round(v * sy))), thick + 1, DETECTOR_BGR, -1, cv2.LINE_AA)
    ew, eh = run.image_size[row]
    ew, eh = (ew, eh) if ew > 0 and eh > 0 else (w, h)
    if run.present[row] and np.isfinite(run.camera[row]).all():
        uv, ok = project(run.joints[row], run.camera[row], run.focal_px[row], ew, eh)
        uv = uv * np.array([w / ew, h / eh])
        for j in range(1, NUM_JOINTS):
            p = PARENTS[j]
            if ok[j] and ok[p]:
                cv2.line(out, tuple(int(round(x)) for x in uv[p]), tuple(int(round(x)) for x in uv[j]),
                         ESTIMATE_BGR, thick, cv2.LINE_AA)
    t = (fi - int(run.frame_index[0])) / run.fps
    lines = [f"frame {fi}  t={t:.2f} s", f"vfov {run.vfov_deg[row]:.1f} deg  iteration {run.iteration[row]}",
             ("estimate (reprojected)", ESTIMATE_BGR)]
    if run.keypoint_frames:
        lines.append(("detector 2D keypoints", DETECTOR_BGR))
    if not run.person[row]:
        lines.insert(2, ("NO PERSON DETECTED", NO_PERSON_BGR))
    elif np.isfinite(run.reprojection_px[row]):
        lines[1] += f"  reproj {run.reprojection_px[row]:.1f} px"
    _text(out, lines)
    return out


def choose_stills(run: RunEstimates, n: int) -> list[int]:
    """Up to ``n`` frame indices evenly spread over the estimated frames (with a person when any
    frame has one)."""
    cand = run.frame_index[run.present & run.person]
    if len(cand) == 0:
        cand = run.frame_index[run.present]
    if n <= 0 or len(cand) == 0:
        return []
    pick = np.unique(np.round(np.linspace(0, len(cand) - 1, min(n, len(cand)))).astype(int))
    return [int(cand[i]) for i in pick]


def _open_video(out_dir: Path, fps: float, size: tuple[int, int]):
    """(writer, path) with mp4v, else MJPG AVI, else (None, None); prints what happened."""
    for name, fourcc in ((VIDEO_FILE, VIDEO_FOURCC), (FALLBACK_VIDEO_FILE, FALLBACK_FOURCC)):
        path = out_dir / name
        writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*fourcc), float(fps), size)
        if writer.isOpened():
            if name != VIDEO_FILE:
                print(f"{PROG}: OpenCV cannot encode MP4 ({VIDEO_FOURCC}); wrote the video as {name} ({fourcc})",
                      file=sys.stderr)
            return writer, path
        writer.release()
        path.unlink(missing_ok=True)
    print(f"{PROG}: OpenCV has neither the {VIDEO_FOURCC} nor the {FALLBACK_FOURCC} encoder: no video written "
          "(stills and plots are unaffected)", file=sys.stderr)
    return None, None


def _decode(topic: str, msg) -> np.ndarray:
    from gm_detect import image_codec

    return image_codec.compressed_to_bgr(msg) if topic == IMAGE_TOPIC else image_codec.image_to_bgr(msg)


def render_images(bag, run: RunEstimates, out_dir: Path, stills: int, video: bool = True,
                  progress: bool = True) -> dict:
    """Video and stills from the input bag's images. Returns {"video": path | None, "stills": [...]}."""
    from tqdm import tqdm

    still_frames = set(choose_stills(run, stills))
    by_stamp, by_frame = _row_lookup(run)
    written = {"video": None, "stills": [], "image_frames": 0, "matched_by_stamp": 0, "matched_by_index": 0}
    with BagReader(bag) as r:
        topics = r.topics()
        topic = IMAGE_TOPIC if IMAGE_TOPIC in topics else RAW_IMAGE_TOPIC if RAW_IMAGE_TOPIC in topics else None
        if topic is None:
            raise ReportError(f"{bag}: no {IMAGE_TOPIC} or {RAW_IMAGE_TOPIC} topic "
                              f"(bag has {', '.join(sorted(topics)) or 'none'})")
        writer, size, tried = None, None, False
        try:
            bar = tqdm(r.messages([topic]), total=topics[topic].count, desc=f"{PROG} video", unit="frame",
                       disable=not progress)
            for k, (_, _, msg) in enumerate(bar):
                try:
                    img = _decode(topic, msg)
                except ValueError as exc:
                    raise ReportError(f"{bag}: image {k} on {topic} does not decode ({exc})") from None
                row = by_stamp.get(ns_from_stamp(msg.header.stamp))
                if row is not None:
                    written["matched_by_stamp"] += 1
                else:
                    row = by_frame(k)
                    row = row if row is not None and run.present[row] else None
                    written["matched_by_index"] += row is not None
                over = draw_overlay(img, run, row)
                written["image_frames"] += 1
                if video and not tried:
                    tried, size = True, (img.shape[1], img.shape[0])
                    writer, written["video"] = _open_video(out_dir, run.fps, size)
                if writer is not None:
                    writer.write(over if (over.shape[1], over.shape[0]) == size else cv2.resize(over, size))
                if row is not None and int(run.frame_index[row]) in still_frames:
                    path = out_dir / STILL_PATTERN.format(int(run.frame_index[row]))
                    cv2.imwrite(str(path), np.hstack([img, over]))
                    written["stills"].append(path)
                    still_frames.discard(int(run.frame_index[row]))
        finally:
            if writer is not None:
                writer.release()
    return written


# =========================================================================== plots
def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _runs(mask) -> list[tuple[int, int]]:
    """(start, end) inclusive index runs where the (N,) bool mask is True."""
    m = np.asarray(mask, bool)
    out, i = [], 0
    while i < len(m):
        if m[i]:
            j = i
            while j + 1 < len(m) and m[j + 1]:
                j += 1
            out.append((i, j))
            i = j + 1
        else:
            i += 1
    return out


def _shade(ax, run: RunEstimates) -> None:
    """Shade frames without a person (red) and without an estimate (grey) on a time axis."""
    t, half = run.time_s, 0.5 / run.fps
    for mask, colour, label in ((run.present & ~run.person, NO_PERSON_COLOUR, "no person detected"),
                                (~run.present, NO_ESTIMATE_COLOUR, "no estimate")):
        for k, (a, b) in enumerate(_runs(mask)):
            ax.axvspan(t[a] - half, t[b] + half, color=colour, alpha=SHADE_ALPHA, lw=0,
                       label=label if k == 0 else None)


def _finish(fig, ax, path: Path) -> Path:
    handles, labels = ax.get_legend_handles_labels()
    if handles:
        ax.legend(loc="best", fontsize="small")
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=PLOT_DPI)
    _plt().close(fig)
    return path


def align_to_ground_truth(run: RunEstimates, gt: GroundTruth | None):
    """(scale, R, t) of the limited Procrustes fit of the estimated root path onto the true one
    (metrics.subject_position_error), or None when there is no usable ground truth."""
    if gt is None or not gt.has_body:
        return None
    try:
        res = metrics.subject_position_error(run.root[run.present], gt.root[run.present])
    except ValueError:
        return None
    return res.scale, res.rotation, res.translation


def _apply(sim, x):
    return x if sim is None else sim[0] * x @ sim[1].T + sim[2]


def plot_birdseye(run: RunEstimates, gt: GroundTruth | None, path: Path) -> Path:
    """Subject root path and camera path from above (x right, y up), metres (plots.plot_birds_eye):
    o start, s end, x frames without a person, arrows the camera's viewing direction."""
    from gm_eval import plots

    sim = align_to_ground_truth(run, gt)
    root, cams = _apply(sim, run.root), _apply(sim, run.camera_centres)
    view = run.camera_rotations[:, :, 2]  # optical axis in world
    if sim is not None:
        view = view @ sim[1].T
    tracks = {"subject root (estimate)": (root, {"color": EST_COLOUR}),
              "camera (estimate)": (cams, {"color": CAM_COLOUR})}
    if gt is not None and gt.has_body:
        tracks["subject root (truth)"] = (gt.root, {"color": GT_COLOUR, "linestyle": "--"})
    if gt is not None and gt.has_camera:
        tracks["camera (truth)"] = (gt.camera_centres, {"color": GT_CAM_COLOUR, "linestyle": "--"})
    no_p = run.present & ~run.person
    markers = {"no person detected": (root[no_p], {"marker": "x", "color": NO_PERSON_COLOUR})}
    allxy = np.concatenate([root[:, :2], cams[:, :2]])
    allxy = allxy[np.isfinite(allxy).all(axis=1)]
    extent = float(np.ptp(allxy, axis=0).max()) if len(allxy) else 1.0
    step = max(1, int(round(CAMERA_ARROW_PERIOD_S * run.fps)))
    length = CAMERA_ARROW_FRACTION * max(extent, 1.0)
    d = view[::step, :2]
    with np.errstate(invalid="ignore", divide="ignore"):
        d = d / np.linalg.norm(d, axis=1, keepdims=True) * length
    title = "bird's-eye view (o start, s end, arrows: camera view direction)"
    if sim is not None:
        title += "\nestimate aligned to truth: yaw + scale + translation of the root path"
    return plots.plot_birds_eye(path, {k: v[0] for k, v in tracks.items()}, title=title,
                                styles={k: v[1] for k, v in tracks.items()}, markers=markers,
                                arrows=[(cams[::step], d, {"color": CAM_COLOUR})], mark_end=True)


def plot_root_height(run: RunEstimates, gt: GroundTruth | None, path: Path) -> Path:
    plt = _plt()
    sim = align_to_ground_truth(run, gt)
    fig, ax = plt.subplots(figsize=(9, 3.5))
    _shade(ax, run)
    ax.plot(run.time_s, _apply(sim, run.root)[:, 2], color=EST_COLOUR,
            label="estimate" + (" (aligned to truth)" if sim is not None else ""))
    if gt is not None and gt.has_body:
        ax.plot(run.time_s, gt.root[:, 2], "--", color=GT_COLOUR, label="truth")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("root (pelvis) height z [m]")
    ax.set_title("root height")
    return _finish(fig, ax, path)


def moving_average(x, window: int) -> np.ndarray:
    """(N,) -> (N,) centred moving average over ``window`` samples, ignoring NaN (NaN where the
    whole window is NaN)."""
    x = np.asarray(x, dtype=np.float64)
    if window <= 1:
        return x.copy()
    ok = np.isfinite(x)
    k = np.ones(window)
    num = np.convolve(np.where(ok, x, 0.0), k, mode="same")
    den = np.convolve(ok.astype(float), k, mode="same")
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(den > 0, num / np.where(den > 0, den, 1.0), np.nan)


def plot_speed(run: RunEstimates, gt: GroundTruth | None, path: Path) -> Path:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(9, 3.5))
    _shade(ax, run)
    v = plaus.horizontal_speed(run.root, run.fps)
    win = max(1, int(round(SPEED_SMOOTHING_S * run.fps)))
    ax.plot(run.time_s, v, color=EST_COLOUR, alpha=0.35, lw=0.8, label="estimate, per frame")
    ax.plot(run.time_s, moving_average(v, win), color=EST_COLOUR, label=f"estimate, {SPEED_SMOOTHING_S:g} s mean")
    if gt is not None and gt.has_body:
        ax.plot(run.time_s, moving_average(plaus.horizontal_speed(gt.root, run.fps), win), "--", color=GT_COLOUR,
                label=f"truth, {SPEED_SMOOTHING_S:g} s mean")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("horizontal root speed [m/s]")
    ax.set_title("walking speed")
    return _finish(fig, ax, path)


def plot_fov(run: RunEstimates, gt: GroundTruth | None, path: Path) -> Path:
    """Focal length and vertical FoV of every refinement iteration over time."""
    plt = _plt()
    fig, (ax_f, ax_v) = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    h = run.history
    t_all = (h["frame_index"] - run.frame_index[0]) / run.fps
    cmap = plt.get_cmap("viridis")
    iters = np.unique(h["iteration"])
    for n, it in enumerate(iters):
        m = h["iteration"] == it
        col = cmap(n / max(1, len(iters) - 1))
        for ax, key in ((ax_f, "focal_px"), (ax_v, "vfov_deg")):
            ax.plot(t_all[m], h[key][m], ".", ms=3, color=col, label=f"iteration {it}")
    for ax, values, unit in ((ax_f, run.focal_px, "focal length [px]"), (ax_v, run.vfov_deg, "vertical FoV [deg]")):
        _shade(ax, run)
        ax.plot(run.time_s, values, "-", color="black", lw=1, label="selected (final / last)")
        ax.set_ylabel(unit)
    if gt is not None and gt.has_vfov:
        ax_v.plot(run.time_s, gt.vfov_deg, "--", color=GT_COLOUR, label="truth")
    ax_f.set_title("focal length and field of view per refinement iteration"
                   + (" (known intrinsics)" if run.known_intrinsics else ""))
    ax_f.legend(loc="best", fontsize="x-small", ncol=2)
    ax_f.grid(True, alpha=0.3)
    ax_v.set_xlabel("time [s]")
    return _finish(fig, ax_v, path)


def plot_reprojection(run: RunEstimates, path: Path) -> Path:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(9, 3.5))
    _shade(ax, run)
    e = np.where(run.person, run.reprojection_px, np.nan)
    ax.plot(run.time_s, e, ".-", color=EST_COLOUR, ms=3, lw=0.8, label="estimate")
    no_p = run.present & ~run.person
    if no_p.any():
        ax.plot(run.time_s[no_p], np.zeros(int(no_p.sum())), "x", color=NO_PERSON_COLOUR, label="no person detected")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("mean reprojection error [px]")
    ax.set_title("reprojection error per frame")
    return _finish(fig, ax, path)


# =========================================================================== summary files
_MD_ROWS = (
    ("duration_s", "duration", "s", 2), ("frames", "frames estimated", "", 0),
    ("frames_with_person", "frames with a person", "", 0), ("frames_without_person", "frames without a person", "", 0),
    ("frames_missing", "frames without any estimate", "", 0), ("fps", "frame rate", "Hz", 2),
    ("mean_reprojection_error_px", "mean reprojection error", "px", 2),
    ("estimated_vfov_deg", "estimated vertical FoV (median)", "deg", 2),
    ("estimated_focal_px", "estimated focal length (median)", "px", 1),
    ("subject_path_length_m", "subject path length (horizontal)", "m", 3),
    ("mean_speed_m_s", "subject mean speed", "m/s", 3), ("camera_path_length_m", "camera path length (horizontal)", "m", 3),
    ("max_iteration", "highest refinement iteration", "", 0),
)
_MD_PLAUS = (
    ("foot_skating_mean_cm", "foot skating during contact (mean per frame)", "cm", 3),
    ("foot_skating_max_cm", "foot skating during contact (max)", "cm", 3),
    ("ground_height_m", "lowest contact plane (estimated ground)", "m", 3),
    ("ground_penetration_mean_cm", "ground penetration (mean)", "cm", 3),
    ("ground_penetration_max_cm", "ground penetration (max)", "cm", 3),
    ("ground_penetration_fraction", "foot samples more than 1 cm below the ground", "", 3),
    ("joint_jitter_m_s2", "joint jitter (mean acceleration)", "m/s^2", 3),
    ("bone_length_std_mean_mm", "bone length std (mean over bones)", "mm", 3),
    ("bone_length_std_max_mm", "bone length std (max over bones)", "mm", 3),
    ("camera_acceleration_m_s2", "camera acceleration (mean)", "m/s^2", 3),
    ("camera_angular_acceleration_rad_s2", "camera angular acceleration (mean)", "rad/s^2", 3),
    ("camera_translation_extent_m", "camera translation extent (max from mean)", "m", 3),
)
_MD_GT = (
    ("subject_position_error_mm", "subject mean position error", "mm", 1),
    ("camera_path_position_error_mm", "camera path position error", "mm", 1),
    ("fov_error_deg", "FoV error", "deg", 2), ("root_relative_mpjpe_mm", "root-relative MPJPE", "mm", 1),
    ("true_vfov_deg", "true vertical FoV", "deg", 2), ("frames_matched", "frames matched", "", 0),
)


def _fmt(v, digits: int) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "n/a"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, (int, np.integer)) or digits == 0:
        return str(int(v))
    return f"{float(v):.{digits}f}"


def summary_markdown(summary: dict) -> str:
    lines = [f"# gm run report: `{summary.get('run', '')}`", ""]
    lines += [f"- input bag: `{summary['bag']}`" if summary.get("bag") else "- input bag: none (no image outputs)",
              f"- detector: `{summary.get('detector', '')}`, variant: `{summary.get('variant', '')}`, "
              f"mode: `{summary.get('mode', '')}`, known intrinsics: {_fmt(summary.get('known_intrinsics'), 0)}", ""]
    for note in summary.get("notes", []):
        lines.append(f"> {note}")
    if summary.get("notes"):
        lines.append("")

    def table(title, rows, data):
        out = [f"## {title}", "", "| measure | value | unit |", "|---|---:|---|"]
        out += [f"| {label} | {_fmt(data.get(key), d)} | {unit} |" for key, label, unit, d in rows if key in data]
        return out + [""]

    lines += table("Run", _MD_ROWS, summary)
    if summary.get("frames_without_person_list"):
        lines += [f"Frames without a person: {summary['frames_without_person_list']}", ""]
    if summary.get("frames_missing_list"):
        lines += [f"Frames without any estimate: {summary['frames_missing_list']}", ""]
    p = summary["plausibility"]
    lines += table(f"Plausibility (no ground truth; contacts from: {p['contact_source']})", _MD_PLAUS, p)
    if "ground_truth" in summary:
        lines += table("Against ground truth (thesis 5.6.1)", _MD_GT, summary["ground_truth"])
        lines += [f"> {n}" for n in summary["ground_truth"].get("notes", [])]
    lines += ["## Files", ""]
    for name in summary.get("files", []):
        lines.append(f"- [{name}]({name})" + (f"\n\n  ![{name}]({name})" if name.endswith(".png") else ""))
    return "\n".join(lines) + "\n"


# =========================================================================== entry points
def make_report(run_path, out_dir, bag=None, stills: int = DEFAULT_STILLS, video: bool = True,
                progress: bool = True) -> dict:
    """Write every output into ``out_dir`` and return the summary (as written to summary.json)."""
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise ReportError(f"{out}: exists and is not a folder")
    run = load_run(run_path)
    gt = None
    if bag is not None:
        with BagReader(bag) as r:  # fail early on a bag without images
            topics = r.topics()
        if IMAGE_TOPIC not in topics and RAW_IMAGE_TOPIC not in topics:
            raise ReportError(f"{bag}: no {IMAGE_TOPIC} or {RAW_IMAGE_TOPIC} topic "
                              f"(bag has {', '.join(sorted(topics)) or 'none'})")
        gt = load_ground_truth(bag, run)
    out.mkdir(parents=True, exist_ok=True)
    for stale in [*out.glob(STILL_GLOB), out / VIDEO_FILE, out / FALLBACK_VIDEO_FILE]:
        stale.unlink(missing_ok=True)  # a previous report's images must not pass for this one's
    summary = {"run": str(run_path), "bag": str(bag) if bag is not None else None, "notes": []}
    summary.update(summarize(run, gt))
    files = []
    if run.keypoint_frames == 0:
        summary["notes"].append(f"the run has no {KEYPOINTS_TOPIC}: detector keypoints are not drawn")
    if bag is None:
        msg = "no --bag given: the video and the stills were skipped (they need the input bag's images)"
        summary["notes"].append(msg)
        print(f"{PROG}: {msg}", file=sys.stderr)
    else:
        imgs = render_images(bag, run, out, stills, video=video, progress=progress)
        if video and imgs["video"] is not None:
            files.append(imgs["video"].name)
        elif video:
            summary["notes"].append("no video: OpenCV has no usable encoder (mp4v, MJPG)")
        files += [p.name for p in imgs["stills"]]
        for key in ("image_frames", "matched_by_stamp", "matched_by_index"):
            summary[key] = imgs[key]
        if imgs["matched_by_stamp"] + imgs["matched_by_index"] == 0:
            summary["notes"].append(f"no image of {bag} matches an estimate of the run (by stamp or frame index): "
                                    "is it the run's input bag?")
        elif imgs["matched_by_stamp"] == 0:
            summary["notes"].append("no image stamp equals an estimate's stamp: images were matched to estimates "
                                    "by their position in the bag")
    for fn, name in ((lambda p: plot_birdseye(run, gt, p), BIRDSEYE_FILE),
                     (lambda p: plot_root_height(run, gt, p), ROOT_HEIGHT_FILE),
                     (lambda p: plot_speed(run, gt, p), SPEED_FILE),
                     (lambda p: plot_fov(run, gt, p), FOV_FILE),
                     (lambda p: plot_reprojection(run, p), REPROJECTION_FILE)):
        files.append(fn(out / name).name)
    summary["files"] = files + [SUMMARY_JSON, SUMMARY_MD]
    clean = _finite_or_none(summary)
    (out / SUMMARY_JSON).write_text(json.dumps(clean, indent=2) + "\n")
    (out / SUMMARY_MD).write_text(summary_markdown(clean))
    return clean


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog=PROG, description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--run", required=True, help="output bag of gm-run (holds /estimator/global)")
    ap.add_argument("--bag", help="the input bag the run was made from (images; ground truth when present)")
    ap.add_argument("--out", required=True, help="folder for the report (created; files in it are replaced)")
    ap.add_argument("--stills", type=int, default=DEFAULT_STILLS, help="number of still images (default %(default)s)")
    ap.add_argument("--no-video", action="store_true", help="skip the video (stills are still written)")
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = ap.parse_args(argv)
    if args.stills < 0:
        print(f"{PROG}: error: --stills must be >= 0, got {args.stills}", file=sys.stderr)
        return 2
    try:
        summary = make_report(args.run, args.out, args.bag, args.stills, video=not args.no_video,
                              progress=not args.no_progress)
    except (ReportError, BagError) as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return 2
    p = summary["plausibility"]
    reproj = summary["mean_reprojection_error_px"]
    print(f"{PROG}: wrote {args.out}: {summary['frames']} frames ({summary['frames_with_person']} with a person), "
          f"{summary['duration_s']:.2f} s, vfov {_fmt(summary['estimated_vfov_deg'], 1)} deg, "
          f"reprojection {_fmt(reproj, 1)} px, path {summary['subject_path_length_m']:.2f} m, "
          f"skating {_fmt(p['foot_skating_mean_cm'], 2)} cm")
    return 0


if __name__ == "__main__":
    sys.exit(main())
