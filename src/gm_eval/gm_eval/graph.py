"""`gm-graph`: start a set of gm nodes without ROS launch, and shut all of them down cleanly.

A graph is a YAML file:

    nodes:                       # started in this order, stopped in reverse order
      gm_recorder: {module: gm_eval.recorder, params: {bag: out/run, topics: [/a]}}
      gm_player:   {module: gm_eval.player,   params: {bag: bags/sample}}
    exit_when: [gm_player]       # the graph ends when these nodes have exited (default: never)
    stop_delay_s: 2.0            # then waits this long before stopping the rest

Each node runs as a child process (`python -m MODULE --ros-args -r __node:=NAME
--params-file FILE`), or all in this process with `--in-process` (each module then exposes
its node class as `NODE`, and the YAML key must be that node's name). `--set NAME.PARAM=VALUE`
overrides a parameter (VALUE parsed as YAML). SIGINT/SIGTERM to gm-graph are forwarded as
SIGINT to every node (in reverse start order), escalating to SIGTERM and SIGKILL after
`--grace` seconds, so recorders close their bags.

`gm-graph --live [gm-live options]` runs the live camera graph instead (the same as `gm-live`).
"""
from __future__ import annotations

import argparse
import importlib
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field

import yaml

from gm_estimator.ros_runtime import EXIT_WITH_PARENT_ENV

POLL_S = 0.1
DEFAULT_GRACE_S = 15.0
OK_CODES = (0, -signal.SIGINT, 130)  # a node's exit codes that are not failures (130, -2: stopped by SIGINT)


class GraphError(RuntimeError):
    pass


@dataclass
class NodeSpec:
    name: str
    module: str
    params: dict = field(default_factory=dict)


@dataclass
class GraphSpec:
    nodes: list[NodeSpec]
    exit_when: list[str] = field(default_factory=list)
    stop_delay_s: float = 2.0


def images_are_read(simulated_detector: bool, odometry: bool) -> bool:
    """Whether a node of a gm-run / gm-live graph reads the camera images. The simulated detector reads ground
    truth instead, so with it only the odometry does; a player or camera sim must not wait for an image reader
    then (the wait would always run out)."""
    return odometry or not simulated_detector


def with_downstream_wait(node: NodeSpec, listeners: int, pose3d_listeners: int | None = None) -> NodeSpec:
    """``node`` (a detector or the odometry) set to subscribe to its inputs only once its per-frame outputs
    have ``listeners`` matched subscribers (`ros_runtime.subscribe_when_heard`): a player or camera that
    waits for those subscriptions then publishes nothing before the next nodes listen. ``pose3d_listeners``:
    a detector's pose3d output needs that many instead (a static-camera estimator does not read it)."""
    node.params["wait_for_downstream"] = int(listeners)
    if pose3d_listeners is not None:
        node.params["wait_for_downstream_pose3d"] = int(pose3d_listeners)
    return node


def load_graph(source: str | dict, overrides: list[str] = ()) -> GraphSpec:
    """Parse a graph YAML file (or an already loaded dict) and apply NAME.PARAM=VALUE overrides."""
    if isinstance(source, dict):
        data = source
    else:
        try:
            with open(source) as f:
                data = yaml.safe_load(f)
        except OSError as exc:
            raise GraphError(f"{source}: cannot read graph file ({exc.strerror})") from None
        except yaml.YAMLError as exc:
            raise GraphError(f"{source}: not valid YAML ({str(exc).splitlines()[0]})") from None
    if not isinstance(data, dict) or not isinstance(data.get("nodes"), dict) or not data["nodes"]:
        raise GraphError(f"{source}: a graph needs a 'nodes' mapping")
    nodes = []
    for name, spec in data["nodes"].items():
        if not isinstance(spec, dict) or "module" not in spec:
            raise GraphError(f"node {name}: needs a 'module'")
        nodes.append(NodeSpec(name, spec["module"], dict(spec.get("params") or {})))
    by_name = {n.name: n for n in nodes}
    for ov in overrides:
        key, eq, value = ov.partition("=")
        node_name, dot, param = key.partition(".")
        if not eq or not dot or node_name not in by_name:
            raise GraphError(f"--set {ov!r}: expected NODE.PARAM=VALUE with NODE one of {', '.join(by_name)}")
        by_name[node_name].params[param] = yaml.safe_load(value)
    exit_when = list(data.get("exit_when") or [])
    unknown = [n for n in exit_when if n not in by_name]
    if unknown:
        raise GraphError(f"exit_when names unknown node(s) {', '.join(unknown)}")
    return GraphSpec(nodes, exit_when, float(data.get("stop_delay_s", 2.0)))


def _params_file(nodes: list[NodeSpec], folder: str) -> str:
    path = os.path.join(folder, "params.yaml")
    with open(path, "w") as f:
        yaml.safe_dump({n.name: {"ros__parameters": n.params} for n in nodes}, f)
    return path


class GraphRunner:
    """Runs a GraphSpec as child processes; `run()` returns the worst child exit code.

    ``settled``: optional callable polled after the exit_when nodes have exited; the graph keeps
    running until it returns True or ``settle_timeout_s`` passes (gm-run waits for the estimator)."""

    def __init__(self, spec: GraphSpec, log_dir: str | None = None, grace_s: float = DEFAULT_GRACE_S,
                 quiet: bool = False, settled=None, settle_timeout_s: float = 0.0):
        self.spec = spec
        self.grace_s = grace_s
        self.log_dir = log_dir
        self.quiet = quiet
        self.procs: dict[str, subprocess.Popen] = {}
        self.settled = settled
        self.settle_timeout_s = settle_timeout_s
        self._stopping = False
        self._tmp: str | None = None

    def start(self) -> None:
        self._tmp = tempfile.mkdtemp(prefix="gm_graph_")
        params = _params_file(self.spec.nodes, self._tmp)
        env = dict(os.environ, **{EXIT_WITH_PARENT_ENV: "1"})  # no orphans if gm-graph itself is killed
        for n in self.spec.nodes:
            cmd = [sys.executable, "-m", n.module, "--ros-args", "-r", f"__node:={n.name}",
                   "--params-file", params]
            out = None
            if self.log_dir:
                os.makedirs(self.log_dir, exist_ok=True)
                out = open(os.path.join(self.log_dir, f"{n.name}.log"), "w")
            elif self.quiet:
                out = subprocess.DEVNULL
            # Own process group: a terminal's Ctrl-C reaches gm-graph only, which stops nodes in order.
            self.procs[n.name] = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT if out else None,
                                                  start_new_session=True, env=env)

    def _all_exited(self, names) -> bool:
        return all(self.procs[n].poll() is not None for n in names)

    def _failed(self) -> str | None:
        """The first node that has exited with a failure code, if any."""
        for name, p in self.procs.items():
            if p.poll() is not None and p.returncode not in OK_CODES:
                return name
        return None

    def stop(self) -> None:
        """SIGINT each running node in reverse start order, escalating after the grace period."""
        self._stopping = True
        for n in reversed(self.spec.nodes):
            p = self.procs.get(n.name)
            if p is None or p.poll() is not None:
                continue
            for sig, wait in ((signal.SIGINT, self.grace_s), (signal.SIGTERM, 5.0), (signal.SIGKILL, 5.0)):
                p.send_signal(sig)
                try:
                    p.wait(wait)
                    break
                except subprocess.TimeoutExpired:
                    print(f"gm-graph: {n.name} did not stop on {sig.name}", file=sys.stderr)

    def _settle(self) -> None:
        """After the exit_when nodes have exited, wait (bounded) until ``settled()`` says the rest has
        caught up (e.g. a slow estimator has published every frame), while those nodes still run."""
        if self.settled is None:
            return
        deadline = time.monotonic() + self.settle_timeout_s
        while not self.settled() and time.monotonic() < deadline:
            if self._all_exited(self.procs) or self._failed():
                return
            time.sleep(POLL_S)
        if not self.settled():
            print(f"gm-graph: the graph did not settle within {self.settle_timeout_s:g} s; stopping it", file=sys.stderr)

    def run(self, duration_s: float = 0.0, on_poll=None, poll_s: float = POLL_S, stop_on_failure: bool = True,
            label: str = "gm-graph") -> int:
        """Start the nodes and run until Ctrl-C/SIGTERM, ``duration_s`` (0 = no limit), the exit_when
        nodes exit (then settle), every node exits, or (``stop_on_failure``) a node fails. Always stops
        the nodes and removes the parameters folder. ``on_poll(runner)`` is called every ``poll_s``
        (monitoring). Returns 1 if a node exited with a failure code, else 0."""
        def _on_signal(signum, frame):
            raise KeyboardInterrupt

        old_int = signal.signal(signal.SIGINT, _on_signal)
        old_term = signal.signal(signal.SIGTERM, _on_signal)
        t0 = time.monotonic()
        try:
            self.start()
            while True:
                if duration_s and time.monotonic() - t0 >= duration_s:
                    break
                failed = self._failed() if stop_on_failure else None
                if failed:  # the rest would wait for it (a paced player, the estimator) until a timeout
                    print(f"{label}: node {failed} failed; stopping the graph", file=sys.stderr)
                    break
                if self.spec.exit_when and self._all_exited(self.spec.exit_when):
                    self._settle()
                    time.sleep(self.spec.stop_delay_s)
                    break
                if self._all_exited(self.procs):
                    break
                if on_poll is not None:
                    on_poll(self)
                time.sleep(poll_s)
        except KeyboardInterrupt:
            pass
        finally:
            self.stop()
            if self._tmp:  # the parameters file is read at node start-up; the nodes have stopped now
                shutil.rmtree(self._tmp, ignore_errors=True)
            signal.signal(signal.SIGINT, old_int)
            signal.signal(signal.SIGTERM, old_term)
        codes = {n: p.returncode for n, p in self.procs.items()}
        # A node stopped by our SIGINT exits 0 (or -2/130); anything else is a failure to report.
        bad = {n: c for n, c in codes.items() if c not in OK_CODES}
        for n, c in bad.items():
            print(f"{label}: node {n} exited with code {c}", file=sys.stderr)
        return 1 if bad else 0


def run_in_process(spec: GraphSpec) -> int:
    """All nodes in one process and one multi-threaded executor."""
    import rclpy
    from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor

    tmp = tempfile.mkdtemp(prefix="gm_graph_")
    rclpy.init(args=["gm-graph", "--ros-args", "--params-file", _params_file(spec.nodes, tmp)])
    executor = MultiThreadedExecutor()
    nodes = {}
    try:
        for n in spec.nodes:
            cls = getattr(importlib.import_module(n.module), "NODE", None)
            if cls is None:
                raise GraphError(f"node {n.name}: module {n.module} exposes no NODE class for --in-process")
            node = cls()
            if node.get_name() != n.name:
                raise GraphError(f"node {n.name}: in-process the YAML key must be the node name {node.get_name()!r}")
            nodes[n.name] = node
            executor.add_node(node)
        while rclpy.ok():
            executor.spin_once(timeout_sec=POLL_S)
            if spec.exit_when and all(getattr(nodes[x], "done", False) for x in spec.exit_when):
                # Let the other nodes drain what is still in flight, as in child-process mode.
                deadline = time.monotonic() + spec.stop_delay_s
                while time.monotonic() < deadline:
                    executor.spin_once(timeout_sec=POLL_S)
                break
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        for name in reversed(list(nodes)):
            close = getattr(nodes[name], "close", None)
            if close:
                close()
            nodes[name].destroy_node()
        rclpy.try_shutdown()
        shutil.rmtree(tmp, ignore_errors=True)
    return 0


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if "--live" in argv:  # `gm-graph --live ...` is gm-live (issue 10's spelling): the live graph, built in code
        from gm_eval.live import main as live_main
        argv.remove("--live")
        return live_main(argv)
    ap = argparse.ArgumentParser(prog="gm-graph", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("config", help="graph YAML file")
    ap.add_argument("--set", action="append", default=[], metavar="NODE.PARAM=VALUE",
                    help="override a node parameter (repeatable)")
    ap.add_argument("--in-process", action="store_true", help="run every node in this process")
    ap.add_argument("--log-dir", help="write each node's output to LOG_DIR/NAME.log")
    ap.add_argument("--grace", type=float, default=DEFAULT_GRACE_S,
                    help="seconds a node gets to stop on SIGINT before SIGTERM")
    args = ap.parse_args(argv)
    try:
        spec = load_graph(args.config, args.set)
        if args.in_process:
            return run_in_process(spec)
        return GraphRunner(spec, args.log_dir, args.grace).run()
    except GraphError as exc:
        print(f"gm-graph: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
