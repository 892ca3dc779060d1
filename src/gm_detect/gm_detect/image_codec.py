"""sensor_msgs/Image and sensor_msgs/CompressedImage <-> numpy.

Works with rclpy message objects and with rosbags message dataclasses alike: decoders only
read the fields (duck typing: ``height``, ``width``, ``encoding``, ``is_bigendian``, ``step``,
``data`` / ``format``, ``data``); encoders build rclpy messages by default, or any message
class passed as ``factory`` (e.g. ``typestore.types['sensor_msgs/msg/Image']``).

Array conventions (all functions):

* 1-channel encodings decode to ``(H, W)``; multi-channel ones to ``(H, W, C)``, channels
  in the order the encoding names them (``rgb8`` -> R, G, B).
* YUV 4:2:2 (``uyvy``/``yuv422``, ``yuyv``/``yuv422_yuy2``) decodes to ``(H, W, 2)`` uint8,
  the packed byte pairs, which is what OpenCV's ``COLOR_YUV2BGR_*`` conversions take.
* 16-bit data is returned in native byte order whatever ``is_bigendian`` says.

Errors are :class:`UnsupportedEncoding` (encoding or compressed format we do not handle) and
:class:`CorruptImage` (the bytes do not match the header, or the compressed stream does not
decode); both are ``ValueError`` subclasses whose message names the encoding/format.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

__all__ = [
    "UnsupportedEncoding", "CorruptImage", "EncodingInfo", "ENCODINGS", "encoding_info",
    "image_to_numpy", "image_to_bgr", "image_to_rgb", "compressed_to_numpy", "compressed_to_bgr",
    "numpy_to_image", "numpy_to_compressed", "to_bgr",
]


class UnsupportedEncoding(ValueError):
    """The Image encoding or the CompressedImage format is not one we decode/encode."""


class CorruptImage(ValueError):
    """The message's bytes are inconsistent with its header or do not decode."""


@dataclass(frozen=True)
class EncodingInfo:
    """Memory layout of one raw encoding: element dtype (native), channels per pixel, and how to
    get BGR from it (``cv2`` conversion code, ``None`` = already BGR or handled specially)."""
    dtype: np.dtype
    channels: int
    to_bgr: int | None
    kind: str  # "color", "mono", "yuv422"


_U8, _U16 = np.dtype(np.uint8), np.dtype(np.uint16)

ENCODINGS: dict[str, EncodingInfo] = {
    "rgb8": EncodingInfo(_U8, 3, cv2.COLOR_RGB2BGR, "color"),
    "bgr8": EncodingInfo(_U8, 3, None, "color"),
    "rgba8": EncodingInfo(_U8, 4, cv2.COLOR_RGBA2BGR, "color"),
    "bgra8": EncodingInfo(_U8, 4, cv2.COLOR_BGRA2BGR, "color"),
    "mono8": EncodingInfo(_U8, 1, cv2.COLOR_GRAY2BGR, "mono"),
    "8UC1": EncodingInfo(_U8, 1, cv2.COLOR_GRAY2BGR, "mono"),
    "8UC3": EncodingInfo(_U8, 3, None, "color"),  # generic 3-channel: assume BGR as cv_bridge does
    "mono16": EncodingInfo(_U16, 1, cv2.COLOR_GRAY2BGR, "mono"),
    "16UC1": EncodingInfo(_U16, 1, cv2.COLOR_GRAY2BGR, "mono"),
    # ROS image_encodings: "yuv422" is UYVY byte order, "yuv422_yuy2" is YUYV.
    "uyvy": EncodingInfo(_U8, 2, cv2.COLOR_YUV2BGR_UYVY, "yuv422"),
    "yuv422": EncodingInfo(_U8, 2, cv2.COLOR_YUV2BGR_UYVY, "yuv422"),
    "yuyv": EncodingInfo(_U8, 2, cv2.COLOR_YUV2BGR_YUYV, "yuv422"),
    "yuv422_yuy2": EncodingInfo(_U8, 2, cv2.COLOR_YUV2BGR_YUYV, "yuv422"),
}
"""Raw encodings we decode and encode, by their sensor_msgs/image_encodings name."""

# 16-bit -> 8-bit for detector input: keep the high byte (full-range 16-bit -> 0..255).
_U16_TO_U8_SHIFT = 8

_JPEG_MAGIC = b"\xff\xd8\xff"
_JPEG_EOI = b"\xff\xd9"
# A complete JPEG ends with EOI; some encoders append padding, so look for it near the end.
_JPEG_EOI_SEARCH_TAIL = 64
_PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
_JPEG_WORDS = ("jpeg", "jpg")
_PNG_WORDS = ("png",)
DEFAULT_JPEG_QUALITY = 90


def encoding_info(encoding: str) -> EncodingInfo:
    """Layout of ``encoding``; raises :class:`UnsupportedEncoding` for unknown names."""
    try:
        return ENCODINGS[encoding]
    except KeyError:
        raise UnsupportedEncoding(
            f"unsupported image encoding {encoding!r} (supported: {', '.join(ENCODINGS)})") from None


def _as_u8_buffer(data) -> np.ndarray:
    """Message ``data`` (bytes, bytearray, array.array('B'), numpy uint8, list) -> 1-D uint8 view."""
    if isinstance(data, np.ndarray):
        return data.reshape(-1).view(np.uint8) if data.dtype.itemsize == 1 else data.astype(np.uint8)
    try:
        return np.frombuffer(memoryview(data), dtype=np.uint8)
    except TypeError:  # a plain list of ints
        return np.asarray(data, dtype=np.uint8)


# --------------------------------------------------------------------------- raw Image decode
def image_to_numpy(msg) -> np.ndarray:
    """Decode a sensor_msgs/Image into an array in the message's own encoding.

    Honours ``step`` (row padding) and ``is_bigendian``. Returns ``(H, W)`` for 1-channel,
    ``(H, W, C)`` otherwise (``(H, W, 2)`` for YUV 4:2:2), dtype uint8 or native uint16.
    The result may share memory with ``msg.data`` (read-only); copy before writing to it.
    """
    enc = str(msg.encoding)
    info = encoding_info(enc)
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    if h <= 0 or w <= 0:
        raise CorruptImage(f"{enc} image has non-positive size {w}x{h}")
    if info.kind == "yuv422" and w % 2:
        raise CorruptImage(f"{enc} image width {w} is odd (4:2:2 needs pixel pairs)")
    row_bytes = w * info.channels * info.dtype.itemsize
    if step < row_bytes:
        raise CorruptImage(f"{enc} image step {step} < width*bytes per pixel {row_bytes}")
    buf = _as_u8_buffer(msg.data)
    # The last row need not carry its padding.
    need = step * (h - 1) + row_bytes
    if buf.size < need:
        raise CorruptImage(f"{enc} image {w}x{h} step {step} needs {need} bytes, data has {buf.size}")
    if buf.size >= step * h:
        rows = buf[: step * h].reshape(h, step)
    else:  # strided view so a short last row still works without a copy
        rows = np.lib.stride_tricks.as_strided(buf, shape=(h, step), strides=(step, 1))
    rows = rows[:, :row_bytes]
    if info.dtype.itemsize > 1:
        src = np.dtype(">u2" if msg.is_bigendian else "<u2")
        arr = np.ascontiguousarray(rows).view(src).astype(np.uint16, copy=False)
    else:
        arr = rows
    if info.channels == 1:
        return arr.reshape(h, w)
    return arr.reshape(h, w, info.channels)


def to_bgr(array: np.ndarray, encoding: str) -> np.ndarray:
    """Array in ``encoding`` (as :func:`image_to_numpy` returns it) -> BGR uint8 ``(H, W, 3)``.

    16-bit data keeps its high byte (a full-range 16-bit image maps onto 0..255).
    """
    info = encoding_info(encoding)
    if array.dtype == np.uint16:
        array = (array >> _U16_TO_U8_SHIFT).astype(np.uint8)
    if info.to_bgr is None:
        return np.ascontiguousarray(array)
    return cv2.cvtColor(np.ascontiguousarray(array), info.to_bgr)


def image_to_bgr(msg) -> np.ndarray:
    """sensor_msgs/Image of any supported encoding -> BGR uint8 ``(H, W, 3)`` (a fresh array)."""
    out = to_bgr(image_to_numpy(msg), str(msg.encoding))
    return out if out.flags.writeable else out.copy()


def image_to_rgb(msg) -> np.ndarray:
    """sensor_msgs/Image of any supported encoding -> RGB uint8 ``(H, W, 3)``."""
    return cv2.cvtColor(image_to_bgr(msg), cv2.COLOR_BGR2RGB)


# --------------------------------------------------------------------------- compressed decode
def _compressed_kind(fmt: str, buf: np.ndarray) -> str:
    """'jpeg' or 'png' from the format string (e.g. ``"jpeg"``, ``"rgb8; jpeg compressed bgr8"``)
    and the magic bytes; raises UnsupportedEncoding for other formats."""
    f = fmt.lower()
    if "compresseddepth" in f:
        # compressed_depth_image_transport prepends a 12-byte header; not a plain PNG.
        raise UnsupportedEncoding(f"unsupported compressed format {fmt!r} (compressedDepth)")
    head = buf[:8].tobytes()
    if f and not any(w in f for w in _JPEG_WORDS + _PNG_WORDS):
        raise UnsupportedEncoding(f"unsupported compressed format {fmt!r} (supported: jpeg, png)")
    if head.startswith(_JPEG_MAGIC):
        return "jpeg"
    if head.startswith(_PNG_MAGIC):
        return "png"
    raise CorruptImage(f"compressed image (format {fmt!r}) is neither JPEG nor PNG data "
                       f"({buf.size} bytes, starts {head[:4].hex()})")


def compressed_to_numpy(msg) -> np.ndarray:
    """sensor_msgs/CompressedImage (JPEG or PNG) -> BGR ``(H, W, 3)`` or gray ``(H, W)`` array.

    Colour images come back BGR (alpha dropped); grayscale stays ``(H, W)``; 16-bit PNGs stay
    uint16. A truncated JPEG (no end-of-image marker) raises :class:`CorruptImage`: OpenCV
    would otherwise return a partially grey image without error.
    """
    fmt = str(msg.format)
    buf = _as_u8_buffer(msg.data)
    if buf.size == 0:
        raise CorruptImage(f"compressed image (format {fmt!r}) has no data")
    kind = _compressed_kind(fmt, buf)
    if kind == "jpeg" and _JPEG_EOI not in buf[-_JPEG_EOI_SEARCH_TAIL:].tobytes():
        raise CorruptImage(f"truncated JPEG (format {fmt!r}, {buf.size} bytes, no end marker)")
    img = cv2.imdecode(buf, cv2.IMREAD_UNCHANGED)
    if img is None or img.size == 0:
        raise CorruptImage(f"{kind} data (format {fmt!r}, {buf.size} bytes) does not decode")
    if img.ndim == 3 and img.shape[2] == 4:
        img = cv2.cvtColor(img, cv2.COLOR_BGRA2BGR)
    return img


def compressed_to_bgr(msg) -> np.ndarray:
    """sensor_msgs/CompressedImage -> BGR uint8 ``(H, W, 3)`` (gray and 16-bit converted)."""
    img = compressed_to_numpy(msg)
    if img.dtype == np.uint16:
        img = (img >> _U16_TO_U8_SHIFT).astype(np.uint8)
    if img.ndim == 2:
        img = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
    return img


# --------------------------------------------------------------------------- encoders
def _default_image_factory():
    from sensor_msgs.msg import Image  # lazy: rosbags-only users need not have rclpy
    return Image


def _default_compressed_factory():
    from sensor_msgs.msg import CompressedImage
    return CompressedImage


def _is_rclpy_type(factory) -> bool:
    # rosidl-generated classes carry this metaclass hook; rosbags dataclasses do not.
    return hasattr(factory, "_TYPE_SUPPORT") or hasattr(type(factory), "__import_type_support__")


def _expected_shape(array: np.ndarray, info: EncodingInfo, encoding: str) -> None:
    ok_dtype = array.dtype == info.dtype
    if info.channels == 1:
        ok_shape = array.ndim == 2 or (array.ndim == 3 and array.shape[2] == 1)
    else:
        ok_shape = array.ndim == 3 and array.shape[2] == info.channels
    if not (ok_dtype and ok_shape):
        raise ValueError(f"array {array.shape} {array.dtype} does not fit encoding {encoding!r} "
                         f"({info.channels} channel(s) of {info.dtype})")
    if info.kind == "yuv422" and array.shape[1] % 2:
        raise ValueError(f"{encoding} needs an even width, got {array.shape[1]}")


def numpy_to_image(array: np.ndarray, encoding: str, header=None, factory=None,
                   is_bigendian: bool = False):
    """Array -> sensor_msgs/Image (packed rows, ``step = W * C * itemsize``).

    ``array``: ``(H, W)`` or ``(H, W, C)`` laid out as ``encoding`` says (uint16 for the
    16-bit encodings, uint8 otherwise). ``header``: a Header of the same message family
    (rclpy or rosbags); ``None`` leaves the rclpy default (required for rosbags).
    ``factory``: message class, default rclpy ``sensor_msgs.msg.Image``.
    """
    info = encoding_info(encoding)
    array = np.asarray(array)
    _expected_shape(array, info, encoding)
    h, w = array.shape[:2]
    if info.dtype.itemsize > 1:
        array = array.astype(">u2" if is_bigendian else "<u2", copy=False)
    raw = np.ascontiguousarray(array)
    step = w * info.channels * info.dtype.itemsize
    factory = factory or _default_image_factory()
    fields = dict(height=h, width=w, encoding=encoding, is_bigendian=int(bool(is_bigendian)),
                  step=step)
    if _is_rclpy_type(factory):
        msg = factory(**fields)
        if header is not None:
            msg.header = header
        msg.data = raw.tobytes()  # bytes assignment is the fast path for rclpy uint8[]
        return msg
    if header is None:
        raise ValueError("a header is required when building a rosbags message")
    return factory(header=header, data=raw.reshape(-1).view(np.uint8).copy(), **fields)


def numpy_to_compressed(array: np.ndarray, fmt: str = "jpeg", header=None, factory=None,
                        quality: int = DEFAULT_JPEG_QUALITY):
    """BGR ``(H, W, 3)`` or gray ``(H, W)`` array -> sensor_msgs/CompressedImage.

    ``fmt``: ``"jpeg"`` (``quality`` 0..100) or ``"png"``; the message's ``format`` field is
    set to it. ``header``/``factory`` as in :func:`numpy_to_image`.
    """
    f = fmt.lower()
    if f in _JPEG_WORDS:
        ok, enc = cv2.imencode(".jpg", np.ascontiguousarray(array),
                               [int(cv2.IMWRITE_JPEG_QUALITY), int(quality)])
        fmt_out = "jpeg"
    elif f in _PNG_WORDS:
        ok, enc = cv2.imencode(".png", np.ascontiguousarray(array))
        fmt_out = "png"
    else:
        raise UnsupportedEncoding(f"unsupported compressed format {fmt!r} (supported: jpeg, png)")
    if not ok:
        raise ValueError(f"cv2 could not encode array {np.shape(array)} as {fmt_out}")
    factory = factory or _default_compressed_factory()
    if _is_rclpy_type(factory):
        msg = factory(format=fmt_out)
        if header is not None:
            msg.header = header
        msg.data = enc.tobytes()
        return msg
    if header is None:
        raise ValueError("a header is required when building a rosbags message")
    return factory(header=header, format=fmt_out, data=enc.reshape(-1))
