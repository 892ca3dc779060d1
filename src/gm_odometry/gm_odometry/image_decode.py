"""sensor_msgs/Image and CompressedImage -> grey uint8 numpy, without cv_bridge (not on PyPI, ENVIRONMENT.md).

Works on plain attributes (encoding, height, width, step, is_bigendian, data / format, data) so it needs no ROS
import and can be tested with simple stand-ins. Failures raise ImageDecodeError with a short ``kind`` used by
the node to log once per kind.
"""
from __future__ import annotations

import cv2
import numpy as np

#: channels per supported raw encoding.
_CHANNELS = {"rgb8": 3, "bgr8": 3, "rgba8": 4, "bgra8": 4, "mono8": 1, "mono16": 1, "8uc1": 1, "8uc3": 3}


class ImageDecodeError(ValueError):
    """Raised for undecodable images; ``kind`` groups errors for rate-limited logging."""

    def __init__(self, kind: str, message: str):
        super().__init__(message)
        self.kind = kind


def decode_image(msg) -> np.ndarray:
    """sensor_msgs/Image -> (H, W) uint8 grey. Encodings: rgb8, bgr8, rgba8, bgra8, mono8, mono16 (scaled
    by 1/256), 8UC1/8UC3 (treated as mono8/bgr8)."""
    enc = str(msg.encoding).lower()
    if enc not in _CHANNELS:
        raise ImageDecodeError(f"encoding:{enc}", f"unsupported image encoding '{msg.encoding}'")
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    ch = _CHANNELS[enc]
    bpp = 2 if enc == "mono16" else 1
    buf = np.frombuffer(bytes(msg.data) if not isinstance(msg.data, (bytes, bytearray, memoryview, np.ndarray))
                        else msg.data, dtype=np.uint8)
    if h <= 0 or w <= 0 or step < w * ch * bpp or buf.size < h * step:
        raise ImageDecodeError("size", f"image data size {buf.size} does not match {h}x{w} step {step} ({enc})")
    rows = buf[: h * step].reshape(h, step)[:, : w * ch * bpp]
    if enc == "mono16":
        dt = np.dtype(">u2" if msg.is_bigendian else "<u2")
        return (rows.copy().view(dt).reshape(h, w) >> 8).astype(np.uint8)
    img = rows.reshape(h, w, ch) if ch > 1 else rows.reshape(h, w)
    if enc in ("mono8", "8uc1"):
        return np.ascontiguousarray(img)
    code = {"rgb8": cv2.COLOR_RGB2GRAY, "bgr8": cv2.COLOR_BGR2GRAY, "8uc3": cv2.COLOR_BGR2GRAY,
            "rgba8": cv2.COLOR_RGBA2GRAY, "bgra8": cv2.COLOR_BGRA2GRAY}[enc]
    return cv2.cvtColor(np.ascontiguousarray(img), code)


def decode_compressed(msg) -> np.ndarray:
    """sensor_msgs/CompressedImage (jpeg / png, format strings like 'jpeg', 'png', 'rgb8; jpeg compressed bgr8')
    -> (H, W) uint8 grey."""
    fmt = str(msg.format).lower()
    if not any(k in fmt for k in ("jpeg", "jpg", "png")) and fmt.strip():
        raise ImageDecodeError(f"format:{fmt}", f"unsupported compressed format '{msg.format}'")
    buf = np.frombuffer(bytes(msg.data), dtype=np.uint8)
    img = cv2.imdecode(buf, cv2.IMREAD_GRAYSCALE) if buf.size else None
    if img is None:
        raise ImageDecodeError("corrupt", f"could not decode compressed image ({buf.size} bytes, '{msg.format}')")
    return img
