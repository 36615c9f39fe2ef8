"""Sessions: state and status, streamed frames, close, reprocess, delete, and every result."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Path, Query, Request, Response, status

from backend.api.common import (
    CSV_RESPONSE,
    PAIR_BODY,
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
)
from backend.deps import PlatformDep, ReadToken, WriteToken
from backend.errors import BadUpload, UnsupportedMediaType
from backend.repository import FLAP_FIELDS, POINT_FIELDS
from backend.schemas import FlapRow, FrameAccepted, FrameOut, JobRef, PointRow, SessionOut, SessionPage
from backend.services import manage, results, streaming
from backend.states import FrameStatus
from backend.uploads import multipart_parts, read_limited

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
    responses=errors(400, 401, 404, 409, 413, 415, 422),
    openapi_extra=PAIR_BODY,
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
    content_type = request.headers.get("content-type", "")
    if content_type.split(";", 1)[0].strip().lower() != "multipart/form-data":
        raise UnsupportedMediaType("send the pair as multipart/form-data with parts 'left' and 'right'")
    body = await read_limited(request.stream(), limit, "the frame pair", setting="FLAPSCOPE_MAX_FRAME_BYTES")
    parts = multipart_parts(body, content_type, limit)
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


@router.post(
    "/{session_id}/close",
    status_code=status.HTTP_202_ACCEPTED,
    response_model=JobRef,
    responses=errors(401, 404, 409),
    summary="No more frames: finish a streamed session",
)
def close_session(session_id: SessionId, platform: PlatformDep, _token: WriteToken) -> JobRef:
    with platform.database.transaction() as db:
        return JobRef(job_id=streaming.close_stream(db, session_id).id)


@router.post(
    "/{session_id}/reprocess",
    status_code=status.HTTP_202_ACCEPTED,
    response_model=JobRef,
    responses=errors(401, 404, 409),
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
def get_flap(session_id: SessionId, platform: PlatformDep, _token: ReadToken) -> list[dict[str, Any]]:
    with platform.database.transaction(read_only=True) as db:
        return results.flap(db, session_id)


@router.get(
    "/{session_id}/flap.csv",
    response_class=Response,
    responses={**CSV_RESPONSE, **errors(401, 404)},
    summary="The flap table as CSV: exactly formats.md's columns",
)
def get_flap_csv(session_id: SessionId, platform: PlatformDep, _token: ReadToken) -> Response:
    with platform.database.transaction(read_only=True) as db:
        rows = results.flap(db, session_id)
    return csv_response(results.to_csv(rows, FLAP_FIELDS), "flap.csv")


@router.get(
    "/{session_id}/points",
    response_model=list[PointRow],
    responses=errors(401, 404),
    summary="Marker points in the hub frame (mm), per revolution, azimuth and marker",
)
def get_points(session_id: SessionId, platform: PlatformDep, _token: ReadToken) -> list[dict[str, Any]]:
    with platform.database.transaction(read_only=True) as db:
        return results.points(db, session_id)


@router.get(
    "/{session_id}/points.csv",
    response_class=Response,
    responses={**CSV_RESPONSE, **errors(401, 404)},
    summary="Marker points in the hub frame as CSV",
)
def get_points_csv(session_id: SessionId, platform: PlatformDep, _token: ReadToken) -> Response:
    with platform.database.transaction(read_only=True) as db:
        rows = results.points(db, session_id)
    return csv_response(results.to_csv(rows, POINT_FIELDS), "points.csv")


# Fits: JSON as stored, CSV flattened (lists of objects one row each).
# (summary, the list exploded into rows in CSV, top-level keys left out of the CSV)
_FITS: dict[str, tuple[str, str | None, tuple[str, ...]]] = {
    "modes": ("Flap mode per azimuth: polynomial in r through the hinge, its coefficients and RMS", None, ()),
    "laws": (
        "Time law per marker: harmonics (amplitude, phase, standard error), series, spectrum, the paper's fit",
        "harmonic_fit.harmonics",
        ("series", "spectrum", "paper_fit"),
    ),
    "leadlag": ("Lead-lag angle per azimuth", None, ()),
    "spectra": ("FFT amplitude spectrum of each marker's flap over the revolutions", "spectrum", ()),
    "summary": ("Counts and figures of the session's processing", None, ()),
}


def _fit_routes(kind: str, summary: str, explode: str | None, drop: tuple[str, ...]) -> None:
    def get_json(session_id: SessionId, platform: PlatformDep, _token: ReadToken) -> Any:
        with platform.database.transaction(read_only=True) as db:
            return results.spectra(db, session_id) if kind == "spectra" else results.fit(db, session_id, kind)

    def get_csv(session_id: SessionId, platform: PlatformDep, _token: ReadToken) -> Response:
        with platform.database.transaction(read_only=True) as db:
            data = results.spectra(db, session_id) if kind == "spectra" else results.fit(db, session_id, kind)
        return csv_response(results.to_csv(results.tabulate(data, explode, drop)), f"{kind}.csv")

    router.add_api_route(
        f"/{{session_id}}/{kind}",
        get_json,
        methods=["GET"],
        response_model=Any,
        responses=errors(401, 404, 409),
        summary=summary + " (JSON)",
        name=f"get_{kind}",
    )
    router.add_api_route(
        f"/{{session_id}}/{kind}.csv",
        get_csv,
        methods=["GET"],
        response_class=Response,
        responses={**CSV_RESPONSE, **errors(401, 404, 409)},
        summary=summary + " (CSV)",
        name=f"get_{kind}_csv",
    )


for _kind, (_summary, _explode, _drop) in _FITS.items():
    _fit_routes(_kind, _summary, _explode, _drop)
