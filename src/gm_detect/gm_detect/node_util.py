"""Small helpers shared by the detector nodes: a counter that logs each kind of problem once,
and a logger that still works after shutdown. (Parameters: gm_estimator.ros_runtime.declare.)"""
from __future__ import annotations

import sys
import threading
from collections import Counter


__all__ = ["ProblemCounter", "log_final"]


class ProblemCounter:
    """Counts problems by kind (e.g. ``"unsupported_encoding:yuv420"``) and logs the first of
    each kind as a warning, later ones only at debug level, so a bad stream cannot flood logs.
    Thread-safe."""

    def __init__(self, logger):
        self._logger = logger
        self._counts: Counter[str] = Counter()
        self._lock = threading.Lock()

    def report(self, kind: str, detail: str) -> None:
        with self._lock:
            self._counts[kind] += 1
            first = self._counts[kind] == 1
        if first:
            self._logger.warning(f"{kind}: {detail} (logged once for this kind; further ones counted, "
                                 f"frames skipped)")
        else:
            self._logger.debug(f"{kind} #{self._counts[kind]}: {detail}")

    def counts(self) -> dict[str, int]:
        with self._lock:
            return dict(self._counts)

    def total(self) -> int:
        with self._lock:
            return sum(self._counts.values())


def log_final(node, text: str) -> None:
    """Log at shutdown: via the node's logger while its context is alive, else to stderr
    (after Ctrl-C rclpy has already shut the context down and /rosout is gone)."""
    if node.context.ok():
        node.get_logger().info(text)
    else:
        print(f"[{node.get_name()}] {text}", file=sys.stderr)
