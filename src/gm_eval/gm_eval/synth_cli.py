"""`gm-synth`: write a PFST-style ground-truth bag (thesis 5.3, with the substitutions of DESIGN.md).

Real or procedural motion on generated terrain, filmed by a generated handheld camera path of a
PFST type, rendered into real images with realistic degradations, plus full ground truth:

    /camera/image/compressed   sensor_msgs/CompressedImage   jpeg, frame_id "camera"
    /camera/camera_info        sensor_msgs/CameraInfo        the TRUE K (readers other than the
                                                             simulated detector and the evaluator
                                                             must not use it)
    /gt/camera_pose            geometry_msgs/PoseStamped     T_world_camera
    /gt/body                   gm_msgs/GroundTruthBody       24 joints, root pose, contacts
    /gt/terrain                gm_msgs/Terrain               once, at the first stamp
    /gt/scene                  std_msgs/String               JSON: path type, FoV, seed, terrain reason

Usage:
    gm-synth --motion procedural --terrain single-step --path follow-fast --vfov 90 --seed 1 --out BAG
    gm-synth --motion ../shared/data/mocap/.../07_01.bvh --terrain flat --path radial --out BAG
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from dataclasses import dataclass

import cv2
import numpy as np

from gm_detect import bag
from gm_estimator.body.contacts import detect_contacts
from gm_estimator.body.topology import FOOT_JOINTS, JOINT_NAMES
from gm_eval.synth import camera_paths, terrain as terrain_mod
from gm_eval.synth.degrade import Degrader, DegradeConfig, blur_vector_px
from gm_eval.synth.render import DEFAULT_HEIGHT, DEFAULT_WIDTH, Renderer, build_textures, intrinsics_from_vfov

PFST_VFOVS = (115.0, 103.0, 90.0, 71.0)
START_STAMP_NS = 1_700_000_000 * 10**9  # fixed epoch: bags are deterministic for a seed
DEFAULT_FPS = 30.0
PROCEDURAL_STEP_HEIGHT_M = 0.2
MIN_CLIP_FRAMES = 30
"""Fewest frames a cut of a BVH clip (``--start``) may leave: under a second is no bag to estimate from."""
TOPICS = {
    "image": "/camera/image/compressed",
    "camera_info": "/camera/camera_info",
    "camera_pose": "/gt/camera_pose",
    "body": "/gt/body",
    "terrain": "/gt/terrain",
    "scene": "/gt/scene",
}


class SynthError(ValueError):
    pass


@dataclass
class SceneMotion:
    """joints (T, 24, 3) m world z up; root_rot (T, 3, 3); beta (K,); height_m; name."""
    joints: np.ndarray
    root_rot: np.ndarray
    beta: np.ndarray
    height_m: float
    name: str
    terrain: terrain_mod.TerrainScene


def procedural_motion(terrain_kind: str, duration_s: float, seed: int, fps: float) -> SceneMotion:
    """The project's own generator: a walk (flat) or a walk over a box (obstacle kinds)."""
    from gm_estimator.body import procedural

    rng = np.random.default_rng(seed)
    speed = float(rng.uniform(1.0, 1.35))
    if terrain_kind == "flat":
        clip = procedural.walk(duration=duration_s, speed=speed, turn_rate=float(rng.uniform(-0.15, 0.15)),
                               fps=fps, seed=seed)
    else:
        # single-step: one box on the path; double-step: two boxes in a row.
        steps = 2 if terrain_kind == "single-step" else 3
        clip = procedural.box_step(step_height=PROCEDURAL_STEP_HEIGHT_M, speed=speed, duration=duration_s,
                                   fps=fps, seed=seed, box_steps=steps, stop=0.0)
    boxes = tuple(clip.boxes)
    scene = terrain_mod.TerrainScene(terrain_kind if boxes else "flat", 0.0, boxes,
                                     "procedural motion over its own obstacle" if boxes else "procedural walk")
    return SceneMotion(clip.joints, clip.root_rot, np.zeros(0), 1.72, f"procedural-{terrain_kind}-{seed}", scene)


def bvh_motion(path: str, terrain_kind: str, duration_s: float, fps: float, start_s: float = 0.0) -> SceneMotion:
    """A real clip, retargeted; terrain from where its feet actually step up.

    The stretch [start_s, start_s + duration_s) of the clip (seconds; cut at the clip's end) is used, so one
    long clip gives several bags."""
    from gm_estimator.body.bvh import BvhError
    from gm_estimator.body.retarget import retarget_bvh

    try:
        motion, _report = retarget_bvh(path, fps=fps)
    except (BvhError, OSError, ValueError) as exc:
        raise SynthError(f"{path}: cannot use this clip ({exc})") from None
    if start_s < 0.0:
        raise SynthError(f"{path}: start {start_s:g} s is negative")
    first = int(round(start_s * fps))
    if first + MIN_CLIP_FRAMES > motion.num_frames:
        raise SynthError(f"{path}: start {start_s:g} s leaves fewer than {MIN_CLIP_FRAMES} frames of its "
                         f"{motion.num_frames / fps:.1f} s")
    n = min(motion.num_frames - first, int(round(duration_s * fps)))
    joints = motion.joints[first:first + n]
    root_rot = motion.local_rot[first:first + n, 0]
    labels = detect_contacts(joints, fps=fps)
    # A capture floor that is not level would read as steps: level it first (a rotation about a
    # horizontal axis through the clip's start; a steeper fit is left alone as real terrain).
    R, tilt = terrain_mod.floor_tilt(joints[:, list(FOOT_JOINTS)], labels.in_contact)
    if 0.0 < tilt <= terrain_mod.MAX_FLOOR_TILT_DEG:
        origin = joints[0, 0] * np.array([1.0, 1.0, 0.0])
        joints = (joints - origin) @ R.T + origin
        root_rot = R @ root_rot
        print(f"gm-synth: {path}: levelled a capture floor tilted by {tilt:.2f} deg", file=sys.stderr)
    # Put the ground under the lowest stance so terrain and motion agree.
    feet = joints[:, list(FOOT_JOINTS)]
    scene = terrain_mod.terrain_from_contacts(feet, labels.in_contact, ground_height=0.0)
    if terrain_kind != "flat" and not scene.boxes:
        print(f"gm-synth: {path}: the feet never leave one level: flat terrain only ({scene.reason})",
              file=sys.stderr)
    if terrain_kind == "flat" and scene.boxes:
        raise SynthError(f"{path}: the motion steps onto obstacles; flat terrain would put feet in the air")
    return SceneMotion(joints, root_rot, motion.beta, float(motion.height_m),
                       motion.name or path, scene)


def _pose_of(T):
    return bag.pose(T[:3, :3], T[:3, 3])


def camera_info_msg(stamp_ns: int, K: np.ndarray, width: int, height: int):
    CameraInfo = bag.msg_class("sensor_msgs/msg/CameraInfo")
    ROI = bag.msg_class("sensor_msgs/msg/RegionOfInterest")
    P = np.zeros((3, 4))
    P[:3, :3] = K
    return CameraInfo(header=bag.header(stamp_ns, "camera"), height=height, width=width,
                      distortion_model="plumb_bob", d=np.zeros(5), k=K.reshape(-1).astype(np.float64),
                      r=np.eye(3).reshape(-1), p=P.reshape(-1), binning_x=0, binning_y=0,
                      roi=ROI(x_offset=0, y_offset=0, height=0, width=0, do_rectify=False))


def terrain_msg(stamp_ns: int, scene: terrain_mod.TerrainScene):
    Vector3 = bag.msg_class("geometry_msgs/msg/Vector3")
    centres, sizes, yaws = scene.box_arrays()
    poses = []
    for c, yaw in zip(centres, yaws):
        T = np.eye(4)
        T[:3, :3] = [[math.cos(yaw), -math.sin(yaw), 0], [math.sin(yaw), math.cos(yaw), 0], [0, 0, 1]]
        T[:3, 3] = c
        poses.append(_pose_of(T))
    return bag.msg_class("gm_msgs/msg/Terrain")(
        header=bag.header(stamp_ns, "world"), kind=scene.kind, ground_height=float(scene.ground_height),
        box_poses=poses, box_sizes=[Vector3(x=float(s[0]), y=float(s[1]), z=float(s[2])) for s in sizes])


def synthesize(out: str, motion: SceneMotion, path_kind: str, vfov_deg: float, seed: int, *,
               fps: float = DEFAULT_FPS, width: int = DEFAULT_WIDTH, height: int = DEFAULT_HEIGHT,
               degrade: DegradeConfig | None = None, jpeg_quality: int = 85, progress: bool = True) -> dict:
    """Render and write the bag; returns a summary (frames, seconds, frames/s)."""
    from tqdm import tqdm

    joints = motion.joints
    T = len(joints)
    root = joints[:, 0]
    poses = camera_paths.camera_path(path_kind, root, fps=fps, seed=seed, vfov_deg=vfov_deg,
                                     aspect=width / height, ground_height=motion.terrain.ground_height)
    K = intrinsics_from_vfov(vfov_deg, width, height)
    extent = np.concatenate([root[:, :2], poses[:, :2, 3]])
    renderer = Renderer(build_textures(motion.terrain, extent, seed=seed), width, height)
    # The bag's JPEG encoding below is the one compression step.
    cfg = dataclasses.replace(degrade or DegradeConfig(), jpeg=False)
    degrader = Degrader(T, fps=fps, seed=seed, config=cfg)
    labels = detect_contacts(joints, fps=fps)
    CompressedImage = bag.msg_class("sensor_msgs/msg/CompressedImage")
    PoseStamped = bag.msg_class("geometry_msgs/msg/PoseStamped")
    Body = bag.msg_class("gm_msgs/msg/GroundTruthBody")
    String = bag.msg_class("std_msgs/msg/String")
    scene_info = {"motion": motion.name, "terrain": motion.terrain.kind, "terrain_reason": motion.terrain.reason,
                  "path": path_kind, "vfov_deg": vfov_deg, "seed": seed, "fps": fps,
                  "width": width, "height": height, "frames": T}
    t0 = time.monotonic()
    with bag.BagWriter(out) as w:
        w.write(TOPICS["terrain"], terrain_msg(START_STAMP_NS, motion.terrain), START_STAMP_NS)
        w.write(TOPICS["scene"], String(data=json.dumps(scene_info)), START_STAMP_NS)
        for k in tqdm(range(T), desc="gm-synth", unit="frame", disable=not progress):
            stamp = START_STAMP_NS + int(round(k * 1e9 / fps))
            rgb = renderer.render(poses[k], K, joints[k]).image
            blur = blur_vector_px(poses[k - 1], poses[k], K, float(np.linalg.norm(root[k] - poses[k, :3, 3]))) \
                if k > 0 else None
            rgb = degrader.apply(k, rgb, blur)
            ok, jpg = cv2.imencode(".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR),
                                   [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)])
            if not ok:
                raise SynthError("JPEG encoding failed")
            w.write(TOPICS["image"], CompressedImage(header=bag.header(stamp, "camera"), format="jpeg",
                                                     data=np.frombuffer(jpg.tobytes(), np.uint8)), stamp)
            w.write(TOPICS["camera_info"], camera_info_msg(stamp, K, width, height), stamp)
            w.write(TOPICS["camera_pose"], PoseStamped(header=bag.header(stamp, "world"),
                                                       pose=_pose_of(poses[k])), stamp)
            Troot = np.eye(4)
            Troot[:3, :3] = motion.root_rot[k]
            Troot[:3, 3] = root[k]
            w.write(TOPICS["body"], Body(
                header=bag.header(stamp, "world"), frame_index=k, joint_names=list(JOINT_NAMES),
                joints=joints[k].reshape(-1).astype(np.float32), root_pose=_pose_of(Troot),
                beta=np.asarray(motion.beta, np.float32), height_m=float(motion.height_m),
                foot_contact=labels.in_contact[k].astype(np.bool_)), stamp)
    secs = time.monotonic() - t0
    return {**scene_info, "seconds": secs, "frames_per_s": T / secs if secs > 0 else float("inf")}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="gm-synth", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--motion", default="procedural", help="'procedural' or a BVH file")
    ap.add_argument("--terrain", choices=terrain_mod.TERRAIN_KINDS, default="flat")
    ap.add_argument("--path", choices=camera_paths.PATH_KINDS + ("static",), default="follow-fast")
    ap.add_argument("--vfov", type=float, default=90.0, help=f"vertical FoV, deg (PFST: {PFST_VFOVS})")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--duration", type=float, default=8.0, help="seconds of motion")
    ap.add_argument("--start", type=float, default=0.0,
                    help="seconds into a BVH clip where the motion starts (not for procedural motion)")
    ap.add_argument("--fps", type=float, default=DEFAULT_FPS)
    ap.add_argument("--width", type=int, default=DEFAULT_WIDTH)
    ap.add_argument("--height", type=int, default=DEFAULT_HEIGHT)
    ap.add_argument("--jpeg-quality", type=int, default=85)
    ap.add_argument("--clean", action="store_true", help="no degradations (blur, noise, exposure, low texture)")
    ap.add_argument("--out", required=True, help="output bag folder")
    args = ap.parse_args(argv)
    try:
        if args.motion == "procedural":
            if args.start:
                raise SynthError("--start needs a BVH clip (--motion FILE); procedural motion has no clip to cut")
            motion = procedural_motion(args.terrain, args.duration, args.seed, args.fps)
        else:
            motion = bvh_motion(args.motion, args.terrain, args.duration, args.fps, start_s=args.start)
        cfg = DegradeConfig()
        if args.clean:
            cfg = dataclasses.replace(cfg, motion_blur=False, noise=False, exposure=False, low_texture=False)
        summary = synthesize(args.out, motion, args.path, args.vfov, args.seed, fps=args.fps,
                             width=args.width, height=args.height, degrade=cfg, jpeg_quality=args.jpeg_quality)
    except (SynthError, bag.BagError) as exc:
        print(f"gm-synth: error: {exc}", file=sys.stderr)
        return 2
    print(f"gm-synth: wrote {args.out}: {summary['frames']} frames, terrain {summary['terrain']} "
          f"({summary['terrain_reason']}), path {summary['path']}, vfov {summary['vfov_deg']:g} deg, "
          f"{summary['frames_per_s']:.1f} frames/s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
