"""Campaigns: upload, list, read, delete; sessions uploaded or opened as streams; cyclic deltas."""

from __future__ import annotations

from typing import Annotated, Any, Literal

from fastapi import APIRouter, Path, Query, Request, Response, status

from backend.api.common import (
    CSV_RESPONSE,
    JSON_BODY,
    NO_NUL,
    ZIP_BODY,
    ZIP_RESPONSE,
    CampaignId,
    LabelFilter,
    PageDep,
    RoleFilter,
    SessionStatusFilter,
    WholeOrPageDep,
    csv_response,
    errors,
    in_transaction,
    listed,
    read_json,
    total_header,
    zip_response,
    zip_upload,
)
from backend.cancel import watch_disconnect
from backend.deps import Platform, PlatformDep, QueueReady, ReadToken, WriteToken
from backend.result_schemas import (
    CampaignKind,
    CyclicFitRow,
    CyclicMarkerDeltaRow,
    CyclicMarkerFitRow,
    CyclicResultsOut,
    HubFrameOut,
    RunSummaryOut,
)
from backend.schemas import (
    CampaignCreated,
    CampaignOut,
    CampaignSummary,
    ErrorOut,
    SessionCreated,
    SessionPage,
    Stage1Out,
    StreamOpened,
)
from backend.services import ingest, kinds, live, manage, results, streaming

router = APIRouter(prefix="/api/v1/campaigns", tags=["campaigns"])


@router.post(
    "",
    status_code=status.HTTP_201_CREATED,
    response_model=CampaignCreated,
    responses=errors(400, 401, 413, 415, 422, 503),
    openapi_extra=ZIP_BODY,
    dependencies=[QueueReady],
    summary="Upload a campaign (a zip of a campaign folder; sessions/ optional)",
)
async def create_campaign(request: Request, platform: PlatformDep, _token: WriteToken) -> CampaignCreated:
    async with zip_upload(request, platform) as upload, watch_disconnect(request) as cancel:
        created = await in_transaction(
            platform,
            lambda db: ingest.register_campaign(
                db, platform.storage, platform.settings, upload.path, cancel=cancel
            ),
        )
    return CampaignCreated(
        id=created.id,
        name=created.name,
        sessions=[SessionCreated(id=s.id, label=s.label, job_id=s.job_id) for s in created.sessions],
    )


@router.get(
    "",
    response_model=list[CampaignSummary],
    responses={**listed("the campaigns, oldest first"), **errors(401)},
    summary="The campaigns (every one, or a page of them with ?limit=), oldest first",
    description=(
        "A plain list, as api.md has it: every matching campaign without `limit`, a page of at most "
        "`limit` from `offset` with it; `X-Total-Count` says how many match, whatever the page."
    ),
)
def list_campaigns(
    platform: PlatformDep,
    _token: ReadToken,
    response: Response,
    page: WholeOrPageDep,
    name: Annotated[
        str | None,
        Query(
            min_length=1,
            max_length=200,
            pattern=NO_NUL,
            description="only the campaigns of this name (exact)",
        ),
    ] = None,
) -> list[CampaignSummary]:
    with platform.database.transaction(read_only=True) as db:
        campaigns, total = results.list_campaigns(db, name=name, page=page)
    total_header(response, total)
    return campaigns


@router.get(
    "/{campaign_id}",
    response_model=CampaignOut,
    responses=errors(401, 404),
    summary="One campaign: its calibration and its sessions with their state and status",
)
def get_campaign(campaign_id: CampaignId, platform: PlatformDep, _token: ReadToken) -> CampaignOut:
    with platform.database.transaction(read_only=True) as db:
        return results.campaign_out(db, campaign_id)


@router.delete(
    "/{campaign_id}",
    status_code=status.HTTP_204_NO_CONTENT,
    responses=errors(401, 404),
    summary="Delete a campaign, its sessions, results and stored files",
)
def delete_campaign(campaign_id: CampaignId, platform: PlatformDep, _token: WriteToken) -> Response:
    with platform.database.transaction() as db:
        manage.delete_campaign(db, platform.storage, campaign_id)
    return Response(status_code=status.HTTP_204_NO_CONTENT)


@router.post(
    "/{campaign_id}/sessions",
    status_code=status.HTTP_202_ACCEPTED,
    response_model=SessionCreated,
    responses=errors(400, 401, 404, 409, 413, 415, 422, 503),
    openapi_extra=ZIP_BODY,
    dependencies=[QueueReady],
    summary="Upload one session bundle (session.json and its images, zipped)",
)
async def create_session(
    campaign_id: CampaignId, request: Request, platform: PlatformDep, _token: WriteToken
) -> SessionCreated:
    async with zip_upload(request, platform) as upload, watch_disconnect(request) as cancel:
        # Decoded first in a read-only transaction (no write lock), then kept in the write one.
        await in_transaction(
            platform,
            lambda db: ingest.check_session_upload(
                db, platform.settings, campaign_id, upload.path, cancel=cancel
            ),
            read_only=True,
        )
        created = await in_transaction(
            platform,
            lambda db: ingest.register_session(
                db,
                platform.storage,
                platform.settings,
                campaign_id,
                upload.path,
                images_checked=True,
                cancel=cancel,
            ),
        )
    return SessionCreated(id=created.id, label=created.label, job_id=created.job_id)


@router.get(
    "/{campaign_id}/sessions",
    response_model=SessionPage,
    responses=errors(401, 404),
    summary="A campaign's sessions, filtered and paged: {items, total, limit, offset}, oldest first",
)
def list_campaign_sessions(
    campaign_id: CampaignId,
    platform: PlatformDep,
    _token: ReadToken,
    page: PageDep,
    label: LabelFilter = None,
    status: SessionStatusFilter = None,
    role: RoleFilter = None,
) -> SessionPage:
    with platform.database.transaction(read_only=True) as db:
        return results.campaign_sessions(db, campaign_id, page, label=label, statuses=status or (), role=role)


@router.post(
    "/{campaign_id}/streams",
    status_code=status.HTTP_201_CREATED,
    response_model=StreamOpened,
    responses={
        **errors(400, 401, 404, 409, 422),
        409: {
            "model": ErrorOut,
            "description": (
                "the label or the reference role is taken, or the campaign's calibration is not solved: "
                "still pending (try again when it is solved) or failed (a stream cannot be measured)"
            ),
        },
        **errors(413, 415),
    },
    openapi_extra=JSON_BODY,
    summary="Open a session for streaming: a session.json whose frames is empty",
)
async def open_stream(
    campaign_id: CampaignId, request: Request, platform: PlatformDep, _token: WriteToken
) -> StreamOpened:
    session_json = await read_json(request, platform, "session.json")

    def work(db: Any) -> StreamOpened:
        session, _job = streaming.open_stream(db, platform.storage, campaign_id, session_json)
        return StreamOpened(id=session.id, label=session.label)

    return await in_transaction(platform, work)


@router.get(
    "/{campaign_id}/stage1",
    response_model=Stage1Out,
    responses={
        **errors(401, 404, 422),
        409: {
            "model": ErrorOut,
            "description": "the calibration is not solved, or (unless ?scene=optional) the scene is not "
            "measured yet: the client measures it from its first frames and sends it with them",
        },
    },
    summary="What a stream client needs for stage 1: the campaign, its solved calibration, the scene prior",
)
def get_stage1(
    campaign_id: CampaignId,
    platform: PlatformDep,
    _token: ReadToken,
    scene: Annotated[
        Literal["required", "optional"],
        Query(description="optional: answer with scene null rather than 409 while none is measured"),
    ] = "required",
) -> Any:
    with platform.database.transaction(read_only=True) as db:
        if scene == "optional":
            return live.stage1_parts(db, campaign_id)
        return live.stage1_context(db, campaign_id)


def _json(platform: Platform, campaign_id: str, kind: str) -> Any:
    with platform.database.transaction(read_only=True) as db:
        return kinds.campaign_json(db, campaign_id, kind)


_RESULT_ERRORS = errors(401, 404, 409)


@router.get(
    "/{campaign_id}/cyclic",
    response_model=CyclicResultsOut,
    responses=_RESULT_ERRORS,
    summary="cyclic: per cyclic session, its flap minus its 0-cyclic base's, and the sine fit (cyclic.json)",
)
def get_cyclic(campaign_id: CampaignId, platform: PlatformDep, _token: ReadToken) -> Any:
    return _json(platform, campaign_id, "cyclic")


@router.get(
    "/{campaign_id}/cyclic_fits",
    response_model=list[CyclicFitRow],
    responses=_RESULT_ERRORS,
    summary="cyclic_fits: one row per cyclic session, its fit at r/R or why it has none",
)
def get_cyclic_fits(campaign_id: CampaignId, platform: PlatformDep, _token: ReadToken) -> Any:
    return _json(platform, campaign_id, "cyclic_fits")


@router.get(
    "/{campaign_id}/cyclic_marker_fits",
    response_model=list[CyclicMarkerFitRow],
    responses=_RESULT_ERRORS,
    summary="cyclic_marker_fits: one row per cyclic session and marker, the fit of its own deltas",
)
def get_cyclic_marker_fits(campaign_id: CampaignId, platform: PlatformDep, _token: ReadToken) -> Any:
    return _json(platform, campaign_id, "cyclic_marker_fits")


@router.get(
    "/{campaign_id}/cyclic_marker_deltas",
    response_model=list[CyclicMarkerDeltaRow],
    responses=_RESULT_ERRORS,
    summary="cyclic_marker_deltas: one row per cyclic session, marker and azimuth",
)
def get_cyclic_marker_deltas(campaign_id: CampaignId, platform: PlatformDep, _token: ReadToken) -> Any:
    return _json(platform, campaign_id, "cyclic_marker_deltas")


@router.get(
    "/{campaign_id}/hub_residuals",
    response_model=HubFrameOut,
    responses=_RESULT_ERRORS,
    summary="hub_residuals: the hub frame from the campaign's reference session (hub_frame.json)",
)
def get_hub_residuals(campaign_id: CampaignId, platform: PlatformDep, _token: ReadToken) -> Any:
    return _json(platform, campaign_id, "hub_residuals")


@router.get(
    "/{campaign_id}/summary",
    response_model=RunSummaryOut,
    responses=_RESULT_ERRORS,
    summary="sessions: summary.json of the campaign, one entry a session (as CSV: sessions.csv)",
)
def get_run_summary(campaign_id: CampaignId, platform: PlatformDep, _token: ReadToken) -> Any:
    return _json(platform, campaign_id, "sessions")


@router.get(
    "/{campaign_id}/export.zip",
    response_class=Response,
    responses={**ZIP_RESPONSE, **_RESULT_ERRORS},
    summary="Every CSV of the campaign in one zip, laid out as `flapscope process`'s OUT_DIR, with a README",
)
def export_campaign(campaign_id: CampaignId, platform: PlatformDep, _token: ReadToken) -> Response:
    return zip_response(platform, lambda db, target: kinds.export_campaign(db, campaign_id, target))


@router.get(
    "/{campaign_id}/{kind}.csv",
    response_class=Response,
    responses={**CSV_RESPONSE, **_RESULT_ERRORS},
    summary="A result kind of the campaign as CSV, the bytes `flapscope process` writes for it",
)
def get_kind_csv(
    campaign_id: CampaignId,
    kind: Annotated[CampaignKind, Path(description="the result kind (docs/results.md)")],
    platform: PlatformDep,
    _token: ReadToken,
) -> Response:
    with platform.database.transaction(read_only=True) as db:
        text, filename = kinds.campaign_csv(db, campaign_id, kind.value)
    return csv_response(text, filename)
