"""`gm-camera-sim`: plays a bag's images as a live camera (for tests, demos and the soak).

Unlike the player (which replays bag stamps), the camera sim behaves like a camera driver: frame
j of the stream is *captured* at wall-clock time ``(k0 + j) / fps`` (k0 = the first whole frame
period after start) and published then, stamped with that capture time. Its ``frame_index`` is
the *epoch frame index* ``round(stamp * fps)``, the index the detector and odometry compute in
``frame_index_source: epoch`` mode, so every node agrees on indices even after one restarts.
With ``loop`` the bag is played again and again; stamps and indices keep increasing (each loop
start is a jump in the scene, counted as ``loops``).

Published (parameters):
  image_topic: sensor_msgs/CompressedImage as in the bag (``output: compressed``, default topic
    /camera/image/compressed) or sensor_msgs/Image bgr8 decoded from it (``output: raw``, default
    topic /camera/image_raw); QoS ``image_reliability`` (best_effort like a camera driver's
    sensor-data QoS, or reliable), keep last ``image_depth``;
  camera_info_topic: the bag's sensor_msgs/CameraInfo for that frame, restamped ('' = off);
  with ``ground_truth``: /gt/body (frame_index renumbered) and /gt/camera_pose, restamped, so the
    simulated detector can run on the stream (it says SIMULATED in its output).
CameraInfo and ground truth are reliable (small; the simulated detector subscribes reliable).

Fault injection (all off by default; counted on /diagnostics):
  duplicate_every N: every N-th frame is published twice with the same stamp;
  swap_every N: every N-th frame is published after the next one (out-of-order stamps);
  burst_at_frame / burst_frames / burst_factor: frames [at, at + n) are held back (a driver
    stall) and then delivered at burst_factor x fps, with their capture stamps.
A bag without a topic the sim was asked for is a degradation (logged once, counted), not an
error; a bag without images is an error (one line, exit 2).
"""
from __future__ import annotations

import sys
import threading
import time
from dataclasses import dataclass, field

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message

from gm_detect.bag import BagError, BagReader
from gm_estimator.diagnostics import Diagnostics
from gm_estimator.ros_runtime import declare, run_main

BAG_IMAGE_TOPIC = "/camera/image/compressed"
CAMERA_INFO_TOPIC = "/camera/camera_info"
GT_BODY_TOPIC = "/gt/body"
GT_CAMERA_TOPIC = "/gt/camera_pose"
OUTPUTS = ("compressed", "raw")
RELIABILITIES = ("best_effort", "reliable")
DEFAULT_TOPICS = {"compressed": "/camera/image/compressed", "raw": "/camera/image_raw"}
NS = 1_000_000_000
SLEEP_SLICE_S = 0.05
"""The publishing thread sleeps at most this long at a time (so it stops promptly)."""
GT_DEPTH = 100


def epoch_frame_index(stamp_ns: int, fps: float) -> int:
    """The frame index of a capture stamp: round(stamp * fps) (the same formula the nodes use)."""
    return int(round(stamp_ns * fps / NS))


def stamp_of_index(k: int, fps: float) -> int:
    return int(round(k * NS / fps))


def parse_subscriber_counts(entries: list[str]) -> dict[str, int]:
    """'TOPIC=N' strings -> {topic: N}; a bare 'TOPIC' means N = 1. Raises ValueError on a bad entry."""
    counts = {}
    for entry in entries:
        topic, _, n = str(entry).partition("=")
        if not topic.startswith("/") or (n and not n.isdigit()):
            raise ValueError(f"wait_for_subscriptions entry {entry!r}: expected '/topic=N' with N a whole number")
        counts[topic] = int(n) if n else 1
    return counts


def in_burst(pos: int, burst_at: int, burst_frames: int) -> bool:
    return burst_at >= 0 and burst_at <= pos < burst_at + burst_frames


def delivery_schedule(total: int, swap_every: int = 0, burst_at: int = -1, burst_frames: int = 0,
                      burst_factor: float = 10.0):
    """Delivery order of a camera stream with the sim's faults, lazily (a loop is endless).

    Yields (stream position, due time in frame periods after the first frame, swapped) in delivery
    order: normally (j, j); with ``swap_every`` N, frame j = kN - 1 is delivered right after j + 1
    (swapped True on the later one); frames of a burst [burst_at, burst_at + burst_frames) are held
    until the last of them is captured and then delivered at ``burst_factor`` x the frame rate."""
    held: list[int] = []
    pos = 0
    while pos < total:
        if in_burst(pos, burst_at, burst_frames):
            held.append(pos)
            if len(held) == burst_frames or pos + 1 == total:
                t0 = float(held[-1])
                for i, p in enumerate(held):
                    yield p, t0 + i / burst_factor, False
                held.clear()
            pos += 1
            continue
        if swap_every and (pos + 1) % swap_every == 0 and pos + 1 < total \
                and not in_burst(pos + 1, burst_at, burst_frames):
            yield pos + 1, float(pos + 1), False
            yield pos, float(pos + 1), True
            pos += 2
            continue
        yield pos, float(pos), False
        pos += 1


@dataclass
class BagFrame:
    """One image of the bag and the messages that share its header stamp (raw CDR bytes)."""

    image: bytes
    extras: dict = field(default_factory=dict)  # topic -> CDR bytes


def load_frames(path: str, topics: list[str]) -> tuple[list[BagFrame], list[str], str]:
    """Images of the bag in order, each with the ``topics`` messages of the same header stamp.

    Returns (frames, missing topics, image message type). Raises BagError without images."""
    from gm_detect.bag import deserialize

    with BagReader(path) as r:
        info = r.topics()
        if BAG_IMAGE_TOPIC not in info or info[BAG_IMAGE_TOPIC].count == 0:
            raise BagError(f"{path}: no {BAG_IMAGE_TOPIC} images to play (bag has {', '.join(sorted(info))})")
        missing = [t for t in topics if t not in info]
        present = [t for t in topics if t in info]
        frames: list[BagFrame] = []
        by_stamp: dict[int, BagFrame] = {}
        pending: dict[int, dict] = {}
        for topic, msgtype, _, data in r.raw_messages([BAG_IMAGE_TOPIC] + present):
            st = deserialize(data, msgtype).header.stamp
            key = int(st.sec) * NS + int(st.nanosec)
            if topic == BAG_IMAGE_TOPIC:
                fr = BagFrame(data, pending.pop(key, {}))
                frames.append(fr)
                by_stamp[key] = fr
            elif key in by_stamp:
                by_stamp[key].extras[topic] = data
            else:
                pending.setdefault(key, {})[topic] = data
        return frames, missing, info[BAG_IMAGE_TOPIC].msgtype


class CameraSim(Node):
    def __init__(self):
        super().__init__("gm_camera_sim")
        self.bag = declare(self, "bag", "", "Bag whose /camera/image/compressed images are played as a camera.")
        self.fps = declare(self, "fps", 30.0, "Camera frame rate, Hz (capture stamps are on this grid).",
                           low=0.1, high=1000.0)
        self.loop = declare(self, "loop", False, "Play the bag again and again (stamps keep increasing).")
        self.max_frames = declare(self, "max_frames", 0, "Stop after this many frames (0 = at the end of the "
                                  "bag, or never with loop).", low=0, high=2**31 - 1)
        self.output = declare(self, "output", "compressed", "compressed: the bag's JPEGs as "
                              "sensor_msgs/CompressedImage; raw: decoded to sensor_msgs/Image bgr8.", choices=OUTPUTS)
        topic = declare(self, "image_topic", "", "Image output topic ('' = /camera/image/compressed or "
                        "/camera/image_raw by output).")
        self.image_topic = topic or DEFAULT_TOPICS[self.output]
        rel = declare(self, "image_reliability", "best_effort", "QoS reliability of the images (best_effort = a "
                      "camera driver's sensor-data QoS).", choices=RELIABILITIES)
        depth = declare(self, "image_depth", 5, "QoS history depth of the images.", low=1, high=1000)
        self.info_topic = declare(self, "camera_info_topic", CAMERA_INFO_TOPIC,
                                  "sensor_msgs/CameraInfo output ('' = off).")
        self.ground_truth = declare(self, "ground_truth", False, "Also publish /gt/body and /gt/camera_pose "
                                    "(restamped, renumbered) for the simulated detector.")
        self.frame_id = declare(self, "frame_id", "camera", "header.frame_id of images and CameraInfo.")
        self.start_delay = declare(self, "start_delay_s", 1.0, "Wait this long after start (DDS discovery), s.",
                                   low=0.0, high=600.0)
        self.wait_subs = declare(self, "wait_for_subscribers_s", 0.0, "Then wait up to this long for an image "
                                 "subscriber (and the wait_for_publishers), s (0 = a camera does not wait).",
                                 low=0.0, high=600.0)
        self.wait_image = declare(self, "wait_for_image_subscriber", True, "With wait_for_subscribers_s: wait for "
                                  "an image subscriber (false where no node reads the images, e.g. the simulated "
                                  "detector without odometry: the wait would always run out).")
        self.wait_pubs = list(declare(self, "wait_for_publishers", [], "Topics that must have a publisher before "
                                      "the first frame (e.g. /estimator/global: the graph is up), within "
                                      "wait_for_subscribers_s."))
        self.wait_subscribed = parse_subscriber_counts(declare(
            self, "wait_for_subscriptions", [], "'TOPIC=N': a topic this node publishes that must have N "
            "subscribers before the first frame (e.g. /gt/body=2: the simulated detector and a recorder), within "
            "wait_for_subscribers_s."))
        self.duplicate_every = declare(self, "duplicate_every", 0, "Fault: publish every N-th frame twice with "
                                       "the same stamp (0 = off).", low=0, high=1000000)
        self.swap_every = declare(self, "swap_every", 0, "Fault: publish every N-th frame after the next one "
                                  "(out-of-order stamps; 0 = off).", low=0, high=1000000)
        self.burst_at = declare(self, "burst_at_frame", -1, "Fault: first frame of a held-back burst (-1 = off).",
                                low=-1, high=2**31 - 1)
        self.burst_frames = declare(self, "burst_frames", 30, "Fault: frames held back and then burst.",
                                    low=1, high=100000)
        self.burst_factor = declare(self, "burst_factor", 10.0, "Fault: the burst is delivered at this many "
                                    "times fps.", low=1.0, high=1000.0)
        if not self.bag:
            raise BagError("parameter 'bag' is empty: give the bag to play as a camera")
        wanted = [CAMERA_INFO_TOPIC] if self.info_topic else []
        if self.ground_truth:
            wanted += [GT_BODY_TOPIC, GT_CAMERA_TOPIC]
        self.frames, missing, _ = load_frames(self.bag, wanted)
        self.diag = Diagnostics.declare(self, "gm_eval", status_keys=(
            "frames_published_hz", "frames_published", "loops", "duplicated", "swapped", "burst_frames",
            "late_publish"))
        for t in missing:
            self.diag.degrade("missing_topic", f"{self.bag} has no {t}: it is not published")
        from sensor_msgs.msg import CameraInfo, CompressedImage, Image

        self._CompressedImage, self._CameraInfo = CompressedImage, CameraInfo
        img_qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=int(depth),
                             reliability=ReliabilityPolicy.BEST_EFFORT if rel == "best_effort"
                             else ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
        small_qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=GT_DEPTH, reliability=ReliabilityPolicy.RELIABLE)
        self.pub_image = self.create_publisher(Image if self.output == "raw" else CompressedImage,
                                               self.image_topic, img_qos)
        self.pubs = {}
        if self.info_topic and CAMERA_INFO_TOPIC not in missing:
            self.pubs[CAMERA_INFO_TOPIC] = (self.create_publisher(CameraInfo, self.info_topic, small_qos), CameraInfo)
        if self.ground_truth:
            from geometry_msgs.msg import PoseStamped
            from gm_msgs.msg import GroundTruthBody

            for t, cls in ((GT_BODY_TOPIC, GroundTruthBody), (GT_CAMERA_TOPIC, PoseStamped)):
                if t not in missing:
                    self.pubs[t] = (self.create_publisher(cls, t, small_qos), cls)
        for t in self.wait_subscribed:
            if t not in self.pubs:  # a typo, or a topic the bag lacks: say so rather than skip it unnoticed
                self.get_logger().warning(f"wait_for_subscriptions: this node does not publish {t}; not waiting "
                                          "for its subscribers")
        self.done = False
        self.published = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="gm_camera_sim", daemon=True)
        self._thread.start()
        self.get_logger().info(f"camera sim: {len(self.frames)} frames of {self.bag} at {self.fps:g} Hz -> "
                               f"{self.image_topic} ({self.output}, {rel}){', looping' if self.loop else ''}"
                               f"{', with ground truth' if self.ground_truth else ''}")

    # ------------------------------------------------------------------ schedule
    def _in_burst(self, pos: int) -> bool:
        return in_burst(pos, self.burst_at, self.burst_frames)

    def _iter_schedule(self):
        for pos, due, swapped in delivery_schedule(self._total_frames(), self.swap_every, self.burst_at,
                                                   self.burst_frames, self.burst_factor):
            if swapped:
                self.diag.count("swapped")
            yield pos, due

    def _total_frames(self) -> int:
        if self.max_frames:
            return int(self.max_frames)
        if self.loop:
            return 2**62
        return len(self.frames)

    # ------------------------------------------------------------------ publishing thread
    def _wait_ready(self) -> bool:
        t0 = time.monotonic()
        while time.monotonic() - t0 < self.start_delay:
            if self._stop.wait(SLEEP_SLICE_S):
                return False
        t1 = time.monotonic()

        def ready():
            return ((not self.wait_image or self.pub_image.get_subscription_count() > 0)
                    and all(self.count_publishers(t) > 0 for t in self.wait_pubs)
                    and all(self.count_subscribers(t) >= n for t, n in self.wait_subscribed.items()
                            if t in self.pubs))

        while self.wait_subs > 0 and not ready() and time.monotonic() - t1 < self.wait_subs:
            if self._stop.wait(SLEEP_SLICE_S):
                return False
        if self.wait_subs > 0 and not ready():
            self.diag.degrade("started_unready", f"the graph was not ready within {self.wait_subs:g} s: "
                              "publishing anyway")
        return True

    def _run(self):
        try:
            if not self._wait_ready():
                return
            k0 = int(time.time_ns() * self.fps // NS) + 1
            for pos, due in self._iter_schedule():
                if self._stop.is_set():
                    return
                k = k0 + pos
                t_due = (k0 + due) / self.fps
                while True:
                    left = t_due - time.time()
                    if left <= 0:
                        break
                    if self._stop.wait(min(left, SLEEP_SLICE_S)):
                        return
                if -left > 1.0 / self.fps:
                    self.diag.count("late_publish")
                self._publish_frame(pos, k)
                if self.duplicate_every and (pos + 1) % self.duplicate_every == 0:
                    self._publish_frame(pos, k, duplicate=True)
        except Exception as exc:  # noqa: BLE001 -- report, then end like the end of the bag
            self.get_logger().error(f"camera sim stopped: {type(exc).__name__}: {exc}")
        finally:
            self.done = True

    def _publish_frame(self, pos: int, k: int, duplicate: bool = False) -> None:
        n = len(self.frames)
        fr = self.frames[pos % n]
        if pos and pos % n == 0 and not duplicate:
            self.diag.count("loops")
        stamp_ns = stamp_of_index(k, self.fps)
        from builtin_interfaces.msg import Time

        stamp = Time(sec=stamp_ns // NS, nanosec=stamp_ns % NS)
        img = deserialize_message(fr.image, self._CompressedImage)
        img.header.stamp = stamp
        img.header.frame_id = self.frame_id
        if self.output == "raw":
            from gm_detect.image_codec import compressed_to_bgr, numpy_to_image

            img = numpy_to_image(compressed_to_bgr(img), "bgr8", header=img.header)
        for topic, (pub, cls) in self.pubs.items():
            data = fr.extras.get(topic)
            if data is None:
                self.diag.degrade(f"missing_message:{topic}", f"bag frame {pos % n} has no {topic} message")
                continue
            m = deserialize_message(data, cls)
            m.header.stamp = stamp
            if topic == CAMERA_INFO_TOPIC:
                m.header.frame_id = self.frame_id
            if topic == GT_BODY_TOPIC:
                m.frame_index = k
            pub.publish(m)
        self.pub_image.publish(img)
        self.published += 1
        self.diag.tick("frames_published")
        if duplicate:
            self.diag.count("duplicated")
        if self._in_burst(pos) and not duplicate:
            self.diag.count("burst_frames")

    def close(self):
        self._stop.set()
        self._thread.join(2.0)
        self.diag.publish()  # the final counts (the periodic ones may be up to a period old)
        self.get_logger().info(f"camera sim: published {self.published} frames")


NODE = CameraSim


def main(args=None) -> int:
    return run_main("gm-camera-sim", CameraSim, args, errors=(BagError, ValueError), done=lambda n: n.done,
                    on_shutdown=lambda n: n.close())


if __name__ == "__main__":
    sys.exit(main())
