"""Uncompressed TIFFs are read as views of their bytes: the same pixels as libtiff (OpenCV)
gives, for every layout a writer may choose; anything else still goes through OpenCV."""

from __future__ import annotations

import struct

import cv2
import numpy as np
import pytest

from flapscope.formats.images import ImageError, decode_image, raw_tiff_pixels

FLAGS = cv2.IMREAD_ANYDEPTH | cv2.IMREAD_GRAYSCALE | cv2.IMREAD_IGNORE_ORIENTATION


def _cv2(data: bytes) -> np.ndarray:
    return cv2.imdecode(np.frombuffer(data, np.uint8), FLAGS)


def _image(dtype: type, shape: tuple[int, int] = (37, 53), seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.integers(0, np.iinfo(dtype).max, size=shape, endpoint=True).astype(dtype)


def tiff(
    img: np.ndarray,
    *,
    order: str = "<",
    rows_per_strip: int | None = None,
    gap: int = 0,
    photometric: int = 1,
    pad: int = 0,
) -> bytes:
    """A classic TIFF of a grayscale ``img``: strips of ``rows_per_strip`` rows, ``gap`` bytes
    between strips (scattered strips), ``pad`` bytes before the first (odd offsets)."""
    h, w = img.shape
    bits = img.dtype.itemsize * 8
    rps = rows_per_strip or h
    pixels = img.astype(img.dtype.newbyteorder(order)).tobytes()
    row = w * img.dtype.itemsize
    strips = [pixels[r * row : min(h, r + rps) * row] for r in range(0, h, rps)]
    body = bytearray(b"\x00" * pad)
    offsets = []
    start = 8
    for s in strips:
        offsets.append(start + len(body))
        body += s + b"\x00" * gap
    ifd_at = start + len(body)
    ifd_at += ifd_at % 2
    tags: list[tuple[int, int, list[int]]] = [
        (256, 4, [w]),
        (257, 4, [h]),
        (258, 3, [bits]),
        (259, 3, [1]),
        (262, 3, [photometric]),
        (273, 4, offsets),
        (277, 3, [1]),
        (278, 4, [rps]),
        (279, 4, [len(s) for s in strips]),
    ]
    extra = bytearray()
    extra_at = ifd_at + 2 + 12 * len(tags) + 4
    entries = b""
    for tag, typ, values in tags:
        code = "H" if typ == 3 else "I"
        packed = struct.pack(f"{order}{len(values)}{code}", *values)
        if len(packed) <= 4:
            entries += struct.pack(f"{order}HHI", tag, typ, len(values)) + packed.ljust(4, b"\x00")
        else:
            entries += struct.pack(f"{order}HHII", tag, typ, len(values), extra_at + len(extra))
            extra += packed
    head = (b"II*\x00" if order == "<" else b"MM\x00*") + struct.pack(order + "I", ifd_at)
    out = head + bytes(body)
    out += b"\x00" * (ifd_at - len(out))
    return out + struct.pack(order + "H", len(tags)) + entries + b"\x00\x00\x00\x00" + bytes(extra)


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16])
@pytest.mark.parametrize(
    "layout",
    [
        {},
        {"order": ">"},
        {"rows_per_strip": 5},
        {"rows_per_strip": 8, "gap": 3},
        {"pad": 1},
        {"order": ">", "rows_per_strip": 7, "gap": 1, "pad": 1},
    ],
    ids=["one-strip", "big-endian", "strips", "scattered", "odd-offset", "all"],
)
def test_an_uncompressed_tiff_gives_libtiffs_pixels(dtype: type, layout: dict[str, int | str]) -> None:
    img = _image(dtype)
    data = tiff(img, **layout)  # type: ignore[arg-type]
    expected = _cv2(data)
    assert expected is not None and expected.dtype == img.dtype
    np.testing.assert_array_equal(expected, img)  # the writer above is a valid TIFF
    raw = raw_tiff_pixels(data)
    assert raw is not None, "an uncompressed grayscale TIFF must take the direct path"
    assert raw.dtype == img.dtype and raw.shape == img.shape
    np.testing.assert_array_equal(raw, img)
    np.testing.assert_array_equal(decode_image(data, "x.tif"), img)


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16])
def test_opencvs_own_uncompressed_tiff_is_a_view_of_its_bytes(dtype: type) -> None:
    img = _image(dtype, (64, 48), seed=1)
    ok, buf = cv2.imencode(".tif", img, [cv2.IMWRITE_TIFF_COMPRESSION, 1])
    assert ok
    data = buf.tobytes()
    raw = raw_tiff_pixels(data)
    assert raw is not None
    np.testing.assert_array_equal(raw, img)
    assert raw.base is not None and not raw.flags.writeable  # no copy of the pixels


def test_other_images_still_go_through_the_decoder() -> None:
    img = _image(np.uint8, (40, 30), seed=2)
    lzw = cv2.imencode(".tif", img, [cv2.IMWRITE_TIFF_COMPRESSION, 5])[1].tobytes()
    png = cv2.imencode(".png", img)[1].tobytes()
    inverted = tiff(img, photometric=0)  # min-is-white: the bytes are not the pixels
    colour = cv2.imencode(".tif", np.dstack([img] * 3), [cv2.IMWRITE_TIFF_COMPRESSION, 1])[1].tobytes()
    for data in (lzw, png, inverted, colour):
        assert raw_tiff_pixels(data) is None
        np.testing.assert_array_equal(decode_image(data, "x"), _cv2(data))
    np.testing.assert_array_equal(decode_image(lzw, "x"), img)


def test_a_truncated_tiff_is_refused_with_its_name() -> None:
    data = tiff(_image(np.uint8))
    cut = data[: len(data) // 3]
    assert raw_tiff_pixels(cut) is None
    with pytest.raises(ImageError, match=r"r0001_a03\.tif: cannot be decoded"):
        decode_image(cut, "left/r0001_a03.tif")
    for junk in (b"II*\x00\xff\xff\xff\xff", b"MM\x00*\x00\x00\x00\x08\x00"):
        assert raw_tiff_pixels(junk) is None
