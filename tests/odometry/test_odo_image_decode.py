"""Image decoding without cv_bridge: raw encodings, mono16, padded rows, jpeg/png, corrupt data."""
from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from gm_odometry.image_decode import ImageDecodeError, decode_compressed, decode_image


def _raw(arr, enc, pad=0, big=False):
    h, w = arr.shape[:2]
    rows = arr.reshape(h, -1).view(np.uint8) if arr.dtype != np.uint8 else arr.reshape(h, -1)
    rows = np.concatenate([rows, np.zeros((h, pad), np.uint8)], 1)
    return SimpleNamespace(encoding=enc, height=h, width=w, step=rows.shape[1], is_bigendian=big,
                           data=rows.tobytes())


@pytest.fixture
def bgr():
    rng = np.random.default_rng(0)
    return rng.integers(0, 256, (12, 10, 3), dtype=np.uint8)


def test_encodings(bgr):
    grey = cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY)
    assert np.array_equal(decode_image(_raw(bgr, "bgr8", pad=6)), grey)
    assert np.array_equal(decode_image(_raw(bgr[..., ::-1].copy(), "rgb8")), grey)
    bgra = np.concatenate([bgr, np.full((12, 10, 1), 255, np.uint8)], 2)
    assert np.array_equal(decode_image(_raw(bgra, "bgra8")), grey)
    assert np.array_equal(decode_image(_raw(bgra[..., [2, 1, 0, 3]].copy(), "rgba8")), grey)
    assert np.array_equal(decode_image(_raw(grey, "mono8", pad=2)), grey)
    m16 = grey.astype(np.uint16) * 256 + 7
    assert np.array_equal(decode_image(_raw(m16, "mono16")), grey)
    assert np.array_equal(decode_image(_raw(m16.byteswap(), "mono16", big=True)), grey)


def test_bad_raw():
    with pytest.raises(ImageDecodeError) as e:
        decode_image(SimpleNamespace(encoding="bayer_rggb8", height=2, width=2, step=4, is_bigendian=False, data=b"0" * 8))
    assert e.value.kind.startswith("encoding")
    with pytest.raises(ImageDecodeError):
        decode_image(SimpleNamespace(encoding="mono8", height=4, width=4, step=4, is_bigendian=False, data=b"0" * 5))


def test_compressed(bgr):
    grey = cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY)
    ok, png = cv2.imencode(".png", bgr)
    out = decode_compressed(SimpleNamespace(format="png", data=png.tobytes()))
    # libpng's own grey conversion may round differently from cv2.cvtColor by one level
    assert np.abs(out.astype(int) - grey).max() <= 1
    ok, jpg = cv2.imencode(".jpg", bgr)
    out = decode_compressed(SimpleNamespace(format="rgb8; jpeg compressed bgr8", data=jpg.tobytes()))
    assert out.shape == grey.shape
    with pytest.raises(ImageDecodeError) as e:
        decode_compressed(SimpleNamespace(format="jpeg", data=b"\xff\xd8garbage"))
    assert e.value.kind == "corrupt"


def test_yuv422_from_common_cameras_decodes_to_its_luma():
    """Through the shared codec the odometry reads yuv422 (UYVY), which many USB cameras send."""
    h, w = 4, 6
    luma = np.arange(h * w, dtype=np.uint8).reshape(h, w) * 8 + 16
    uyvy = np.empty((h, w * 2), np.uint8)
    uyvy[:, 0::2] = 128  # U and V: no colour
    uyvy[:, 1::2] = luma
    msg = SimpleNamespace(encoding="yuv422", height=h, width=w, step=w * 2, is_bigendian=False, data=uyvy.tobytes())
    # BT.601 video range: Y 16..235 spans grey 0..255.
    expected = np.clip((luma.astype(float) - 16) * 255 / 219, 0, 255)
    assert np.abs(decode_image(msg) - expected).max() <= 2
