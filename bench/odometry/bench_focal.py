#!/usr/bin/env python3
"""Focal self-calibration benchmark: PFST-style gm-synth bags (+ bags/sample), true vs estimated vertical FoV.

For every bag the images go through VisualOdometry.process() (consecutive pairs) and match_pair() for pairs
(i - span, i), every STRIDE-th i, for each span of --spans; VisualOdometry.focal_estimate() then runs on
several pair sets (configurations), and VisualOdometry.focal_estimate_rotating() on the homography pairs
(FALLBACK_CONFIGS: alone, and as the focal tracker combines the two; at the end of each bag). Only the benchmark reads the true K (/camera/camera_info) and the true
camera poses (/gt/camera_pose, for the rotation-angle diagnostics); the estimator sees images only.

    .venv/bin/python bench/odometry/bench_focal.py [--quick] [--out out/bench_focal]

Bags are generated once with gm-synth and cached under --bags-dir (default /tmp/gm_focal_bags).
Single core: BLAS and OpenCV threads pinned to 1.
"""
import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import pathlib  # noqa: E402
import shutil  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from gm_detect.bag import BagReader  # noqa: E402
from gm_odometry.image_decode import decode_compressed, decode_image  # noqa: E402
from gm_odometry.model_selection import MODEL_NAMES  # noqa: E402
from gm_odometry.odometry import OdometryParams, VisualOdometry  # noqa: E402
from gm_odometry.self_calibration import SelfCalibParams, vfov_from_focal  # noqa: E402

REPO = pathlib.Path(__file__).resolve().parents[2]
PATHS = ("lateral90", "lateral45", "radial", "follow-fast", "follow-slow-fade")
VFOVS = (115.0, 103.0, 90.0, 71.0)
#: Full grid: flat terrain x every path x every FoV, single-step x every path x (widest, narrowest) FoV.
FULL_GRID = ([("flat", p, v) for p in PATHS for v in VFOVS]
             + [("single-step", p, v) for p in PATHS for v in (VFOVS[0], VFOVS[-1])])
#: --quick: every path once, FoVs cycling.
QUICK_GRID = [("flat", p, VFOVS[i % len(VFOVS)]) for i, p in enumerate(PATHS)]
DEFAULT_SPANS = (1, 8, 16)
#: Stride between the later frames of the non-consecutive pairs of one span.
STRIDE = 2
#: Configurations reported: name -> (spans of the pairs used, SelfCalibParams overrides).
CONFIGS = {"consecutive": ((1,), {}), "span8": ((8,), {}), "span16": ((16,), {}), "span8+16": ((8, 16), {}),
           "span8+16-nocond": ((8, 16), {"min_conditioning": 0.0})}
#: Configurations of the rotating-camera estimate (homography pairs of one span, VisualOdometry.
#: focal_estimate_rotating) and of the focal tracker's rule (the fundamental estimate of that span when well
#: posed, else the rotating one when that is): name -> (span, method).
FALLBACK_CONFIGS = {"rotating-span8": (8, "rotating"), "tracker-span8": (8, "tracker")}
#: Configuration of the main table.
MAIN_CONFIG = "span8+16"
IMAGE_TOPICS = ("/camera/image/compressed", "/camera/image")


def bag_name(terrain, path, vfov, seed):
    return f"{terrain}_{path}_v{int(vfov)}_s{seed}"


def ensure_bag(bags_dir: pathlib.Path, terrain, path, vfov, seed, duration) -> pathlib.Path:
    out = bags_dir / bag_name(terrain, path, vfov, seed)
    if (out / "metadata.yaml").exists():
        return out
    if out.exists():
        shutil.rmtree(out)
    exe = pathlib.Path(sys.executable).parent / "gm-synth"
    cmd = [str(exe), "--motion", "procedural", "--terrain", terrain, "--path", path, "--vfov", str(vfov),
           "--seed", str(seed), "--duration", str(duration), "--out", str(out)]
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    print(f"  generated {out.name} in {time.perf_counter() - t0:.0f} s", flush=True)
    return out


def _quat_matrix(q):
    x, y, z, w = q.x, q.y, q.z, q.w
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def read_bag(path):
    """Grey images (list of (H, W) uint8), true vfov (deg, from camera_info: benchmark only), GT rotations
    (list of R_world_camera (3, 3) or empty)."""
    imgs, vfov, rots = [], None, []
    with BagReader(path) as r:
        topics = [t for t in (*IMAGE_TOPICS, "/camera/camera_info", "/gt/camera_pose") if t in r.topics()]
        for topic, _, m in r.messages(topics):
            if topic == "/camera/image/compressed":
                imgs.append(decode_compressed(m))
            elif topic == "/camera/image":
                imgs.append(decode_image(m))
            elif topic == "/camera/camera_info" and vfov is None:
                vfov = vfov_from_focal(float(m.k[4]), int(m.height))
            elif topic == "/gt/camera_pose":
                rots.append(_quat_matrix(m.pose.orientation))
    return imgs, vfov, rots


def rot_angle_deg(Ra, Rb):
    return math.degrees(math.acos(max(-1.0, min(1.0, (np.trace(Ra.T @ Rb) - 1.0) / 2.0))))


def evaluate_bag(path, spans, calib):
    imgs, vfov_true, rots = read_bag(path)
    h = imgs[0].shape[0]
    vo = VisualOdometry(OdometryParams())
    models = {s: {} for s in spans if s > 1}     # span -> model name -> count (match_pair classifications)
    t_match = []
    t0 = time.perf_counter()
    for i, im in enumerate(imgs):
        vo.process(i, None, im)
        for s in spans:
            if s > 1 and i >= s and i % STRIDE == 0:
                t1 = time.perf_counter()
                cls = vo.match_pair(i - s, i)
                t_match.append(time.perf_counter() - t1)
                name = MODEL_NAMES.get(cls.model, "?") if cls is not None else "no features"
                models[s][name] = models[s].get(name, 0) + 1
    t_odo = time.perf_counter() - t0
    res = {"frames": len(imgs), "vfov_true": vfov_true, "odometry_s": t_odo, "summary": vo.summary(),
           "match_pair_ms_median": 1e3 * float(np.median(t_match)) if t_match else float("nan"),
           "span_models": {str(k): v for k, v in models.items()}, "configs": {}}
    f_true = h / (2.0 * math.tan(math.radians(vfov_true) / 2.0))
    for name, (cfg_spans, overrides) in CONFIGS.items():
        if not set(cfg_spans) <= set(spans):
            continue
        cp = dataclasses.replace(calib, **overrides)
        pairs = [p for p in vo.fundamental_pairs() if (p[1] - p[0]) in cfg_spans]
        t1 = time.perf_counter()
        # Same call as VisualOdometry.focal_estimate(), restricted to this configuration's spans.
        if len(cfg_spans) == 1:
            est = vo.focal_estimate(cp, min_span=cfg_spans[0], max_span=cfg_spans[0])
        else:
            est = vo.focal_estimate(cp, min_span=min(cfg_spans), max_span=max(cfg_spans))
            if set(range(min(cfg_spans), max(cfg_spans) + 1)) & set(spans) != set(cfg_spans):
                raise RuntimeError("configuration spans must be the only spans in their range")
        res["configs"][name] = _config_result(est, pairs, rots, vfov_true, f_true, time.perf_counter() - t1)
    for name, (span, method) in FALLBACK_CONFIGS.items():
        if span not in spans:
            continue
        t1 = time.perf_counter()
        est = vo.focal_estimate_rotating(calib, min_span=span, max_span=span)
        used = [p for p in vo.homography_pairs() if p[1] - p[0] == span]
        if method == "tracker":
            fund = vo.focal_estimate(calib, min_span=span, max_span=span)
            if fund.well_posed or not est.well_posed:
                est = fund
                used = [p for p in vo.fundamental_pairs() if p[1] - p[0] == span]
        res["configs"][name] = _config_result(est, used, rots, vfov_true, f_true, time.perf_counter() - t1)
    return res


def _config_result(est, pairs, rots, vfov_true, f_true, calibration_s):
    """One configuration's row: the estimate's summary, its errors against the true FoV / focal, and the median
    true rotation between the frames of the pairs it used (deg)."""
    rot = [rot_angle_deg(rots[a], rots[b]) for a, b, *_ in pairs] if rots else []
    d = est.as_dict()
    d.update(vfov_err_deg=(est.vfov_deg - vfov_true) if math.isfinite(est.vfov_deg) else float("nan"),
             focal_rel_err=(est.focal_px / f_true - 1.0) if math.isfinite(est.focal_px) else float("nan"),
             median_gt_rotation_deg=float(np.median(rot)) if rot else float("nan"),
             calibration_s=calibration_s)
    return d


def _fmt(x, spec):
    return format(x, spec) if x is not None and math.isfinite(x) else "nan".rjust(len(format(0.0, spec)))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--bags-dir", default="/tmp/gm_focal_bags")
    ap.add_argument("--out", default="out/bench_focal")
    ap.add_argument("--duration", type=float, default=3.0)
    ap.add_argument("--quick", action="store_true", help="five bags (one per path) instead of the full grid")
    ap.add_argument("--no-sample", action="store_true", help="skip bags/sample")
    ap.add_argument("--generate-only", action="store_true", help="only generate (cache) the bags")
    args = ap.parse_args()
    cv2.setNumThreads(1)
    bags_dir = pathlib.Path(args.bags_dir)
    bags_dir.mkdir(parents=True, exist_ok=True)
    os.makedirs(args.out, exist_ok=True)
    grid = QUICK_GRID if args.quick else FULL_GRID
    items = []
    for k, (terrain, path, vfov) in enumerate(grid):
        items.append((bag_name(terrain, path, vfov, k + 1), path, terrain,
                      lambda t=terrain, p=path, v=vfov, s=k + 1: ensure_bag(bags_dir, t, p, v, s, args.duration)))
    if not args.no_sample and (REPO / "bags" / "sample" / "metadata.yaml").exists():
        items.append(("bags/sample", "follow-fast", "single-step", lambda: REPO / "bags" / "sample"))
    if args.generate_only:
        for item in items:
            item[3]()
        return
    calib = SelfCalibParams()
    spans = sorted({s for c, _ in CONFIGS.values() for s in c})
    results = []
    hdr = (f"{'bag':<34}{'path':<17}{'true':>6}{'est':>7}{'err':>7}{'f err':>7}{'rel sd':>7}{'conf':>6}"
           f"{'ok':>4}{'pairs':>6}{'rot':>6}")
    print(f"main configuration: {MAIN_CONFIG} (pairs (i - s, i), s in {CONFIGS[MAIN_CONFIG][0]}, every "
          f"{STRIDE}nd i, pairs with design conditioning < {calib.min_conditioning} dropped)")
    print("true / est / err: vertical FoV, deg; f err: relative focal error; rel sd: estimated std of log f;"
          " ok: well_posed; rot: median true rotation between the two frames of a pair, deg\n")
    print(hdr)
    for name, path, terrain, get in items:
        bag = get()
        r = evaluate_bag(bag, spans, calib)
        r.update(bag=name, path=path, terrain=terrain)
        results.append(r)
        c = r["configs"][MAIN_CONFIG]
        print(f"{name:<34}{path:<17}{r['vfov_true']:>6.0f}{_fmt(c['vfov_deg'], '7.1f')}"
              f"{_fmt(c['vfov_err_deg'], '+7.1f')}{_fmt(100 * c['focal_rel_err'], '+6.1f')}%"
              f"{_fmt(100 * c['rel_std'], '6.1f')}%{c['confidence']:>6.2f}{'y' if c['well_posed'] else 'n':>4}"
              f"{c['pairs_used']:>6d}{_fmt(c['median_gt_rotation_deg'], '6.2f')}", flush=True)
    # Per configuration and path type: how often well posed, and how wrong when well posed / overall.
    print(f"\n{'config':<16}{'path':<17}{'bags':>5}{'ok':>4}{'med |err| ok':>13}{'max |err| ok':>13}"
          f"{'med |err| all':>14}{'ok & |f err| > 5%':>19}")
    summary = {}
    for cfg in list(CONFIGS) + list(FALLBACK_CONFIGS):
        for path in PATHS:
            rs = [r["configs"][cfg] for r in results if r["path"] == path and cfg in r["configs"]]
            if not rs:
                continue
            ok = [c for c in rs if c["well_posed"]]
            e_ok = [abs(c["vfov_err_deg"]) for c in ok]
            e_all = [abs(c["vfov_err_deg"]) for c in rs if math.isfinite(c["vfov_err_deg"])]
            bad = sum(1 for c in ok if abs(c["focal_rel_err"]) > 0.05)
            s = {"bags": len(rs), "well_posed": len(ok),
                 "median_abs_err_well_posed_deg": float(np.median(e_ok)) if e_ok else float("nan"),
                 "max_abs_err_well_posed_deg": float(np.max(e_ok)) if e_ok else float("nan"),
                 "median_abs_err_all_deg": float(np.median(e_all)) if e_all else float("nan"),
                 "well_posed_focal_err_over_5pct": bad}
            summary.setdefault(cfg, {})[path] = s
            print(f"{cfg:<16}{path:<17}{s['bags']:>5}{s['well_posed']:>4}"
                  f"{_fmt(s['median_abs_err_well_posed_deg'], '13.2f')}{_fmt(s['max_abs_err_well_posed_deg'], '13.2f')}"
                  f"{_fmt(s['median_abs_err_all_deg'], '14.2f')}{bad:>19d}")
    # Calibration of the reported uncertainty: z = log(f_est / f_true) / rel_std over all bags with an estimate.
    print(f"\n{'config':<16}{'bags':>5}{'rms z':>7}{'|z| > 2':>8}{'rms z boot':>11}{'rms z prof/sqrt(deff)':>22}")
    calibration = {}
    for cfg in list(CONFIGS) + list(FALLBACK_CONFIGS):
        cs = [r["configs"][cfg] for r in results if cfg in r["configs"]]
        cs = [c for c in cs if math.isfinite(c["focal_rel_err"]) and math.isfinite(c["rel_std"])]
        if not cs:
            continue
        le = np.array([math.log1p(c["focal_rel_err"]) for c in cs])
        z = le / np.array([c["rel_std"] for c in cs])
        zb = le / np.array([c["rel_std_bootstrap"] for c in cs])
        zp = le / np.array([c["rel_std_profile"] / math.sqrt(c["design_effect"]) for c in cs])
        rms = lambda v: float(np.sqrt(np.nanmean(np.where(np.isfinite(v), v, np.nan) ** 2)))  # noqa: E731
        calibration[cfg] = {"bags": len(cs), "rms_z": rms(z), "abs_z_over_2": int((np.abs(z) > 2).sum()),
                            "rms_z_bootstrap": rms(zb), "rms_z_profile_without_design_effect": rms(zp)}
        k = calibration[cfg]
        print(f"{cfg:<16}{k['bags']:>5}{k['rms_z']:>7.2f}{k['abs_z_over_2']:>8d}{k['rms_z_bootstrap']:>11.2f}"
              f"{k['rms_z_profile_without_design_effect']:>22.2f}")
    mp = [r["match_pair_ms_median"] for r in results]
    fe = [r["configs"][MAIN_CONFIG]["calibration_s"] * 1e3 for r in results]
    print(f"\ntime (one core, nice 10, shared machine): match_pair median {np.median(mp):.0f} ms per pair, "
          f"focal_estimate ({MAIN_CONFIG}, ~{np.median([r['configs'][MAIN_CONFIG]['pairs_used'] for r in results]):.0f}"
          f" pairs) median {np.median(fe):.0f} ms")
    out = {"main_config": MAIN_CONFIG, "configs": {k: [list(v[0]), v[1]] for k, v in CONFIGS.items()},
           "fallback_configs": {k: list(v) for k, v in FALLBACK_CONFIGS.items()},
           "stride": STRIDE, "calibration_of_uncertainty": calibration,
           "duration_s": args.duration, "calibration": calib.__dict__, "results": results, "summary": summary}
    with open(os.path.join(args.out, "bench_focal.json"), "w") as fh:
        json.dump(out, fh, indent=2, default=lambda o: o.tolist() if hasattr(o, "tolist") else str(o))
    print(f"\nwrote {args.out}/bench_focal.json")


if __name__ == "__main__":
    main()
