"""Checking uploads safely: zip archives and image pairs, read from a spooled file.

Bodies arrive on disk (:mod:`backend.spool`); archives are opened from there, and every entry
is checked (path, type, declared size, compression ratio, count and total; a JSON file's
size) before any of it is read; reading then counts the bytes again, so an archive whose
headers lie is stopped at the limit all the same. The entry count is read from the archive's
end record before the central directory is parsed, so that 300 000 entries cost nothing.
Images are checked by their header before they are decoded (``FLAPSCOPE_MAX_IMAGE_PIXELS``),
each distinct image once, two at a time: memory is bounded by the settings, not the input.
"""

from __future__ import annotations

import io
import stat
import zipfile
import zlib
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Literal, cast

from backend.cancel import NEVER, CancelToken
from backend.errors import BadUpload, InvalidContent, UploadTooLarge, capped
from backend.settings import Settings
from flapscope.formats import check_relative_path
from flapscope.formats.images import ImageError, ImageTooLarge, decode_image

_READ_CHUNK = 1024 * 1024
CHECK_THREADS = 2  # images decoded at once while an upload is checked (OpenCV frees the GIL)


@dataclass(frozen=True)
class ZipLimits:
    max_entries: int
    max_entry_bytes: int
    max_total_bytes: int
    max_ratio: float
    ratio_min_bytes: int
    max_json_bytes: int = 32 * 1024 * 1024

    @classmethod
    def from_settings(cls, s: Settings) -> ZipLimits:
        return cls(
            s.max_zip_entries,
            s.max_entry_bytes,
            s.max_uncompressed_bytes,
            s.max_compression_ratio,
            s.ratio_check_min_bytes,
            s.max_json_bytes,
        )


_CORRUPT = (zipfile.BadZipFile, zlib.error, NotImplementedError, RuntimeError, EOFError)


def _corrupt(name: str, exc: Exception) -> BadUpload:
    # A bad CRC, bad deflate data, an unknown compression method, or encryption.
    return BadUpload(f"entry {name!r} is corrupt and cannot be read: {exc}")


class _CheckedEntry:
    """An open entry whose read errors leave as :class:`BadUpload` naming the entry."""

    def __init__(self, fh: IO[bytes], name: str) -> None:
        self._fh = fh
        self._name = name

    def read(self, n: int = -1) -> bytes:
        try:
            return self._fh.read(n)
        except _CORRUPT as exc:
            raise _corrupt(self._name, exc) from exc

    def close(self) -> None:
        self._fh.close()

    def __enter__(self) -> _CheckedEntry:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class CheckedZip(zipfile.ZipFile):
    """A zip archive whose entries passed :func:`open_checked_zip`; reads count their bytes.

    Reading a corrupt entry raises :class:`BadUpload` (400) rather than zipfile's or zlib's errors.
    """

    limits: ZipLimits

    def open(  # type: ignore[override]
        self,
        name: str | zipfile.ZipInfo,
        mode: Literal["r", "w"] = "r",
        pwd: bytes | None = None,
        *,
        force_zip64: bool = False,
    ) -> IO[bytes]:
        if mode != "r":
            return super().open(name, mode, pwd, force_zip64=force_zip64)
        info = name if isinstance(name, zipfile.ZipInfo) else self.getinfo(name)
        try:
            fh = super().open(info, mode, pwd)
        except _CORRUPT as exc:
            raise _corrupt(info.filename, exc) from exc
        return cast(IO[bytes], _CheckedEntry(fh, info.filename))

    def read(self, name: str | zipfile.ZipInfo, pwd: bytes | None = None) -> bytes:
        info = name if isinstance(name, zipfile.ZipInfo) else self.getinfo(name)
        cap = min(info.file_size, self.limits.max_entry_bytes)
        out = bytearray()
        with self.open(info) as fh:
            while True:
                chunk = fh.read(_READ_CHUNK)
                if not chunk:
                    break
                out.extend(chunk)
                if len(out) > cap:
                    raise BadUpload(
                        f"entry {info.filename!r} inflates past its declared size or the limit "
                        f"of {cap} bytes: refused as a zip bomb"
                    )
        return bytes(out)


def _declared_entries(source: Path | bytes) -> int | None:
    """The entry count of the archive's end record (zip64 included), read without parsing the
    central directory; None if there is no readable end record."""
    fp: IO[bytes] = io.BytesIO(source) if isinstance(source, bytes) else source.open("rb")
    try:
        end = zipfile._EndRecData(fp)  # type: ignore[attr-defined]
    except (OSError, ValueError, zipfile.BadZipFile):
        return None
    finally:
        fp.close()
    return None if end is None else int(end[zipfile._ECD_ENTRIES_TOTAL])  # type: ignore[attr-defined]


def open_checked_zip(source: Path | bytes, limits: ZipLimits, what: str = "the upload") -> CheckedZip:
    """The archive in ``source`` (a spooled file, or bytes), every entry checked; BadUpload saying
    what is wrong."""
    empty = len(source) == 0 if isinstance(source, bytes) else source.stat().st_size == 0
    if empty:
        raise BadUpload(f"{what} is empty; send a zip archive")
    if not zipfile.is_zipfile(io.BytesIO(source) if isinstance(source, bytes) else source):
        raise BadUpload(f"{what} is not a zip archive")
    declared = _declared_entries(source)
    if declared is not None and declared > limits.max_entries:
        raise BadUpload(
            f"{what} has {declared} entries; at most {limits.max_entries} are accepted "
            "(FLAPSCOPE_MAX_ZIP_ENTRIES)"
        )
    try:
        zf = CheckedZip(io.BytesIO(source) if isinstance(source, bytes) else source)
    except (zipfile.BadZipFile, zipfile.LargeZipFile, ValueError, EOFError) as exc:
        raise BadUpload(f"{what} is not a readable zip archive: {exc}") from exc
    except OSError as exc:
        raise BadUpload(f"{what} is not a readable zip archive") from exc
    zf.limits = limits
    infos = zf.infolist()
    if len(infos) > limits.max_entries:
        raise BadUpload(
            f"{what} has {len(infos)} entries; at most {limits.max_entries} are accepted "
            "(FLAPSCOPE_MAX_ZIP_ENTRIES)"
        )
    total = 0
    seen: set[str] = set()
    for info in infos:
        name = info.filename
        reason = check_relative_path(name.rstrip("/") or name)
        if reason is not None:
            raise BadUpload(f"{what}: entry {reason}")
        mode = info.external_attr >> 16
        if stat.S_ISLNK(mode):
            raise BadUpload(f"{what}: entry {name!r} is a symbolic link; links are not accepted")
        if info.flag_bits & 0x1:
            raise BadUpload(f"{what}: entry {name!r} is encrypted")
        if name in seen:
            raise BadUpload(f"{what}: entry {name!r} appears twice")
        seen.add(name)
        if info.file_size > limits.max_entry_bytes:
            raise BadUpload(
                f"{what}: entry {name!r} is {info.file_size} bytes uncompressed; at most "
                f"{limits.max_entry_bytes} (FLAPSCOPE_MAX_ENTRY_BYTES)"
            )
        if info.file_size >= limits.ratio_min_bytes and info.file_size > 0:
            ratio = info.file_size / max(info.compress_size, 1)
            if ratio > limits.max_ratio:
                raise BadUpload(
                    f"{what}: entry {name!r} inflates {ratio:.0f} times; at most "
                    f"{limits.max_ratio:g} (FLAPSCOPE_MAX_COMPRESSION_RATIO): refused as a zip bomb"
                )
        if name.lower().endswith(".json") and info.file_size > limits.max_json_bytes:
            raise UploadTooLarge(
                f"{what}: entry {name!r} is {info.file_size} bytes; a JSON file may be at most "
                f"{limits.max_json_bytes} (FLAPSCOPE_MAX_JSON_BYTES)"
            )
        total += info.file_size
        if total > limits.max_total_bytes:
            raise BadUpload(
                f"{what} inflates to more than {limits.max_total_bytes} bytes "
                "(FLAPSCOPE_MAX_UNCOMPRESSED_BYTES)"
            )
    return zf


@dataclass(frozen=True)
class PairCheck:
    """What to check of each image pair: the size the calibration expects, (width, height), and
    the most pixels an image may have (its header is read first)."""

    image_size: tuple[int, int] | None
    max_pixels: int | None = None


def _problem(exc: ImageError, name: str) -> str:
    """The error's text without the image's name in front; a size limit names its setting."""
    text = str(exc)
    text = text[len(name) + 2 :] if text.startswith(f"{name}: ") else text
    return text + " (FLAPSCOPE_MAX_IMAGE_PIXELS)" if isinstance(exc, ImageTooLarge) else text


def image_size(data: bytes, check: PairCheck) -> tuple[tuple[int, int] | None, str | None]:
    """An image's (width, height) once decoded, or why it cannot be used (no name in front)."""
    try:
        img = decode_image(data, "image", max_pixels=check.max_pixels)
    except ImageError as exc:
        return None, _problem(exc, "image")
    return (int(img.shape[1]), int(img.shape[0])), None


def _pair_reason(
    where: str,
    left: tuple[tuple[int, int] | None, str | None],
    right: tuple[tuple[int, int] | None, str | None],
    check: PairCheck,
) -> str | None:
    for side, (_size, problem) in (("left", left), ("right", right)):
        if problem is not None:
            return f"{where} {side}: {problem}"
    sa, sb = left[0], right[0]
    assert sa is not None and sb is not None
    if sa != sb:
        return f"{where}: left is {sa[0]}x{sa[1]} but right is {sb[0]}x{sb[1]} pixels; a pair has one size"
    if check.image_size is not None and sa != tuple(check.image_size):
        w, h = check.image_size
        return f"{where}: images are {sa[0]}x{sa[1]} pixels but the calibration's image_size is {w}x{h}"
    return None


def check_pair(left: bytes, right: bytes, where: str, check: PairCheck) -> str | None:
    """Why the pair cannot be used (undecodable, too large, sizes differ), or None if it can."""
    return _pair_reason(where, image_size(left, check), image_size(right, check), check)


ImageLoader = Callable[[str], bytes]  # an image's bytes by its path; ImageError if it cannot be read


def check_pairs(
    pairs: list[tuple[str, str, str]],
    load: ImageLoader,
    check: PairCheck,
    *,
    cancel: CancelToken = NEVER,
    max_issues: int = 20,
) -> None:
    """Decode every image the pairs ``(where, left path, right path)`` name; InvalidContent
    listing the pairs that cannot be used.

    Each distinct image is loaded and decoded once (a session whose frames all name one pair
    costs one pair), CHECK_THREADS at a time, so that memory holds a few images, never a
    session; the work stops (:class:`backend.cancel.Cancelled`) once ``cancel`` is.
    """
    paths = list(dict.fromkeys(p for _w, left, right in pairs for p in (left, right)))

    def one(path: str) -> tuple[tuple[int, int] | None, str | None]:
        cancel.check()
        try:
            data = load(path)
        except ImageError as exc:
            return None, _problem(exc, path)
        return image_size(data, check)

    with ThreadPoolExecutor(max_workers=CHECK_THREADS) as pool:
        futures = [pool.submit(one, p) for p in paths]
        try:
            found = dict(zip(paths, (f.result() for f in futures), strict=True))
        except BaseException:
            for f in futures:
                f.cancel()
            raise
    issues = [
        r for where, left, right in pairs if (r := _pair_reason(where, found[left], found[right], check))
    ]
    if issues:
        shown = issues[:max_issues]
        more = f" (and {len(issues) - len(shown)} more)" if len(issues) > len(shown) else ""
        raise InvalidContent(
            f"{len(issues)} image pair(s) cannot be used{more}: " + "; ".join(shown), issues=capped(issues)
        )
