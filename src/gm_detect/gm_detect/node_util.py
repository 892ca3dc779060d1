"""Small rclpy helpers shared by the detector nodes: typed parameters with descriptions and
ranges, and a counter that logs each kind of problem once."""
from __future__ import annotations

import sys
import threading
from collections import Counter

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor

__all__ = ["declare", "ProblemCounter", "log_final"]


def declare(node, name: str, default, description: str, *, lo=None, hi=None, choices=None,
            read_only: bool = True):
    """Declare a parameter with a description (and a range or choices) and return its value.

    ``lo``/``hi``: inclusive range (int or float, by the default's type). ``choices``: allowed
    strings, listed in the description and checked here (ROS has no string enum descriptor).
    Read-only by default: the nodes read parameters once at start.
    """
    desc = description
    if choices:
        desc += f" One of: {', '.join(choices)}."
    d = ParameterDescriptor(description=desc, read_only=read_only)
    if lo is not None and hi is not None:
        if isinstance(default, bool):
            raise TypeError("ranges do not apply to bools")
        if isinstance(default, int):
            d.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=0)]
        else:
            d.floating_point_range = [FloatingPointRange(from_value=float(lo), to_value=float(hi),
                                                         step=0.0)]
    value = node.declare_parameter(name, default, d).value
    if choices and value not in choices:
        raise ValueError(f"parameter {name}={value!r} must be one of {list(choices)}")
    return value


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
