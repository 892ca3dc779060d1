"""image_codec: Image/CompressedImage <-> numpy round trips for each encoding, and the errors."""
import cv2
import numpy as np
import pytest
from sensor_msgs.msg import CompressedImage, Image

from gm_detect import image_codec as ic
from gm_detect.bag import header as bag_header
from gm_detect.bag import typestore

RNG = np.random.default_rng(7)
H, W = 6, 10


def _random(encoding):
    info = ic.ENCODINGS[encoding]
    hi = 65535 if info.dtype == np.uint16 else 255
    shape = (H, W) if info.channels == 1 else (H, W, info.channels)
    return RNG.integers(0, hi + 1, size=shape).astype(info.dtype)


def _rosbags_factory():
    return typestore().types["sensor_msgs/msg/Image"]


@pytest.mark.parametrize("encoding", sorted(ic.ENCODINGS))
@pytest.mark.parametrize("family", ["rclpy", "rosbags"])
@pytest.mark.parametrize("bigendian", [False, True])
def test_raw_round_trip(encoding, family, bigendian):
    a = _random(encoding)
    if family == "rclpy":
        msg = ic.numpy_to_image(a, encoding, is_bigendian=bigendian)
        assert isinstance(msg, Image)
    else:
        msg = ic.numpy_to_image(a, encoding, header=bag_header(5, "cam"),
                                factory=_rosbags_factory(), is_bigendian=bigendian)
        # and it serialises as a real sensor_msgs/Image
        assert len(typestore().serialize_cdr(msg, msg.__msgtype__)) > a.nbytes
    assert msg.step == W * ic.ENCODINGS[encoding].channels * a.itemsize
    back = ic.image_to_numpy(msg)
    assert back.dtype == a.dtype and back.shape == a.shape
    np.testing.assert_array_equal(back, a)
    bgr = ic.image_to_bgr(msg)
    assert bgr.shape == (H, W, 3) and bgr.dtype == np.uint8


def test_step_padding_and_big_endian_are_honoured():
    a = _random("mono16")
    pad = 6
    step = W * 2 + pad
    rows = np.zeros((H, step), np.uint8)
    rows[:, : W * 2] = a.astype(">u2").view(np.uint8).reshape(H, W * 2)
    msg = Image(height=H, width=W, encoding="mono16", is_bigendian=1, step=step)
    # the last row's padding may be missing from the data
    msg.data = rows.reshape(-1)[:-pad].tobytes()
    np.testing.assert_array_equal(ic.image_to_numpy(msg), a)


def test_channel_order_to_bgr():
    rgb = np.zeros((2, 4, 3), np.uint8)
    rgb[..., 0] = 200  # red
    for enc, arr in [("rgb8", rgb), ("bgr8", rgb[..., ::-1]),
                     ("rgba8", np.dstack([rgb, np.full((2, 4), 9, np.uint8)])),
                     ("bgra8", np.dstack([rgb[..., ::-1], np.full((2, 4), 9, np.uint8)]))]:
        bgr = ic.image_to_bgr(ic.numpy_to_image(np.ascontiguousarray(arr), enc))
        assert (bgr[..., 2] == 200).all() and (bgr[..., :2] == 0).all(), enc
    mono16 = np.full((2, 4), 0xAB12, np.uint16)
    assert (ic.image_to_bgr(ic.numpy_to_image(mono16, "mono16")) == 0xAB).all()
    np.testing.assert_array_equal(ic.image_to_rgb(ic.numpy_to_image(rgb, "rgb8")), rgb)


@pytest.mark.parametrize("encoding", ["uyvy", "yuv422", "yuyv", "yuv422_yuy2"])
def test_yuv422_grey_decodes_to_grey(encoding):
    packed = np.full((4, 6, 2), 128, np.uint8)  # Y = U = V = 128: mid grey
    bgr = ic.image_to_bgr(ic.numpy_to_image(packed, encoding))
    assert bgr.shape == (4, 6, 3)
    assert np.abs(bgr.astype(int) - 128).max() <= 2


def test_compressed_round_trips():
    a = RNG.integers(0, 256, size=(32, 48, 3)).astype(np.uint8)
    png = ic.numpy_to_compressed(a, "png")
    assert isinstance(png, CompressedImage) and png.format == "png"
    np.testing.assert_array_equal(ic.compressed_to_numpy(png), a)
    smooth = cv2.GaussianBlur(a, (0, 0), 3)
    jpg = ic.numpy_to_compressed(smooth, "jpeg", quality=95)
    assert jpg.format == "jpeg"
    assert np.abs(ic.compressed_to_bgr(jpg).astype(int) - smooth).mean() < 3
    gray = a[..., 0].copy()
    g = ic.compressed_to_numpy(ic.numpy_to_compressed(gray, "png"))
    assert g.shape == gray.shape
    assert ic.compressed_to_bgr(ic.numpy_to_compressed(gray, "png")).shape == (32, 48, 3)
    d16 = RNG.integers(0, 65536, size=(8, 8)).astype(np.uint16)
    np.testing.assert_array_equal(ic.compressed_to_numpy(ic.numpy_to_compressed(d16, "png")), d16)
    # rosbags family, and an image_transport style format string
    Cmp = typestore().types["sensor_msgs/msg/CompressedImage"]
    m = ic.numpy_to_compressed(a, "png", header=bag_header(1, "cam"), factory=Cmp)
    m2 = Cmp(header=m.header, format="bgr8; png compressed bgr8", data=m.data)
    np.testing.assert_array_equal(ic.compressed_to_numpy(m2), a)


def test_unsupported_encodings_name_themselves():
    for enc in ("yuv420", "bayer_rggb8", "32FC1", ""):
        msg = Image(height=2, width=2, encoding=enc, step=2, data=bytes(4))
        with pytest.raises(ic.UnsupportedEncoding) as err:
            ic.image_to_numpy(msg)
        assert repr(enc) in str(err.value)
    with pytest.raises(ic.UnsupportedEncoding, match="h264"):
        ic.compressed_to_numpy(CompressedImage(format="h264", data=b"\x00\x00\x01"))
    with pytest.raises(ic.UnsupportedEncoding, match="compressedDepth"):
        ic.compressed_to_numpy(CompressedImage(format="16UC1; compressedDepth png", data=bytes(20)))
    with pytest.raises(ic.UnsupportedEncoding):
        ic.numpy_to_compressed(np.zeros((2, 2), np.uint8), "webp")
    assert issubclass(ic.UnsupportedEncoding, ValueError) and issubclass(ic.CorruptImage, ValueError)


def test_corrupt_images():
    short = Image(height=4, width=4, encoding="rgb8", step=12, data=bytes(40))
    with pytest.raises(ic.CorruptImage, match="rgb8"):
        ic.image_to_numpy(short)
    with pytest.raises(ic.CorruptImage, match="step"):
        ic.image_to_numpy(Image(height=2, width=4, encoding="rgb8", step=8, data=bytes(24)))
    with pytest.raises(ic.CorruptImage, match="odd"):
        ic.image_to_numpy(Image(height=2, width=3, encoding="uyvy", step=6, data=bytes(12)))
    with pytest.raises(ic.CorruptImage):
        ic.image_to_numpy(Image(height=0, width=4, encoding="mono8", step=4))
    a = RNG.integers(0, 256, size=(64, 64, 3)).astype(np.uint8)
    jpg = ic.numpy_to_compressed(a, "jpeg")
    truncated = CompressedImage(format="jpeg", data=bytes(jpg.data)[: len(jpg.data) // 2])
    with pytest.raises(ic.CorruptImage, match="JPEG"):
        ic.compressed_to_numpy(truncated)
    with pytest.raises(ic.CorruptImage, match="jpeg"):
        ic.compressed_to_numpy(CompressedImage(format="jpeg", data=b"not an image at all"))
    with pytest.raises(ic.CorruptImage):
        ic.compressed_to_numpy(CompressedImage(format="jpeg", data=b""))
    png = ic.numpy_to_compressed(a, "png")
    with pytest.raises(ic.CorruptImage, match="png"):
        ic.compressed_to_numpy(CompressedImage(format="png", data=bytes(png.data)[:200]))


def test_encoder_rejects_mismatched_arrays():
    with pytest.raises(ValueError, match="rgb8"):
        ic.numpy_to_image(np.zeros((2, 2), np.uint8), "rgb8")
    with pytest.raises(ValueError, match="mono16"):
        ic.numpy_to_image(np.zeros((2, 2), np.uint8), "mono16")
    with pytest.raises(ValueError, match="header"):
        ic.numpy_to_image(np.zeros((2, 2), np.uint8), "mono8", factory=_rosbags_factory())
