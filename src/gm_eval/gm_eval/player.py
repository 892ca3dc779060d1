"""Bag player node: replays a rosbag2 bag onto ROS 2 topics.

Modes (parameter `rate`):
- `rate > 0`: paced by the bag's log times, scaled (1.0 = real time, 2.0 = twice as fast);
- `rate == 0`: as fast as possible, optionally paced by subscribers: with `pace_topics` set,
  the player keeps at most `max_ahead` messages of `pace_source` in flight beyond the count
  received on every pace topic (so a slow estimator is never flooded).

Messages are published as the bag's raw CDR bytes (no decode/encode round trip).
"""
from __future__ import annotations

import sys
import time

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from gm_detect.bag import BagError, BagReader
from gm_estimator.ros_runtime import declare, import_message, run_main

STATUS_PERIOD_S = 5.0
ACK_TIMEOUT_S = 5.0  # per publisher, at the end of the bag


class BagPlayer(Node):
    def __init__(self):
        super().__init__("gm_player")
        self.bag_path = declare(self, "bag", "", "Path of the rosbag2 bag to play.")
        topics = declare(self, "topics", [], "Topics to play (empty: all topics of the bag).")
        self.rate = declare(self, "rate", 1.0, "Playback rate factor; 0 = as fast as possible.",
                            low=0.0, high=1000.0)
        self.start_delay = declare(self, "start_delay_s", 0.5,
                                   "Seconds to wait after creating publishers (DDS discovery).",
                                   low=0.0, high=60.0)
        self.wait_subs = declare(self, "wait_for_subscribers_s", 5.0,
                                 "Wait up to this long for every topic to have a subscriber.",
                                 low=0.0, high=600.0)
        self.pace_topics = list(declare(self, "pace_topics", [],
                                        "With rate 0: topics whose message counts pace the player."))
        self.pace_source = declare(self, "pace_source", "",
                                   "With pace_topics: the played topic whose messages are paced.")
        self.max_ahead = declare(self, "max_ahead", 30,
                                 "With pace_topics: messages of pace_source allowed in flight.",
                                 low=1, high=100000)
        self.pace_stall_s = declare(self, "pace_stall_s", 0.0,
                                    "With pace_topics: give up (exit code 1) when the player is held back "
                                    "and no pace topic advanced for this long, s (0 = wait for ever).",
                                    low=0.0, high=86400.0)
        self.depth = declare(self, "qos_depth", 1000, "Publisher history depth (reliable QoS).",
                             low=1, high=100000)
        if not self.bag_path:
            raise BagError("parameter 'bag' is empty: give the bag to play")
        self.reader = BagReader(self.bag_path)
        info = self.reader.topics()
        self.topics = list(topics) or sorted(info)
        self.reader.require(self.topics)
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=self.depth,
                         reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
        self.pubs = {}
        for t in self.topics:
            try:
                cls = import_message(info[t].msgtype)
            except LookupError as exc:
                raise BagError(f"{self.bag_path}: topic {t}: {exc}") from None
            self.pubs[t] = self.create_publisher(cls, t, qos)
        self.pace_counts = {t: 0 for t in self.pace_topics}
        for t in self.pace_topics:
            self.create_subscription(import_message(self._topic_type_or_raise(t)), t, self._make_pace_cb(t),
                                     QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
        self.published = {t: 0 for t in self.topics}
        self.done = False
        self._iter = None
        self._t0_wall = None
        self._t0_bag = None
        self._pending = None
        self._created = time.monotonic()
        self._pace_progress = self._created
        self._last_status = time.monotonic()
        self.timer = self.create_timer(0.002, self._tick)
        self.get_logger().info(
            f"playing {self.bag_path}: {len(self.topics)} topics, "
            f"{sum(info[t].count for t in self.topics)} messages, rate {self.rate:g}")

    def _topic_type_or_raise(self, topic: str) -> str:
        """Type of a pace topic: from the graph (it may be produced by another node)."""
        deadline = time.monotonic() + max(self.wait_subs, 1.0)
        while time.monotonic() < deadline:
            for name, types in self.get_topic_names_and_types():
                if name == topic and types:
                    return types[0]
            time.sleep(0.1)
        raise BagError(f"pace topic {topic} not seen on the graph within {self.wait_subs:g} s")

    def _make_pace_cb(self, topic):
        def cb(_msg):
            self.pace_counts[topic] += 1
            self._pace_progress = time.monotonic()
        return cb

    def _check_stall(self) -> None:
        """Held back by the pace topics: give up when none advanced for pace_stall_s (a stalled consumer
        would otherwise hold the whole graph for ever)."""
        if self.pace_stall_s <= 0:
            return
        held = time.monotonic() - self._pace_progress
        if held > self.pace_stall_s:
            sent = self.published.get(self.pace_source, 0)
            counts = ", ".join(f"{t} {c}" for t, c in self.pace_counts.items())
            self.get_logger().error(f"held back for {held:.0f} s: {sent} messages of {self.pace_source} sent, "
                                    f"answered: {counts}; the consumer is stalled or lost them: giving up")
            raise SystemExit(1)

    def _ready_to_start(self) -> bool:
        waited = time.monotonic() - self._created
        if waited < self.start_delay:
            return False
        if waited < self.start_delay + self.wait_subs:
            if any(p.get_subscription_count() == 0 for p in self.pubs.values()):
                return False
            # A pace topic's producer (e.g. the estimator) creates its publisher after its own
            # subscriptions: once it is visible, the producer is listening too.
            if any(self.count_publishers(t) == 0 for t in self.pace_topics):
                return False
            return True
        unheard = [t for t, p in self.pubs.items() if p.get_subscription_count() == 0]
        if unheard:  # say so: a topic nobody reads cost the whole wait
            self.get_logger().warning(f"no subscriber on {', '.join(unheard)} after {self.wait_subs:g} s: "
                                      "playing anyway")
        return True

    def _paced_out(self) -> bool:
        if self.rate > 0 or not self.pace_topics or not self.pace_source:
            return False
        sent = self.published.get(self.pace_source, 0)
        return any(sent - c >= self.max_ahead for c in self.pace_counts.values())

    def _tick(self):
        if self.done:
            return
        if self._iter is None:
            if not self._ready_to_start():
                return
            self._iter = self.reader.raw_messages(self.topics)
            self._t0_wall = time.monotonic()
        budget_end = time.monotonic() + 0.05  # yield to the executor regularly
        while time.monotonic() < budget_end:
            if self._pending is None:
                self._pending = next(self._iter, None)
                if self._pending is None:
                    self._finish()
                    return
            topic, _msgtype, stamp, data = self._pending
            if self._t0_bag is None:
                self._t0_bag = stamp
            if self.rate > 0:
                due = self._t0_wall + (stamp - self._t0_bag) / 1e9 / self.rate
                if time.monotonic() < due:
                    break
            elif topic == self.pace_source and self._paced_out():
                self._check_stall()
                break
            self.pubs[topic].publish(data)
            self.published[topic] += 1
            self._pace_progress = time.monotonic()
            self._pending = None
        if time.monotonic() - self._last_status > STATUS_PERIOD_S:
            self._last_status = time.monotonic()
            self.get_logger().info(f"played {sum(self.published.values())} messages")

    def _finish(self):
        # Reliable delivery: wait until subscribers acknowledged everything before exiting.
        from rclpy.duration import Duration
        for pub in self.pubs.values():
            pub.wait_for_all_acked(Duration(seconds=ACK_TIMEOUT_S))
        self.done = True
        self.get_logger().info("finished: " + ", ".join(f"{t} {n}" for t, n in self.published.items()))


def main(args=None) -> int:
    return run_main("gm-player", BagPlayer, args, errors=(BagError,), done=lambda n: n.done,
                    on_shutdown=lambda n: n.reader.close())

NODE = BagPlayer


if __name__ == "__main__":
    sys.exit(main())
