"""Soak benchmark of the live graph (issue 10.4).

    python bench/soak/soak.py [--minutes 10] [--bag bags/sample] [--detector simulated|blazepose]
                              [--sim-output compressed|raw] [--out bench/soak/out] [--set NODE.PARAM=VALUE]

Loops BAG through gm-camera-sim as a 30 Hz camera into the live graph of gm-live (detector,
odometry, estimator with the live settings) for N minutes and records:
  * the resident memory (VmRSS from /proc/PID/status; psutil is not installed) of every node
    process every --sample-s seconds;
  * latency from image stamp (the capture time) to the first GlobalEstimate of each frame, to the
    first one with a body, to the first one from an optimised window, and to the final one, as
    p50 / p95 / p99 / max over the frames captured after --warmup-s (gm_eval.live.LatencyMonitor,
    a monitor node in this process);
  * dropped-frame counts from each node's /diagnostics (gm_estimator.diagnostics);
  * the load average of the machine (the CPUs are shared: figures depend on it).
Prints a table, writes OUT/soak.json and OUT/soak.png (RSS per node over time, latency over time).
RSS counts as flat when its least-squares slope after the warm-up is below FLAT_MB_PER_MIN.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np
import yaml

from gm_eval.graph import load_graph
from gm_eval.live import LatencyMonitor, build_live_graph, graph_yaml, isolate_domain, percentiles, run_graph

REPO = Path(__file__).resolve().parents[2]

FLAT_MB_PER_MIN = 1.0
DEFAULT_SAMPLE_S = 5.0
DEFAULT_WARMUP_S = 30.0
DROP_KEYS = {  # node diagnostics name -> keys that count frames not (fully) processed
    "gm_camera_sim": ("frames_published", "late_publish", "loops"),
    "simulated_detector": ("published", "dropped_unmatched", "degraded.no_camera_info"),
    "pose_detector": ("processed", "dropped_superseded", "dropped_stale"),
    "gm_odometry": ("frames_in", "frames_skipped", "degraded.duplicate_frame", "degraded.out_of_order_frame"),
    "gm_estimator": ("frames_in", "estimates_out", "provisional_out", "first_pass_out", "degraded.dropped_behind",
                     "degraded.chain_restart", "gap_frames_filled", "degraded.odometry_lost", "errors"),
}


def rss_mb(pid: int) -> float | None:
    """VmRSS of a process in MB, None when it is gone."""
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024.0
    except (FileNotFoundError, ProcessLookupError):
        return None
    return None


def slope_mb_per_min(t_s: np.ndarray, mb: np.ndarray) -> float:
    if len(t_s) < 3:
        return float("nan")
    return float(np.polyfit(t_s / 60.0, mb, 1)[0])


def write_png(path: Path, t0: float, rss: dict, lat_t: np.ndarray, lat: np.ndarray, warmup_s: float) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(2, 1, figsize=(9, 7), sharex=True)
    for name, series in rss.items():
        if series:
            ts, ms = zip(*series)
            a.plot((np.array(ts) - t0) / 60.0, ms, label=name)
    a.axvline(warmup_s / 60.0, color="grey", ls=":", label="warm-up end")
    a.set_ylabel("RSS (MB)")
    a.set_title("gm live graph soak: resident memory per node")
    a.legend(fontsize=8)
    if len(lat):
        b.plot((lat_t - t0) / 60.0, lat, ".", ms=2)
    b.set_ylabel("stamp -> first estimate (s)")
    b.set_xlabel("minutes")
    b.set_yscale("log")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--bag", default=str(REPO / "bags" / "sample"))
    ap.add_argument("--detector", choices=("simulated", "blazepose"), default="simulated")
    ap.add_argument("--sim-output", choices=("compressed", "raw"), default="compressed")
    ap.add_argument("--out", default=str(REPO / "bench" / "soak" / "results"))
    ap.add_argument("--sample-s", type=float, default=DEFAULT_SAMPLE_S)
    ap.add_argument("--warmup-s", type=float, default=DEFAULT_WARMUP_S)
    ap.add_argument("--set", action="append", default=[], metavar="NODE.PARAM=VALUE")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    spec = build_live_graph(detector=args.detector, camera_sim=args.bag, loop=True, sim_output=args.sim_output)
    spec = load_graph(yaml.safe_load(graph_yaml(spec)), args.set)
    (out / "graph.yaml").write_text(graph_yaml(spec))
    domain = isolate_domain()
    mon = LatencyMonitor()
    rss: dict[str, list] = {}
    load: list = []
    state = {"last": 0.0, "t_stream": None}
    t0 = time.time()

    def poll(runner):
        now = time.time()
        if now - state["last"] < args.sample_s:
            return
        state["last"] = now
        for name, p in runner.procs.items():
            m = rss_mb(p.pid)
            if m is not None:
                rss.setdefault(name, []).append((now, m))
        load.append((now, os.getloadavg()[0]))
        if state["t_stream"] is None and mon.frames:
            state["t_stream"] = now

    print(f"soak: {args.minutes:g} min of {args.bag} looped at 30 Hz through the live graph "
          f"({args.detector} detector), ROS_DOMAIN_ID {domain}; logs in {out / 'logs'}", flush=True)
    code = run_graph(spec, duration_s=args.minutes * 60.0, log_dir=str(out / "logs"), on_poll=poll)
    time.sleep(1.0)
    t_stream = state["t_stream"] or t0
    since_ns = int((t_stream + args.warmup_s) * 1e9)
    summary = mon.summary(since_ns)
    with mon._lock:
        fr = sorted(mon.frames.values(), key=lambda f: f.stamp_ns)
    # frames captured after the warm-up, by the epoch index range of what the monitor saw (the camera
    # stamps every frame on the 30 Hz grid; a frame nobody estimated still falls inside the range)
    idx = [k for k, f in mon.frames.items() if f.stamp_ns >= since_ns]
    summary["frames_captured_after_warmup"] = int(max(idx) - min(idx) + 1) if idx else 0
    lat_t = np.array([f.stamp_ns / 1e9 for f in fr if f.first_ns])
    lat = np.array([(f.first_ns - f.stamp_ns) / 1e9 for f in fr if f.first_ns])
    diag = dict(mon.diagnostics)
    mon.close()
    warm_end = t_stream + args.warmup_s
    rss_table = {}
    for name, series in rss.items():
        a = np.array(series)
        after = a[a[:, 0] >= warm_end] if len(a) else a
        rss_table[name] = {
            "start_mb": round(float(a[0, 1]), 1), "after_warmup_mb": round(float(after[0, 1]), 1) if len(after) else None,
            "end_mb": round(float(a[-1, 1]), 1), "max_mb": round(float(a[:, 1].max()), 1),
            "slope_mb_per_min": round(slope_mb_per_min(after[:, 0] - warm_end, after[:, 1]), 3) if len(after) else None,
        }
        s = rss_table[name]["slope_mb_per_min"]
        rss_table[name]["flat"] = bool(s is not None and np.isfinite(s) and abs(s) < FLAT_MB_PER_MIN)
    drops = {n: {k: diag.get(n, {}).get(k) for k in keys} for n, keys in DROP_KEYS.items() if n in diag}
    captured = int(diag.get("gm_camera_sim", {}).get("frames_published", 0) or 0)
    result = {
        "minutes": args.minutes, "ros_domain_id": domain, "bag": args.bag, "detector": args.detector, "sim_output": args.sim_output,
        "warmup_s": args.warmup_s, "graph_exit_code": code, "frames_captured": captured,
        "latency_s_after_warmup": summary, "latency_s_all_frames_first": percentiles(lat),
        "rss": rss_table, "drops": drops,
        "load_average": {"min": round(min(v for _, v in load), 2) if load else None,
                         "mean": round(float(np.mean([v for _, v in load])), 2) if load else None,
                         "max": round(max(v for _, v in load), 2) if load else None, "cpus": os.cpu_count()},
        "overrides": args.set,
        "rss_series": {n: [(round(t - t0, 1), round(m, 1)) for t, m in s] for n, s in rss.items()},
    }
    (out / "soak.json").write_text(json.dumps(result, indent=2))
    write_png(out / "soak.png", t0, rss, lat_t, lat, (t_stream - t0) + args.warmup_s)
    print(f"\nlatency after {args.warmup_s:g} s warm-up (s)   n      p50    p95    p99    max")
    for kind in ("first", "first_body", "first_window", "final"):
        d = summary[kind]
        if d["n"]:
            print(f"  stamp -> {kind:<24} {d['n']:>6} {d['p50']:>6.2f} {d['p95']:>6.2f} {d['p99']:>6.2f} {d['max']:>6.2f}")
        else:
            print(f"  stamp -> {kind:<24}      0")
    print(f"frames captured {captured}; after warm-up {summary['frames_captured_after_warmup']}, of which "
          f"{summary['frames_with_estimate']} with an estimate and {summary['frames_with_final']} with a final one")
    print("\nRSS (MB)            start  warm   end    max   slope MB/min  flat")
    for n, r in rss_table.items():
        print(f"  {n:<18} {r['start_mb']:>6} {r['after_warmup_mb']!s:>6} {r['end_mb']:>6} {r['max_mb']:>6} "
              f"{r['slope_mb_per_min']!s:>10}   {r['flat']}")
    print("\ndrops and counters (last /diagnostics of each node)")
    for n, d in drops.items():
        print(f"  {n:<18} " + ", ".join(f"{k} {v}" for k, v in d.items() if v is not None))
    la = result["load_average"]
    print(f"\nload average during the run: min {la['min']} mean {la['mean']} max {la['max']} on {la['cpus']} CPUs")
    print(f"wrote {out / 'soak.json'} and {out / 'soak.png'}; graph exit code {code}")
    return code


if __name__ == "__main__":
    sys.exit(main())
