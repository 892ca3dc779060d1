"""Diagnostics shared by gm's nodes: counters, rates and gauges published as
diagnostic_msgs/DiagnosticArray on /diagnostics, a one-line status log every few seconds, and
degradations (bad input, dropped frames, a missing peer) counted by kind and logged once per kind.

Every node uses it the same way::

    self.diag = Diagnostics.declare(self, "gm_odometry")   # declares the two period parameters
    self.diag.tick("frames_in")                             # an event: counted, and a rate over 5 s
    self.diag.count("bias_requests")                        # a counter
    self.diag.set("queue_depth", 3)                         # a gauge (last value)
    self.diag.gauge("queue_depth", lambda: q.qsize())       # or a gauge read at publish time
    self.diag.degrade("dropped_behind", "frame 812 was 1.7 s old")  # counted + logged once per kind

One DiagnosticStatus per node (name = the node's name, hardware_id = its package); its key/values
are the counters, the gauges, the rates (``<event>_hz``) and the degradation counts
(``degraded.<kind>``). Level: WARN while a degradation was counted in the last ``WARN_HOLD_S``
seconds or ``set_condition`` holds one, else OK. Everything is thread-safe (the estimator's worker
thread counts too). No ROS types leak out: ``snapshot()`` returns a plain dict (tests, the soak).
"""
from __future__ import annotations

import threading
import time
from collections import Counter, deque
from typing import Callable

DIAGNOSTICS_TOPIC = "/diagnostics"
DEFAULT_PERIOD_S = 1.0
"""How often a node publishes its DiagnosticArray."""
DEFAULT_STATUS_LOG_S = 5.0
"""How often a node logs its one-line status."""
RATE_WINDOW_S = 5.0
"""Rates are events per second over this trailing window."""
WARN_HOLD_S = 10.0
"""A degradation keeps the status at WARN for this long after it was last counted."""
REPEAT_LOG_EVERY = 100
"""After the first (logged) occurrence of a degradation kind, every this-many-th is logged again."""
DEGRADED_PREFIX = "degraded."


class RateMeter:
    """Events per second over a trailing window (monotonic clock)."""

    def __init__(self, window_s: float = RATE_WINDOW_S):
        self.window_s = float(window_s)
        self._t: deque[float] = deque()
        self.total = 0

    def tick(self, n: int = 1, now: float | None = None) -> None:
        now = time.monotonic() if now is None else now
        for _ in range(int(n)):
            self._t.append(now)
        self.total += int(n)
        self._trim(now)

    def _trim(self, now: float) -> None:
        while self._t and now - self._t[0] > self.window_s:
            self._t.popleft()

    def rate(self, now: float | None = None) -> float:
        now = time.monotonic() if now is None else now
        self._trim(now)
        return len(self._t) / self.window_s


class Diagnostics:
    """See the module docstring. ``node`` is an rclpy Node; ``period_s``/``log_period_s`` 0 = off."""

    def __init__(self, node, hardware_id: str, *, period_s: float = DEFAULT_PERIOD_S,
                 log_period_s: float = DEFAULT_STATUS_LOG_S, topic: str = DIAGNOSTICS_TOPIC,
                 status_keys: tuple[str, ...] | None = None):
        from diagnostic_msgs.msg import DiagnosticArray

        self.node = node
        self.hardware_id = hardware_id
        self.status_keys = status_keys
        self._lock = threading.Lock()
        self._counters: Counter[str] = Counter()
        self._values: dict[str, object] = {}
        self._gauges: dict[str, Callable[[], object]] = {}
        self._rates: dict[str, RateMeter] = {}
        self._degraded: Counter[str] = Counter()
        self._last_degraded: tuple[float, str] | None = None
        self._conditions: dict[str, str] = {}
        self._sources: list[Callable[[], dict]] = []
        self.pub = node.create_publisher(DiagnosticArray, topic, 10)
        if period_s > 0:
            node.create_timer(float(period_s), self.publish)
        if log_period_s > 0:
            node.create_timer(float(log_period_s), self.log_status)

    @classmethod
    def declare(cls, node, hardware_id: str, *, period_s: float = DEFAULT_PERIOD_S,
                log_period_s: float = DEFAULT_STATUS_LOG_S, status_keys: tuple[str, ...] | None = None,
                period_param: str = "diagnostics_period_s") -> "Diagnostics":
        """Declare ``diagnostics_period_s`` (or ``period_param``) and ``status_log_period_s`` on the
        node, then build it. ``status_keys``: the keys the one-line status shows (default: all)."""
        from .ros_runtime import declare

        if node.has_parameter(period_param):  # a node that declared its own period (e.g. stats_period_s)
            period = float(node.get_parameter(period_param).value)
        else:
            period = declare(node, period_param, float(period_s),
                             f"Publish counters and rates on {DIAGNOSTICS_TOPIC} this often, s (0 = off).",
                             low=0.0, high=3600.0)
        log_period = declare(node, "status_log_period_s", float(log_period_s),
                             "Log a one-line status this often, s (0 = off).", low=0.0, high=3600.0)
        return cls(node, hardware_id, period_s=period, log_period_s=log_period, status_keys=status_keys)

    # ------------------------------------------------------------------ recording
    def count(self, key: str, n: int = 1) -> None:
        with self._lock:
            self._counters[key] += int(n)

    def tick(self, key: str, n: int = 1) -> None:
        """An event: counts ``key`` and feeds the rate ``key_hz``."""
        with self._lock:
            self._counters[key] += int(n)
            self._rates.setdefault(key, RateMeter()).tick(n)

    def set(self, key: str, value) -> None:
        with self._lock:
            self._values[key] = value

    def gauge(self, key: str, fn: Callable[[], object]) -> None:
        with self._lock:
            self._gauges[key] = fn

    def add_source(self, fn: Callable[[], dict]) -> None:
        """Extra key/values read at publish time (e.g. a node's existing counter dict)."""
        with self._lock:
            self._sources.append(fn)

    def degrade(self, kind: str, detail: str, n: int = 1, log: bool = True) -> None:
        """Count a degradation of ``kind``; its first occurrence (and every REPEAT_LOG_EVERY-th) is
        logged as a warning, so a bad stream cannot flood the log (``log=False``: the caller logs)."""
        with self._lock:
            before = self._degraded[kind]
            self._degraded[kind] += int(n)
            after = self._degraded[kind]
            self._last_degraded = (time.monotonic(), kind)
        if not log:
            return
        if before == 0:
            self._warn(f"degraded ({kind}): {detail} [logged once; further ones are counted on "
                       f"{DIAGNOSTICS_TOPIC} as {DEGRADED_PREFIX}{kind}]")
        elif before // REPEAT_LOG_EVERY != after // REPEAT_LOG_EVERY:
            self._warn(f"degraded ({kind}): {after} so far; latest: {detail}")

    def set_condition(self, name: str, text: str | None) -> None:
        """A standing condition (e.g. 'odometry absent: cVAE-only'); None clears it. Holds WARN."""
        with self._lock:
            if text is None:
                self._conditions.pop(name, None)
            else:
                self._conditions[name] = text

    # ------------------------------------------------------------------ reading
    def degraded(self, kind: str) -> int:
        with self._lock:
            return self._degraded[kind]

    def snapshot(self) -> dict:
        """Every key/value as plain python values (what publish() sends, before str())."""
        with self._lock:
            out: dict = dict(self._counters)
            out.update(self._values)
            gauges = dict(self._gauges)
            now = time.monotonic()
            for k, r in self._rates.items():
                out[f"{k}_hz"] = round(r.rate(now), 2)
            for k, n in self._degraded.items():
                out[DEGRADED_PREFIX + k] = n
            conditions = dict(self._conditions)
            sources = list(self._sources)
        for fn in sources:
            try:
                out.update(fn())
            except Exception as exc:  # noqa: BLE001
                out["source_error"] = f"{type(exc).__name__}: {exc}"
        for k, fn in gauges.items():
            try:
                out[k] = fn()
            except Exception as exc:  # noqa: BLE001 -- a gauge must never break publishing
                out[k] = f"error: {type(exc).__name__}"
        for k, v in conditions.items():
            out[f"condition.{k}"] = v
        return out

    def level_and_message(self) -> tuple[int, str]:
        from diagnostic_msgs.msg import DiagnosticStatus

        with self._lock:
            conditions = list(self._conditions.values())
            recent = (self._last_degraded is not None
                      and time.monotonic() - self._last_degraded[0] < WARN_HOLD_S)
            kind = self._last_degraded[1] if self._last_degraded else ""
        if conditions:
            return DiagnosticStatus.WARN, "; ".join(conditions)
        if recent:
            return DiagnosticStatus.WARN, f"degraded: {kind}"
        return DiagnosticStatus.OK, "ok"

    def status_line(self) -> str:
        snap = self.snapshot()
        keys = self.status_keys
        if keys is None:
            items = sorted(snap.items())
        else:
            items = [(k, snap[k]) for k in keys if k in snap]
            items += sorted((k, v) for k, v in snap.items() if k.startswith(DEGRADED_PREFIX)
                            or k.startswith("condition."))
        from diagnostic_msgs.msg import DiagnosticStatus

        level, msg = self.level_and_message()
        fmt = lambda v: f"{v:.3g}" if isinstance(v, float) else str(v)  # noqa: E731
        word = "OK" if level == DiagnosticStatus.OK else "WARN"
        return f"status {word} ({msg}): " + ", ".join(f"{k} {fmt(v)}" for k, v in items)

    # ------------------------------------------------------------------ output
    def to_msg(self):
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

        level, message = self.level_and_message()
        st = DiagnosticStatus(name=self.node.get_name(), hardware_id=self.hardware_id, level=level, message=message)
        st.values = [KeyValue(key=str(k), value=str(v)) for k, v in sorted(self.snapshot().items())]
        arr = DiagnosticArray(status=[st])
        arr.header.stamp = self.node.get_clock().now().to_msg()
        return arr

    def publish(self) -> None:
        if self.node.context.ok():
            self.pub.publish(self.to_msg())

    def log_status(self) -> None:
        if self.node.context.ok():
            self.node.get_logger().info(self.status_line())

    def _warn(self, text: str) -> None:
        try:
            self.node.get_logger().warning(text)
        except Exception:  # noqa: BLE001 -- after shutdown the logger may be gone
            import sys
            print(f"[{self.node.get_name()}] {text}", file=sys.stderr)


def level_int(level) -> int:
    """DiagnosticStatus.level as an int (rclpy gives a one-byte ``bytes``)."""
    return int.from_bytes(level, "little") if isinstance(level, (bytes, bytearray)) else int(level)


def status_values(status) -> dict[str, str]:
    """diagnostic_msgs/DiagnosticStatus key/values as a dict (for monitors and tests)."""
    return {kv.key: kv.value for kv in status.values}
