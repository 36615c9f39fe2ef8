"""Sessions: state and status, streamed frames, close, reprocess, delete, and every result."""

from __future__ import annotations

import json
from typing import Annotated, Any

from fastapi import APIRouter, Path, Query, Request, Response, status

from backend.api.common import (
    CSV_RESPONSE,
    PAIR_BODY,
    ZIP_RESPONSE,
    CampaignFilter,
    LabelFilter,
    PageDep,
    RoleFilter,
    SessionId,
    SessionStatusFilter,
    WholeOrPageDep,
    csv_response,
    errors,
    in_transaction,
    listed,
    total_header,
    zip_response,
)
from backend.deps import Platform, PlatformDep, QueueReady, ReadToken, WriteToken
from backend.errors import BadUpload, InvalidContent, NotFound, UnsupportedMediaType
from backend.readshare import etag_matches
from backend.result_schemas import (
    FlapFullRow,
    HubFrameOut,
    LeadLagOut,
    ModeSetOut,
    PaperFitRow,
    PointsOut,
    SeriesRow,
    SessionKind,
    SessionSummaryOut,
    SpectrumRow,
    TimeLawsOut,
    TorsionOut,
)
from backend.schemas import (
    FlapRow,
    FrameAccepted,
    FrameOut,
    JobRef,
    LiveOut,
    MeasurementsAccepted,
    SessionOut,
    SessionPage,
)
from backend.services import kinds, live, manage, results, streaming
from backend.spool import media_type, multipart_in_memory, receive_body
from backend.states import FrameStatus

router = APIRouter(prefix="/api/v1/sessions", tags=["sessions"])


@router.get(
    "",
    response_model=SessionPage,
    responses=errors(401),
    summary="Sessions of any campaigns, filtered and paged: {items, total, limit, offset}, oldest first",
)
def list_sessions(
    platform: PlatformDep,
    _token: ReadToken,
    page: PageDep,
    campaign: CampaignFilter = None,
    label: LabelFilter = None,
    status: SessionStatusFilter = None,
    role: RoleFilter = None,
) -> SessionPage:
    with platform.database.transaction(read_only=True) as db:
        return results.find_sessions(
            db, page, campaign_id=campaign, label=label, statuses=status or (), role=role
        )


@router.get("/{session_id}", response_model=SessionOut, responses=errors(401, 404), summary="One session")
def get_session(session_id: SessionId, platform: PlatformDep, _token: ReadToken) -> SessionOut:
    with platform.database.transaction(read_only=True) as db:
        return results.session_out(db, results.get_session(db, session_id))


@router.delete(
    "/{session_id}",
    status_code=status.HTTP_204_NO_CONTENT,
    responses=errors(401, 404),
    summary="Delete a session, its results and its stored images",
)
def delete_session(session_id: SessionId, platform: PlatformDep, _token: WriteToken) -> Response:
    with platform.database.transaction() as db:
        manage.delete_session(db, platform.storage, session_id)
    return Response(status_code=status.HTTP_204_NO_CONTENT)


@router.put(
    "/{session_id}/frames/{revolution}/{azimuth_index}",
    status_code=status.HTTP_202_ACCEPTED,
    response_model=FrameAccepted,
    responses=errors(400, 401, 404, 409, 413, 415, 422, 503),
    openapi_extra=PAIR_BODY,
    dependencies=[QueueReady],
    summary="One frame pair of a streamed session, as the rig takes it (a repeat replaces it)",
)
async def put_frame(
    session_id: SessionId,
    revolution: Annotated[int, Path(ge=0, description="revolution number, from 0")],
    azimuth_index: Annotated[int, Path(ge=0, description="azimuth index, 0 to azimuths_per_rev - 1")],
    request: Request,
    platform: PlatformDep,
    _token: WriteToken,
    time_s: Annotated[
        float | None, Query(allow_inf_nan=False, description="when the pair was taken, s")
    ] = None,
) -> FrameAccepted:
    limit = platform.settings.max_frame_bytes
    if media_type(request) != "multipart/form-data":
        raise UnsupportedMediaType("send the pair as multipart/form-data with parts 'left' and 'right'")
    parts = await multipart_in_memory(
        request, ("left", "right"), limit, "the frame pair", "FLAPSCOPE_MAX_FRAME_BYTES"
    )
    missing = [p for p in ("left", "right") if p not in parts]
    if missing:
        raise BadUpload(f"the multipart body lacks the part(s) {', '.join(repr(m) for m in missing)}")
    # Decoded first in a read-only transaction (no write lock), then kept in a short write one.
    await in_transaction(
        platform,
        lambda db: streaming.check_frame(
            db, platform.settings, session_id, revolution, azimuth_index, parts["left"], parts["right"]
        ),
        read_only=True,
    )
    accepted = await in_transaction(
        platform,
        lambda db: streaming.put_frame(
            db,
            platform.storage,
            platform.settings,
            session_id,
            revolution,
            azimuth_index,
            parts["left"],
            parts["right"],
            time_s=time_s,
            pair_checked=True,
        ),
    )
    return FrameAccepted(
        session_id=accepted.session_id,
        revolution=accepted.revolution,
        azimuth_index=accepted.azimuth_index,
        replaced=accepted.replaced,
        status=accepted.status,
    )


INT32_MAX = 2**31 - 1  # the database's integers: a larger number is a 422, not a query that fails

MEASUREMENTS_BODY: dict[str, Any] = {
    "requestBody": {
        "required": True,
        "description": (
            'a batch of measured pairs (docs/platform.md, "Live streams"): {frames: [{revolution, '
            "azimuth_index, time_s?, points | error, crops?}], scene?}; at most FLAPSCOPE_MAX_MEASUREMENTS "
            "pairs and FLAPSCOPE_MAX_MEASUREMENTS_BYTES bytes"
        ),
        "content": {"application/json": {"schema": {"type": "object", "additionalProperties": True}}},
    }
}


@router.post(
    "/{session_id}/measurements",
    status_code=status.HTTP_202_ACCEPTED,
    response_model=MeasurementsAccepted,
    responses=errors(400, 401, 404, 409, 413, 415, 422, 503),
    openapi_extra=MEASUREMENTS_BODY,
    dependencies=[QueueReady],
    summary="Pairs of a streamed session measured by the stream client (a pair sent again replaces its slot)",
)
async def post_measurements(
    session_id: SessionId, request: Request, platform: PlatformDep, _token: WriteToken
) -> MeasurementsAccepted:
    if media_type(request) not in ("application/json", ""):
        raise UnsupportedMediaType("send the measurements as application/json")
    chunks: list[bytes] = []
    await receive_body(
        request,
        platform.settings.max_measurements_bytes,
        "the measurements",
        "FLAPSCOPE_MAX_MEASUREMENTS_BYTES",
        chunks.append,
    )
    try:
        body = json.loads(b"".join(chunks))
    except (ValueError, RecursionError) as exc:
        raise InvalidContent(f"the measurements are not valid JSON: {exc}") from None
    accepted = await in_transaction(
        platform,
        lambda db: live.post_measurements(db, platform.storage, platform.settings, session_id, body),
    )
    return MeasurementsAccepted(
        session_id=accepted.session_id,
        accepted=accepted.accepted,
        replaced=accepted.replaced,
        unchanged=accepted.unchanged,
        complete=accepted.complete,
    )


@router.get(
    "/{session_id}/frames/{revolution}/{azimuth_index}/crops",
    response_model=list[dict[str, Any]],
    responses=errors(401, 404, 422),
    summary="The audit crops kept of one measured pair: side, x, y, width, height, sha256",
)
def list_crops(
    session_id: SessionId,
    revolution: Annotated[int, Path(ge=0, le=INT32_MAX, description="revolution number, from 0")],
    azimuth_index: Annotated[int, Path(ge=0, le=INT32_MAX, description="azimuth index")],
    platform: PlatformDep,
    _token: ReadToken,
) -> Any:
    with platform.database.transaction(read_only=True) as db:
        crops = live.crops_of(db, session_id, revolution, azimuth_index)
    return [{k: v for k, v in c.items() if k != "key"} for c in crops]


@router.get(
    "/{session_id}/frames/{revolution}/{azimuth_index}/crops/{index}",
    responses={200: {"content": {"image/png": {}}, "description": "the crop, PNG"}, **errors(401, 404, 422)},
    response_class=Response,
    summary="One audit crop of a measured pair, PNG as sent",
)
def get_crop(
    session_id: SessionId,
    revolution: Annotated[int, Path(ge=0, le=INT32_MAX, description="revolution number, from 0")],
    azimuth_index: Annotated[int, Path(ge=0, le=INT32_MAX, description="azimuth index")],
    index: Annotated[int, Path(ge=0, le=INT32_MAX, description="the crop's place in the list, from 0")],
    platform: PlatformDep,
    _token: ReadToken,
) -> Response:
    with platform.database.transaction(read_only=True) as db:
        crops = live.crops_of(db, session_id, revolution, azimuth_index)
    if index >= len(crops):
        raise NotFound(
            f"the pair at revolution {revolution}, azimuth {azimuth_index} has {len(crops)} crop(s); no crop {index}"
        )
    crop = crops[index]
    return Response(platform.storage.get(crop["key"], sha=crop["sha256"]), media_type="image/png")


@router.get(
    "/{session_id}/live",
    response_model=LiveOut,
    responses={
        304: {"description": "nothing changed since the ETag sent in If-None-Match"},
        **errors(401, 404, 409, 422),
    },
    summary="The streamed session's last revolutions, each fitted alone: tip flap, cone, tip-path-plane tilt",
)
def get_live(
    session_id: SessionId,
    request: Request,
    response: Response,
    platform: PlatformDep,
    _token: ReadToken,
    since: Annotated[
        int,
        Query(ge=0, le=INT32_MAX, description="only fits newer than this cursor (the last answer's cursor)"),
    ] = 0,
    revolutions: Annotated[
        int | None,
        Query(ge=1, description="at most this many revolutions, the last (default and cap: settings)"),
    ] = None,
) -> Any:
    limit = platform.settings.live_revolutions
    if revolutions is not None and revolutions > limit:
        raise InvalidContent(
            f"revolutions {revolutions}: at most {limit} (FLAPSCOPE_LIVE_REVOLUTIONS) may be asked for"
        )
    with platform.database.transaction(read_only=True) as db:
        tag = live.live_tag(db, session_id)
        if etag_matches(request.headers.get("if-none-match", ""), tag):
            return Response(status_code=status.HTTP_304_NOT_MODIFIED, headers={"ETag": tag})
        view = live.live_view(db, session_id, since=since, limit=revolutions or limit)
    response.headers["ETag"] = tag
    response.headers["Cache-Control"] = "no-cache"
    return view


@router.post(
    "/{session_id}/close",
    status_code=status.HTTP_202_ACCEPTED,
    response_model=JobRef,
    responses=errors(401, 404, 409, 503),
    dependencies=[QueueReady],
    summary="No more frames: finish a streamed session",
)
def close_session(session_id: SessionId, platform: PlatformDep, _token: WriteToken) -> JobRef:
    with platform.database.transaction() as db:
        return JobRef(job_id=streaming.close_stream(db, session_id).id)


@router.post(
    "/{session_id}/reprocess",
    status_code=status.HTTP_202_ACCEPTED,
    response_model=JobRef,
    responses=errors(401, 404, 409, 503),
    dependencies=[QueueReady],
    summary="Measure and fit the session again from its stored images",
)
def reprocess_session(session_id: SessionId, platform: PlatformDep, _token: WriteToken) -> JobRef:
    with platform.database.transaction() as db:
        return JobRef(job_id=manage.reprocess_session(db, session_id).id)


@router.get(
    "/{session_id}/frames",
    response_model=list[FrameOut],
    responses={**listed("the frames, in revolution and azimuth order"), **errors(401, 404)},
    summary="The session's frames: status, error, points found, checksums (every one, or a page with ?limit=)",
)
def list_frames(
    session_id: SessionId,
    platform: PlatformDep,
    _token: ReadToken,
    response: Response,
    page: WholeOrPageDep,
    status: Annotated[
        list[FrameStatus] | None,
        Query(description="only the frames of this status; repeat it for any of several"),
    ] = None,
) -> list[FrameOut]:
    with platform.database.transaction(read_only=True) as db:
        frames, total = results.frames(db, session_id, page, statuses=status or ())
    total_header(response, total)
    return frames


@router.get(
    "/{session_id}/flap",
    response_model=list[FlapRow],
    responses=errors(401, 404),
    summary="The flap table: rows as in formats.md flap.csv",
)
def get_flap(session_id: SessionId, platform: PlatformDep, _token: ReadToken) -> Any:
    with platform.database.transaction(read_only=True) as db:
        return kinds.session_json(db, session_id, "flap")


@router.get(
    "/{session_id}/flap.csv",
    response_class=Response,
    responses={**CSV_RESPONSE, **errors(401, 404, 409)},
    summary="The flap table as CSV: exactly formats.md's columns",
)
def get_flap_csv(session_id: SessionId, platform: PlatformDep, _token: ReadToken) -> Response:
    return _csv(platform, session_id, "flap")


def _json(platform: Platform, session_id: str, kind: str) -> Any:
    with platform.database.transaction(read_only=True) as db:
        return kinds.session_json(db, session_id, kind)


def _csv(platform: Platform, session_id: str, kind: str) -> Response:
    with platform.database.transaction(read_only=True) as db:
        text, filename = kinds.session_csv(db, session_id, kind)
    return csv_response(text, filename)


_RESULT_ERRORS = errors(401, 404, 409)


@router.get(
    "/{session_id}/flap_full",
    response_model=list[FlapFullRow],
    responses=_RESULT_ERRORS,
    summary="flap_full: the flap table's rows with the mean flap's standard errors",
)
def get_flap_full(session_id: SessionId, platform: PlatformDep, _token: ReadToken) -> Any:
    return _json(platform, session_id, "flap_full")


@router.get(
    "/{session_id}/points",
    response_model=PointsOut,
    responses=_RESULT_ERRORS,
    summary="points: every labelled 3D point in the hub and rig frames (MeasuredPoints.to_dict())",
)
def get_points(session_id: SessionId, platform: PlatformDep, _token: ReadToken) -> Any:
    return _json(platform, session_id, "points")


@router.get(
    "/{session_id}/modes",
    response_model=ModeSetOut,
    responses=_RESULT_ERRORS,
    summary="modes: the flap mode fit of each azimuth, and the azimuths without one (ModeSet.to_dict())",
)
def get_modes(session_id: SessionId, platform: PlatformDep, _token: ReadToken) -> Any:
    return _json(platform, session_id, "modes")


@router.get(
    "/{session_id}/laws",
    response_model=TimeLawsOut,
    responses=_RESULT_ERRORS,
    summary="laws: each marker's time law, series, spectrum and the paper's fit (laws.json)",
)
def get_laws(session_id: SessionId, platform: PlatformDep, _token: ReadToken) -> Any:
    return _json(platform, session_id, "laws")


@router.get(
    "/{session_id}/spectrum",
    response_model=list[SpectrumRow],
    responses=_RESULT_ERRORS,
    summary="spectrum: one row per marker and FFT bin (spectrum.csv's rows)",
)
def get_spectrum(session_id: SessionId, platform: PlatformDep, _token: ReadToken) -> Any:
    return _json(platform, session_id, "spectrum")


@router.get(
    "/{session_id}/spectra",
    response_model=list[SpectrumRow],
    responses=_RESULT_ERRORS,
    summary="spectra: the spectrum's former route, kept working: the same as /spectrum",
)
def get_spectra(session_id: SessionId, platform: PlatformDep, _token: ReadToken) -> Any:
    return _json(platform, session_id, "spectrum")


@router.get(
    "/{session_id}/paper_fit",
    response_model=list[PaperFitRow],
    responses=_RESULT_ERRORS,
    summary="paper_fit: one row per marker and term of the paper's free-frequency fit",
)
def get_paper_fit(session_id: SessionId, platform: PlatformDep, _token: ReadToken) -> Any:
    return _json(platform, session_id, "paper_fit")


@router.get(
    "/{session_id}/series",
    response_model=list[SeriesRow],
    responses=_RESULT_ERRORS,
    summary="series: one row per marker and sample of its series of whole revolutions",
)
def get_series(session_id: SessionId, platform: PlatformDep, _token: ReadToken) -> Any:
    return _json(platform, session_id, "series")


@router.get(
    "/{session_id}/leadlag",
    response_model=LeadLagOut,
    responses=_RESULT_ERRORS,
    summary="leadlag: the blade's lead-lag angle per azimuth and per frame (LeadLagTable.to_dict())",
)
def get_leadlag(session_id: SessionId, platform: PlatformDep, _token: ReadToken) -> Any:
    return _json(platform, session_id, "leadlag")


@router.get(
    "/{session_id}/torsion",
    response_model=TorsionOut,
    responses=_RESULT_ERRORS,
    summary="torsion: elastic twist per station and azimuth, its laws and span fits (TorsionTable.to_dict()); "
    "409 for a layout without torsion stations",
)
def get_torsion(session_id: SessionId, platform: PlatformDep, _token: ReadToken) -> Any:
    return _json(platform, session_id, "torsion")


@router.get(
    "/{session_id}/hub_residuals",
    response_model=HubFrameOut,
    responses=_RESULT_ERRORS,
    summary="hub_residuals: the reference session's hub frame and its markers' residuals (hub_frame.json)",
)
def get_hub_residuals(session_id: SessionId, platform: PlatformDep, _token: ReadToken) -> Any:
    return _json(platform, session_id, "hub_residuals")


@router.get(
    "/{session_id}/summary",
    response_model=SessionSummaryOut,
    responses=_RESULT_ERRORS,
    summary="summary: the session's entry of summary.json: its state, frames, figures, warnings or error",
)
def get_summary(session_id: SessionId, platform: PlatformDep, _token: ReadToken) -> Any:
    return _json(platform, session_id, "summary")


@router.get(
    "/{session_id}/export.zip",
    response_class=Response,
    responses={**ZIP_RESPONSE, **_RESULT_ERRORS},
    summary="Every CSV of the session in one zip (under <session>/), with a README of their columns",
)
def export_session(session_id: SessionId, platform: PlatformDep, _token: ReadToken) -> Response:
    return zip_response(platform, lambda db, target: kinds.export_session(db, session_id, target))


@router.get(
    "/{session_id}/{kind}.csv",
    response_class=Response,
    responses={**CSV_RESPONSE, **_RESULT_ERRORS},
    summary="A result kind of the session as CSV, the bytes `flapscope process` writes for it",
)
def get_kind_csv(
    session_id: SessionId,
    kind: Annotated[SessionKind, Path(description="the result kind (docs/results.md)")],
    platform: PlatformDep,
    _token: ReadToken,
) -> Response:
    return _csv(platform, session_id, kind.value)
