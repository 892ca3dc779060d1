"""gm-video2bag: a video becomes CompressedImage + CameraInfo messages with frame-time stamps."""
import math
import subprocess
import sys

import cv2
import numpy as np
import pytest

from gm_detect.bag import BagReader, ns_from_stamp
from gm_detect.image_codec import compressed_to_bgr
from gm_detect.video2bag import IMAGE_TOPIC, INFO_TOPIC, convert, focal_from_vfov

FPS, W, H, N = 25, 320, 240, 12


@pytest.fixture(scope="module")
def video(tmp_path_factory):
    path = tmp_path_factory.mktemp("video") / "clip.mp4"
    wr = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), FPS, (W, H))
    if not wr.isOpened():
        pytest.skip("OpenCV cannot write mp4v here")
    for i in range(N):
        f = np.zeros((H, W, 3), np.uint8)
        f[:, : 20 * (i + 1)] = 200  # a growing bar identifies the frame
        wr.write(f)
    wr.release()
    return path


def test_convert_stamps_info_and_resize(video, tmp_path):
    out = tmp_path / "bag"
    s = convert(str(video), str(out), vfov_deg=50.0, max_frames=10, resize_h=120, progress=False)
    assert s["frames"] == 10 and (s["width"], s["height"]) == (160, 120)
    with BagReader(out) as r:
        topics = r.topics()
        assert topics[IMAGE_TOPIC].count == 10 and topics[INFO_TOPIC].count == 10
        imgs, infos = [], []
        for topic, t, m in r.messages():
            assert ns_from_stamp(m.header.stamp) == t  # log time = header stamp
            (imgs if topic == IMAGE_TOPIC else infos).append(m)
    stamps = np.array([ns_from_stamp(m.header.stamp) for m in imgs])
    np.testing.assert_allclose(np.diff(stamps), 1e9 / FPS, atol=1e6)
    assert stamps[0] == 0 and imgs[0].header.frame_id == "camera" and imgs[0].format == "jpeg"
    first, last = compressed_to_bgr(imgs[0]), compressed_to_bgr(imgs[-1])
    assert first.shape == (120, 160, 3)
    assert first[:, 40:].mean() < last[:, 40:].mean()  # frames in order
    k = np.asarray(infos[0].k).reshape(3, 3)
    f = focal_from_vfov(120, 50.0)
    np.testing.assert_allclose(k, [[f, 0, 80], [0, f, 60], [0, 0, 1]])
    assert math.isclose(2 * math.degrees(math.atan(60 / f)), 50.0)
    assert (infos[0].width, infos[0].height) == (160, 120)


def test_cli(video, tmp_path):
    out = tmp_path / "cli_bag"
    run = subprocess.run([sys.executable, "-m", "gm_detect.video2bag", str(video), "--out", str(out),
                          "--max-frames", "3", "--no-progress", "--start-time", "5"],
                         capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stderr
    assert "wrote 3 frames" in run.stdout
    with BagReader(out) as r:
        assert r.start_ns == 5_000_000_000
    bad = subprocess.run([sys.executable, "-m", "gm_detect.video2bag", str(tmp_path / "nope.mp4"),
                          "--out", str(tmp_path / "b2")], capture_output=True, text=True, timeout=60)
    assert bad.returncode == 1 and "cannot open" in bad.stderr
