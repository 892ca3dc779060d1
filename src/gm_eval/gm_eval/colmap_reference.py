"""An independent reference for gm-bench: pycolmap incremental SfM on a bag's images.

    python -m gm_eval.colmap_reference BAG [--stride 2] [--max-size 640]

The bag's /camera/image/compressed frames (every `stride`-th) are written as JPEG files to a
temporary folder; pycolmap extracts SIFT features, matches them sequentially, and its incremental
mapper reconstructs with ONE shared SIMPLE_PINHOLE camera whose focal length bundle adjustment
refines (the true K in the bag is not used). The registered images' camera centres and the focal
length (as a vertical FoV) are scored against the bag's ground truth with gm_eval.score.score_run
(camera path error, full similarity alignment) and gm_eval.metrics.fov_error.

A failure (pycolmap missing, no model, fewer than MIN_REGISTERED_FRACTION of the used frames
registered, any exception) is returned as a ReferenceResult with status 'failed' (or
'unavailable' when pycolmap cannot be imported) and the reason; nothing is raised, so a bench
can count failures and go on.
"""
from __future__ import annotations

import argparse
import json
import math
import pathlib
import sys
import tempfile
import time
from dataclasses import asdict, dataclass, field

import numpy as np

from gm_eval import metrics, score

IMAGE_TOPIC = "/camera/image/compressed"
VARIANT = "pycolmap"
DEFAULT_STRIDE = 3  # a 4 s bag of 540x960 images: ~45 images, under a minute on 2 busy cores
DEFAULT_MAX_SIZE = 480
MAX_FEATURES = 2048
SEQUENTIAL_OVERLAP = 6
MIN_REGISTERED_FRACTION = 0.5
DEFAULT_MAX_RUNTIME_S = 300.0


@dataclass
class ReferenceResult:
    """status: 'ok', 'failed' or 'unavailable'; metrics NaN where not produced."""

    status: str
    error: str | None = None
    camera_path_position_error_mm: float = math.nan
    fov_error_deg: float = math.nan
    vfov_deg: float = math.nan
    frames_used: int = 0
    frames_registered: int = 0
    wall_s: float = 0.0
    notes: list[str] = field(default_factory=list)

    def as_dict(self) -> dict:
        d = asdict(self)
        return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in d.items()}


def available() -> str | None:
    """None if pycolmap imports, else the reason (one line)."""
    try:
        import pycolmap  # noqa: F401
    except Exception as exc:  # ImportError, or a broken binary wheel
        return f"pycolmap unavailable ({type(exc).__name__}: {exc})"
    return None


def extract_images(bag, folder: pathlib.Path, stride: int = DEFAULT_STRIDE,
                   max_size: int = DEFAULT_MAX_SIZE) -> tuple[dict[str, int], int]:
    """Write every stride-th image of `bag` into `folder` as NNNNNN.jpg (NNNNNN = frame index).

    Images larger than max_size (longest side) are downscaled. Returns ({file name: frame
    index}, height of the written images in pixels).
    """
    import cv2

    from gm_detect.bag import BagReader

    names: dict[str, int] = {}
    height = 0
    with BagReader(str(bag)) as r:
        for k, (_, _, msg) in enumerate(r.messages([IMAGE_TOPIC])):
            if k % stride:
                continue
            data = np.asarray(msg.data, dtype=np.uint8)
            img = cv2.imdecode(data, cv2.IMREAD_COLOR)
            if img is None:
                continue
            h, w = img.shape[:2]
            if max(h, w) > max_size:
                s = max_size / max(h, w)
                img = cv2.resize(img, (max(1, round(w * s)), max(1, round(h * s))), interpolation=cv2.INTER_AREA)
            name = f"{k:06d}.jpg"
            cv2.imwrite(str(folder / name), img, [cv2.IMWRITE_JPEG_QUALITY, 95])
            names[name] = k
            height = img.shape[0]
    return names, height


def _centre(image) -> np.ndarray:
    """Camera centre of a pycolmap Image in the model's world frame."""
    if hasattr(image, "projection_center"):
        return np.asarray(image.projection_center(), dtype=float)
    pose = image.cam_from_world() if callable(image.cam_from_world) else image.cam_from_world
    return np.asarray(pose.inverse().translation, dtype=float)


def reconstruct(image_dir: pathlib.Path, work: pathlib.Path, *, num_threads: int = 1,
                max_runtime_s: float = DEFAULT_MAX_RUNTIME_S):
    """pycolmap: SIFT, sequential matching, incremental mapping with one shared SIMPLE_PINHOLE camera.

    Returns the largest reconstruction, or None when the mapper built none.
    """
    import pycolmap

    try:  # COLMAP logs every registration at INFO; keep warnings and errors only
        pycolmap.logging.minloglevel = 1
    except AttributeError:
        pass
    db = work / "database.db"
    reader = pycolmap.ImageReaderOptions()
    reader.camera_model = "SIMPLE_PINHOLE"
    extraction = pycolmap.FeatureExtractionOptions()
    extraction.num_threads = num_threads
    extraction.use_gpu = False
    extraction.sift.max_num_features = MAX_FEATURES
    pycolmap.extract_features(db, image_dir, camera_mode=pycolmap.CameraMode.SINGLE, reader_options=reader,
                              extraction_options=extraction, device=pycolmap.Device.cpu)
    matching = pycolmap.FeatureMatchingOptions()
    matching.num_threads = num_threads
    matching.use_gpu = False
    pairing = pycolmap.SequentialPairingOptions()
    pairing.overlap = SEQUENTIAL_OVERLAP
    pairing.loop_detection = False
    pycolmap.match_sequential(db, matching_options=matching, pairing_options=pairing, device=pycolmap.Device.cpu)
    opts = pycolmap.IncrementalPipelineOptions()
    opts.num_threads = num_threads
    opts.ba_refine_focal_length = True
    opts.ba_refine_principal_point = False
    opts.ba_refine_extra_params = False
    opts.multiple_models = False
    opts.random_seed = 0
    opts.ba_global_max_num_iterations = 30
    opts.ba_local_max_num_iterations = 15
    if hasattr(opts, "max_runtime_seconds"):
        opts.max_runtime_seconds = int(max_runtime_s)
    out = work / "sparse"
    out.mkdir(exist_ok=True)
    models = pycolmap.incremental_mapping(db, image_dir, out, options=opts)
    if not models:
        return None
    return max(models.values(), key=lambda m: m.num_reg_images())


def run_reference(bag, gt: score.GroundTruth | None = None, *, stride: int = DEFAULT_STRIDE,
                  max_size: int = DEFAULT_MAX_SIZE, num_threads: int = 1) -> ReferenceResult:
    """Reconstruct `bag` with pycolmap and score camera path + FoV. Never raises."""
    t0 = time.monotonic()
    reason = available()
    if reason:
        return ReferenceResult("unavailable", error=reason)
    try:
        gt = gt if gt is not None else score.load_ground_truth(bag)
        with tempfile.TemporaryDirectory(prefix="gm_colmap_") as tmp:
            work = pathlib.Path(tmp)
            image_dir = work / "images"
            image_dir.mkdir()
            names, height = extract_images(bag, image_dir, stride=stride, max_size=max_size)
            if len(names) < 3:
                return ReferenceResult("failed", error=f"pycolmap: only {len(names)} images in the bag",
                                       frames_used=len(names), wall_s=time.monotonic() - t0)
            model = reconstruct(image_dir, work, num_threads=num_threads)
            if model is None:
                return ReferenceResult("failed", error="pycolmap: no model reconstructed", frames_used=len(names),
                                       wall_s=time.monotonic() - t0)
            frames, centres = [], []
            for image in model.images.values():
                if getattr(image, "has_pose", True) and image.name in names:
                    frames.append(names[image.name])
                    centres.append(_centre(image))
            cams = list(model.cameras.values())
            focal = float(cams[0].params[0]) if cams else math.nan
        n_reg = len(frames)
        res = ReferenceResult("ok", frames_used=len(names), frames_registered=n_reg)
        if len(cams) != 1:
            res.notes.append(f"{len(cams)} cameras in the model (expected one shared camera)")
        if n_reg < MIN_REGISTERED_FRACTION * len(names):
            res.status = "failed"
            res.error = (f"pycolmap: {n_reg}/{len(names)} frames registered "
                         f"(< {MIN_REGISTERED_FRACTION:.0%})")
            res.wall_s = time.monotonic() - t0
            return res
        order = np.argsort(frames)
        idx = np.asarray(frames, dtype=np.int64)[order]
        centres = np.asarray(centres, dtype=float)[order]
        vfov = math.degrees(2.0 * math.atan(0.5 * height / focal)) if focal > 0 else math.nan
        res.vfov_deg = vfov
        n = len(idx)
        est = score.Estimate(idx, np.full((n, 3), np.nan), np.full((n, score.NUM_JOINTS, 3), np.nan), centres,
                             np.full(n, vfov), camera_only=True, variant=VARIANT, detector="")
        scored = score.score_run(gt, est)
        res.camera_path_position_error_mm = float(scored.camera_path_position_error_mm)
        res.notes += [nt for nt in scored.notes if nt != score.CAMERA_ONLY_NOTE]
        ie, ig = metrics.match_by_frame_index(idx, gt.frame_index)
        try:
            res.fov_error_deg = float(metrics.fov_error(np.full(len(ie), vfov), gt.vfov_deg[ig]))
        except ValueError as exc:
            res.notes.append(f"FoV error: not scored ({exc})")
        if not math.isfinite(res.camera_path_position_error_mm):
            res.status = "failed"
            res.error = "pycolmap: camera path not scorable (" + "; ".join(res.notes) + ")"
    except Exception as exc:  # a reference failure is counted, never fatal
        msg = " ".join(str(exc).split())[:300]
        return ReferenceResult("failed", error=f"pycolmap: {type(exc).__name__}: {msg}",
                               wall_s=time.monotonic() - t0)
    res.wall_s = time.monotonic() - t0
    return res


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="gm-colmap-reference", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("bag")
    ap.add_argument("--stride", type=int, default=DEFAULT_STRIDE, help="use every N-th frame")
    ap.add_argument("--max-size", type=int, default=DEFAULT_MAX_SIZE, help="longest image side, px")
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args(argv)
    res = run_reference(args.bag, stride=args.stride, max_size=args.max_size, num_threads=args.threads)
    print(json.dumps(res.as_dict(), indent=2))
    return 0 if res.status == "ok" else 1


if __name__ == "__main__":
    sys.exit(main())
