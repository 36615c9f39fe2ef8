"""The database tables: campaigns, calibrations, sessions, frames, results, jobs, tokens.

Ids are 32-character hex UUIDs, made here so that a row's id is known before it is
flushed (the storage keys use it). Every foreign key cascades on delete, so deleting a
campaign removes all it holds in one statement. Constraint names follow one convention
so that Alembic's batch mode (SQLite) can find them again.
"""

from __future__ import annotations

import uuid
from datetime import UTC, datetime
from enum import StrEnum
from typing import Any, Generic, TypeVar

from sqlalchemy import (
    JSON,
    Boolean,
    DateTime,
    Float,
    ForeignKey,
    Index,
    Integer,
    MetaData,
    String,
    Text,
    TypeDecorator,
    UniqueConstraint,
)
from sqlalchemy.engine import Dialect
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column

from backend.states import (
    CalibrationKind,
    CalibrationStatus,
    FrameSource,
    FrameStatus,
    JobKind,
    JobStatus,
    ReasonCode,
    Role,
    SessionStatus,
    Stage,
)

NAMING_CONVENTION = {
    "ix": "ix_%(column_0_label)s",
    "uq": "uq_%(table_name)s_%(column_0_name)s",
    "ck": "ck_%(table_name)s_%(constraint_name)s",
    "fk": "fk_%(table_name)s_%(column_0_name)s_%(referred_table_name)s",
    "pk": "pk_%(table_name)s",
}

E = TypeVar("E", bound=StrEnum)


class EnumText(TypeDecorator[E], Generic[E]):
    """A :class:`~enum.StrEnum` kept as its value in a plain ``VARCHAR`` (no database enum type,
    no constraint: adding a member needs no migration). Values are checked on the way in, and
    come back as members."""

    impl = String
    cache_ok = True

    def __init__(self, enum: type[E], length: int) -> None:
        super().__init__(length)
        self.enum = enum

    def process_bind_param(self, value: Any, dialect: Dialect) -> str | None:
        return None if value is None else self.enum(value).value

    def process_result_value(self, value: Any, dialect: Dialect) -> E | None:
        return None if value is None else self.enum(value)


def new_id() -> str:
    return uuid.uuid4().hex


def utcnow() -> datetime:
    return datetime.now(UTC)


class Base(DeclarativeBase):
    metadata = MetaData(naming_convention=NAMING_CONVENTION)
    type_annotation_map = {dict[str, Any]: JSON, list[Any]: JSON, datetime: DateTime(timezone=True)}  # noqa: RUF012


class Campaign(Base):
    __tablename__ = "campaigns"

    id: Mapped[str] = mapped_column(String(32), primary_key=True, default=new_id)
    name: Mapped[str] = mapped_column(String(200))
    spec: Mapped[dict[str, Any]] = mapped_column(comment="campaign.json as uploaded")
    archive_key: Mapped[str | None] = mapped_column(String(500))
    archive_sha256: Mapped[str | None] = mapped_column(String(64))
    created_at: Mapped[datetime] = mapped_column(default=utcnow)


class Calibration(Base):
    """The campaign's calibration: solved as uploaded, or images still to solve."""

    __tablename__ = "calibrations"

    id: Mapped[str] = mapped_column(String(32), primary_key=True, default=new_id)
    campaign_id: Mapped[str] = mapped_column(ForeignKey("campaigns.id", ondelete="CASCADE"), unique=True)
    kind: Mapped[CalibrationKind] = mapped_column(
        EnumText(CalibrationKind, 20), comment="'solved' or 'images'"
    )
    path: Mapped[str] = mapped_column(String(500), comment="the file's path in the campaign")
    spec: Mapped[dict[str, Any]] = mapped_column(comment="the calibration file as uploaded")
    files: Mapped[list[Any]] = mapped_column(default=list, comment="[{path, key, sha256}] of its images")
    image_width: Mapped[int] = mapped_column(Integer)
    image_height: Mapped[int] = mapped_column(Integer)
    status: Mapped[CalibrationStatus] = mapped_column(
        EnumText(CalibrationStatus, 20), comment="pending, succeeded or failed"
    )
    solved: Mapped[dict[str, Any] | None] = mapped_column(comment="calibration.json once solved")
    report: Mapped[dict[str, Any] | None] = mapped_column()
    error: Mapped[str | None] = mapped_column(Text)
    scene: Mapped[dict[str, Any] | None] = mapped_column(
        comment="the scene prior measured from the first frames"
    )
    doctor: Mapped[dict[str, Any] | None] = mapped_column(comment="the campaign's check (flapscope doctor)")


class Session(Base):
    """One run state of the rotor (formats.md session.json) and its processing status."""

    __tablename__ = "sessions"
    __table_args__ = (UniqueConstraint("campaign_id", "label", name="uq_sessions_campaign_id_label"),)

    id: Mapped[str] = mapped_column(String(32), primary_key=True, default=new_id)
    campaign_id: Mapped[str] = mapped_column(ForeignKey("campaigns.id", ondelete="CASCADE"), index=True)
    label: Mapped[str] = mapped_column(String(200))
    role: Mapped[Role] = mapped_column(EnumText(Role, 20))
    rotor_speed_rpm: Mapped[float] = mapped_column(Float)
    collective_deg: Mapped[float] = mapped_column(Float)
    collective_approach: Mapped[str | None] = mapped_column(String(10))
    cyclic_deg: Mapped[float] = mapped_column(Float)
    azimuths_per_rev: Mapped[int] = mapped_column(Integer)
    status: Mapped[SessionStatus] = mapped_column(EnumText(SessionStatus, 20), default=SessionStatus.PENDING)
    streaming: Mapped[bool] = mapped_column(Boolean, default=False)
    open: Mapped[bool] = mapped_column(Boolean, default=False, comment="a stream still taking frames")
    spec: Mapped[dict[str, Any]] = mapped_column(comment="session.json as uploaded or opened")
    archive_key: Mapped[str | None] = mapped_column(String(500))
    archive_sha256: Mapped[str | None] = mapped_column(String(64))
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    updated_at: Mapped[datetime] = mapped_column(default=utcnow, onupdate=utcnow)


class Frame(Base):
    """One stereo pair of a session, its raw images in storage, and its stage-1 status.

    A pair measured by the stream client (``source`` 'points') has no images: no keys, its
    paths name its slot, and both checksums are the SHA-256 of the measurement item as
    received (docs/platform.md, "Live streams"); ``crops`` lists the audit crops kept of it."""

    __tablename__ = "frames"
    __table_args__ = (
        UniqueConstraint("session_id", "revolution", "azimuth_index", name="uq_frames_session_id_rev_az"),
    )

    id: Mapped[str] = mapped_column(String(32), primary_key=True, default=new_id)
    session_id: Mapped[str] = mapped_column(ForeignKey("sessions.id", ondelete="CASCADE"), index=True)
    revolution: Mapped[int] = mapped_column(Integer)
    azimuth_index: Mapped[int] = mapped_column(Integer)
    time_s: Mapped[float | None] = mapped_column(Float)
    left_path: Mapped[str] = mapped_column(String(500))
    right_path: Mapped[str] = mapped_column(String(500))
    left_key: Mapped[str | None] = mapped_column(String(500), comment="null: no image kept (source points)")
    right_key: Mapped[str | None] = mapped_column(String(500), comment="null: no image kept (source points)")
    left_sha256: Mapped[str] = mapped_column(String(64))
    right_sha256: Mapped[str] = mapped_column(String(64))
    status: Mapped[FrameStatus] = mapped_column(
        EnumText(FrameStatus, 20), default=FrameStatus.PENDING, comment="pending, measured, failed"
    )
    error: Mapped[str | None] = mapped_column(Text)
    n_points: Mapped[int | None] = mapped_column(Integer)
    source: Mapped[FrameSource] = mapped_column(
        EnumText(FrameSource, 10),
        default=FrameSource.IMAGES,
        server_default=FrameSource.IMAGES.value,
        comment="images: measured by a worker; points: measured by the stream client",
    )
    crops: Mapped[list[Any] | None] = mapped_column(
        comment="[{side, x, y, width, height, key, sha256}] of the audit crops sent with it"
    )


class LiveRevolution(Base):
    """One revolution of a streamed session fitted alone (flapscope.pipeline.live), kept while
    it streams and after: ``id`` grows with every fit, the live route's ``since`` cursor."""

    __tablename__ = "live_revolutions"
    __table_args__ = (
        UniqueConstraint("session_id", "revolution", name="uq_live_revolutions_session_id_revolution"),
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    session_id: Mapped[str] = mapped_column(ForeignKey("sessions.id", ondelete="CASCADE"), index=True)
    revolution: Mapped[int] = mapped_column(Integer)
    data: Mapped[dict[str, Any]] = mapped_column(comment="LiveRevolution.to_dict()")
    completed_at: Mapped[datetime] = mapped_column(comment="when its last pair was stored")
    fitted_at: Mapped[datetime] = mapped_column(default=utcnow)


class FramePoints(Base):
    """Stage 1 of one frame: flapscope.pipeline.FramePoints.to_dict()."""

    __tablename__ = "frame_points"

    frame_id: Mapped[str] = mapped_column(ForeignKey("frames.id", ondelete="CASCADE"), primary_key=True)
    session_id: Mapped[str] = mapped_column(ForeignKey("sessions.id", ondelete="CASCADE"), index=True)
    data: Mapped[dict[str, Any]] = mapped_column()


class FlapRow(Base):
    """One row of a session's flap table: the columns of flap.csv (formats.md's, then the flap's
    standard and expanded uncertainty, docs/formats.md; null for rows fitted before 0006)."""

    __tablename__ = "flap_rows"

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    session_id: Mapped[str] = mapped_column(ForeignKey("sessions.id", ondelete="CASCADE"), index=True)
    azimuth_index: Mapped[int] = mapped_column(Integer)
    azimuth_deg: Mapped[float] = mapped_column(Float)
    marker_id: Mapped[int] = mapped_column(Integer)
    r_mm: Mapped[float] = mapped_column(Float)
    r_over_R: Mapped[float] = mapped_column(Float)
    flap_mm: Mapped[float] = mapped_column(Float)
    flap_std_mm: Mapped[float] = mapped_column(Float)
    n_used: Mapped[int] = mapped_column(Integer)
    n_rejected: Mapped[int] = mapped_column(Integer)
    flap_u_mm: Mapped[float | None] = mapped_column(Float, nullable=True)
    flap_u95_mm: Mapped[float | None] = mapped_column(Float, nullable=True)


class Fit(Base):
    """A stage-2 result of a session as JSON, one row per kind: the ``to_dict()`` of each result
    kind it has (``flap``, ``points``, ``summary``; a measurement session's ``modes``, ``laws``,
    ``leadlag``; the reference's ``hub_residuals``), and the reference's ``result``
    (``ReferenceResult.to_dict()``, what measurement sessions are fitted against)."""

    __tablename__ = "fits"
    __table_args__ = (UniqueConstraint("session_id", "kind", name="uq_fits_session_id_kind"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    session_id: Mapped[str] = mapped_column(ForeignKey("sessions.id", ondelete="CASCADE"), index=True)
    kind: Mapped[str] = mapped_column(String(20))
    provisional: Mapped[bool] = mapped_column(Boolean, default=False)
    data: Mapped[Any] = mapped_column(JSON)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)


class CampaignResult(Base):
    """A result of a whole campaign as JSON, one row per kind: ``cyclic`` (``CyclicResults.to_dict()``),
    stored whenever a session of the campaign is fitted, reprocessed or deleted."""

    __tablename__ = "campaign_results"
    __table_args__ = (UniqueConstraint("campaign_id", "kind", name="uq_campaign_results_campaign_id_kind"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    campaign_id: Mapped[str] = mapped_column(ForeignKey("campaigns.id", ondelete="CASCADE"), index=True)
    kind: Mapped[str] = mapped_column(String(40))
    data: Mapped[Any] = mapped_column(JSON)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)


class Job(Base):
    """Processing of a session or a calibration; its progress lives here, not in the broker."""

    __tablename__ = "jobs"
    __table_args__ = (Index("ix_jobs_campaign_id_stage", "campaign_id", "stage"),)

    id: Mapped[str] = mapped_column(String(32), primary_key=True, default=new_id)
    kind: Mapped[JobKind] = mapped_column(EnumText(JobKind, 20), comment="'session' or 'calibration'")
    campaign_id: Mapped[str] = mapped_column(ForeignKey("campaigns.id", ondelete="CASCADE"))
    session_id: Mapped[str | None] = mapped_column(ForeignKey("sessions.id", ondelete="CASCADE"), index=True)
    status: Mapped[JobStatus] = mapped_column(EnumText(JobStatus, 20), default=JobStatus.QUEUED)
    stage: Mapped[Stage] = mapped_column(
        EnumText(Stage, 40), default=Stage.QUEUED, comment="a stage code (backend/states.py Stage)"
    )
    progress: Mapped[float] = mapped_column(Float, default=0.0)
    attempts: Mapped[int] = mapped_column(Integer, default=0)
    error: Mapped[str | None] = mapped_column(Text)
    reason_code: Mapped[ReasonCode | None] = mapped_column(
        EnumText(ReasonCode, 40),
        comment="why it waits or failed, when the cause is outside the job: 'no_reference', 'reference_failed'",
    )
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    started_at: Mapped[datetime | None] = mapped_column()
    finished_at: Mapped[datetime | None] = mapped_column()
    updated_at: Mapped[datetime] = mapped_column(default=utcnow, onupdate=utcnow)


class ApiToken(Base):
    """A named API token; only the SHA-256 of the token is kept."""

    __tablename__ = "api_tokens"

    id: Mapped[str] = mapped_column(String(32), primary_key=True, default=new_id)
    name: Mapped[str] = mapped_column(String(200))
    token_sha256: Mapped[str] = mapped_column(String(64), unique=True)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    last_used_at: Mapped[datetime | None] = mapped_column()
