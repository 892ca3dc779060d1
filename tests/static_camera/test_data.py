"""Synthetic data (thesis 4.3.2): camera ranges, projection consistency, out-of-view frames."""
import dataclasses

import numpy as np

from gm_estimator.body.keypoints import BLAZEPOSE_JOINT_PAIRS
from gm_estimator.geometry import intrinsics
from gm_estimator.static_camera.data import CameraRanges, ClipCycle, sample_camera, synthesize_sequence
from gm_estimator.static_camera.view import fov_from_focal_px

PIXEL_TOLERANCE = 8.0
"""Median reprojection residual allowed [px]: the detector's noise is ~3-6 px for typical confidences."""


def test_sampled_cameras_follow_the_ranges(rng):
    r = CameraRanges()
    cams = [sample_camera(rng, r) for _ in range(400)]
    hf = np.array([c.hfov_deg for c in cams])
    assert hf.min() >= 34.0 and hf.max() <= 80.0 and hf.max() - hf.min() > 40.0
    for c in cams:
        assert r.height_m[0] <= c.height_m <= r.height_m[1]
        assert r.roll_deg[0] <= c.roll_deg <= r.roll_deg[1]
        assert r.pitch_deg[0] <= c.pitch_deg <= r.pitch_deg[1]
        assert (c.width, c.height) in r.image_sizes
        assert abs(fov_from_focal_px(c.focal_px, c.width) - c.hfov_deg) < 1e-9
        assert abs(fov_from_focal_px(c.focal_px, c.height) - c.vfov_deg) < 1e-9
        assert c.area_xy[1] > 0  # the subject area is in front of the camera


def test_known_camera_reprojects_true_joints_to_the_keypoints(walk_clips, skeleton, rng):
    seq = synthesize_sequence(ClipCycle(walk_clips, rng), rng, 120, skeleton)
    cam = seq.camera
    assert seq.detected.mean() > 0.5

    def residual(K):
        T = cam.T_world_camera
        lm, jt = zip(*BLAZEPOSE_JOINT_PAIRS)
        pts = seq.joints[:, list(jt)]
        p = (pts - T[:3, 3]) @ T[:3, :3]
        uv = (p @ K.T)[..., :2] / p[..., 2:3]
        ok = seq.confidence[:, list(lm)] > 0
        return np.median(np.linalg.norm(uv - seq.keypoints_px[:, list(lm)], axis=-1)[ok])

    assert residual(cam.K) < PIXEL_TOLERANCE
    assert residual(intrinsics(cam.focal_px * 1.2, cam.width, cam.height)) > 2 * PIXEL_TOLERANCE


def test_out_of_view_frames_get_confidence_zero(walk_clips, skeleton, rng):
    cam = dataclasses.replace(sample_camera(rng), area_xy=np.array([0.0, -8.0]), pitch_deg=0.0)  # behind the camera
    seq = synthesize_sequence(ClipCycle(walk_clips, rng), rng, 60, skeleton, camera=cam)
    assert not seq.detected.any() and (seq.confidence == 0).all()
