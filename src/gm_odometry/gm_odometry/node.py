"""ROS 2 node ``gm-odometry``: images in, CameraDelta per frame out; BiasTarget in, CameraDeltaArray out.

Topics (parameters):
  image_topic (sensor_msgs/Image, default /camera/image; rgb8, bgr8, rgba8, bgra8, mono8, mono16)
  compressed_topic (sensor_msgs/CompressedImage jpeg/png, default /camera/image/compressed; '' disables)
  delta_topic (gm_msgs/CameraDelta, default /odometry/delta): one per frame after the first
  ground_topic (gm_msgs/GroundPlane, default /odometry/ground_plane; '' disables): the ground's up in each frame's
    camera from the wide pair's scene points (ground_plane.py), one per delta, valid or with the reason it is not
  bias_topic (gm_msgs/BiasTarget, default /estimator/bias_target) -> biased_topic (gm_msgs/CameraDeltaArray,
    default /odometry/biased) with the same window_id and iteration.
Frame index: ``frame_index_source`` = "count" (default: arrival order 0, 1, 2, ... over both image topics),
"stamp" (round((stamp - first stamp) * nominal_fps), robust to dropped frames) or "epoch" (round(stamp *
nominal_fps): the same index in every node however late it started or whether it restarted; live mode).
With "stamp" or "epoch", a frame whose index is not above the last processed one (a duplicated or
out-of-order stamp) is dropped and counted, and skipped indices are counted as dropped upstream.
Live streams: ``image_reliability`` best_effort subscribes like a sensor-data consumer (a camera driver
publishes best effort); with a small ``image_queue_depth`` the node then processes the newest frames it
can and never builds a backlog. Counters, rates and times go to /diagnostics (gm_estimator.diagnostics).
The node keeps a map index <-> stamp; BiasTarget.frame_indices are interpreted in this index space, which matches the rest of the
graph when every node counts frames of the same stream (CONVENTIONS.md: frame_index first, stamp second).
Focal: initial guess ``focal_px`` when given (gm-run passes its whole-bag self-calibration), else from ``vfov_deg``
(70 deg); the BiasTarget's focal_px is adopted when
``adopt_estimator_focal``. CameraInfo is read only when ``known_intrinsics`` is true. Ground-truth topics
(/gt/...) are refused.
"""
from __future__ import annotations

import sys
from collections import OrderedDict
from typing import Dict, Optional

import numpy as np
import rclpy
from builtin_interfaces.msg import Time
from gm_estimator.diagnostics import Diagnostics
from gm_estimator.geometry import matrix_to_quat, pose_to_matrix
from gm_estimator.ros_runtime import declare_downstream_wait, subscribe_when_heard
from gm_estimator.stamps import ns_from_stamp
from gm_msgs.msg import BiasTarget, CameraDelta, CameraDeltaArray, FocalEstimate, GroundPlane
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy, HistoryPolicy
from sensor_msgs.msg import CameraInfo, CompressedImage, Image

from .biased_ransac import RansacParams
from .features import DEFAULT_MIN_CONTRAST_RANGE, FeatureParams
from .image_decode import ImageDecodeError, decode_compressed, decode_image
from .model_selection import SelectionParams
from .focal_tracker import STREAM_CACHE_FUNDAMENTALS, FocalTracker
from .odometry import Delta, OdometryParams, VisualOdometry, answer_bias_target
from .wide_rotation import (DEFAULT_MAX_DISAGREEMENT_DEG, DEFAULT_ROTATION_SPAN, DEFAULT_WIDE_MODEL,
                            DEFAULT_WIDE_WEIGHT)

#: Bound of the index <-> stamp map (frames).
_STAMP_MAP_SIZE = 2000
#: Image queue depth: a biased re-run of a long window blocks the single-threaded executor for a while.
_IMAGE_QUEUE_DEPTH = 60
GT_PREFIX = "/gt/"
INDEX_SOURCES = ("count", "stamp", "epoch")
RELIABILITIES = ("reliable", "best_effort")


def _float(lo, hi, desc):
    return ParameterDescriptor(description=desc, floating_point_range=[FloatingPointRange(from_value=float(lo),
                                                                                          to_value=float(hi))])


def _int(lo, hi, desc):
    return ParameterDescriptor(description=desc, integer_range=[IntegerRange(from_value=int(lo), to_value=int(hi))])


def _str(desc):
    return ParameterDescriptor(description=desc)


def delta_to_msg(d: Delta, frame_id: str) -> CameraDelta:
    """Core Delta -> gm_msgs/CameraDelta (stamps must be builtin_interfaces/Time or None)."""
    m = CameraDelta()
    m.header.frame_id = frame_id
    if isinstance(d.stamp_b, Time):
        m.header.stamp = d.stamp_b
    if isinstance(d.stamp_a, Time):
        m.stamp_a = d.stamp_a
    m.frame_index_a, m.frame_index_b = int(d.frame_index_a), int(d.frame_index_b)
    m.model, m.valid, m.translation_known, m.reason = int(d.model), bool(d.valid), bool(d.translation_known), d.reason
    q = matrix_to_quat(d.R)
    m.rotation.x, m.rotation.y, m.rotation.z, m.rotation.w = (float(v) for v in q)
    m.translation.x, m.translation.y, m.translation.z = (float(v) for v in d.t)
    m.num_matches, m.num_inliers = int(d.num_matches), int(d.num_inliers)
    fin = lambda v: float(v) if np.isfinite(v) else 0.0  # noqa: E731  (NaN is not useful in a message)
    m.median_shift_px, m.score, m.focal_px = fin(d.median_shift_px), fin(d.score), fin(d.focal_px)
    m.window_id, m.iteration, m.bias_weight = int(d.window_id), int(d.iteration), float(d.bias_weight)
    return m


def ground_plane_msg(d: Delta, frame_id: str) -> GroundPlane:
    """The core Delta's ground (ground_plane.GroundPlane) -> gm_msgs/GroundPlane, stamped with frame b."""
    g = d.ground
    m = GroundPlane()
    m.header.frame_id = frame_id
    if isinstance(d.stamp_b, Time):
        m.header.stamp = d.stamp_b
    m.frame_index_a, m.frame_index_b = int(g.frame_index_a), int(g.frame_index_b)
    m.valid, m.reason = bool(g.valid), g.reason
    m.up.x, m.up.y, m.up.z = (float(v) for v in g.up)
    m.parallax_deg = float(g.parallax_deg) if np.isfinite(g.parallax_deg) else 0.0
    m.num_points, m.num_inliers = int(g.num_points), int(g.num_inliers)
    m.focal_px = float(d.focal_px) if np.isfinite(d.focal_px) else 0.0
    return m


def focal_estimate_msg(fe, stamp) -> FocalEstimate:
    """self_calibration.FocalEstimate -> gm_msgs/FocalEstimate (NaN/inf kept: they mean 'unknown')."""
    m = FocalEstimate()
    if isinstance(stamp, Time):
        m.header.stamp = stamp
    m.header.frame_id = "camera"
    m.focal_px, m.vfov_deg, m.rel_std = float(fe.focal_px), float(fe.vfov_deg), float(fe.rel_std)
    m.confidence, m.well_posed, m.pairs_used = float(fe.confidence), bool(fe.well_posed), int(fe.pairs_used)
    m.reason = fe.reason or ""
    return m


class OdometryNode(Node):
    def __init__(self):
        super().__init__("gm_odometry")
        dp = self.declare_parameter
        dp("image_topic", "/camera/image", _str("sensor_msgs/Image input topic"))
        dp("compressed_topic", "/camera/image/compressed", _str("sensor_msgs/CompressedImage input ('' = off)"))
        dp("delta_topic", "/odometry/delta", _str("gm_msgs/CameraDelta output, one per frame after the first"))
        dp("bias_topic", "/estimator/bias_target", _str("gm_msgs/BiasTarget input"))
        dp("biased_topic", "/odometry/biased", _str("gm_msgs/CameraDeltaArray output"))
        dp("camera_frame_id", "camera", _str("header.frame_id of published deltas (camera optical frame)"))
        dp("frame_index_source", "count", _str("'count' (arrival order), 'stamp' ((stamp - first stamp) * "
                                               "nominal_fps) or 'epoch' (stamp * nominal_fps; live)"))
        dp("image_reliability", "reliable", _str("QoS reliability of the image subscriptions: 'reliable' or "
                                                 "'best_effort' (live camera drivers publish best effort)"))
        dp("nominal_fps", 30.0, _float(1, 1000, "fps for frame_index_source=stamp"))
        dp("internal_height", 320, _int(64, 4096, "SIFT image height in px (input is downscaled, never up)"))
        dp("nfeatures", 500, _int(50, 20000, "SIFT feature cap per frame"))
        dp("contrast_threshold", 0.03, _float(0.001, 0.5, "SIFT contrast threshold"))
        dp("min_contrast_range", DEFAULT_MIN_CONTRAST_RANGE, _float(0.0, 255.0, "a frame whose 1st-99th percentile "
                                                                    "intensity range is below this (DN) is gained "
                                                                    "up to it before SIFT (faded or dark stretches; "
                                                                    "0 = off)"))
        dp("ratio", 0.8, _float(0.1, 1.0, "Lowe ratio test threshold"))
        dp("mutual", True, _str("keep only mutual best matches"))
        dp("ransac_max_iterations", 512, _int(8, 100000, "max minimal-sample hypotheses per model"))
        dp("ransac_min_iterations", 64, _int(1, 100000, "min hypotheses before adaptive termination"))
        dp("ransac_threshold_px", 2.0, _float(0.05, 50.0, "inlier threshold on Sampson/transfer error, full-res px"))
        dp("ransac_confidence", 0.999, _float(0.5, 0.999999, "adaptive termination confidence"))
        dp("lo_iterations", 4, _int(0, 50, "local-optimisation re-fits"))
        dp("s_rt", 2.0, _float(0.0, 1000.0, "s_R/T of eq. 5.22: rotation vs translation weight in d_cVAE"))
        dp("seed", 0, _int(0, 2 ** 31 - 1, "RANSAC base seed"))
        dp("min_matches", 30, _int(8, 100000, "putative matches needed for a valid delta"))
        dp("min_inliers", 20, _int(4, 100000, "inliers needed for a valid delta"))
        dp("static_shift_px", 0.3, _float(0.0, 100.0, "median shift (px) below which the pair is static"))
        dp("gric_margin", 0.0, _float(-10.0, 10.0, "per-match GRIC margin; > 0 favours homography"))
        dp("vfov_deg", 70.0, _float(5.0, 175.0, "initial focal guess as vertical field of view (deg)"))
        dp("focal_px", 0.0, _float(0.0, 1e6, "initial focal guess in px, e.g. a self-calibration over the whole "
                                             "recording (0 = from vfov_deg)"))
        dp("known_intrinsics", False, _str("if true, read the focal from CameraInfo (never otherwise)"))
        dp("camera_info_topic", "/camera/camera_info", _str("CameraInfo topic, only with known_intrinsics"))
        dp("adopt_estimator_focal", True, _str("use BiasTarget.focal_px as the current focal from then on"))
        dp("image_queue_depth", _IMAGE_QUEUE_DEPTH, _int(1, 100000, "images queued while a biased re-run blocks "
                                                             "the node (older ones are dropped)"))
        dp("self_calibrate", True, _str("estimate the focal from F of frame pairs focal_span apart (from their H "
                                        "where the camera only turns) and publish it (adopted for E once well "
                                        "posed; off with known_intrinsics)"))
        dp("focal_span", 8, _int(2, 100, "frames between the frames of a self-calibration pair"))
        dp("focal_topic", "/odometry/focal", _str("gm_msgs/FocalEstimate output"))
        dp("ground_topic", "/odometry/ground_plane", _str("gm_msgs/GroundPlane output: the ground's up in each "
                                                           "frame's camera from the scene ('' = off)"))
        dp("cache_pairs", 300, _int(2, 100000, "match records kept for biased re-runs (LRU)"))
        dp("rotation_span", DEFAULT_ROTATION_SPAN, _int(1, 100, "a delta's rotation also comes from the pair of "
                                                          "frames this many frames apart (more parallax: no "
                                                          "homography pitch drift; 1 = consecutive pairs only)"))
        dp("wide_weight", DEFAULT_WIDE_WEIGHT, _float(0.0, 1.0, "weight of the wide pair's orientation against the "
                                                      "consecutive pair's"))
        dp("wide_model", DEFAULT_WIDE_MODEL, _str("which model of the wide pair gives its rotation: 'fundamental' "
                                                  "(also where selection chose a homography) or 'selected'"))
        dp("max_disagreement_deg", DEFAULT_MAX_DISAGREEMENT_DEG, _float(0.01, 180.0, "a wide rotation further than "
                                                                        "this from the pair's own is not taken"))
        dp("planar_homography", True, _str("read a homography that is not a rotation as the floor seen by a "
                                            "translating camera and take that decomposition's rotation (false: "
                                            "every homography is read as a rotation)"))
        g = lambda n: self.get_parameter(n).value  # noqa: E731

        topics = {n: g(n) for n in ("image_topic", "compressed_topic", "delta_topic", "bias_topic", "biased_topic",
                                    "camera_info_topic")}
        for name, topic in topics.items():
            if topic and str(topic).startswith(GT_PREFIX):
                raise ValueError(f"parameter {name}={topic}: the odometry must never use ground-truth topics")
        self._index_source = g("frame_index_source")
        if self._index_source not in INDEX_SOURCES:
            raise ValueError(f"frame_index_source must be one of {', '.join(INDEX_SOURCES)}, got {self._index_source}")
        reliability = g("image_reliability")
        if reliability not in RELIABILITIES:
            raise ValueError(f"image_reliability must be one of {', '.join(RELIABILITIES)}, got {reliability}")
        self._fps = float(g("nominal_fps"))
        self._frame_id = g("camera_frame_id")
        params = OdometryParams(
            features=FeatureParams(g("internal_height"), g("nfeatures"), g("contrast_threshold"), g("ratio"),
                                   g("mutual"), float(g("min_contrast_range"))),
            ransac=RansacParams(threshold_px=g("ransac_threshold_px"), max_iterations=g("ransac_max_iterations"),
                                min_iterations=g("ransac_min_iterations"), confidence=g("ransac_confidence"),
                                lo_iterations=g("lo_iterations"), s_rt=g("s_rt"), seed=g("seed"),
                                planar_homography=bool(g("planar_homography"))),
            selection=SelectionParams(min_matches=g("min_matches"), min_inliers=g("min_inliers"),
                                      static_shift_px=g("static_shift_px"), gric_margin=g("gric_margin")),
            vfov_deg=g("vfov_deg"), focal_px=g("focal_px") or None, cache_pairs=g("cache_pairs"),
            cache_frames=g("cache_pairs") + 1,
            cache_fundamentals=STREAM_CACHE_FUNDAMENTALS, rotation_span=g("rotation_span"),
            wide_weight=g("wide_weight"), max_disagreement_deg=g("max_disagreement_deg"), wide_model=g("wide_model"))
        self.vo = VisualOdometry(params)
        self._adopt_focal = bool(g("adopt_estimator_focal"))
        self._count = 0
        self._first_stamp_ns: Optional[int] = None
        self._stamps: "OrderedDict[int, Time]" = OrderedDict()
        self._bad: Dict[str, int] = {}
        self._last_index: Optional[int] = None
        self.diag = Diagnostics.declare(self, "gm_odometry", status_keys=(
            "frames_in_hz", "deltas_out_hz", "frames_in", "deltas_out", "frames_skipped", "bias_requests",
            "frame_ms", "rerun_ms"))

        qos_img = QoSProfile(depth=int(g("image_queue_depth")), history=HistoryPolicy.KEEP_LAST,
                             reliability=ReliabilityPolicy.RELIABLE if reliability == "reliable"
                             else ReliabilityPolicy.BEST_EFFORT)
        self.pub_delta = self.create_publisher(CameraDelta, topics["delta_topic"], 50)
        self.pub_biased = self.create_publisher(CameraDeltaArray, topics["biased_topic"], 10)
        self.pub_focal = self.create_publisher(FocalEstimate, g("focal_topic"), 10)
        self.pub_ground = self.create_publisher(GroundPlane, g("ground_topic"), 50) if g("ground_topic") else None
        self.focal_tracker = None
        if g("self_calibrate") and not g("known_intrinsics"):
            self.focal_tracker = FocalTracker(self.vo, span=g("focal_span"))

        def subscribe_images():
            self.create_subscription(Image, topics["image_topic"], self._on_image, qos_img)
            if topics["compressed_topic"]:
                self.create_subscription(CompressedImage, topics["compressed_topic"], self._on_compressed, qos_img)

        subscribe_when_heard(self, (self.pub_delta,), *declare_downstream_wait(self), subscribe_images)
        self.create_subscription(BiasTarget, topics["bias_topic"], self._on_bias, 10)
        if g("known_intrinsics"):
            self.create_subscription(CameraInfo, topics["camera_info_topic"], self._on_info, 1)
        self.get_logger().info(f"gm_odometry up: images {topics['image_topic']}, deltas {topics['delta_topic']}, "
                               "initial focal " + (f"{g('focal_px'):.1f} px" if g("focal_px") else
                                                   f"from vfov {g('vfov_deg')} deg")
                               + f", internal height {g('internal_height')} px")

    # ------------------------------------------------------------------------------------------ helpers
    def _bad_image(self, kind: str, text: str) -> None:
        n = self._bad.get(kind, 0) + 1
        self._bad[kind] = n
        self.diag.count(f"bad_image.{kind}")
        if n == 1:  # once per kind; the counter is in the diagnostics of later logs
            self.get_logger().warning(f"skipping bad image ({kind}): {text} [further ones counted silently]")
        elif n % 100 == 0:
            self.get_logger().warning(f"{n} bad images of kind {kind} skipped so far")

    def _index_for(self, stamp: Time) -> int:
        if self._index_source == "count":
            idx = self._count
        elif self._index_source == "epoch":
            idx = int(round(ns_from_stamp(stamp) * 1e-9 * self._fps))
        else:
            ns = ns_from_stamp(stamp)
            if self._first_stamp_ns is None:
                self._first_stamp_ns = ns
            idx = int(round((ns - self._first_stamp_ns) * 1e-9 * self._fps))
        self._count += 1
        return idx

    def _handle(self, img: np.ndarray, stamp: Time) -> None:
        import time

        idx = self._index_for(stamp)
        self.diag.tick("frames_in")
        last = self._last_index
        if self._index_source != "count" and last is not None:
            if idx <= last:
                kind = "duplicate_frame" if idx == last else "out_of_order_frame"
                self.diag.degrade(kind, f"image with frame index {idx} after {last}: dropped")
                return
            if idx > last + 1:
                self.diag.count("frames_skipped", idx - last - 1)
        self._last_index = idx
        t0 = time.perf_counter()
        self._stamps[idx] = stamp
        while len(self._stamps) > _STAMP_MAP_SIZE:
            self._stamps.popitem(last=False)
        try:
            d = self.vo.process(idx, stamp, img)
        except Exception as e:  # defensive: the stream must go on (the core is not expected to raise)
            self.get_logger().error(f"odometry failed on frame {idx}: {e!r}")
            self.diag.degrade("odometry_error", repr(e))
            return
        self.diag.set("frame_ms", round(1000 * (time.perf_counter() - t0), 1))
        if d is not None:
            self.pub_delta.publish(delta_to_msg(d, self._frame_id))
            self.diag.tick("deltas_out")
            if self.pub_ground is not None and d.ground is not None:
                self.pub_ground.publish(ground_plane_msg(d, self._frame_id))
                self.diag.count("ground_planes_valid" if d.ground.valid else "ground_planes_invalid")
        if self.focal_tracker is not None:
            fe = self.focal_tracker.after_frame(idx)
            if fe is not None:
                self.pub_focal.publish(focal_estimate_msg(fe, stamp))

    # ---------------------------------------------------------------------------------------- callbacks
    def _on_image(self, msg: Image) -> None:
        try:
            img = decode_image(msg)
        except ImageDecodeError as e:
            return self._bad_image(e.kind, str(e))
        self._handle(img, msg.header.stamp)

    def _on_compressed(self, msg: CompressedImage) -> None:
        try:
            img = decode_compressed(msg)
        except ImageDecodeError as e:
            return self._bad_image(e.kind, str(e))
        self._handle(img, msg.header.stamp)

    def _on_info(self, msg: CameraInfo) -> None:
        f = float(msg.k[0])
        if f > 0 and (self.vo.focal_px is None or abs(self.vo.focal_px - f) > 1e-6):
            self.vo.set_focal(f)
            self.get_logger().info(f"known_intrinsics: focal {f:.1f} px from CameraInfo")

    def _on_bias(self, msg: BiasTarget) -> None:
        import time

        t0 = time.perf_counter()
        self.diag.tick("bias_requests")
        out = CameraDeltaArray()
        out.header.stamp = self.get_clock().now().to_msg()
        out.header.frame_id = self._frame_id
        out.window_id, out.iteration, out.bias_weight = msg.window_id, msg.iteration, msg.bias_weight
        idx = [int(i) for i in msg.frame_indices]
        if len(idx) != len(msg.camera_poses):
            self.get_logger().error(f"BiasTarget window {msg.window_id}: {len(idx)} indices vs "
                                    f"{len(msg.camera_poses)} poses; answering with no deltas")
            self.pub_biased.publish(out)
            return
        poses = np.array([pose_to_matrix(p) for p in msg.camera_poses]).reshape(-1, 4, 4)
        deltas = answer_bias_target(
            self.vo, idx, poses, msg.bias_weight, msg.focal_px, msg.window_id, msg.iteration,
            adopt_focal=self._adopt_focal,
            own_focal_well_posed=self.focal_tracker is not None and self.focal_tracker.well_posed)
        for d in deltas:
            d.stamp_a = d.stamp_a if isinstance(d.stamp_a, Time) else self._stamps.get(d.frame_index_a)
            d.stamp_b = d.stamp_b if isinstance(d.stamp_b, Time) else self._stamps.get(d.frame_index_b)
            out.deltas.append(delta_to_msg(d, self._frame_id))
        self.pub_biased.publish(out)
        self.diag.set("rerun_ms", round(1000 * (time.perf_counter() - t0), 1))


def main(args=None) -> int:
    rclpy.init(args=args)
    node = None
    try:
        node = OdometryNode()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
