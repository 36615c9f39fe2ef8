"""Shared pieces of the routers: documented error responses, upload bodies, CSV responses."""

from __future__ import annotations

import json
import tempfile
from collections.abc import Callable, Iterator, Sequence
from contextlib import AbstractAsyncContextManager
from typing import IO, Annotated, Any, TypeVar

from fastapi import Depends, Path, Query, Request
from fastapi.responses import Response, StreamingResponse
from sqlalchemy.orm import Session as DB
from starlette.concurrency import run_in_threadpool

from backend.deps import Platform, PlatformDep
from backend.errors import InvalidContent, UnsupportedMediaType
from backend.repository import PageRequest
from backend.schemas import ErrorOut
from backend.spool import SpooledZip, media_type, receive_body, spooled_zip
from backend.states import Role, SessionStatus

T = TypeVar("T")

ID_PATTERN = "^[0-9a-f]{32}$"
CampaignId = Annotated[str, Path(pattern=ID_PATTERN, description="a campaign id (32 hex digits)")]
SessionId = Annotated[str, Path(pattern=ID_PATTERN, description="a session id (32 hex digits)")]
JobId = Annotated[str, Path(pattern=ID_PATTERN, description="a job id (32 hex digits)")]

# Filters of the list routes. Text filters match exactly; a NUL can match nothing stored.
NO_NUL = "^[^\\x00]*$"
CampaignFilter = Annotated[
    str | None, Query(pattern=ID_PATTERN, description="only those of this campaign (its id)")
]
SessionFilter = Annotated[
    str | None, Query(pattern=ID_PATTERN, description="only those of this session (its id)")
]
LabelFilter = Annotated[
    str | None,
    Query(
        min_length=1, max_length=200, pattern=NO_NUL, description="only the session with this label (exact)"
    ),
]

SessionStatusFilter = Annotated[
    list[SessionStatus] | None,
    Query(description="only the sessions of this status; repeat it for any of several"),
]
RoleFilter = Annotated[Role | None, Query(description="only the sessions of this role")]

# Paging: ?limit= items from ?offset= on, in a fixed order; the total says how many match.
MAX_OFFSET = 2**31 - 1
TOTAL_HEADER = "X-Total-Count"
_LIMIT = (
    "how many items to give, at most FLAPSCOPE_MAX_PAGE_SIZE (the schema's maximum; a larger limit is a 422)"
)
_OFFSET = "how many matching items to skip first (the order is fixed: oldest first)"
Offset = Annotated[int, Query(ge=0, le=MAX_OFFSET, description=_OFFSET)]


def _bounded(platform: Platform, limit: int) -> int:
    largest = platform.settings.max_page_size
    if limit > largest:
        raise InvalidContent(
            f"limit: {limit} is more than the largest page, {largest} (FLAPSCOPE_MAX_PAGE_SIZE); "
            "page with ?limit= and ?offset=",
            issues=[f"query.limit: at most {largest}"],
        )
    return limit


def page_request(
    platform: PlatformDep,
    limit: Annotated[
        int | None, Query(ge=1, description=_LIMIT + "; default FLAPSCOPE_DEFAULT_PAGE_SIZE (100)")
    ] = None,
    offset: Offset = 0,
) -> PageRequest:
    """A page of a list route that answers ``{"items", "total", "limit", "offset"}``."""
    size = platform.settings.default_page_size if limit is None else _bounded(platform, limit)
    return PageRequest(limit=size, offset=offset)


def whole_or_page_request(
    platform: PlatformDep,
    limit: Annotated[
        int | None, Query(ge=1, description=_LIMIT + "; without it, every matching item (as before paging)")
    ] = None,
    offset: Offset = 0,
) -> PageRequest:
    """A page of a list route that answers a plain list (its total in ``X-Total-Count``): every
    item without ``?limit=``, as the route did before it paged."""
    return PageRequest(limit=None if limit is None else _bounded(platform, limit), offset=offset)


PageDep = Annotated[PageRequest, Depends(page_request)]
WholeOrPageDep = Annotated[PageRequest, Depends(whole_or_page_request)]


def total_header(response: Response, total: int) -> None:
    response.headers[TOTAL_HEADER] = str(total)


def listed(description: str) -> dict[int | str, dict[str, Any]]:
    """The 200 response of a plain-list route, with its ``X-Total-Count`` header documented."""
    return {
        200: {
            "description": description,
            "headers": {
                TOTAL_HEADER: {
                    "description": "how many items match the filters, whatever the page",
                    "schema": {"type": "integer", "minimum": 0},
                }
            },
        }
    }


def bound_limits(schema: dict[str, Any], largest: int) -> dict[str, Any]:
    """Write FLAPSCOPE_MAX_PAGE_SIZE into the schema as each ``limit`` parameter's maximum."""
    for operations in schema.get("paths", {}).values():
        for operation in operations.values():
            for param in operation.get("parameters", []) if isinstance(operation, dict) else []:
                if param.get("in") != "query" or param.get("name") != "limit":
                    continue
                for branch in [param.get("schema", {}), *param.get("schema", {}).get("anyOf", [])]:
                    if branch.get("type") == "integer":
                        branch["maximum"] = largest
    return schema


_REASONS = {
    400: "the body is not what this route takes (not a zip, unsafe entries, ...)",
    401: "missing or unknown API token",
    404: "no such resource",
    409: "the request does not fit the resource's current state",
    413: "the body is larger than the configured limit",
    415: "unsupported Content-Type",
    422: "invalid parameters, or content that fails the interchange formats or their checks",
    503: "the database or the broker cannot be reached just now (Retry-After says when to try again); nothing was changed",
}


def errors(*codes: int) -> dict[int | str, dict[str, Any]]:
    """OpenAPI responses for the error statuses a route can answer, all ``{"detail": ...}``.

    422 is always among them: invalid parameters are answered in the same shape
    (:func:`backend.errors.install_handlers`), not FastAPI's default one.
    """
    return {c: {"model": ErrorOut, "description": _REASONS[c]} for c in sorted({*codes, 422})}


_BINARY = {"schema": {"type": "string", "format": "binary"}}
ZIP_BODY: dict[str, Any] = {
    "requestBody": {
        "required": True,
        "description": (
            "the zip archive, either as the raw body (Content-Type application/zip or "
            "application/octet-stream) or as multipart/form-data with the archive in a part named 'file'"
        ),
        "content": {
            "application/zip": _BINARY,
            "application/octet-stream": _BINARY,
            "multipart/form-data": {
                "schema": {
                    "type": "object",
                    "properties": {"file": {"type": "string", "format": "binary"}},
                    "required": ["file"],
                }
            },
        },
    }
}
JSON_BODY: dict[str, Any] = {
    "requestBody": {
        "required": True,
        "description": 'session.json (formats.md) with "frames": [] (at most FLAPSCOPE_MAX_JSON_BYTES)',
        "content": {"application/json": {"schema": {"type": "object", "additionalProperties": True}}},
    }
}
PAIR_BODY: dict[str, Any] = {
    "requestBody": {
        "required": True,
        "description": "the pair as multipart/form-data: parts 'left' and 'right', each a PNG or TIFF image",
        "content": {
            "multipart/form-data": {
                "schema": {
                    "type": "object",
                    "properties": {
                        "left": {"type": "string", "format": "binary"},
                        "right": {"type": "string", "format": "binary"},
                    },
                    "required": ["left", "right"],
                }
            }
        },
    }
}


def zip_upload(request: Request, platform: Platform) -> AbstractAsyncContextManager[SpooledZip]:
    """The zip of an upload, raw or multipart, spooled to disk as it arrives up to the upload
    limit; removed when the block ends."""
    s = platform.settings
    return spooled_zip(request, s.resolved_spool_dir, s.max_upload_bytes)


async def read_json(request: Request, platform: Platform, what: str) -> Any:
    """A JSON body, refused past FLAPSCOPE_MAX_JSON_BYTES (before it is parsed)."""
    limit = platform.settings.max_json_bytes
    chunks: list[bytes] = []

    def keep(data: bytes) -> None:
        chunks.append(data)

    if media_type(request) not in ("application/json", ""):
        raise UnsupportedMediaType(f"send {what} as application/json")
    await receive_body(request, limit, what, "FLAPSCOPE_MAX_JSON_BYTES", keep)
    try:
        return json.loads(b"".join(chunks))
    except ValueError as exc:
        raise InvalidContent(f"{what} is not valid JSON: {exc}") from exc


async def in_transaction(platform: Platform, work: Callable[[DB], T], *, read_only: bool = False) -> T:
    """Run ``work`` in one transaction, in a thread (it may decode images or touch storage)."""

    def run() -> T:
        with platform.database.transaction(read_only=read_only) as db:
            return work(db)

    return await run_in_threadpool(run)


def _attachment(filename: str) -> dict[str, str]:
    # The name is made of [A-Za-z0-9._-] only (backend.services.kinds.safe_name): no quoting needed.
    return {"Content-Disposition": f'attachment; filename="{filename}"'}


def csv_response(text: str, filename: str) -> Response:
    return Response(text, media_type="text/csv; charset=utf-8", headers=_attachment(filename))


_DISPOSITION = {
    "Content-Disposition": {
        "description": 'attachment; filename="<campaign>_<session>_<kind>.csv" (a campaign\'s kind: '
        "<campaign>_<kind>.csv; an export: <campaign>_<session>.zip or <campaign>.zip), "
        "every character outside A-Z a-z 0-9 . _ - made _",
        "schema": {"type": "string"},
    }
}
CSV_RESPONSE: dict[int | str, dict[str, Any]] = {
    200: {
        "content": {"text/csv": {"schema": {"type": "string"}}},
        "description": "CSV with a header row (docs/results.md: the columns of each kind)",
        "headers": _DISPOSITION,
    }
}
ZIP_RESPONSE: dict[int | str, dict[str, Any]] = {
    200: {
        "content": {"application/zip": {"schema": {"type": "string", "format": "binary"}}},
        "description": "a zip of every CSV, and README.md with each file's columns",
        "headers": _DISPOSITION,
    }
}
SPOOL_IN_MEMORY_BYTES = 16 * 2**20


def zip_response(platform: Platform, write: Callable[[DB, IO[bytes]], str]) -> StreamingResponse:
    """A zip made by ``write(db, target)`` (which returns its file name), streamed from a spooled
    file: in memory up to SPOOL_IN_MEMORY_BYTES, on disk beyond, each CSV built one at a time."""
    spool = tempfile.SpooledTemporaryFile(max_size=SPOOL_IN_MEMORY_BYTES)  # noqa: SIM115
    try:
        with platform.database.transaction(read_only=True) as db:
            filename = write(db, spool)
        spool.seek(0)
    except BaseException:
        spool.close()
        raise

    def chunks() -> Iterator[bytes]:
        try:
            while block := spool.read(1 << 16):
                yield block
        finally:
            spool.close()

    return StreamingResponse(chunks(), media_type="application/zip", headers=_attachment(filename))


def join_ids(values: Sequence[str]) -> list[str]:
    return [v for item in values for v in item.split(",") if v.strip()]
