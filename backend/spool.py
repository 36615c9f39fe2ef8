"""Request bodies received as they arrive, never whole in memory.

An upload's zip (the raw body, or the multipart part ``file``) is written to a file under the
spool folder (``FLAPSCOPE_SPOOL_DIR``) as its bytes come in, through python-multipart's
streaming parser for a multipart body; it is checked from there (:mod:`backend.uploads`,
:mod:`backend.services.ingest`) and the file is removed once the request is done, kept or
refused. A streamed pair's parts (``left``, ``right``) are small and go to memory, parsed as
they arrive all the same (the body is never held twice). Every body is refused (413, naming the
setting) as soon as it passes its limit, or at once when its Content-Length says it would.
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import io
import os
import time
import uuid
from collections.abc import AsyncIterator, Callable
from dataclasses import dataclass, field
from pathlib import Path

from python_multipart.exceptions import MultipartParseError
from python_multipart.multipart import MultipartParser, parse_options_header
from starlette.concurrency import run_in_threadpool
from starlette.requests import Request

from backend.errors import BadUpload, ServiceUnavailable, UnsupportedMediaType, UploadTooLarge

ZIP_TYPES = ("application/zip", "application/x-zip-compressed", "application/octet-stream")
_FLUSH_BYTES = 1 << 20  # body bytes gathered before a write to disk (in a thread)
STALE_S = 6 * 3600  # a spool file this old was left by a process that died: removed at start


def media_type(request: Request) -> str:
    return request.headers.get("content-type", "").split(";", 1)[0].strip().lower()


def _declared_too_large(request: Request, limit: int, what: str, setting: str) -> None:
    declared = request.headers.get("content-length", "")
    if declared.isdigit() and int(declared) > limit:
        raise UploadTooLarge(
            f"{what} is {int(declared)} bytes, larger than the limit of {limit} bytes ({setting})"
        )


Sink = Callable[[bytes], object]  # where a part's bytes go


class _Parts:
    """python-multipart's callbacks: each part's bytes to the sink ``open_part(name)`` gives
    (None: dropped), its name taken from its Content-Disposition."""

    def __init__(self, open_part: Callable[[str], Sink | None]) -> None:
        self.open_part = open_part
        self.names: list[str] = []
        self.finished = False
        self._headers: dict[bytes, bytes] = {}
        self._field = bytearray()
        self._value = bytearray()
        self._sink: Sink | None = None

    def callbacks(self) -> dict[str, Callable[..., None]]:
        return {
            "on_part_begin": self._begin,
            "on_header_field": lambda d, s, e: self._field.extend(d[s:e]),
            "on_header_value": lambda d, s, e: self._value.extend(d[s:e]),
            "on_header_end": self._header_end,
            "on_headers_finished": self._headers_finished,
            "on_part_data": self._data,
            "on_part_end": self._end,
            "on_end": self._finish,
        }

    def _begin(self) -> None:
        self._headers = {}

    def _header_end(self) -> None:
        self._headers[bytes(self._field).lower()] = bytes(self._value)
        self._field.clear()
        self._value.clear()

    def _headers_finished(self) -> None:
        _kind, params = parse_options_header(self._headers.get(b"content-disposition", b""))
        name = params.get(b"name", b"").decode("utf-8", "replace")
        self.names.append(name)
        self._sink = self.open_part(name)

    def _data(self, data: bytes, start: int, end: int) -> None:
        if self._sink is not None:
            self._sink(data[start:end])

    def _end(self) -> None:
        self._sink = None

    def _finish(self) -> None:
        self.finished = True


async def receive_body(
    request: Request, limit: int, what: str, setting: str, write: Callable[[bytes], None]
) -> int:
    """Every chunk of the body to ``write`` (in a thread, a megabyte at a time); its size."""
    _declared_too_large(request, limit, what, setting)
    total = 0
    buf = bytearray()
    async for chunk in request.stream():
        total += len(chunk)
        if total > limit:
            raise UploadTooLarge(f"{what} is larger than the limit of {limit} bytes ({setting})")
        buf.extend(chunk)
        if len(buf) >= _FLUSH_BYTES:
            data, buf = bytes(buf), bytearray()
            await run_in_threadpool(write, data)
    if buf:
        await run_in_threadpool(write, bytes(buf))
    return total


def _parser(request: Request, parts: _Parts) -> MultipartParser:
    _, params = parse_options_header(request.headers.get("content-type", ""))
    boundary = params.get(b"boundary")
    if not boundary:
        raise BadUpload("multipart body without a boundary in its Content-Type")
    return MultipartParser(boundary, parts.callbacks())  # type: ignore[arg-type]


def _feed(parser: MultipartParser) -> Callable[[bytes], None]:
    def write(data: bytes) -> None:
        try:
            parser.write(data)
        except MultipartParseError as exc:
            raise BadUpload(f"the multipart body cannot be parsed: {exc}") from exc

    return write


@dataclass
class SpooledZip:
    """An upload's zip on disk: its path, size and SHA-256."""

    path: Path
    size: int = 0
    sha256: str = ""
    _hash: hashlib._Hash = field(default_factory=hashlib.sha256, repr=False)


def clean_spool(folder: Path) -> None:
    """Remove spool files left by a process that died (older than STALE_S)."""
    if not folder.is_dir():
        return
    now = time.time()
    for p in folder.glob("*.zip"):
        with contextlib.suppress(OSError):
            if now - p.stat().st_mtime > STALE_S:
                p.unlink()


@contextlib.asynccontextmanager
async def spooled_zip(request: Request, folder: Path, limit: int) -> AsyncIterator[SpooledZip]:
    """The zip of an upload (raw, or the multipart part ``file``) in a file under ``folder``,
    written as the body arrives; the file is removed when the block ends, whatever happened."""
    media = media_type(request)
    if media != "multipart/form-data" and media not in (*ZIP_TYPES, ""):
        raise UnsupportedMediaType(
            f"Content-Type {media!r} is not accepted: send the zip as application/zip "
            "(or application/octet-stream), or as multipart/form-data with a part named 'file'"
        )
    folder.mkdir(parents=True, exist_ok=True)
    spooled = SpooledZip(folder / f"{uuid.uuid4().hex}.zip")
    fh = spooled.path.open("wb")
    try:

        def keep(data: bytes) -> None:
            spooled._hash.update(data)
            spooled.size += len(data)
            fh.write(data)

        try:
            if media == "multipart/form-data":
                taken: list[str] = []

                def open_part(name: str) -> Sink | None:
                    if name == "file" and not taken:
                        taken.append(name)
                        return keep
                    return None  # any other part is not kept

                parts = _Parts(open_part)
                await receive_body(
                    request, limit, "the upload", "FLAPSCOPE_MAX_UPLOAD_BYTES", _feed(_parser(request, parts))
                )
                if not parts.finished:
                    raise BadUpload("the multipart body ends before its closing boundary")
                if not taken:
                    names = ", ".join(sorted(set(parts.names))) or "none"
                    raise BadUpload(f"the multipart body has no part named 'file' (parts: {names})")
            else:
                await receive_body(request, limit, "the upload", "FLAPSCOPE_MAX_UPLOAD_BYTES", keep)
            await run_in_threadpool(fh.flush)
        except OSError as exc:
            if exc.errno in (errno.ENOSPC, errno.EDQUOT):
                raise ServiceUnavailable(
                    "the server has no room to receive this upload just now; try again later"
                ) from exc
            raise
        finally:
            fh.close()
        spooled.sha256 = spooled._hash.hexdigest()
        yield spooled
    finally:
        with contextlib.suppress(OSError):
            os.unlink(spooled.path)


async def multipart_in_memory(
    request: Request, names: tuple[str, ...], limit: int, what: str, setting: str
) -> dict[str, bytes]:
    """The parts ``names`` of a small multipart body (a streamed pair), parsed as it arrives."""
    kept: dict[str, io.BytesIO] = {}

    def open_part(name: str) -> Sink | None:
        if name in names and name not in kept:
            kept[name] = io.BytesIO()
            return kept[name].write
        return None

    parts = _Parts(open_part)
    await receive_body(request, limit, what, setting, _feed(_parser(request, parts)))
    if not parts.finished:
        raise BadUpload("the multipart body ends before its closing boundary")
    return {name: buf.getvalue() for name, buf in kept.items()}
