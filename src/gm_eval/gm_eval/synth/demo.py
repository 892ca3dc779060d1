"""Render example frames of every PFST path type and measure render speed on one core.

    python -m gm_eval.synth.demo --out /tmp/gm_synth_examples [--frames 60] [--vfov 90]

A rigid standing body glides along +x at 1.3 m/s over a double-step layout (a stand-in
until the procedural motion generator exists). Writes <kind>.png (clean) and
<kind>_degraded.png per path type and prints frames/s of Renderer.render alone and of
render + degradation.
"""

from __future__ import annotations

import argparse
import os
import time

import cv2
import numpy as np

from gm_eval.synth.camera_paths import ALL_PATH_KINDS, camera_path
from gm_eval.synth.degrade import Degrader, blur_vector_px
from gm_eval.synth.render import DEFAULT_FPS, Renderer, build_textures, intrinsics_from_vfov
from gm_eval.synth.terrain import obstacle_layout

_STANDING = np.array([
    [0, 0, 0.95], [0, 0.09, 0.88], [0, -0.09, 0.88], [0, 0, 1.05], [0, 0.1, 0.5], [0, -0.1, 0.5],
    [0, 0, 1.18], [0, 0.1, 0.08], [0, -0.1, 0.08], [0, 0, 1.3], [0.13, 0.1, 0.03], [0.13, -0.1, 0.03],
    [0, 0, 1.5], [0, 0.08, 1.42], [0, -0.08, 1.42], [0.02, 0, 1.6], [0, 0.19, 1.42], [0, -0.19, 1.42],
    [0, 0.2, 1.15], [0, -0.2, 1.15], [0.05, 0.2, 0.9], [0.05, -0.2, 0.9], [0.1, 0.2, 0.85], [0.1, -0.2, 0.85]])


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="/tmp/gm_synth_examples")
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--vfov", type=float, default=90.0)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    cv2.setNumThreads(1)  # the budget is one core
    os.makedirs(args.out, exist_ok=True)
    T = args.frames
    t = np.arange(T) / DEFAULT_FPS
    joints = np.repeat(_STANDING[None], T, 0)
    joints[:, :, 0] += 1.3 * t[:, None] - 1.0
    terrain = obstacle_layout("double-step", (0.0, 0.0), 0.0, n_obstacles=2, first_distance=0.8, spacing=2.5)
    paths = {k: camera_path(k, joints[:, 0], seed=args.seed) for k in ALL_PATH_KINDS}
    extent = np.vstack([joints[:, 0, :2]] + [p[:, :2, 3] for p in paths.values()])
    t0 = time.perf_counter()
    scene = build_textures(terrain, extent, seed=args.seed)
    print(f"scene textures: {time.perf_counter() - t0:.2f} s")
    renderer = Renderer(scene)
    K = intrinsics_from_vfov(args.vfov)
    t_render = t_degrade = 0.0
    n = 0
    for kind, P in paths.items():
        deg = Degrader(T, seed=args.seed)
        for i in range(T):
            a = time.perf_counter()
            res = renderer.render(P[i], K, joints[i])
            b = time.perf_counter()
            blur = blur_vector_px(P[max(i - 1, 0)], P[i], K, float(res.depth[res.depth.shape[0] // 2,
                                                                           res.depth.shape[1] // 2]))
            out = deg.apply(i, res.image, blur)
            t_render += b - a
            t_degrade += time.perf_counter() - b
            n += 1
        cv2.imwrite(os.path.join(args.out, f"{kind}.png"), res.image[..., ::-1])
        cv2.imwrite(os.path.join(args.out, f"{kind}_degraded.png"), out[..., ::-1])
    print(f"render: {n / t_render:.1f} frames/s ({1000 * t_render / n:.1f} ms/frame, 540x960, 1 thread); "
          f"render + degrade: {n / (t_render + t_degrade):.1f} frames/s")


if __name__ == "__main__":
    main()
