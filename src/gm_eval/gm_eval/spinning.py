"""An rclpy node in a context of its own, spun by a background thread.

For small observers inside a tool's own process (gm-run's EstimateMonitor, gm-live's LatencyMonitor)
and for tests (tests/rosproc.py): the process keeps its main thread, and the node's context is shut
down on close() without touching any other rclpy context of the process.

    with SpinningNode("gm_observer") as sn:           # spins at once
        sn.node.create_subscription(...)
    sn = SpinningNode("gm_monitor", start=False)      # create subscriptions first, then spin
    sn.node.create_subscription(...); sn.start(); ...; sn.close()
"""
from __future__ import annotations

import threading

SPIN_TIMEOUT_S = 0.05
"""spin_once timeout: how long the thread may take to notice close()."""
JOIN_TIMEOUT_S = 5.0
"""How long close() waits for the spinning thread."""


class SpinningNode:
    """``node`` (rclpy Node), ``context`` and ``executor`` (SingleThreadedExecutor: further nodes may be
    added to it) of a private context; a daemon thread spins the executor from start() to close()."""

    def __init__(self, name: str, *, start: bool = True, thread_name: str | None = None):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        self.context = rclpy.Context()
        rclpy.init(context=self.context, args=[])
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._stop = False
        self._started = False
        self._thread = threading.Thread(target=self._spin, name=thread_name or name, daemon=True)
        if start:
            self.start()

    def start(self) -> None:
        """Start spinning; later calls do nothing."""
        if not self._started:
            self._started = True
            self._thread.start()

    def _spin(self) -> None:
        while not self._stop and self.context.ok():
            self.executor.spin_once(timeout_sec=SPIN_TIMEOUT_S)

    def close(self) -> None:
        """Stop the thread, destroy the node and shut the private context down."""
        self._stop = True
        if self._started:
            self._thread.join(JOIN_TIMEOUT_S)
        self.executor.shutdown()
        self.node.destroy_node()
        self.context.try_shutdown()

    def __enter__(self) -> "SpinningNode":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
