"""Shared rclpy plumbing for gm's nodes: parameters with descriptions and ranges, and a main
loop that shuts down cleanly on SIGINT and SIGTERM (so outputs are flushed and closed).

Nodes stay thin: they declare parameters here, convert messages, and call the pure cores.
"""
from __future__ import annotations

import os
import signal
import sys
import time
from typing import Callable

import rclpy
from rclpy.signals import SignalHandlerOptions
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.exceptions import ParameterUninitializedException
from rclpy.node import Node
from rclpy.parameter import Parameter


def declare(node: Node, name: str, default, description: str, *, low=None, high=None, choices=None,
            read_only: bool = True):
    """Declare a parameter with a description and return its value.

    ``low``/``high``: inclusive numeric range (int or float, by the default's type).
    ``choices``: allowed strings, listed in the description and checked here (ROS has no string
    enum descriptor). Read-only by default: gm's nodes read their parameters once at start.
    An empty list default is declared as a string array.
    """
    if choices:
        description += f" One of: {', '.join(choices)}."
    desc = ParameterDescriptor(description=description, read_only=read_only)
    if low is not None or high is not None:
        if isinstance(default, bool):
            raise TypeError(f"{name}: a bool parameter has no range")
        if isinstance(default, int):
            desc.integer_range = [IntegerRange(from_value=int(low), to_value=int(high), step=0)]
        else:
            desc.floating_point_range = [FloatingPointRange(from_value=float(low), to_value=float(high),
                                                            step=0.0)]
    if isinstance(default, (list, tuple)) and len(default) == 0:
        # An empty list has no type of its own: declare a string array without a default.
        node.declare_parameter(name, Parameter.Type.STRING_ARRAY, desc)
        try:
            return list(node.get_parameter(name).value)
        except ParameterUninitializedException:
            return []
    value = node.declare_parameter(name, default, desc).value
    if choices and value not in choices:
        raise ValueError(f"parameter {name}={value!r} must be one of {list(choices)}")
    return value


def declare_downstream_wait(node: Node) -> tuple[int, float]:
    """Declare the two parameters of `subscribe_when_heard` on ``node``; returns (count, timeout_s)."""
    count = declare(node, "wait_for_downstream", 0, "create the input subscriptions only once every per-frame "
                    "output has this many matched subscribers, so a bag player that waits for this node's "
                    "subscriptions starts only when the next nodes listen (0 = subscribe at once)", low=0, high=100)
    timeout_s = declare(node, "wait_for_downstream_s", 30.0, "with wait_for_downstream: subscribe anyway (with a "
                        "warning) after this long, s", low=0.0, high=3600.0)
    return int(count), float(timeout_s)


def declare_detector_downstream_wait(node: Node) -> tuple[list[int], float]:
    """`declare_downstream_wait` for a detector, whose outputs are (keypoints2d, pose3d), plus
    ``wait_for_downstream_pose3d``; returns ([keypoints count, pose3d count], timeout_s)."""
    count, timeout_s = declare_downstream_wait(node)
    pose3d = declare(node, "wait_for_downstream_pose3d", -1, "with wait_for_downstream: the matched subscribers "
                     "the pose3d output needs (a static-camera estimator reads only the keypoints; -1 = "
                     "wait_for_downstream)", low=-1, high=100)
    return [count, count if int(pose3d) < 0 else int(pose3d)], timeout_s


def subscribe_when_heard(node: Node, publishers, min_subscribers, timeout_s: float,
                         subscribe: Callable[[], None], poll_s: float = 0.05) -> None:
    """Call ``subscribe()`` (which creates the node's input subscriptions) once every publisher in
    ``publishers`` has at least ``min_subscribers`` matched subscriptions, or after ``timeout_s``.
    ``min_subscribers``: one count for all publishers, or one per publisher (0 = that one is not waited for).

    Why: a player that starts when it sees this node's subscriptions cannot see whether the node's own
    outputs are matched yet; DDS matches each writer and reader pair on its own, and samples a reliable
    volatile writer publishes before it has matched a reader are never delivered to that reader. The
    publisher's matched count is the writer's own view, so once it is reached nothing it sends is lost.
    """
    publishers = tuple(publishers)
    wanted = ([int(min_subscribers)] * len(publishers) if isinstance(min_subscribers, (int, float))
              else [int(c) for c in min_subscribers])
    if len(wanted) != len(publishers):
        raise ValueError(f"{len(wanted)} subscriber counts for {len(publishers)} publishers")
    if max(wanted, default=0) <= 0:
        subscribe()
        return
    deadline = time.monotonic() + timeout_s
    state = {"timer": None}

    def _poll():
        heard = all(p.get_subscription_count() >= c for p, c in zip(publishers, wanted))
        if not heard and time.monotonic() < deadline:
            return
        node.destroy_timer(state["timer"])
        if not heard:
            counts = ", ".join(f"{p.topic_name} {p.get_subscription_count()} of {c}"
                               for p, c in zip(publishers, wanted))
            node.get_logger().warning(f"downstream not all listening after {timeout_s:g} s (matched subscribers: "
                                      f"{counts}): subscribing to inputs anyway")
        subscribe()

    state["timer"] = node.create_timer(poll_s, _poll)


EXIT_WITH_PARENT_ENV = "GM_EXIT_WITH_PARENT"
"""Environment variable: "1" makes `run_node` stop when its parent process has gone (set by gm-graph)."""


class _Terminated(Exception):
    pass


def run_node(make_node: Callable[[], Node], args=None, on_shutdown: Callable[[Node], None] | None = None,
             done: Callable[[Node], bool] | None = None) -> int:
    """Initialise rclpy, spin the node until SIGINT/SIGTERM (or `done(node)`), then shut down.

    `on_shutdown(node)` always runs (also after a signal or an exception) before the node is
    destroyed: that is where a node closes its files and publishes its last results. rclpy's own
    signal handlers are not installed (they would shut the ROS context down before on_shutdown could
    publish); SIGINT arrives as KeyboardInterrupt and SIGTERM through our handler instead, and the
    context stays valid until on_shutdown has returned. ``node.executor`` can still be spun there.
    Returns a process exit code.
    """
    rclpy.init(args=args if args is not None else sys.argv, signal_handler_options=SignalHandlerOptions.NO)

    def _term(signum, frame):
        raise _Terminated()

    previous = signal.signal(signal.SIGTERM, _term)
    # A process started in the background by a non-interactive shell inherits SIGINT *ignored*, and
    # Python then installs no KeyboardInterrupt handler: gm-graph's and the tests' SIGINT would be lost.
    previous_int = signal.signal(signal.SIGINT, signal.default_int_handler)
    node = None
    code = 0
    # Started by gm-graph / gm-run: stop (cleanly, outputs closed) if that supervisor dies, e.g. killed by a
    # timeout, instead of running on as an orphan that no one will stop.
    parent = os.getppid() if os.environ.get(EXIT_WITH_PARENT_ENV) == "1" else None
    try:
        node = make_node()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        while rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
            if done is not None and done(node):
                break
            if parent is not None and os.getppid() != parent:
                node.get_logger().warning("the process that started this node has gone: stopping")
                break
    except (KeyboardInterrupt, _Terminated, ExternalShutdownException):
        pass
    except SystemExit as exc:
        code = int(exc.code or 0)
    finally:
        signal.signal(signal.SIGTERM, previous)
        signal.signal(signal.SIGINT, previous_int)
        if node is not None:
            try:
                if on_shutdown is not None:
                    on_shutdown(node)
            finally:
                node.destroy_node()
        if rclpy.ok():
            rclpy.try_shutdown()
    return code


def run_main(prog: str, make_node: Callable[[], Node], args=None, *,
             errors: tuple[type[BaseException], ...] = (ValueError, RuntimeError), error_code: int = 2,
             on_shutdown: Callable[[Node], None] | None = None,
             done: Callable[[Node], bool] | None = None) -> int:
    """A node's console entry: `run_node`, with the errors a user can cause while the node starts
    (bad parameters, a missing bag, a model that is not shipped) printed as one line
    ``PROG: error: ...`` (no traceback) and returned as `error_code`."""
    try:
        return run_node(make_node, args, on_shutdown=on_shutdown, done=done)
    except errors as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return error_code


def import_message(msgtype: str):
    """rclpy message class from a type name such as 'sensor_msgs/msg/Image'."""
    import importlib

    try:
        pkg, kind, name = msgtype.split("/")
        return getattr(importlib.import_module(f"{pkg}.{kind}"), name)
    except (ValueError, ImportError, AttributeError):
        raise LookupError(f"message type {msgtype!r} is not available in this ROS environment") from None
