"""What the live mode's quick estimates cost in accuracy (issue 10.1).

    python bench/soak/accuracy.py [--bag bags/sample] [--loops 3] [--out bench/soak/out_accuracy]

Plays a PFST-style bag (ground truth inside) through gm-live (camera sim, simulated detector,
odometry, the live estimator), records the outputs and the restamped ground truth, and scores the
three kinds of GlobalEstimate the live estimator publishes (thesis 5.6.1 metrics, gm_eval.metrics).
A live run restarts its window chain (a new world frame) whenever it falls behind, so every chain is
aligned to the ground truth on its own (provisional estimates with the chain of the optimised frame
they extrapolate from) and the figures are frame-weighted means over chains; MPJPE is taken after the
chain's yaw fit. ``--analyse BAG`` scores a gm-run output the same way (one chain), so offline and
live figures compare. Kinds:
  provisional  (window_id 0, non-final: extrapolated on arrival, no optimisation),
  first pass   (window_id > 0, non-final: after a window's first optimisation pass),
  final        (after the odometry refinement).
Also reports how far provisional estimates extrapolate: the frames between a provisional's frame
and the newest optimised frame published before it (its snapshot), and the frame coverage of each
kind. Writes OUT/accuracy.json and prints it. The offline cost of the live window settings
(all frames, no drops) is measured separately with gm-run (see bench/soak/README.md).
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
from pathlib import Path

import numpy as np

from gm_detect.bag import BagReader
from gm_eval.graph import load_graph
from gm_eval.live import build_live_graph, graph_yaml, isolate_domain, percentiles, run_graph
from gm_eval.score import load_ground_truth

KINDS = ("provisional", "first_pass", "final")
MIN_GROUP_FRAMES = 12
"""A chain (or a provisional snapshot group) with fewer scored frames is left out of the means."""


def kind_of(m) -> str:
    if m.final:
        return "final"
    return "provisional" if m.window_id == 0 else "first_pass"


def _vec(p):
    return np.array([p.x, p.y, p.z], float)


def chains_of(msgs) -> dict[int, int]:
    """window_id -> chain number. A window starts a new chain when a gap separates its frames from the
    previous window's (the live estimator restarts its chain, a new world frame, only at a gap of more
    than max_gap_frames or after an idle flush); windows of one chain overlap or abut."""
    ranges: dict[int, list] = {}
    for _, m in msgs:
        if m.window_id > 0:
            r = ranges.setdefault(int(m.window_id), [int(m.frame_index), int(m.frame_index)])
            r[0], r[1] = min(r[0], int(m.frame_index)), max(r[1], int(m.frame_index))
    out, chain, prev_hi = {}, -1, None
    for w in sorted(ranges):
        lo, hi = ranges[w]
        if prev_hi is None or lo > prev_hi + 1:
            chain += 1
        out[w] = chain
        prev_hi = max(hi, prev_hi or hi)
    return out


def group_scores(rows: list, gt) -> dict | None:
    """Metrics of 5.6.1 on one group of frames of one world frame: subject position (yaw + scale +
    translation fit), camera path (similarity), FoV, and MPJPE of root-centred joints after the subject
    fit's yaw (the chain's world yaw is arbitrary). rows: (frame, root, joints, centre, vfov)."""
    from gm_eval import metrics

    idx = {int(f): i for i, f in enumerate(gt.frame_index)}
    rows = [r for r in rows if r[0] in idx and np.isfinite(r[1]).all() and np.isfinite(r[2]).all()]
    if len(rows) < MIN_GROUP_FRAMES:
        return None
    g = np.array([idx[r[0]] for r in rows])
    root, joints = np.array([r[1] for r in rows]), np.array([r[2] for r in rows])
    cams, vfov = np.array([r[3] for r in rows]), np.array([r[4] for r in rows])
    out = {"frames": len(rows)}
    try:
        sub = metrics.subject_position_error(root, gt.root[g])
        out["subject_mm"] = sub.error_mm
        centred = (joints - joints[:, :1]) @ sub.rotation.T
        out["mpjpe_mm"] = metrics.root_relative_mpjpe(centred + joints[:, :1], gt.joints[g]).error_mm
    except ValueError:
        return None
    try:
        out["camera_mm"] = metrics.camera_path_error(cams, gt.camera_centres[g]).error_mm
    except ValueError:
        out["camera_mm"] = float("nan")
    try:
        out["fov_deg"] = metrics.fov_error(vfov, gt.vfov_deg[g])
    except ValueError:
        out["fov_deg"] = float("nan")
    return out


def weighted(groups: list) -> dict:
    groups = [x for x in groups if x]
    if not groups:
        return {"frames": 0}
    n = np.array([x["frames"] for x in groups], float)
    out = {"frames": int(n.sum()), "groups": len(groups)}
    for k in ("subject_mm", "camera_mm", "fov_deg", "mpjpe_mm"):
        v = np.array([x[k] for x in groups], float)
        ok = np.isfinite(v)
        out[k] = round(float((v[ok] * n[ok]).sum() / n[ok].sum()), 1) if ok.any() else None
    return out


def analyse(est_bag: Path, gt_bag: Path | None = None) -> dict:
    """Per-kind accuracy of an estimate bag (a gm-live recording, or a gm-run output with ``gt_bag``)."""
    gt = load_ground_truth(gt_bag or est_bag)
    msgs = []
    with BagReader(est_bag) as r:
        for _, t, m in r.messages(["/estimator/global"]):
            msgs.append((t, m))
    msgs.sort(key=lambda x: x[0])
    chain = chains_of(msgs)
    groups: dict = {k: {} for k in KINDS}
    frames = {k: set() for k in KINDS}
    ages = []
    newest = None  # (frame, window) of the newest optimised frame published so far
    for _, m in msgs:
        k = kind_of(m)
        body = len(m.joints) > 0
        f = int(m.frame_index)
        if k == "provisional":
            if newest is None or not body:
                continue
            ages.append(f - newest[0])
            key = chain.get(newest[1], -1)
        else:
            if not body:
                continue
            if newest is None or f > newest[0]:
                newest = (f, int(m.window_id))
            key = chain.get(int(m.window_id), -1)
        frames[k].add(f)
        row = (f, _vec(m.root_pose.position), np.asarray(m.joints, float).reshape(24, 3),
               _vec(m.camera_pose.position), float(m.vfov_deg))
        groups[k].setdefault(key, {})[f] = row  # the latest message of a frame in a group wins
    out = {"frames_gt": int(len(gt.frame_index)), "frames_with_body": {k: len(v) for k, v in frames.items()},
           "chains": len(set(chain.values()))}
    out["per_chain_scores"] = {k: weighted([group_scores(list(g.values()), gt) for g in groups[k].values()])
                               for k in KINDS}
    # latency: the recorder's log time is its wall-clock arrival time; the stamp is the capture time
    first: dict = {k: {} for k in KINDS}
    for t, m in msgs:
        if len(m.joints):
            st = int(m.header.stamp.sec) * 1_000_000_000 + int(m.header.stamp.nanosec)
            first[kind_of(m)].setdefault(int(m.frame_index), (t - st) / 1e9)
    out["latency_s"] = {k: percentiles(list(v.values())) for k, v in first.items()}
    a = np.asarray(ages)
    out["provisional_extrapolation_frames"] = ({"n": int(len(a)), "p50": float(np.percentile(a, 50)),
                                                "p95": float(np.percentile(a, 95)), "max": int(a.max())}
                                               if len(a) else {"n": 0})
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--bag", default="bags/sample")
    ap.add_argument("--loops", type=int, default=3, help="play the bag this many times")
    ap.add_argument("--out", default="bench/soak/results", help="accuracy.json goes here")
    ap.add_argument("--record", help="keep the recorded run (and node logs) here (default: a temporary folder)")
    ap.add_argument("--set", action="append", default=[], metavar="NODE.PARAM=VALUE",
                    help="override a live-graph parameter, e.g. gm_estimator.window_frames=16")
    ap.add_argument("--analyse", metavar="EST_BAG", help="only score an existing estimate bag (e.g. gm-run's "
                    "output; ground truth from --bag) and print the table")
    args = ap.parse_args(argv)
    if args.analyse:
        print(json.dumps(analyse(Path(args.analyse), Path(args.bag)), indent=2))
        return 0
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    work = Path(args.record) if args.record else Path(tempfile.mkdtemp(prefix="gm_accuracy_"))
    rec = work / "run"
    if rec.exists():
        shutil.rmtree(rec)
    with BagReader(args.bag) as r:
        n = r.topics()["/camera/image/compressed"].count
    spec = build_live_graph(detector="simulated", camera_sim=args.bag, loop=True, sim_output="compressed",
                            record=str(rec), sim_params={"max_frames": n * args.loops})
    import yaml

    spec = load_graph(yaml.safe_load(graph_yaml(spec)), args.set)
    isolate_domain()
    code = run_graph(spec, log_dir=str(work / "logs"))
    result = {"bag": args.bag, "loops": args.loops, "graph_exit_code": code, "overrides": args.set, "load_average_1min": os.getloadavg()[0],
              **analyse(rec)}
    (out / "accuracy.json").write_text(json.dumps(result, indent=2))
    print(json.dumps(result, indent=2))
    if not args.record:
        shutil.rmtree(work, ignore_errors=True)
    return code


if __name__ == "__main__":
    sys.exit(main())
