"""sensor_msgs/Image and CompressedImage -> grey uint8 numpy for the odometry.

A thin adapter over the project's one image codec (`gm_detect.image_codec`, which knows the
encodings, row padding and endianness): it converts to grey and turns the codec's errors into
ImageDecodeError with a short ``kind``, which the node uses to log once per kind.
"""
from __future__ import annotations

import cv2
import numpy as np

from gm_detect.image_codec import (CorruptImage, UnsupportedEncoding, compressed_to_numpy,
                                   image_to_bgr, image_to_numpy)

U16_TO_U8_SHIFT = 8  # mono16 -> mono8 keeps the high byte


class ImageDecodeError(ValueError):
    """Raised for undecodable images; ``kind`` groups errors for rate-limited logging."""

    def __init__(self, kind: str, message: str):
        super().__init__(message)
        self.kind = kind


def _grey(img: np.ndarray) -> np.ndarray:
    if img.dtype == np.uint16:
        img = (img >> U16_TO_U8_SHIFT).astype(np.uint8)
    if img.ndim == 2:
        return np.ascontiguousarray(img)
    code = cv2.COLOR_BGRA2GRAY if img.shape[2] == 4 else cv2.COLOR_BGR2GRAY
    return cv2.cvtColor(np.ascontiguousarray(img), code)


def decode_image(msg) -> np.ndarray:
    """sensor_msgs/Image (any encoding gm_detect.image_codec supports) -> (H, W) uint8 grey."""
    try:
        raw = image_to_numpy(msg)
        return _grey(raw) if raw.ndim == 2 else _grey(image_to_bgr(msg))
    except UnsupportedEncoding as exc:
        raise ImageDecodeError(f"encoding:{str(msg.encoding).lower()}", str(exc)) from None
    except CorruptImage as exc:
        raise ImageDecodeError("size", str(exc)) from None


def decode_compressed(msg) -> np.ndarray:
    """sensor_msgs/CompressedImage (jpeg / png) -> (H, W) uint8 grey."""
    try:
        return _grey(compressed_to_numpy(msg))
    except UnsupportedEncoding as exc:
        raise ImageDecodeError(f"format:{str(msg.format).lower()}", str(exc)) from None
    except CorruptImage as exc:
        raise ImageDecodeError("corrupt", str(exc)) from None
