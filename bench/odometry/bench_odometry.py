#!/usr/bin/env python3
"""Odometry benchmark: our RANSAC (b = 0) vs OpenCV USAC_MAGSAC + recoverPose on the same matches, timing per
frame (detect / match / RANSAC incl. model selection), and a PNG of error vs wrong focal (unbiased vs strong
bias towards the true target). Single core: BLAS and OpenCV threads pinned to 1.

    .venv/bin/python bench/odometry/bench_odometry.py [--frames 31] [--out out/bench_odometry]
"""
import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from gm_odometry import synthetic as S  # noqa: E402
from gm_odometry.biased_ransac import MODEL_F, PoseTarget, RansacParams, run_ransac  # noqa: E402
from gm_odometry.eight_point import intrinsics  # noqa: E402
from gm_odometry.features import FeatureParams  # noqa: E402
from gm_odometry.odometry import OdometryParams, VisualOdometry, delta_from_poses, focal_from_vfov  # noqa: E402

FOCAL_FACTORS = (0.5, 0.6, 0.7, 0.8, 0.9, 1.0, 1.15, 1.3, 1.5, 1.75, 2.0)
STRONG_BIAS = 1000.0


def errors(R, t, R_gt, t_gt):
    return S.rotation_angle_deg(R, R_gt), S.angle_deg(t, t_gt)


def magsac(pa, pb, K, th):
    F, mask = cv2.findFundamentalMat(pa, pb, cv2.USAC_MAGSAC, th, 0.999, 1000)
    if F is None or F.shape != (3, 3):
        return None
    E = K.T @ F @ K
    _, R, t, _ = cv2.recoverPose(E, pa, pb, K, mask=mask.copy())
    return R, t.ravel() / np.linalg.norm(t)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=31)
    ap.add_argument("--internal-height", type=int, default=FeatureParams.internal_height)
    ap.add_argument("--nfeatures", type=int, default=FeatureParams.nfeatures)
    ap.add_argument("--out", default="out/bench_odometry")
    args = ap.parse_args()
    cv2.setNumThreads(1)
    os.makedirs(args.out, exist_ok=True)
    f = focal_from_vfov(70.0, 960)
    t0 = time.perf_counter()
    imgs, poses = S.translation_sequence(args.frames, f, step=(0.05, -0.01, 0.03), yaw_deg=0.4)
    print(f"rendered {args.frames} frames 540x960 in {time.perf_counter() - t0:.1f} s")
    params = OdometryParams(features=FeatureParams(internal_height=args.internal_height, nfeatures=args.nfeatures))
    vo = VisualOdometry(params)
    timing = {"detect": [], "match": [], "ransac": []}
    for k, im in enumerate(imgs):
        vo.process(k, k / 30.0, im)
        if k > 0:
            for key in timing:
                timing[key].append(vo.last_timing[key] * 1e3)
    K = intrinsics(f, (540, 960))
    rp = params.ransac
    ours_r, ours_t, mag_r, mag_t, ours_ms, mag_ms = [], [], [], [], [], []
    pairs = []
    for k in range(1, args.frames):
        rec = vo._pairs.get((k - 1, k))
        pa, pb = rec.matches.pts_a, rec.matches.pts_b
        R_gt, t_gt = delta_from_poses(poses[k - 1], poses[k])
        pairs.append((pa, pb, R_gt, t_gt))
        t1 = time.perf_counter()
        r = run_ransac(MODEL_F, pa, pb, K, rp, seed=k)
        ours_ms.append((time.perf_counter() - t1) * 1e3)
        er, et = errors(r.R, r.t, R_gt, t_gt)
        ours_r.append(er)
        ours_t.append(et)
        t1 = time.perf_counter()
        m = magsac(pa, pb, K, rp.threshold_px)
        mag_ms.append((time.perf_counter() - t1) * 1e3)
        er, et = errors(m[0], m[1], R_gt, t_gt) if m else (np.nan, np.nan)
        mag_r.append(er)
        mag_t.append(et)
    med = lambda x: float(np.nanmedian(x))  # noqa: E731
    total = [a + b + c for a, b, c in zip(timing["detect"], timing["match"], timing["ransac"])]
    res = {
        "frames": args.frames, "image": [540, 960], "internal_height": args.internal_height,
        "nfeatures": args.nfeatures, "median_matches": med([len(p[0]) for p in pairs]),
        "ours": {"rot_err_deg": med(ours_r), "trans_err_deg": med(ours_t), "f_ransac_ms": med(ours_ms)},
        "magsac": {"rot_err_deg": med(mag_r), "trans_err_deg": med(mag_t), "f_ransac_ms": med(mag_ms)},
        "timing_ms_median": {k: med(v) for k, v in timing.items()} | {"total": med(total)},
        "timing_ms_p90_total": float(np.percentile(total, 90)),
        "summary": vo.summary(),
    }
    res["ratio_vs_magsac"] = {"rot": res["ours"]["rot_err_deg"] / res["magsac"]["rot_err_deg"],
                              "trans": res["ours"]["trans_err_deg"] / res["magsac"]["trans_err_deg"]}
    # error vs focal factor: unbiased vs strongly biased towards the true target
    curve = {"factor": list(FOCAL_FACTORS), "unbiased_rot": [], "unbiased_trans": [], "biased_rot": [],
             "biased_trans": []}
    for fac in FOCAL_FACTORS:
        Kf = intrinsics(f * fac, (540, 960))
        ur, ut, br, bt = [], [], [], []
        for k, (pa, pb, R_gt, t_gt) in enumerate(pairs, start=1):
            r = run_ransac(MODEL_F, pa, pb, Kf, rp, seed=k)
            e = errors(r.R, r.t, R_gt, t_gt)
            ur.append(e[0]); ut.append(e[1])  # noqa: E702
            r = run_ransac(MODEL_F, pa, pb, Kf, rp, seed=k, target=PoseTarget(R_gt, t_gt), bias_weight=STRONG_BIAS)
            e = errors(r.R, r.t, R_gt, t_gt)
            br.append(e[0]); bt.append(e[1])  # noqa: E702
        for key, v in (("unbiased_rot", ur), ("unbiased_trans", ut), ("biased_rot", br), ("biased_trans", bt)):
            curve[key].append(med(v))
    res["focal_curve"] = curve
    print(f"\n{'method':<22}{'rot err (deg)':>15}{'trans err (deg)':>17}{'F-RANSAC ms':>13}")
    for name, key in (("ours (b=0, LO)", "ours"), ("cv2 USAC_MAGSAC", "magsac")):
        d = res[key]
        print(f"{name:<22}{d['rot_err_deg']:>15.4f}{d['trans_err_deg']:>17.3f}{d['f_ransac_ms']:>13.2f}")
    print(f"ratio ours/MAGSAC: rot {res['ratio_vs_magsac']['rot']:.2f}, trans {res['ratio_vs_magsac']['trans']:.2f}"
          f"  (target <= 1.5)")
    tm = res["timing_ms_median"]
    print(f"\nper frame (median ms, one core): detect {tm['detect']:.1f}  match {tm['match']:.1f}  "
          f"RANSAC+model selection (F and H) {tm['ransac']:.1f}  total {tm['total']:.1f}  "
          f"(p90 total {res['timing_ms_p90_total']:.1f}; target <= 33)")
    print(f"median matches per pair: {res['median_matches']:.0f}; pairs: {res['summary']}")
    print(f"\n{'focal factor':>12}{'unbiased rot':>14}{'unbiased t':>12}{'biased rot':>12}{'biased t':>10}")
    for i, fac in enumerate(FOCAL_FACTORS):
        print(f"{fac:>12.2f}{curve['unbiased_rot'][i]:>14.3f}{curve['unbiased_trans'][i]:>12.2f}"
              f"{curve['biased_rot'][i]:>12.3f}{curve['biased_trans'][i]:>10.2f}")
    with open(os.path.join(args.out, "bench_odometry.json"), "w") as fh:
        json.dump(res, fh, indent=2)
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(1, 2, figsize=(10, 4))
    for i, (kind, lab) in enumerate((("rot", "rotation error (deg)"), ("trans", "translation direction error (deg)"))):
        ax[i].plot(FOCAL_FACTORS, curve[f"unbiased_{kind}"], "o-", label="unbiased (b = 0)")
        ax[i].plot(FOCAL_FACTORS, curve[f"biased_{kind}"], "s-", label=f"biased to true target (b = {STRONG_BIAS:g})")
        ax[i].set_xlabel("focal used / true focal")
        ax[i].set_ylabel(lab)
        ax[i].set_xscale("log")
        ax[i].grid(True, alpha=0.3)
        ax[i].legend()
    fig.suptitle("gm_odometry: median error vs wrong focal length (rendered 3D scene)")
    fig.tight_layout()
    fig.savefig(os.path.join(args.out, "focal_curve.png"), dpi=110)
    print(f"\nwrote {args.out}/bench_odometry.json and focal_curve.png")


if __name__ == "__main__":
    main()
