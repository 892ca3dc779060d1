"""Recorder node: writes chosen topics to a rosbag2 bag (MCAP storage).

Subscriptions are raw (CDR bytes straight into the bag). Topic types come from the graph
(discovery is retried until every requested topic is seen) or from `types` entries
'topic=pkg/msg/Type'. The bag is flushed every `flush_period_s` and closed on SIGINT/SIGTERM
or when `stop_after_idle_s` passes without a message: a stopped recorder always leaves a
complete bag. After SIGKILL, everything up to the last flush is on disk (`gm-bag recover`).
"""
from __future__ import annotations

import sys
import time

from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

from gm_detect.bag import BagError, BagWriter
from gm_estimator.ros_runtime import declare, import_message, run_main

DISCOVERY_PERIOD_S = 0.2


class BagRecorder(Node):
    def __init__(self):
        super().__init__("gm_recorder")
        out = declare(self, "bag", "", "Output bag path (a new folder).")
        self.topics = list(declare(self, "topics", [], "Topics to record."))
        types = list(declare(self, "types", [], "Explicit types, entries 'topic=pkg/msg/Type'."))
        self.flush_period = declare(self, "flush_period_s", 1.0,
                                    "Flush pending data to disk this often (bounds loss on SIGKILL).",
                                    low=0.05, high=3600.0)
        self.idle_stop = declare(self, "stop_after_idle_s", 0.0,
                                 "Stop after this long without a message once one arrived (0: never).",
                                 low=0.0, high=86400.0)
        depth = declare(self, "qos_depth", 1000, "Subscription history depth.", low=1, high=100000)
        best_effort = declare(self, "best_effort", False, "Subscribe with best-effort QoS (live sensors).")
        if not out:
            raise BagError("parameter 'bag' is empty: give the output bag path")
        if not self.topics:
            raise BagError("parameter 'topics' is empty: name the topics to record")
        self.known_types = {}
        for entry in types:
            topic, _, msgtype = entry.partition("=")
            if not msgtype:
                raise BagError(f"types entry {entry!r} is not 'topic=pkg/msg/Type'")
            self.known_types[topic] = msgtype
        self.writer = BagWriter(out)
        self.qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                              reliability=ReliabilityPolicy.BEST_EFFORT if best_effort
                              else ReliabilityPolicy.RELIABLE)
        self.subs = {}
        self.last_msg = None
        self.done = False
        self._subscribe_known()
        self.create_timer(DISCOVERY_PERIOD_S, self._discover)
        self.create_timer(self.flush_period, self.writer.flush)
        if self.idle_stop > 0:
            self.create_timer(0.1, self._check_idle)
        self.get_logger().info(f"recording {len(self.topics)} topics to {out}")

    def _subscribe(self, topic: str, msgtype: str):
        cls = import_message(msgtype)
        self.writer.add_topic(topic, msgtype)

        def cb(data: bytes, topic=topic, msgtype=msgtype):
            self.writer.write_raw(topic, msgtype, data, time.time_ns())
            self.last_msg = time.monotonic()

        self.subs[topic] = self.create_subscription(cls, topic, cb, self.qos, raw=True)

    def _subscribe_known(self):
        for topic, msgtype in self.known_types.items():
            if topic in self.topics and topic not in self.subs:
                self._subscribe(topic, msgtype)

    def _discover(self):
        missing = [t for t in self.topics if t not in self.subs]
        if not missing:
            return
        graph = dict(self.get_topic_names_and_types())
        for t in missing:
            if graph.get(t):
                self._subscribe(t, graph[t][0])

    def _check_idle(self):
        if self.last_msg is not None and time.monotonic() - self.last_msg > self.idle_stop:
            self.done = True

    def close(self):
        self.writer.close()
        counts = ", ".join(f"{t} {n}" for t, n in self.writer.counts.items())
        self.get_logger().info(f"closed {self.writer.path}: {counts or 'no messages'}")


def main(args=None) -> int:
    return run_main("gm-recorder", BagRecorder, args, errors=(BagError,), done=lambda n: n.done,
                    on_shutdown=lambda n: n.close())

NODE = BagRecorder


if __name__ == "__main__":
    sys.exit(main())
