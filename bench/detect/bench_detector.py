"""Throughput of the pose detector at 540x960 (portrait) on one CPU core.

    nice .venv/bin/python bench/detect/bench_detector.py [--frames 60] [--core 0] [--out bench_detector.json]

Measures, per frame, on a person photo (matplotlib's grace_hopper.jpg) placed in a 540x960
canvas and shifted a few pixels per frame (a moving subject for the tracker):

* ``jpeg_decode``: CompressedImage -> BGR (what the node does for bag input);
* ``detect_video``: BlazePose in video (tracking) mode, the node's default;
* ``detect_static``: BlazePose re-detecting the person on every frame;
* ``node_path_video``: decode + detect + building both output messages (no DDS).

The process is pinned to one core before mediapipe is imported (its threads inherit the
affinity). The machine is shared, so each stage runs ``--repeats`` times and the run with
the lowest median is kept (the least disturbed one). Prints a table (median / p90 ms,
frames/s from the median) and writes JSON (with the load average, to judge the numbers).
"""
from __future__ import annotations

import argparse
import json
import os
import pathlib
import platform
import statistics
import sys
import time

import numpy as np

WIDTH, HEIGHT = 540, 960
WARMUP_FRAMES = 5
SHIFT_PX_PER_FRAME = 2  # subject motion between frames


def _frames(n: int) -> list[np.ndarray]:
    import cv2
    import matplotlib

    photo = cv2.imread(str(pathlib.Path(matplotlib.get_data_path()) / "sample_data" / "grace_hopper.jpg"))
    scale = WIDTH / photo.shape[1]
    photo = cv2.resize(photo, (WIDTH, int(photo.shape[0] * scale)), interpolation=cv2.INTER_AREA)
    out = []
    for k in range(n):
        canvas = np.full((HEIGHT, WIDTH, 3), 90, np.uint8)
        dy = 150 + (k * SHIFT_PX_PER_FRAME) % 100
        canvas[dy:dy + photo.shape[0]] = photo[: HEIGHT - dy]
        out.append(canvas)
    return out


def _time(fn, items, repeats: int = 1) -> list[float]:
    """Per-item seconds of the repeat with the lowest median."""
    best = None
    for _ in range(max(1, repeats)):
        for it in items[:WARMUP_FRAMES]:
            fn(it)
        ts = []
        for it in items:
            t0 = time.perf_counter()
            fn(it)
            ts.append(time.perf_counter() - t0)
        if best is None or statistics.median(ts) < statistics.median(best):
            best = ts
    return best


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--core", type=int, default=0, help="CPU core to pin to (-1: no pinning)")
    ap.add_argument("--repeats", type=int, default=3, help="runs per stage; the best is kept")
    ap.add_argument("--out", default="bench_detector.json")
    a = ap.parse_args(argv)
    if a.core >= 0:
        os.sched_setaffinity(0, {a.core})
    from std_msgs.msg import Header

    from gm_detect.blazepose import BlazePoseDetector
    from gm_detect.image_codec import compressed_to_bgr, numpy_to_compressed
    from gm_detect.messages import make_keypoints2d, make_local_pose3d

    frames = _frames(a.frames)
    msgs = [numpy_to_compressed(f, "jpeg") for f in frames]
    results = {}
    results["jpeg_decode"] = _time(compressed_to_bgr, msgs, a.repeats)
    with BlazePoseDetector(static_image_mode=False) as d:
        results["detect_video"] = _time(d.detect, frames, a.repeats)
        detected = sum(d.detect(f).person_detected for f in frames[:10])
    with BlazePoseDetector(static_image_mode=True) as d:
        results["detect_static"] = _time(d.detect, frames, a.repeats)
    with BlazePoseDetector(static_image_mode=False) as d:
        hdr = Header(frame_id="camera")

        def node_path(m):
            det = d.detect(compressed_to_bgr(m))
            make_keypoints2d(hdr, 0, d.name, det.person_detected, det.image_size, det.uv,
                             det.confidence)
            make_local_pose3d(hdr, 0, d.name, det.person_detected, det.xyz, det.confidence)

        results["node_path_video"] = _time(node_path, msgs, a.repeats)

    rows = {}
    print(f"pose detector, {WIDTH}x{HEIGHT}, {a.frames} frames x best of {a.repeats}, "
          f"{'core ' + str(a.core) if a.core >= 0 else 'unpinned'}, person found in {detected}/10")
    print(f"{'stage':<18}{'median ms':>10}{'p90 ms':>9}{'frames/s':>10}")
    for name, ts in results.items():
        ms = sorted(1e3 * t for t in ts)
        med, p90 = statistics.median(ms), ms[int(0.9 * (len(ms) - 1))]
        rows[name] = dict(median_ms=med, p90_ms=p90, fps=1e3 / med)
        print(f"{name:<18}{med:>10.1f}{p90:>9.1f}{1e3 / med:>10.1f}")
    import mediapipe

    report = dict(width=WIDTH, height=HEIGHT, frames=a.frames, repeats=a.repeats, core=a.core,
                  results=rows,
                  person_detected_first10=int(detected), mediapipe=mediapipe.__version__,
                  python=sys.version.split()[0], machine=platform.machine(),
                  cpu_count=os.cpu_count(), load_avg=os.getloadavg())
    pathlib.Path(a.out).write_text(json.dumps(report, indent=2))
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
