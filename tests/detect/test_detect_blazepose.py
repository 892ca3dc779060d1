"""The real detector (MediaPipe BlazePose) on a real photo of a person, and on an empty image."""
import subprocess
import sys

import numpy as np
import pytest

from gm_detect.blazepose import (BlazePoseDetector, ModelNotAvailable, available_model_complexities,
                                 MODEL_FILES)
from gm_estimator.body.topology import BLAZEPOSE_INDEX as I
from gm_estimator.body.topology import BLAZEPOSE_NAMES

# mediapipe 0.10.14 calls a deprecated protobuf API per frame; pytest resets the filter that
# BlazePoseDetector installs, so repeat it here.
pytestmark = pytest.mark.filterwarnings("ignore:SymbolDatabase.GetPrototype")

# Visibility above which a landmark counts as seen in the photo (head and shoulders only).
SEEN = 0.5


@pytest.fixture(scope="module")
def detector():
    with BlazePoseDetector(model_complexity=1, static_image_mode=True) as d:
        yield d


def test_person_in_photo(detector, person_bgr):
    h, w = person_bgr.shape[:2]
    det = detector.detect(person_bgr)
    assert det.person_detected
    assert det.image_size == (w, h)
    assert det.uv.shape == (33, 2) and det.xyz.shape == (33, 3) and det.confidence.shape == (33,)
    assert det.names == BLAZEPOSE_NAMES
    assert np.isfinite(det.uv).all() and np.isfinite(det.xyz).all()
    assert ((det.confidence >= 0) & (det.confidence <= 1)).all()
    seen = det.confidence > SEEN
    # the face and the shoulders are in the photo
    for name in ("nose", "left_eye", "right_eye", "left_shoulder", "right_shoulder"):
        assert seen[I[name]], name
    u, v = det.uv[seen].T
    assert ((u >= 0) & (u < w) & (v >= 0) & (v < h)).all(), "seen keypoints lie inside the image"
    # frontal subject: her left shoulder appears on the image right, the nose above the shoulders
    assert det.uv[I["left_shoulder"], 0] > det.uv[I["right_shoulder"], 0]
    assert det.uv[I["nose"], 1] < det.uv[I["left_shoulder"], 1]


def test_world_landmarks_in_camera_axes(detector, person_bgr):
    det = detector.detect(person_bgr)
    xyz = det.xyz
    mid_hip = 0.5 * (xyz[I["left_hip"]] + xyz[I["right_hip"]])
    assert np.linalg.norm(mid_hip) < 0.05, "hip-centred"
    assert np.abs(xyz).max() < 1.5, "metres, human sized"
    assert xyz[I["nose"], 1] < -0.3, "y down: the head is above the hips"
    assert xyz[I["left_shoulder"], 0] > xyz[I["right_shoulder"], 0], "x right (frontal subject)"
    assert xyz[I["nose"], 2] < mid_hip[2] + 0.05, "z forward: the face is not behind the hips"
    shoulder_width = np.linalg.norm(xyz[I["left_shoulder"]] - xyz[I["right_shoulder"]])
    assert 0.2 < shoulder_width < 0.5


def test_no_person_in_blank_image(detector, blank_bgr):
    det = detector.detect(blank_bgr)
    assert not det.person_detected
    assert det.uv.shape == (0, 2) and det.confidence.shape == (0,) and det.xyz.shape == (0, 3)
    assert det.image_size == (360, 480)


def test_video_mode_min_confidence_and_gray(person_bgr):
    import cv2

    with BlazePoseDetector(static_image_mode=False, min_confidence=0.6) as d:
        a = d.detect(person_bgr)
        b = d.detect(person_bgr)  # tracked from the first frame
        g = d.detect(cv2.cvtColor(person_bgr, cv2.COLOR_BGR2GRAY))
    assert a.person_detected and b.person_detected and g.person_detected
    assert np.abs(a.uv[a.confidence > 0] - b.uv[a.confidence > 0]).max() < 10
    c = a.confidence
    assert ((c == 0) | (c >= 0.6)).all() and (c == 0).any()


def test_bad_arguments():
    with pytest.raises(ValueError, match="model_complexity"):
        BlazePoseDetector(model_complexity=3)
    with pytest.raises(ValueError, match="min_confidence"):
        BlazePoseDetector(min_confidence=1.5)
    missing = sorted(set(MODEL_FILES) - set(available_model_complexities()))
    if missing:
        with pytest.raises(ModelNotAvailable, match=MODEL_FILES[missing[0]]):
            BlazePoseDetector(model_complexity=missing[0])


def test_import_is_lazy():
    code = ("import sys, gm_detect.blazepose, gm_detect.pose_detector_node; "
            "assert 'mediapipe' not in sys.modules")
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)
