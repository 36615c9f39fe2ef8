"""The JSON bodies of the REST API (../shared/spec/api.md and what Flapscope adds)."""

from __future__ import annotations

from datetime import datetime
from typing import Any, Generic, Literal, TypeVar

from pydantic import BaseModel, Field, computed_field

from backend.result_schemas import FlapRow, ModeSetOut, SessionSummaryOut, TimeLawsOut
from backend.states import (
    CalibrationKind,
    CalibrationStatus,
    FrameStatus,
    JobKind,
    JobStatus,
    ReasonCode,
    Role,
    SessionStatus,
    Stage,
)

T = TypeVar("T")


class ErrorOut(BaseModel):
    detail: str = Field(description="what is wrong, and what to do about it")
    issues: list[str] | None = Field(
        default=None,
        description="every problem, when there are several (at most 50, then one saying how many more)",
    )
    request_id: str | None = Field(
        default=None, description="this request's id (also in the X-Request-ID header and the server's log)"
    )


class SessionCreated(BaseModel):
    id: str
    label: str
    job_id: str | None


class CampaignCreated(BaseModel):
    id: str
    name: str
    sessions: list[SessionCreated]


class StreamOpened(BaseModel):
    id: str
    label: str


class JobRef(BaseModel):
    job_id: str


class JobOut(BaseModel):
    id: str
    kind: JobKind
    status: JobStatus
    progress: float = Field(ge=0.0, le=1.0)
    stage: Stage = Field(
        description="where the job is, as a stable code for scripts; `stage_label` says it in words"
    )
    error: str | None = Field(
        description="why it failed and what to do; while it waits on something missing, what that is"
    )
    reason_code: ReasonCode | None = Field(
        default=None,
        description="when the cause lies outside the job: 'no_reference' (waiting: the campaign has no "
        "reference session yet), 'reference_failed' (failed because the campaign's reference session failed "
        "or was deleted; a new, reprocessed or retried reference restarts it)",
    )
    attempts: int
    campaign_id: str
    session_id: str | None
    created_at: datetime
    started_at: datetime | None
    finished_at: datetime | None

    @computed_field(description="the stage in words, as the dashboard shows it")  # type: ignore[prop-decorator]
    @property
    def stage_label(self) -> str:
        return self.stage.label


class FrameCounts(BaseModel):
    total: int
    pending: int
    measured: int
    failed: int
    revolutions: int


class SessionOut(BaseModel):
    """A session: its state (formats.md session.json), its status and frame counts."""

    id: str
    campaign_id: str
    label: str
    role: Role
    status: SessionStatus
    rotor_speed_rpm: float
    collective_deg: float
    collective_approach: Literal["up", "down"] | None
    cyclic_deg: float
    azimuths_per_rev: int
    streaming: bool
    open: bool
    provisional: bool = Field(description="results so far are provisional (a stream still running)")
    frames: FrameCounts
    job: JobOut | None
    created_at: datetime


class Page(BaseModel, Generic[T]):
    """One page of a list: its items, and where it lies in all that match."""

    items: list[T]
    total: int = Field(ge=0, description="how many items match the filters, whatever the page")
    limit: int = Field(ge=1, description="the most items a page holds (the request's limit or the default)")
    offset: int = Field(ge=0, description="how many matching items come before this page's first")


class SessionPage(Page[SessionOut]):
    """Sessions, filtered and paged."""


class JobPage(Page[JobOut]):
    """Jobs, filtered and paged."""


class CalibrationOut(BaseModel):
    kind: CalibrationKind
    status: CalibrationStatus
    image_size: list[int]
    rms_px: float | None
    error: str | None
    report: dict[str, Any] | None
    job_id: str | None
    scene: dict[str, Any] | None = Field(
        default=None,
        description="the scene prior (docs/formats.md, scene.json) measured from the first frames, once solved",
    )
    doctor: dict[str, Any] | None = Field(
        default=None,
        description="the campaign's check, as `flapscope doctor --json` prints it: geometry, scene, "
        "the probed frames and findings (each an error or a warning)",
    )


class CampaignSummary(BaseModel):
    id: str
    name: str
    session_count: int
    created_at: datetime


class CampaignOut(BaseModel):
    id: str
    name: str
    created_at: datetime
    spec: dict[str, Any] = Field(description="campaign.json as uploaded")
    calibration: CalibrationOut
    sessions: list[SessionOut]


class FrameOut(BaseModel):
    revolution: int
    azimuth_index: int
    time_s: float | None
    status: FrameStatus
    error: str | None
    n_points: int | None
    left_sha256: str
    right_sha256: str


class FrameAccepted(BaseModel):
    session_id: str
    revolution: int
    azimuth_index: int
    replaced: bool = Field(description="a pair was already stored for this revolution and azimuth")
    status: FrameStatus


class CompareSession(BaseModel):
    session: SessionOut
    campaign_name: str
    flap: list[FlapRow]
    modes: ModeSetOut | None = Field(description="the session's modes (GET .../modes); null: none")
    laws: TimeLawsOut | None = Field(description="its time laws (GET .../laws); null: none")
    summary: SessionSummaryOut | None = Field(description="its summary (GET .../summary); null: none")


class CompareOut(BaseModel):
    sessions: list[CompareSession]


class TokenInfo(BaseModel):
    name: str
    created_at: datetime
    last_used_at: datetime | None


class Health(BaseModel):
    status: Literal["ok", "unavailable"] = Field(description="ok, or unavailable (answered with 503)")
    database: str = Field(description="the database's kind (sqlite, postgresql)")
    broker: str = Field(description="the broker's kind (filesystem, redis)")
    down: list[str] = Field(default_factory=list, description="which of database, broker cannot be reached")
    detail: str | None = Field(default=None, description="what cannot be reached, in words")
