"""Test helpers: start gm nodes as real child processes and spin an in-test rclpy node."""
from __future__ import annotations

import os
import subprocess
import sys
import time

from gm_eval.spinning import SpinningNode as _SpinningNode


FRESH_DOMAIN_FIRST, FRESH_DOMAIN_COUNT = 200, 30  # beside conftest's per-process domains (50..199)
_fresh = [0]


def fresh_domain_env() -> dict:
    """The environment with a ROS_DOMAIN_ID no earlier graph of this test process used. A whole graph
    started by a test (gm-run, gm-live) gets one: DDS discovery remembers the nodes of a graph that just
    ended for a while, and a player or camera sim that waits for subscribers and publishers would count
    those ghosts and start before the new graph is listening."""
    _fresh[0] += 1
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(FRESH_DOMAIN_FIRST + (os.getpid() + _fresh[0]) % FRESH_DOMAIN_COUNT)
    return env


def synth_bag(out, path: str, duration_s: float, seed: int = 3):
    """A small PFST-style bag from gm-synth (flat terrain, 90 deg vFoV, 270 x 480) at ``out``; returns ``out``."""
    r = subprocess.run([sys.executable, "-m", "gm_eval.synth_cli", "--terrain", "flat", "--path", path,
                        "--vfov", "90", "--seed", str(seed), "--duration", str(duration_s), "--width", "270",
                        "--height", "480", "--out", str(out)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    return out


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


class SpinningNode(_SpinningNode):
    """An rclpy node spun in a background thread (gm_eval.spinning); use as a context manager in tests."""

    def __init__(self, name: str = "gm_test_node"):
        super().__init__(name)
