"""Decode the images a session or a calibration names: 8- or 16-bit grayscale PNG or TIFF.

A colour image is read as grayscale (formats.md). Undecodable bytes raise
:class:`ImageError`, naming the image, so that a bad frame can be reported and skipped.

:func:`image_header` reads an image's size from its header alone (PNG's IHDR, TIFF's first
IFD, classic or BigTIFF, JPEG's frame header), so that a caller can refuse an image too large
to decode before a single pixel is allocated: ``decode_image(..., max_pixels=N)``.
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
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from flapscope.formats.bundle import Bundle, FolderBundle

Image = NDArray[np.uint8] | NDArray[np.uint16]
#: What an image's encoded bytes may come as: bytes, or a buffer over them (a mapped file).
Buffer = bytes | bytearray | memoryview | mmap.mmap


class ImageError(ValueError):
    """An image that is missing or cannot be decoded; the message names it."""


class ImageTooLarge(ImageError):
    """An image whose header gives more pixels than the caller accepts."""


@dataclass(frozen=True)
class ImageHeader:
    """What an image's header says: its format, width and height in pixels."""

    format: str  # "png", "tiff" or "jpeg"
    width: int
    height: int

    @property
    def pixels(self) -> int:
        return self.width * self.height


def _png_header(data: memoryview) -> ImageHeader | None:
    # Signature, then the IHDR chunk first of all: length, "IHDR", width, height (big-endian).
    if len(data) < 24 or bytes(data[12:16]) != b"IHDR":
        return None
    width, height = struct.unpack(">II", data[16:24])
    return ImageHeader("png", width, height)


_TIFF_SIZES = {1: 1, 2: 1, 3: 2, 4: 4, 5: 8, 6: 1, 7: 1, 8: 2, 9: 4, 10: 8, 11: 4, 12: 8, 16: 8, 17: 8, 18: 8}


def _tiff_header(data: memoryview) -> ImageHeader | None:
    """Width and height from the first IFD (the page a decoder reads), classic or BigTIFF."""
    order = "<" if bytes(data[:2]) == b"II" else ">"
    (magic,) = struct.unpack(order + "H", data[2:4])
    if magic == 42:
        (offset,) = struct.unpack(order + "I", data[4:8])
        count_fmt, entry_size, head = "H", 12, 2
        entry_fmt = order + "HHI4s"
    elif magic == 43:
        (offset,) = struct.unpack(order + "Q", data[8:16])
        count_fmt, entry_size, head = "Q", 20, 8
        entry_fmt = order + "HHQ8s"
    else:
        return None
    if offset + head > len(data):
        return None
    (n,) = struct.unpack(order + count_fmt, data[offset : offset + head])
    found: dict[int, int] = {}
    for i in range(min(n, 4096)):
        start = offset + head + i * entry_size
        if start + entry_size > len(data):
            return None
        tag, kind, count, value = struct.unpack(entry_fmt, data[start : start + entry_size])
        if tag in (256, 257) and count >= 1 and kind in (3, 4, 16):  # SHORT, LONG, LONG8
            fmt = {3: "H", 4: "I", 16: "Q"}[kind]
            found[tag] = struct.unpack(order + fmt, value[: struct.calcsize(fmt)])[0]
    if 256 not in found or 257 not in found:
        return None
    return ImageHeader("tiff", found[256], found[257])


_SOF = {0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF}


def _jpeg_header(data: memoryview) -> ImageHeader | None:
    i = 2
    while i + 9 <= len(data):
        if data[i] != 0xFF:
            return None
        marker = data[i + 1]
        if marker == 0xFF:
            i += 1
            continue
        if marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7:
            i += 2
            continue
        (length,) = struct.unpack(">H", data[i + 2 : i + 4])
        if marker in _SOF:
            height, width = struct.unpack(">HH", data[i + 5 : i + 9])
            return ImageHeader("jpeg", width, height)
        i += 2 + length
    return None


def image_header(data: Buffer, name: str) -> ImageHeader:
    """The size an image's header gives, read without decoding any pixel; ImageError if ``data``
    is not a PNG, TIFF or JPEG image or its header cannot be read."""
    header: ImageHeader | None = None
    view = memoryview(data).cast("B")
    head = bytes(view[:8])
    try:
        if head.startswith(b"\x89PNG\r\n\x1a\n"):
            header = _png_header(view)
        elif head[:4] in (b"II*\x00", b"MM\x00*", b"II+\x00", b"MM\x00+"):
            header = _tiff_header(view)
        elif head.startswith(b"\xff\xd8"):
            header = _jpeg_header(view)
        else:
            raise ImageError(f"{name}: cannot be decoded as a PNG or TIFF image")
    except struct.error:
        header = None
    if header is None:
        raise ImageError(f"{name}: cannot be decoded as a PNG or TIFF image: its header cannot be read")
    return header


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


def decode_image(data: Buffer, name: str, *, max_pixels: int | None = None) -> Image:
    """The grayscale image in ``data`` (uint8 or uint16, shape (height, width)); an
    uncompressed TIFF's is a read-only view of ``data``.

    ``max_pixels``: refuse (:class:`ImageTooLarge`) an image whose header gives more pixels,
    before it is decoded; only PNG, TIFF and JPEG are decoded then (their headers are read).
    """
    if not len(memoryview(data)):
        raise ImageError(f"{name}: is empty")
    if max_pixels is not None:
        header = image_header(data, name)
        if header.pixels > max_pixels:
            raise ImageTooLarge(
                f"{name}: is {header.width} x {header.height} pixels ({header.pixels} in all, by its "
                f"header); at most {max_pixels} pixels are accepted"
            )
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
