"""Decode the images a session or a calibration names: 8- or 16-bit grayscale PNG or TIFF.

A colour image is read as grayscale (formats.md). Undecodable bytes raise
:class:`ImageError`, naming the image, so that a bad frame can be reported and skipped.
"""

from __future__ import annotations

import zipfile
import zlib

import cv2
import numpy as np
from numpy.typing import NDArray

from flapscope.formats.bundle import Bundle

Image = NDArray[np.uint8] | NDArray[np.uint16]


class ImageError(ValueError):
    """An image that is missing or cannot be decoded; the message names it."""


def decode_image(data: bytes, name: str) -> Image:
    """The grayscale image in ``data`` (uint8 or uint16, shape (height, width))."""
    if not data:
        raise ImageError(f"{name}: is empty")
    buf = np.frombuffer(data, dtype=np.uint8)
    # Pixel coordinates must be the sensor's: never turn an image by its EXIF orientation.
    img = cv2.imdecode(buf, cv2.IMREAD_ANYDEPTH | cv2.IMREAD_GRAYSCALE | cv2.IMREAD_IGNORE_ORIENTATION)
    if img is None:
        raise ImageError(f"{name}: cannot be decoded as a PNG or TIFF image")
    if img.dtype not in (np.uint8, np.uint16):
        raise ImageError(f"{name}: has {img.dtype} pixels; 8-bit or 16-bit grayscale is required")
    if img.ndim != 2:
        raise ImageError(f"{name}: is not a single-channel image")
    return img  # type: ignore[return-value]


def read_image(bundle: Bundle, path: str) -> Image:
    """The image at ``path`` in ``bundle``; ImageError if it is missing or undecodable."""
    name = f"{bundle.name}/{path}" if bundle.name else path
    if not bundle.exists(path):
        raise ImageError(f"{name}: is not in the bundle")
    try:
        data = bundle.read_bytes(path)
    except (OSError, zipfile.BadZipFile, zlib.error, NotImplementedError, RuntimeError, EOFError) as exc:
        # A file that cannot be read, or a zip member that is corrupt, encrypted or packed
        # by an unsupported method: a bad frame like any other.
        raise ImageError(f"{name}: cannot be read: {exc}") from exc
    return decode_image(data, name)


def encode_png(image: Image, *, compression: int = 1) -> bytes:
    """PNG bytes of a grayscale image; low compression by default, for speed."""
    ok, buf = cv2.imencode(".png", image, [cv2.IMWRITE_PNG_COMPRESSION, compression])
    if not ok:
        raise ImageError("image could not be encoded as PNG")
    return bytes(buf.tobytes())
