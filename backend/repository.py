"""Every database query of the platform; the services call these and never write SQL.

Functions take an ORM session inside a transaction and never commit: the caller's unit of
work (:meth:`backend.db.Database.transaction`) does. ``lock_*`` functions take the row's
write lock (``SELECT ... FOR UPDATE`` on PostgreSQL; SQLite transactions are ``BEGIN
IMMEDIATE`` and hold the database's write lock already), so that decisions made on counts
read after them cannot race another worker's.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from datetime import datetime
from typing import Any, TypeVar

from sqlalchemy import Select, delete, distinct, func, insert, select, update
from sqlalchemy.orm import Session as DB

from backend.models import (
    ApiToken,
    Calibration,
    Campaign,
    CampaignResult,
    Fit,
    FlapRow,
    Frame,
    FramePoints,
    Job,
    Session,
    utcnow,
)
from backend.states import (
    FrameSource,
    FrameStatus,
    JobKind,
    JobStatus,
    ReasonCode,
    Role,
    SessionStatus,
    Stage,
)

T = TypeVar("T")

FLAP_FIELDS = (
    "azimuth_index",
    "azimuth_deg",
    "marker_id",
    "r_mm",
    "r_over_R",
    "flap_mm",
    "flap_std_mm",
    "n_used",
    "n_rejected",
    "flap_u_mm",
    "flap_u95_mm",
)


@dataclass(frozen=True)
class PageRequest:
    """Which part of a list to read: ``limit`` rows (``None``: all) from ``offset`` on."""

    limit: int | None
    offset: int = 0


EVERY = PageRequest(None)


def _page(db: DB, stmt: Select[*tuple[Any, ...]], page: PageRequest) -> tuple[list[Any], int]:
    """The rows of ``stmt`` (ordered) on ``page``, and how many rows it has in all."""
    total = int(db.scalar(select(func.count()).select_from(stmt.order_by(None).subquery())) or 0)
    paged = stmt.offset(page.offset) if page.offset else stmt
    if page.limit is not None:
        paged = paged.limit(page.limit)
    return list(db.execute(paged).all()), total


def add(db: DB, *rows: object) -> None:
    """Insert rows in the order given (parents first: the models declare no relationships)."""
    for row in rows:
        db.add(row)
        db.flush()


# Campaigns and calibrations ----------------------------------------------------------


def get_campaign(db: DB, campaign_id: str) -> Campaign | None:
    return db.get(Campaign, campaign_id)


def list_campaigns(
    db: DB, *, name: str | None = None, page: PageRequest = EVERY
) -> tuple[list[tuple[Campaign, int]], int]:
    """Campaigns (named ``name``, if given), oldest first, each with its session count; and how
    many there are in all."""
    counts = select(Session.campaign_id, func.count().label("n")).group_by(Session.campaign_id).subquery()
    stmt = (
        select(Campaign, func.coalesce(counts.c.n, 0))
        .outerjoin(counts, counts.c.campaign_id == Campaign.id)
        .order_by(Campaign.created_at, Campaign.id)
    )
    if name is not None:
        stmt = stmt.where(Campaign.name == name)
    rows, total = _page(db, stmt, page)
    return [(c, int(n)) for c, n in rows], total


def campaign_names(db: DB, campaign_ids: Iterable[str]) -> dict[str, str]:
    stmt = select(Campaign.id, Campaign.name).where(Campaign.id.in_(list(set(campaign_ids))))
    return {i: n for i, n in db.execute(stmt).all()}


def delete_campaign(db: DB, campaign_id: str) -> None:
    db.execute(delete(Campaign).where(Campaign.id == campaign_id))


def get_calibration(db: DB, campaign_id: str, *, lock: bool = False) -> Calibration | None:
    stmt = select(Calibration).where(Calibration.campaign_id == campaign_id)
    if lock:
        stmt = stmt.with_for_update()
    return db.scalars(stmt.execution_options(populate_existing=True)).first()


# Sessions and frames --------------------------------------------------------------


def get_session(db: DB, session_id: str, *, lock: bool = False) -> Session | None:
    return db.get(Session, session_id, with_for_update=lock, populate_existing=lock)


def list_sessions(db: DB, campaign_id: str) -> list[Session]:
    stmt = (
        select(Session).where(Session.campaign_id == campaign_id).order_by(Session.created_at, Session.label)
    )
    return list(db.scalars(stmt))


def find_sessions(
    db: DB,
    *,
    campaign_id: str | None = None,
    label: str | None = None,
    statuses: Sequence[SessionStatus] = (),
    role: Role | None = None,
    page: PageRequest = EVERY,
) -> tuple[list[Session], int]:
    """Sessions that match every filter given, oldest first; and how many match in all."""
    stmt = select(Session).order_by(Session.created_at, Session.label, Session.id)
    if campaign_id is not None:
        stmt = stmt.where(Session.campaign_id == campaign_id)
    if label is not None:
        stmt = stmt.where(Session.label == label)
    if statuses:
        stmt = stmt.where(Session.status.in_(list(statuses)))
    if role is not None:
        stmt = stmt.where(Session.role == role)
    rows, total = _page(db, stmt, page)
    return [r[0] for r in rows], total


def sessions_by_ids(db: DB, ids: Sequence[str]) -> list[Session]:
    found = {s.id: s for s in db.scalars(select(Session).where(Session.id.in_(list(ids))))}
    return [found[i] for i in ids if i in found]


def session_by_label(db: DB, campaign_id: str, label: str) -> Session | None:
    stmt = select(Session).where(Session.campaign_id == campaign_id, Session.label == label)
    return db.scalars(stmt).first()


def reference_session(db: DB, campaign_id: str) -> Session | None:
    stmt = select(Session).where(Session.campaign_id == campaign_id, Session.role == Role.REFERENCE)
    return db.scalars(stmt).first()


def delete_session(db: DB, session_id: str) -> None:
    db.execute(delete(Session).where(Session.id == session_id))


def insert_frames(db: DB, rows: Sequence[dict[str, Any]]) -> None:
    if rows:
        db.execute(insert(Frame), list(rows))


def get_frame(db: DB, session_id: str, revolution: int, azimuth_index: int) -> Frame | None:
    stmt = select(Frame).where(
        Frame.session_id == session_id, Frame.revolution == revolution, Frame.azimuth_index == azimuth_index
    )
    return db.scalars(stmt).first()


def frames_by_ids(db: DB, frame_ids: Sequence[str]) -> list[Frame]:
    stmt = select(Frame).where(Frame.id.in_(list(frame_ids))).order_by(Frame.revolution, Frame.azimuth_index)
    return list(db.scalars(stmt))


def list_frames(db: DB, session_id: str) -> list[Frame]:
    stmt = select(Frame).where(Frame.session_id == session_id).order_by(Frame.revolution, Frame.azimuth_index)
    return list(db.scalars(stmt))


def frame_ids(db: DB, session_id: str, statuses: Iterable[FrameStatus]) -> list[str]:
    stmt = (
        select(Frame.id)
        .where(Frame.session_id == session_id, Frame.status.in_(list(statuses)))
        .order_by(Frame.revolution, Frame.azimuth_index)
    )
    return list(db.scalars(stmt))


def find_frames(
    db: DB, session_id: str, *, statuses: Sequence[FrameStatus] = (), page: PageRequest = EVERY
) -> tuple[list[Frame], int]:
    """A session's frames (of ``statuses``, if given) in revolution and azimuth order; and how
    many match in all."""
    stmt = select(Frame).where(Frame.session_id == session_id).order_by(Frame.revolution, Frame.azimuth_index)
    if statuses:
        stmt = stmt.where(Frame.status.in_(list(statuses)))
    rows, total = _page(db, stmt, page)
    return [r[0] for r in rows], total


def frame_stats(db: DB, session_ids: Sequence[str]) -> dict[str, tuple[dict[FrameStatus, int], int]]:
    """For each session: its frames by status (all present, maybe 0) and how many revolutions
    they span."""
    ids = list(session_ids)
    out: dict[str, tuple[dict[FrameStatus, int], int]] = {i: (dict.fromkeys(FrameStatus, 0), 0) for i in ids}
    if not ids:
        return out
    by_status = (
        select(Frame.session_id, Frame.status, func.count())
        .where(Frame.session_id.in_(ids))
        .group_by(Frame.session_id, Frame.status)
    )
    for sid, status, n in db.execute(by_status).all():
        out[sid][0][status] = int(n)
    revolutions = (
        select(Frame.session_id, func.count(distinct(Frame.revolution)))
        .where(Frame.session_id.in_(ids))
        .group_by(Frame.session_id)
    )
    for sid, n in db.execute(revolutions).all():
        out[sid] = (out[sid][0], int(n))
    return out


def frame_counts(db: DB, session_id: str) -> dict[FrameStatus, int]:
    """Frames of a session by status: pending, measured, failed (all present, maybe 0)."""
    stmt = select(Frame.status, func.count()).where(Frame.session_id == session_id).group_by(Frame.status)
    counts = dict.fromkeys(FrameStatus, 0)
    counts.update({status: int(n) for status, n in db.execute(stmt).all()})
    return counts


def revolution_done(db: DB, session_id: str, revolution: int) -> int:
    """How many frames of one revolution are no longer pending."""
    stmt = select(func.count()).where(
        Frame.session_id == session_id, Frame.revolution == revolution, Frame.status != FrameStatus.PENDING
    )
    return int(db.scalar(stmt) or 0)


def reset_frames(db: DB, session_id: str, statuses: Iterable[FrameStatus]) -> None:
    """Mark frames pending again and drop their stage-1 results; a frame the stream client
    measured (no images) keeps its own, as it was sent: there is nothing to measure it again from."""
    which = (
        Frame.session_id == session_id,
        Frame.status.in_(list(statuses)),
        Frame.source == FrameSource.IMAGES,
    )
    ids = select(Frame.id).where(*which)
    db.execute(delete(FramePoints).where(FramePoints.frame_id.in_(ids)))
    db.execute(update(Frame).where(*which).values(status=FrameStatus.PENDING, error=None, n_points=None))


def save_frame_result(
    db: DB, frame: Frame, data: dict[str, Any] | None, n_points: int | None, error: str | None
) -> None:
    """Replace one frame's stage-1 result (delete then insert: running it twice leaves one)."""
    db.execute(delete(FramePoints).where(FramePoints.frame_id == frame.id))
    if data is not None:
        db.execute(
            insert(FramePoints), [{"frame_id": frame.id, "session_id": frame.session_id, "data": data}]
        )
    frame.status = FrameStatus.MEASURED if error is None else FrameStatus.FAILED
    frame.error = error
    frame.n_points = n_points


def frame_points(db: DB, session_id: str) -> list[dict[str, Any]]:
    """Stage-1 results of a session's measured frames, in revolution and azimuth order."""
    stmt = (
        select(FramePoints.data)
        .join(Frame, Frame.id == FramePoints.frame_id)
        .where(FramePoints.session_id == session_id, Frame.status == FrameStatus.MEASURED)
        .order_by(Frame.revolution, Frame.azimuth_index)
    )
    return list(db.scalars(stmt))


# Results -----------------------------------------------------------------------------


def delete_results(db: DB, session_id: str) -> None:
    for model in (FlapRow, Fit):
        db.execute(delete(model).where(model.session_id == session_id))  # type: ignore[attr-defined]


def replace_results(
    db: DB,
    session_id: str,
    *,
    flap: Sequence[dict[str, Any]],
    fits: dict[str, Any],
    provisional: bool,
) -> None:
    """Replace a session's stage-2 results: its flap rows in bulk, and each result kind's JSON."""
    delete_results(db, session_id)
    if flap:
        db.execute(
            insert(FlapRow), [{"session_id": session_id, **{k: r[k] for k in FLAP_FIELDS}} for r in flap]
        )
    if fits:
        db.execute(
            insert(Fit),
            [
                {
                    "session_id": session_id,
                    "kind": kind,
                    "data": data,
                    "provisional": provisional,
                    "created_at": utcnow(),
                }
                for kind, data in fits.items()
            ],
        )


def flap_rows(db: DB, session_id: str) -> list[dict[str, Any]]:
    cols = [getattr(FlapRow, k) for k in FLAP_FIELDS]
    stmt = (
        select(*cols)
        .where(FlapRow.session_id == session_id)
        .order_by(FlapRow.azimuth_index, FlapRow.marker_id)
    )
    return [dict(zip(FLAP_FIELDS, row, strict=True)) for row in db.execute(stmt).all()]


def get_fit(db: DB, session_id: str, kind: str) -> Fit | None:
    return db.scalars(select(Fit).where(Fit.session_id == session_id, Fit.kind == kind)).first()


def fit_id(db: DB, session_id: str, kind: str) -> str | None:
    """The id of a session's fit of ``kind`` (its JSON not read), or None."""
    return db.scalars(select(Fit.id).where(Fit.session_id == session_id, Fit.kind == kind)).first()


def fit_data(db: DB, fit_id: str) -> Any:
    """The JSON of fit ``fit_id`` (a KeyError when it is gone)."""
    data = db.scalars(select(Fit.data).where(Fit.id == fit_id)).first()
    if data is None:
        raise KeyError(fit_id)
    return data


def fits_of_kind(db: DB, session_ids: Sequence[str], kind: str) -> dict[str, Fit]:
    stmt = select(Fit).where(Fit.session_id.in_(list(session_ids)), Fit.kind == kind)
    return {f.session_id: f for f in db.scalars(stmt)}


def provisional_flags(db: DB, session_ids: Sequence[str], kind: str) -> dict[str, bool]:
    """For each session that has ``kind`` stored, whether it is provisional (its JSON not read)."""
    stmt = select(Fit.session_id, Fit.provisional).where(
        Fit.session_id.in_(list(session_ids)), Fit.kind == kind
    )
    return {sid: bool(p) for sid, p in db.execute(stmt).all()}


def fit_kinds(db: DB, session_ids: Sequence[str]) -> dict[str, dict[str, bool]]:
    """For each session, the kinds of result it has stored, each with its provisional flag."""
    stmt = select(Fit.session_id, Fit.kind, Fit.provisional).where(Fit.session_id.in_(list(session_ids)))
    out: dict[str, dict[str, bool]] = {}
    for session_id, kind, provisional in db.execute(stmt).all():
        out.setdefault(session_id, {})[kind] = bool(provisional)
    return out


def get_campaign_result(db: DB, campaign_id: str, kind: str) -> CampaignResult | None:
    stmt = select(CampaignResult).where(
        CampaignResult.campaign_id == campaign_id, CampaignResult.kind == kind
    )
    return db.scalars(stmt).first()


def set_campaign_result(db: DB, campaign_id: str, kind: str, data: Any) -> None:
    """Replace a campaign's result of one kind (``None``: remove it)."""
    db.execute(
        delete(CampaignResult).where(CampaignResult.campaign_id == campaign_id, CampaignResult.kind == kind)
    )
    if data is not None:
        db.add(CampaignResult(campaign_id=campaign_id, kind=kind, data=data, created_at=utcnow()))
        db.flush()


def lock_campaign(db: DB, campaign_id: str) -> Campaign | None:
    """The campaign's row, write-locked: its stored results are rewritten one writer at a time."""
    return db.get(Campaign, campaign_id, with_for_update=True, populate_existing=True)


# Jobs ----------------------------------------------------------------------------------


def get_job(db: DB, job_id: str, *, lock: bool = False) -> Job | None:
    return db.get(Job, job_id, with_for_update=lock, populate_existing=lock)


def latest_job(db: DB, session_id: str) -> Job | None:
    stmt = select(Job).where(Job.session_id == session_id).order_by(Job.created_at.desc(), Job.id).limit(1)
    return db.scalars(stmt).first()


def latest_jobs(db: DB, session_ids: Sequence[str]) -> dict[str, Job]:
    """Each session's latest job, as :func:`latest_job` chooses it (the last one wins here)."""
    stmt = select(Job).where(Job.session_id.in_(list(session_ids))).order_by(Job.created_at, Job.id.desc())
    return {j.session_id: j for j in db.scalars(stmt) if j.session_id is not None}


def find_jobs(
    db: DB,
    *,
    campaign_id: str | None = None,
    session_id: str | None = None,
    kinds: Sequence[JobKind] = (),
    statuses: Sequence[JobStatus] = (),
    stages: Sequence[Stage] = (),
    reason_codes: Sequence[ReasonCode] = (),
    page: PageRequest = EVERY,
) -> tuple[list[Job], int]:
    """Jobs that match every filter given, oldest first; and how many match in all."""
    stmt = select(Job).order_by(Job.created_at, Job.id)
    if campaign_id is not None:
        stmt = stmt.where(Job.campaign_id == campaign_id)
    if session_id is not None:
        stmt = stmt.where(Job.session_id == session_id)
    for column, values in (
        (Job.kind, kinds),
        (Job.status, statuses),
        (Job.stage, stages),
        (Job.reason_code, reason_codes),
    ):
        if values:
            stmt = stmt.where(column.in_(list(values)))
    rows, total = _page(db, stmt, page)
    return [r[0] for r in rows], total


def stalled_jobs(db: DB, before: datetime, *, limit: int) -> list[str]:
    """Ids of the queued or running jobs not touched since ``before``, the longest silent first."""
    stmt = (
        select(Job.id)
        .where(Job.status.in_([JobStatus.QUEUED, JobStatus.RUNNING]), Job.updated_at < before)
        .order_by(Job.updated_at)
        .limit(limit)
    )
    return list(db.scalars(stmt))


def lock_stalled_job(db: DB, job_id: str, before: datetime) -> Job | None:
    """The job, locked, if it is still queued or running and untouched since ``before``; None if
    another sweeper holds it or it moved on (``SKIP LOCKED``: two sweepers never send it twice)."""
    stmt = (
        select(Job)
        .where(
            Job.id == job_id,
            Job.status.in_([JobStatus.QUEUED, JobStatus.RUNNING]),
            Job.updated_at < before,
        )
        .with_for_update(skip_locked=True)
        .execution_options(populate_existing=True)
    )
    return db.scalars(stmt).first()


def touch_job(db: DB, job_id: str) -> int:
    """Mark a queued or running job as heard from now (a worker's heartbeat); how many rows."""
    stmt = (
        update(Job)
        .where(Job.id == job_id, Job.status.in_([JobStatus.QUEUED, JobStatus.RUNNING]))
        .values(updated_at=utcnow())
    )
    return int(db.execute(stmt).rowcount or 0)  # type: ignore[attr-defined]


def calibration_job(db: DB, campaign_id: str) -> Job | None:
    stmt = (
        select(Job)
        .where(Job.campaign_id == campaign_id, Job.kind == JobKind.CALIBRATION)
        .order_by(Job.created_at.desc())
        .limit(1)
    )
    return db.scalars(stmt).first()


def jobs_in_stage(db: DB, campaign_id: str, stage: Stage) -> list[Job]:
    stmt = select(Job).where(
        Job.campaign_id == campaign_id,
        Job.kind == JobKind.SESSION,
        Job.stage == stage,
        Job.status != JobStatus.FAILED,
    )
    return list(db.scalars(stmt))


def failed_jobs_with_reason(db: DB, campaign_id: str, reason_code: ReasonCode) -> list[Job]:
    """The campaign's failed session jobs whose ``reason_code`` is ``reason_code``, oldest first."""
    stmt = (
        select(Job)
        .where(
            Job.campaign_id == campaign_id,
            Job.kind == JobKind.SESSION,
            Job.status == JobStatus.FAILED,
            Job.reason_code == reason_code,
        )
        .order_by(Job.created_at, Job.id)
    )
    return list(db.scalars(stmt))


# Tokens --------------------------------------------------------------------------------


def token_by_hash(db: DB, token_sha256: str) -> ApiToken | None:
    return db.scalars(select(ApiToken).where(ApiToken.token_sha256 == token_sha256)).first()


def list_tokens(db: DB) -> list[ApiToken]:
    return list(db.scalars(select(ApiToken).order_by(ApiToken.created_at)))


def delete_tokens_named(db: DB, name: str) -> int:
    result = db.execute(delete(ApiToken).where(ApiToken.name == name))
    return int(getattr(result, "rowcount", 0) or 0)


def first(items: Sequence[T]) -> T | None:
    return items[0] if items else None
