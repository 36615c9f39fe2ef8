"""Resumable uploads (S3-style multipart): create, PUT parts with their SHA-256, complete.

The archive a campaign's or a session's ordinary upload route takes, sent in parts that
survive a dropped connection; completing it runs the same checks and gives the same answer.
See :mod:`backend.services.resumable` and docs/platform.md, Resumable uploads.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from fastapi import APIRouter, Header, Path, Request, Response, status
from fastapi.responses import JSONResponse
from pydantic import BaseModel, Field
from starlette.concurrency import run_in_threadpool

from backend.api.common import ID_PATTERN, errors, in_transaction
from backend.deps import PlatformDep, WriteToken
from backend.schemas import CampaignCreated, SessionCreated
from backend.services import ingest, resumable

router = APIRouter(prefix="/api/v1/uploads", tags=["uploads"])

UploadId = Annotated[str, Path(pattern=ID_PATTERN, description="an upload id (32 hex digits)")]


class UploadCreate(BaseModel):
    kind: Literal["campaign", "session"] = Field(
        description="'campaign': a campaign's zip (POST /api/v1/campaigns takes); 'session': one "
        "session's zip for campaign_id (POST /api/v1/campaigns/{id}/sessions takes)"
    )
    campaign_id: str | None = Field(default=None, pattern=ID_PATTERN, description="the session's campaign")
    size: int = Field(ge=1, description="the archive's size in bytes")
    sha256: str = Field(pattern="^[0-9a-fA-F]{64}$", description="the archive's SHA-256, hex")


class PartOut(BaseModel):
    number: int = Field(description="from 1")
    size: int
    sha256: str


class UploadOut(BaseModel):
    id: str | None = Field(description="the upload's id; null when the server holds the archive already")
    kind: Literal["campaign", "session"]
    campaign_id: str | None
    size: int
    sha256: str
    part_size: int | None = Field(description="bytes a part: every part has this size but the last")
    part_count: int | None
    parts: list[PartOut] = Field(description="the parts received whole and checked")
    held: dict[str, Any] | None = Field(
        description="what already holds an archive of this SHA-256 (the campaign, or the session with "
        "its latest job_id), as the ordinary upload route answers: nothing is to be sent"
    )


def _out(platform: Any, upload: resumable.Upload) -> UploadOut:
    got = resumable.parts(platform.storage, upload)
    return UploadOut(
        id=upload.id,
        kind=upload.kind,
        campaign_id=upload.campaign_id,
        size=upload.size,
        sha256=upload.sha256,
        part_size=upload.part_size,
        part_count=upload.part_count,
        parts=[PartOut(number=p.number, size=p.size, sha256=p.sha256) for p in got],
        held=None,
    )


@router.post(
    "",
    status_code=status.HTTP_201_CREATED,
    response_model=UploadOut,
    responses={
        200: {"model": UploadOut, "description": "the server holds this archive already (`held`)"},
        **errors(401, 404, 413, 422),
    },
    summary="Start (or find again) the resumable upload of a campaign's or a session's zip",
    description=(
        "The same kind, campaign, size and sha256 always name the same upload: after an interruption "
        "this answers it with the parts it has, and the client sends the rest. An archive the server "
        "holds already (by its SHA-256) is not sent again: 200 with `held`."
    ),
)
def create_upload(body: UploadCreate, platform: PlatformDep, _token: WriteToken) -> Any:
    with platform.database.transaction(read_only=True) as db:
        upload, held = resumable.create(
            db,
            platform.storage,
            platform.settings,
            kind=body.kind,
            campaign_id=body.campaign_id,
            size=body.size,
            sha256=body.sha256,
        )
    if upload is None:
        out = UploadOut(
            id=None,
            kind=body.kind,
            campaign_id=body.campaign_id,
            size=body.size,
            sha256=body.sha256.lower(),
            part_size=None,
            part_count=None,
            parts=[],
            held=held,
        )
        return JSONResponse(out.model_dump(), status_code=status.HTTP_200_OK)
    return _out(platform, upload)


@router.get(
    "/{upload_id}",
    response_model=UploadOut,
    responses=errors(401, 404),
    summary="An upload: its part size and the parts received (what to send to resume)",
)
def get_upload(upload_id: UploadId, platform: PlatformDep, _token: WriteToken) -> UploadOut:
    return _out(platform, resumable.get(platform.storage, upload_id))


@router.put(
    "/{upload_id}/parts/{number}",
    response_model=PartOut,
    responses=errors(400, 401, 404, 422),
    openapi_extra={
        "requestBody": {
            "required": True,
            "content": {"application/octet-stream": {"schema": {"type": "string", "format": "binary"}}},
        }
    },
    summary="One part of an upload: the body is its bytes, X-Part-SHA256 their SHA-256",
    description=(
        "Streamed to the storage as it arrives and kept only whole and matching its SHA-256 and size "
        "(part_size, the last part the rest). Sending a part again replaces it."
    ),
)
async def put_part(
    upload_id: UploadId,
    number: Annotated[int, Path(ge=1, le=resumable.MAX_PARTS, description="the part's number, from 1")],
    request: Request,
    platform: PlatformDep,
    _token: WriteToken,
    x_part_sha256: Annotated[str, Header(description="the part's SHA-256, hex")],
) -> PartOut:
    # Content-Length is HTTP's own (the server refuses a malformed one before any route runs),
    # not a parameter of this route's: read here, not declared in the OpenAPI schema.
    sent = request.headers.get("content-length", "")
    declared = int(sent) if sent.isdigit() else None
    part = await resumable.put_part(
        platform.storage, upload_id, number, x_part_sha256, request.stream(), declared=declared
    )
    return PartOut(number=part.number, size=part.size, sha256=part.sha256)


@router.post(
    "/{upload_id}/complete",
    status_code=status.HTTP_201_CREATED,
    response_model=CampaignCreated,
    responses={
        202: {"model": SessionCreated, "description": "a session's upload: the session, queued"},
        **errors(400, 401, 404, 409, 413, 422),
    },
    summary="Assemble the parts and keep the archive as its ordinary upload route would",
    description=(
        "The parts are assembled in order and checked against the upload's size and SHA-256, then "
        "the archive goes through the ordinary route's checks: 201 and the campaign (kind campaign), "
        "or 202 and the session (kind session), exactly as POST /api/v1/campaigns and POST "
        "/api/v1/campaigns/{id}/sessions answer; their refusals are its refusals. Either way the upload "
        "and its parts are removed: nothing is kept on refusal. 409 while parts are missing (nothing "
        "removed) or while it is being completed already."
    ),
)
async def complete_upload(upload_id: UploadId, platform: PlatformDep, _token: WriteToken) -> Any:
    upload, path = await run_in_threadpool(resumable.assemble, platform.storage, platform.settings, upload_id)
    try:
        if upload.kind == "campaign":
            created = await in_transaction(
                platform, lambda db: ingest.register_campaign(db, platform.storage, platform.settings, path)
            )
            return CampaignCreated(
                id=created.id,
                name=created.name,
                sessions=[SessionCreated(id=s.id, label=s.label, job_id=s.job_id) for s in created.sessions],
            )
        campaign_id = upload.campaign_id or ""
        await in_transaction(
            platform,
            lambda db: ingest.check_session_upload(db, platform.settings, campaign_id, path),
            read_only=True,
        )
        session = await in_transaction(
            platform,
            lambda db: ingest.register_session(
                db, platform.storage, platform.settings, campaign_id, path, images_checked=True
            ),
        )
        out = SessionCreated(id=session.id, label=session.label, job_id=session.job_id)
        return JSONResponse(out.model_dump(), status_code=status.HTTP_202_ACCEPTED)
    finally:
        await run_in_threadpool(resumable.finish, platform.storage, upload_id, path)


@router.delete(
    "/{upload_id}",
    status_code=status.HTTP_204_NO_CONTENT,
    responses=errors(401, 404),
    summary="Abort an upload: its parts are removed",
)
def abort_upload(upload_id: UploadId, platform: PlatformDep, _token: WriteToken) -> Response:
    resumable.abort(platform.storage, upload_id)
    return Response(status_code=status.HTTP_204_NO_CONTENT)
