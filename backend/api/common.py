"""Shared pieces of the routers: documented error responses, upload bodies, CSV responses."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Annotated, Any, TypeVar

from fastapi import Path, Request
from fastapi.responses import Response
from sqlalchemy.orm import Session as DB
from starlette.concurrency import run_in_threadpool

from backend.deps import Platform
from backend.schemas import ErrorOut
from backend.uploads import read_limited, zip_from_body

T = TypeVar("T")

ID_PATTERN = "^[0-9a-f]{32}$"
CampaignId = Annotated[str, Path(pattern=ID_PATTERN, description="a campaign id (32 hex digits)")]
SessionId = Annotated[str, Path(pattern=ID_PATTERN, description="a session id (32 hex digits)")]
JobId = Annotated[str, Path(pattern=ID_PATTERN, description="a job id (32 hex digits)")]

_REASONS = {
    400: "the body is not what this route takes (not a zip, unsafe entries, ...)",
    401: "missing or unknown API token",
    404: "no such resource",
    409: "the request does not fit the resource's current state",
    413: "the body is larger than the configured limit",
    415: "unsupported Content-Type",
    422: "invalid parameters, or content that fails the interchange formats or their checks",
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


async def zip_upload(request: Request, platform: Platform) -> bytes:
    """The zip of an upload, raw or multipart, read into memory up to the upload limit."""
    limit = platform.settings.max_upload_bytes
    body = await read_limited(request.stream(), limit, "the upload", setting="FLAPSCOPE_MAX_UPLOAD_BYTES")
    return zip_from_body(body, request.headers.get("content-type", ""), limit)


async def in_transaction(platform: Platform, work: Callable[[DB], T], *, read_only: bool = False) -> T:
    """Run ``work`` in one transaction, in a thread (it may decode images or touch storage)."""

    def run() -> T:
        with platform.database.transaction(read_only=read_only) as db:
            return work(db)

    return await run_in_threadpool(run)


def csv_response(text: str, filename: str) -> Response:
    return Response(
        text,
        media_type="text/csv; charset=utf-8",
        headers={"Content-Disposition": f'attachment; filename="{filename}"'},
    )


CSV_RESPONSE: dict[int | str, dict[str, Any]] = {
    200: {"content": {"text/csv": {"schema": {"type": "string"}}}, "description": "CSV with a header row"}
}


def join_ids(values: Sequence[str]) -> list[str]:
    return [v for item in values for v in item.split(",") if v.strip()]
