"""``gm-video2bag video.mp4 --out BAG [--vfov-guess DEG] [--max-frames N] [--resize H]``

Reads a video with OpenCV and writes a rosbag2 (MCAP) bag with

* ``/camera/image/compressed`` sensor_msgs/CompressedImage (JPEG), one per frame, and
* ``/camera/camera_info`` sensor_msgs/CameraInfo per frame, from the vertical-FoV guess:
  square pixels, principal point at the image centre (docs/CONVENTIONS.md),
  ``f_px = (H / 2) / tan(vfov / 2)``, no distortion (``plumb_bob``, zeros).

Header stamps come from the frame times: ``CAP_PROP_POS_MSEC`` when the container reports
increasing times, otherwise ``frame_index / fps`` (``fps`` from the container, or
``--fps``), offset by ``--start-time`` seconds (default 0: bag time = video time). The
bag log time equals the header stamp. ``frame_id`` is ``--frame-id`` (default ``camera``,
the optical frame). ``--resize H`` scales every frame to height H (aspect kept, width
rounded to even).
"""
from __future__ import annotations

import argparse
import math
import sys

import cv2
import numpy as np

from .image_codec import DEFAULT_JPEG_QUALITY

IMAGE_TOPIC = "/camera/image/compressed"
INFO_TOPIC = "/camera/camera_info"
DEFAULT_VFOV_DEG = 60.0  # a typical phone main camera in portrait video (~ 55-65 deg vertical)
DEFAULT_FPS = 30.0  # CONVENTIONS.md: nominal rate, used when the container does not say
_NS = 1_000_000_000


def focal_from_vfov(height_px: int, vfov_deg: float) -> float:
    """Focal length in pixels giving vertical field of view ``vfov_deg`` on an image of height H."""
    if not 0.0 < vfov_deg < 180.0:
        raise ValueError(f"vfov must be in (0, 180) degrees, got {vfov_deg}")
    return 0.5 * height_px / math.tan(math.radians(vfov_deg) / 2.0)


def camera_info(store, header, width: int, height: int, f_px: float):
    """rosbags sensor_msgs/CameraInfo with K = [[f, 0, W/2], [0, f, H/2], [0, 0, 1]]."""
    t = store.types
    cx, cy = width / 2.0, height / 2.0
    k = np.array([f_px, 0, cx, 0, f_px, cy, 0, 0, 1], np.float64)
    p = np.array([f_px, 0, cx, 0, 0, f_px, cy, 0, 0, 0, 1, 0], np.float64)
    roi = t["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0,
                                                do_rectify=False)
    return t["sensor_msgs/msg/CameraInfo"](
        header=header, height=height, width=width, distortion_model="plumb_bob",
        d=np.zeros(5, np.float64), k=k, r=np.eye(3).reshape(-1), p=p, binning_x=0, binning_y=0,
        roi=roi)


def _resize(frame: np.ndarray, height: int | None) -> np.ndarray:
    if not height or frame.shape[0] == height:
        return frame
    h, w = frame.shape[:2]
    new_w = max(2, int(round(w * height / h / 2.0)) * 2)  # even width: friendlier to codecs
    interp = cv2.INTER_AREA if height < h else cv2.INTER_LINEAR
    return cv2.resize(frame, (new_w, height), interpolation=interp)


def convert(video: str, out: str, vfov_deg: float = DEFAULT_VFOV_DEG, max_frames: int | None = None,
            resize_h: int | None = None, quality: int = DEFAULT_JPEG_QUALITY,
            frame_id: str = "camera", fps: float | None = None, start_time_s: float = 0.0,
            overwrite: bool = False, progress: bool = True) -> dict:
    """Convert ``video`` into the bag ``out``; returns a summary dict (frames, size, fps, f_px)."""
    from tqdm import tqdm

    from .bag import BagWriter, header, typestore

    cap = cv2.VideoCapture(video)
    if not cap.isOpened():
        raise RuntimeError(f"{video}: cannot open video")
    try:
        n_total = int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) or None
        container_fps = cap.get(cv2.CAP_PROP_FPS)
        rate = fps or (container_fps if container_fps and container_fps > 0 else DEFAULT_FPS)
        if max_frames is not None:
            n_total = min(n_total, max_frames) if n_total else max_frames
        store = typestore()
        Compressed = store.types["sensor_msgs/msg/CompressedImage"]
        start_ns = int(round(start_time_s * _NS))
        n, last_ns, size, f_px = 0, -1, None, None
        with BagWriter(out, overwrite=overwrite) as writer, \
                tqdm(total=n_total, unit="frame", disable=not progress, desc="video2bag") as bar:
            while max_frames is None or n < max_frames:
                ok, frame = cap.read()
                if not ok:
                    break
                pos_ms = cap.get(cv2.CAP_PROP_POS_MSEC)  # after read: this frame's time (FFmpeg)
                frame = _resize(frame, resize_h)
                h, w = frame.shape[:2]
                if size is None:
                    size, f_px = (w, h), focal_from_vfov(h, vfov_deg)
                # Container times when they increase; else the nominal frame time.
                t_ns = start_ns + (int(round(pos_ms * 1e6)) if pos_ms and pos_ms > 0
                                   else int(round(n * _NS / rate)))
                if t_ns <= last_ns:
                    t_ns = start_ns + int(round(n * _NS / rate))
                    t_ns = max(t_ns, last_ns + 1)
                last_ns = t_ns
                ok, jpg = cv2.imencode(".jpg", frame, [int(cv2.IMWRITE_JPEG_QUALITY), int(quality)])
                if not ok:
                    raise RuntimeError(f"{video}: frame {n} could not be JPEG-encoded")
                hdr = header(t_ns, frame_id)
                writer.write(IMAGE_TOPIC, Compressed(header=hdr, format="jpeg",
                                                     data=jpg.reshape(-1)), t_ns)
                writer.write(INFO_TOPIC, camera_info(store, hdr, w, h, f_px), t_ns)
                n += 1
                bar.update(1)
    finally:
        cap.release()
    if n == 0:
        raise RuntimeError(f"{video}: no frames could be read")
    return dict(frames=n, width=size[0], height=size[1], fps=rate, f_px=f_px, vfov_deg=vfov_deg,
                out=str(out))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="gm-video2bag", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("video")
    ap.add_argument("--out", required=True, help="bag folder to write")
    ap.add_argument("--vfov-guess", type=float, default=DEFAULT_VFOV_DEG,
                    help=f"vertical field of view guess, degrees (default {DEFAULT_VFOV_DEG})")
    ap.add_argument("--max-frames", type=int, default=None)
    ap.add_argument("--resize", type=int, default=None, metavar="H", help="output image height")
    ap.add_argument("--quality", type=int, default=DEFAULT_JPEG_QUALITY, help="JPEG quality 1-100")
    ap.add_argument("--frame-id", default="camera")
    ap.add_argument("--fps", type=float, default=None, help="override the container's frame rate")
    ap.add_argument("--start-time", type=float, default=0.0, help="stamp of frame 0, seconds")
    ap.add_argument("--overwrite", action="store_true")
    ap.add_argument("--no-progress", action="store_true")
    a = ap.parse_args(argv)
    if a.max_frames is not None and a.max_frames <= 0:
        ap.error("--max-frames must be > 0")
    if a.resize is not None and a.resize < 2:
        ap.error("--resize must be >= 2")
    if not 1 <= a.quality <= 100:
        ap.error("--quality must be in 1..100")
    try:
        s = convert(a.video, a.out, a.vfov_guess, a.max_frames, a.resize, a.quality, a.frame_id,
                    a.fps, a.start_time, a.overwrite, progress=not a.no_progress)
    except Exception as e:  # noqa: BLE001 -- CLI: one line, exit code 1
        print(f"gm-video2bag: error: {e}", file=sys.stderr)
        return 1
    print(f"wrote {s['frames']} frames {s['width']}x{s['height']} @ {s['fps']:.3f} fps, "
          f"f = {s['f_px']:.1f} px (vfov {s['vfov_deg']:g} deg) -> {s['out']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
