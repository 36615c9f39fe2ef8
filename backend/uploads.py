"""Reading upload bodies safely: the raw or multipart body, zip archives, and image pairs.

Nothing here writes to disk: bodies are read into memory up to their limit, archives are
opened from memory, and every entry is checked (path, type, declared size, compression
ratio, count and total) before any of it is read; reading then counts the bytes again, so
an archive whose headers lie is stopped at the limit all the same.
"""

from __future__ import annotations

import io
import stat
import zipfile
import zlib
from collections.abc import AsyncIterator, Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Literal, cast

from python_multipart.multipart import Field, File, FormParser, parse_options_header

from backend.errors import BadUpload, InvalidContent, UnsupportedMediaType, UploadTooLarge
from backend.settings import Settings
from flapscope.formats import check_relative_path
from flapscope.formats.images import Image, ImageError, decode_image

ZIP_TYPES = ("application/zip", "application/x-zip-compressed", "application/octet-stream")
_READ_CHUNK = 1024 * 1024


@dataclass(frozen=True)
class ZipLimits:
    max_entries: int
    max_entry_bytes: int
    max_total_bytes: int
    max_ratio: float
    ratio_min_bytes: int

    @classmethod
    def from_settings(cls, s: Settings) -> ZipLimits:
        return cls(
            s.max_zip_entries,
            s.max_entry_bytes,
            s.max_uncompressed_bytes,
            s.max_compression_ratio,
            s.ratio_check_min_bytes,
        )


async def read_limited(stream: AsyncIterator[bytes], limit: int, what: str, *, setting: str) -> bytes:
    """The whole body, refused (413, naming the ``setting`` that sets it) once it passes ``limit`` bytes."""
    buf = bytearray()
    async for chunk in stream:
        buf.extend(chunk)
        if len(buf) > limit:
            raise UploadTooLarge(f"{what} is larger than the limit of {limit} bytes ({setting})")
    return bytes(buf)


def multipart_parts(body: bytes, content_type: str, limit: int) -> dict[str, bytes]:
    """The parts of a multipart/form-data body by name (files and fields alike), in memory."""
    _, params = parse_options_header(content_type)
    boundary = params.get(b"boundary")
    if not boundary:
        raise BadUpload("multipart body without a boundary in its Content-Type")
    parts: dict[str, bytes] = {}

    def on_field(f: Field) -> None:
        if f.field_name is not None:
            parts[f.field_name.decode("utf-8", "replace")] = f.value or b""

    def on_file(f: File) -> None:
        if f.field_name is not None:
            fo = f.file_object
            fo.seek(0)
            parts[f.field_name.decode("utf-8", "replace")] = fo.read()

    parser = FormParser(
        "multipart/form-data",
        on_field,
        on_file,
        boundary=boundary,
        config={"MAX_MEMORY_FILE_SIZE": limit + 1, "MAX_BODY_SIZE": limit},
    )
    try:
        parser.write(body)
        parser.finalize()
    except Exception as exc:  # python-multipart raises its own FormParserError family
        raise BadUpload(f"the multipart body cannot be parsed: {exc}") from exc
    return parts


def zip_from_body(body: bytes, content_type: str, limit: int) -> bytes:
    """The zip bytes of an upload: the raw body, or the multipart part named ``file``."""
    media = content_type.split(";", 1)[0].strip().lower()
    if media == "multipart/form-data":
        parts = multipart_parts(body, content_type, limit)
        if "file" not in parts:
            names = ", ".join(sorted(parts)) or "none"
            raise BadUpload(f"the multipart body has no part named 'file' (parts: {names})")
        return parts["file"]
    if media in ZIP_TYPES or media == "":
        return body
    raise UnsupportedMediaType(
        f"Content-Type {media!r} is not accepted: send the zip as application/zip "
        "(or application/octet-stream), or as multipart/form-data with a part named 'file'"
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


def open_checked_zip(data: bytes | Path, limits: ZipLimits, what: str = "the upload") -> CheckedZip:
    """The archive in ``data`` (its bytes, or a zip file on disk), every entry checked;
    BadUpload saying what is wrong."""
    if not (data.stat().st_size if isinstance(data, Path) else data):
        raise BadUpload(f"{what} is empty; send a zip archive")
    source: Path | io.BytesIO = data if isinstance(data, Path) else io.BytesIO(data)
    if not zipfile.is_zipfile(source):
        raise BadUpload(f"{what} is not a zip archive")
    try:
        zf = CheckedZip(data if isinstance(data, Path) else io.BytesIO(data))
    except (zipfile.BadZipFile, zipfile.LargeZipFile, ValueError, EOFError) as exc:
        raise BadUpload(f"{what} is not a readable zip archive: {exc}") from exc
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
        total += info.file_size
        if total > limits.max_total_bytes:
            raise BadUpload(
                f"{what} inflates to more than {limits.max_total_bytes} bytes "
                "(FLAPSCOPE_MAX_UNCOMPRESSED_BYTES)"
            )
    return zf


@dataclass(frozen=True)
class PairCheck:
    """What to check of each image pair: the size the calibration expects, (width, height)."""

    image_size: tuple[int, int] | None


def check_pair(left: bytes, right: bytes, where: str, check: PairCheck) -> str | None:
    """Why the pair cannot be used (undecodable, sizes differ), or None if it can."""
    try:
        a: Image = decode_image(left, f"{where} left")
        b: Image = decode_image(right, f"{where} right")
    except ImageError as exc:
        return str(exc)
    sa = (int(a.shape[1]), int(a.shape[0]))
    sb = (int(b.shape[1]), int(b.shape[0]))
    if sa != sb:
        return f"{where}: left is {sa[0]}x{sa[1]} but right is {sb[0]}x{sb[1]} pixels; a pair has one size"
    if check.image_size is not None and sa != tuple(check.image_size):
        w, h = check.image_size
        return f"{where}: images are {sa[0]}x{sa[1]} pixels but the calibration's image_size is {w}x{h}"
    return None


PairLoader = Callable[[], tuple[bytes, bytes]]


def check_pairs(pairs: list[tuple[str, PairLoader]], check: PairCheck, *, max_issues: int = 20) -> None:
    """Decode every pair (in threads: OpenCV decodes without the GIL); InvalidContent listing failures.

    Each pair is loaded when it is checked, so memory holds a few pairs, never a session.
    """

    def one(item: tuple[str, PairLoader]) -> str | None:
        where, load = item
        left, right = load()
        return check_pair(left, right, where, check)

    with ThreadPoolExecutor(max_workers=4) as pool:
        reasons = list(pool.map(one, pairs))
    issues = [r for r in reasons if r is not None]
    if issues:
        shown = issues[:max_issues]
        more = f" (and {len(issues) - len(shown)} more)" if len(issues) > len(shown) else ""
        raise InvalidContent(
            f"{len(issues)} image pair(s) cannot be used{more}: " + "; ".join(shown), issues=shown
        )
