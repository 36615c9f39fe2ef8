"""An image's size read from its header alone (PNG, TIFF classic and BigTIFF, JPEG), and an image
with more pixels than a caller accepts refused before a pixel is decoded."""

from __future__ import annotations

import struct

import cv2
import numpy as np
import pytest
from support.probes import blank_png

from flapscope.formats.images import ImageError, ImageTooLarge, decode_image, encode_png, image_header


def encoded(ext: str, image: np.ndarray) -> bytes:
    ok, buf = cv2.imencode(ext, image)
    assert ok
    return bytes(buf.tobytes())


@pytest.mark.parametrize(
    ("data", "fmt"),
    [
        (encode_png(np.zeros((30, 40), np.uint8)), "png"),
        (encode_png(np.zeros((30, 40), np.uint16)), "png"),
        (encoded(".tif", np.zeros((30, 40), np.uint8)), "tiff"),
        (encoded(".tif", np.zeros((30, 40), np.uint16)), "tiff"),
        (encoded(".jpg", np.zeros((30, 40), np.uint8)), "jpeg"),
    ],
)
def test_the_header_gives_the_size_the_decoder_finds(data: bytes, fmt: str) -> None:
    h = image_header(data, "x")
    assert (h.format, h.width, h.height, h.pixels) == (fmt, 40, 30, 1200)
    assert decode_image(data, "x", max_pixels=1200).shape == (30, 40)


def big_endian_tiff(width: int, height: int) -> bytes:
    """A big-endian TIFF header whose first IFD gives width (SHORT) and height (LONG)."""
    entries = struct.pack(">HHI4s", 256, 3, 1, struct.pack(">H", width) + b"\0\0")
    entries += struct.pack(">HHI4s", 257, 4, 1, struct.pack(">I", height))
    return b"MM\0*" + struct.pack(">I", 8) + struct.pack(">H", 2) + entries + b"\0\0\0\0"


def bigtiff(width: int, height: int) -> bytes:
    """A little-endian BigTIFF header (magic 43, 8-byte offsets) with width and height as LONG8."""
    entries = struct.pack("<HHQ8s", 256, 16, 1, struct.pack("<Q", width))
    entries += struct.pack("<HHQ8s", 257, 16, 1, struct.pack("<Q", height))
    return b"II+\0" + struct.pack("<HHQ", 8, 0, 16) + struct.pack("<Q", 2) + entries + b"\0" * 8


def test_tiff_headers_of_either_byte_order_and_bigtiff_are_read() -> None:
    assert (
        image_header(big_endian_tiff(5000, 7000), "b").width,
        image_header(big_endian_tiff(5000, 7000), "b").height,
    ) == (5000, 7000)
    h = image_header(bigtiff(100_000, 80_000), "big")
    assert (h.format, h.width, h.height) == ("tiff", 100_000, 80_000)


def test_an_image_larger_than_the_limit_is_refused_by_its_header_before_decoding() -> None:
    # 20000 x 20000 16-bit: 800 MB once decoded, under 800 kB as a file.
    data = blank_png(20_000, 20_000, bit_depth=16)
    assert len(data) < 1_000_000
    with pytest.raises(
        ImageTooLarge,
        match=r"^probe.png: is 20000 x 20000 pixels \(400000000 in all, by its header\); at most 16777216 pixels are accepted$",
    ):
        decode_image(data, "probe.png", max_pixels=16 * 1024 * 1024)
    with pytest.raises(ImageTooLarge, match="is 100000 x 80000 pixels"):
        decode_image(bigtiff(100_000, 80_000), "big.tif", max_pixels=10**6)


@pytest.mark.parametrize(
    ("data", "message"),
    [
        (b"BM" + b"\0" * 60, "x: cannot be decoded as a PNG or TIFF image"),
        (
            b"\x89PNG\r\n\x1a\n" + b"\0" * 4,
            "x: cannot be decoded as a PNG or TIFF image: its header cannot be read",
        ),
        (
            b"II*\0" + struct.pack("<I", 10**6),
            "x: cannot be decoded as a PNG or TIFF image: its header cannot be read",
        ),
    ],
)
def test_with_a_limit_an_image_whose_size_cannot_be_read_is_refused(data: bytes, message: str) -> None:
    with pytest.raises(ImageError) as info:
        decode_image(data, "x", max_pixels=10**6)
    assert str(info.value) == message
