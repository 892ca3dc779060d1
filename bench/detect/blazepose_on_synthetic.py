"""How well does the real detector (BlazePose) see the rendered person of a PFST-style bag?

For every frame: run BlazePose on the image, project the ground-truth body joints with the true
camera, and compare the 12 landmarks that are body joints (hips, knees, ankles, shoulders,
elbows, wrists; keypoints.BLAZEPOSE_JOINT_PAIRS). Prints a table, writes JSON.

    python bench/detect/blazepose_on_synthetic.py --bag bags/sample --out out/bench_blazepose_synth.json
"""
import argparse
import json

import cv2
import numpy as np

from gm_detect.bag import BagReader
from gm_detect.blazepose import BlazePoseDetector
from gm_estimator.body.keypoints import BLAZEPOSE_JOINT_PAIRS
from gm_estimator.geometry import pose_to_matrix


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--bag", default="bags/sample")
    ap.add_argument("--out", default="out/bench_blazepose_synth.json")
    ap.add_argument("--min-confidence", type=float, default=0.5)
    args = ap.parse_args()
    frames = {}
    with BagReader(args.bag) as r:
        for topic, stamp, msg in r.messages(["/camera/image/compressed", "/camera/camera_info",
                                              "/gt/camera_pose", "/gt/body"]):
            frames.setdefault(stamp, {})[topic] = msg
    det = BlazePoseDetector()
    errors, detected, total = [], 0, 0
    for stamp in sorted(frames):
        f = frames[stamp]
        if len(f) < 4:
            continue
        total += 1
        img = cv2.imdecode(np.asarray(f["/camera/image/compressed"].data), cv2.IMREAD_COLOR)
        res = det.detect(img)
        if not res.person_detected:
            continue
        detected += 1
        K = np.asarray(f["/camera/camera_info"].k).reshape(3, 3)
        T_wc = pose_to_matrix(f["/gt/camera_pose"].pose)
        R_wc, c = T_wc[:3, :3], T_wc[:3, 3]
        joints = np.asarray(f["/gt/body"].joints).reshape(24, 3)
        pc = (joints - c) @ R_wc
        uv = (pc @ K.T)[:, :2] / pc[:, 2:3]
        for b, j in BLAZEPOSE_JOINT_PAIRS:
            if res.confidence[b] >= args.min_confidence:
                errors.append(float(np.linalg.norm(res.uv[b] - uv[j])))
    e = np.array(errors)
    out = {"bag": args.bag, "frames": total, "frames_detected": detected,
           "joint_landmarks_compared": int(e.size),
           "median_px": float(np.median(e)) if e.size else None,
           "mean_px": float(e.mean()) if e.size else None,
           "p90_px": float(np.percentile(e, 90)) if e.size else None}
    print("| frames | detected | landmarks | median px | mean px | p90 px |\n|---|---|---|---|---|---|")
    print(f"| {total} | {detected} | {e.size} | {out['median_px']} | {out['mean_px']} | {out['p90_px']} |")
    import pathlib
    pathlib.Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    pathlib.Path(args.out).write_text(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
