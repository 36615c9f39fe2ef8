"""Decode the images a session or a calibration names: 8- or 16-bit grayscale PNG or TIFF.

A colour image is read as grayscale (formats.md). Undecodable bytes raise
:class:`ImageError`, naming the image, so that a bad frame can be reported and skipped.

An uncompressed grayscale TIFF (what a rig that must be followed live writes) is not
decoded at all: its pixels are the file's bytes, so the image is a NumPy view of them
(:func:`raw_tiff_pixels`), 10 to 20 times cheaper than going through libtiff. Anything
else goes through OpenCV.
"""

from __future__ import annotations

import mmap
import struct
import zipfile
import zlib

import cv2
import numpy as np
from numpy.typing import NDArray

from flapscope.formats.bundle import Bundle, FolderBundle

Image = NDArray[np.uint8] | NDArray[np.uint16]
#: What an image's encoded bytes may come as: bytes, or a buffer over them (a mapped file).
Buffer = bytes | bytearray | memoryview | mmap.mmap


class ImageError(ValueError):
    """An image that is missing or cannot be decoded; the message names it."""


_TIFF_TYPES = {1: "B", 3: "H", 4: "I"}  # BYTE, SHORT, LONG: the types these tags take


def _tiff_tags(data: memoryview) -> tuple[str, dict[int, tuple[int, ...]]] | None:
    """The byte order and the first IFD's tags (tag -> values) of a classic TIFF, or None."""
    if len(data) < 8 or bytes(data[:4]) not in (b"II*\x00", b"MM\x00*"):
        return None
    bo = "<" if data[0] == 0x49 else ">"
    (ifd,) = struct.unpack_from(bo + "I", data, 4)
    if ifd + 2 > len(data):
        return None
    (n,) = struct.unpack_from(bo + "H", data, ifd)
    if ifd + 2 + 12 * n > len(data):
        return None
    tags: dict[int, tuple[int, ...]] = {}
    for i in range(n):
        tag, typ, count, _ = struct.unpack_from(bo + "HHII", data, ifd + 2 + 12 * i)
        code = _TIFF_TYPES.get(typ)
        if code is None:
            continue
        size = struct.calcsize(code) * count
        at = ifd + 2 + 12 * i + 8 if size <= 4 else struct.unpack_from(bo + "I", data, ifd + 10 + 12 * i)[0]
        if at + size > len(data):
            return None
        tags[tag] = struct.unpack_from(f"{bo}{count}{code}", data, at)
    return bo, tags


def raw_tiff_pixels(data: Buffer) -> Image | None:
    """The pixels of an uncompressed 8- or 16-bit grayscale TIFF as a read-only view of
    ``data`` (a copy only when its strips are scattered or big-endian), or None for any
    other file (compressed, tiled, colour, min-is-white, another depth): decode those."""
    view = memoryview(data).cast("B")
    parsed = _tiff_tags(view)
    if parsed is None:
        return None
    bo, t = parsed

    def one(tag: int, default: int | None = None) -> int | None:
        v = t.get(tag)
        return default if v is None else (v[0] if len(v) == 1 else None)

    width, height, bits = one(256), one(257), one(258)
    plain = (
        one(259, 1) == 1  # no compression
        and one(262) == 1  # BlackIsZero
        and one(277, 1) == 1  # one sample a pixel
        and one(339, 1) == 1  # unsigned integers
        and one(266, 1) == 1  # bits in the usual order
        and 322 not in t  # strips, not tiles
    )
    offsets, counts = t.get(273), t.get(279)
    if not plain or width is None or height is None or bits not in (8, 16) or not offsets or not counts:
        return None
    if len(offsets) != len(counts) or width <= 0 or height <= 0:
        return None
    need = width * height * (bits // 8)
    if sum(counts) < need or any(o + c > len(view) for o, c in zip(offsets, counts, strict=True)):
        return None  # truncated: let the decoder say so
    dtype = np.dtype(np.uint8) if bits == 8 else np.dtype(bo + "u2")
    contiguous = all(offsets[i] + counts[i] == offsets[i + 1] for i in range(len(offsets) - 1))
    if contiguous and (bits == 8 or offsets[0] % 2 == 0):
        pixels = np.frombuffer(view, dtype=dtype, count=width * height, offset=offsets[0])
    else:
        raw = b"".join(bytes(view[o : o + c]) for o, c in zip(offsets, counts, strict=True))
        pixels = np.frombuffer(raw[:need], dtype=dtype)
    if dtype.byteorder == ">":
        pixels = pixels.astype(np.uint16)
    return pixels.reshape(height, width)  # type: ignore[return-value]


def decode_image(data: Buffer, name: str) -> Image:
    """The grayscale image in ``data`` (uint8 or uint16, shape (height, width)); an
    uncompressed TIFF's is a read-only view of ``data``."""
    if not len(memoryview(data)):
        raise ImageError(f"{name}: is empty")
    raw = raw_tiff_pixels(data)
    if raw is not None:
        return raw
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


def image_name(bundle: Bundle, path: str) -> str:
    """How an image of a bundle is named in messages."""
    return f"{bundle.name}/{path}" if bundle.name else path


def read_image_bytes(bundle: Bundle, path: str) -> Buffer:
    """The encoded bytes of the image at ``path`` (a folder's mapped, not copied); ImageError
    if it is missing or cannot be read."""
    name = image_name(bundle, path)
    if not bundle.exists(path):
        raise ImageError(f"{name}: is not in the bundle")
    try:
        return bundle.read_mapped(path) if isinstance(bundle, FolderBundle) else bundle.read_bytes(path)
    except (OSError, zipfile.BadZipFile, zlib.error, NotImplementedError, RuntimeError, EOFError) as exc:
        # A file that cannot be read, or a zip member that is corrupt, encrypted or packed
        # by an unsupported method: a bad frame like any other.
        raise ImageError(f"{name}: cannot be read: {exc}") from exc


def read_image(bundle: Bundle, path: str) -> Image:
    """The image at ``path`` in ``bundle``; ImageError if it is missing or undecodable."""
    return decode_image(read_image_bytes(bundle, path), image_name(bundle, path))


def encode_png(image: Image, *, compression: int = 1) -> bytes:
    """PNG bytes of a grayscale image; low compression by default, for speed."""
    ok, buf = cv2.imencode(".png", image, [cv2.IMWRITE_PNG_COMPRESSION, compression])
    if not ok:
        raise ImageError("image could not be encoded as PNG")
    return bytes(buf.tobytes())
