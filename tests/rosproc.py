"""Test helpers: start gm nodes as real child processes and spin an in-test rclpy node."""
from __future__ import annotations

import os
import subprocess
import sys
import threading
import time


def ros_param_args(params: dict) -> list[str]:
    args = ["--ros-args"]
    for k, v in params.items():
        if isinstance(v, bool):
            v = "true" if v else "false"
        elif isinstance(v, (list, tuple)):
            v = "[" + ",".join(f"'{x}'" if isinstance(x, str) else str(x) for x in v) + "]"
        args += ["-p", f"{k}:={v}"]
    return args


def start_node(module: str, params: dict | None = None, extra_args: list[str] | None = None,
               log_path=None) -> subprocess.Popen:
    """`python -m module --ros-args -p ...` in the same ROS domain as the test process."""
    cmd = [sys.executable, "-m", module] + (extra_args or []) + ros_param_args(params or {})
    out = open(log_path, "w") if log_path else subprocess.DEVNULL
    return subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT, env=os.environ.copy())


def stop(proc: subprocess.Popen, sig=None, timeout: float = 20.0) -> int:
    import signal as _signal

    if proc.poll() is None:
        proc.send_signal(sig or _signal.SIGINT)
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)
    return proc.returncode


def wait_for(predicate, timeout: float, period: float = 0.05) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(period)
    return predicate()


class SpinningNode:
    """An rclpy node spun in a background thread; use as a context manager in tests."""

    def __init__(self, name: str = "gm_test_node"):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        self._rclpy = rclpy
        self.context = rclpy.context.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._stop = False
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self):
        while not self._stop and self.context.ok():
            self.executor.spin_once(timeout_sec=0.05)

    def close(self):
        self._stop = True
        self._thread.join(5)
        self.executor.shutdown()
        self.node.destroy_node()
        self._rclpy.shutdown(context=self.context)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
