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
    std: dict[str, float] | None = Field(
        default=None,
        description="each rig parameter's standard deviation (docs/calibration.md names), from the solved "
        "calibration's std or covariance; null when it has neither (then the calibration's own "
        "uncertainty is not in the results' budgets)",
    )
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


class DifferenceRow(BaseModel):
    """One A - B difference (flapscope.analysis.compare): where, both values, the difference,
    its combined standard and expanded (95 %) uncertainty, and whether it is beyond the noise."""

    azimuth_index: int | None = None
    azimuth_deg: float | None = None
    marker_id: int | None = None
    k: int | None = Field(default=None, description="the harmonic, for the time laws")
    quantity: str | None = Field(
        default=None,
        description="harmonics: a_cos_mm, b_sin_mm, amplitude_mm or phase_deg; cyclic: delta_mm (per "
        "azimuth) or the sine fit's amplitude_mm, phase_deg, offset_mm",
    )
    a: float = Field(description="session A's value")
    b: float = Field(description="session B's value")
    diff: float = Field(description="A - B (angles wrapped to (-180, 180])")
    u: float | None = Field(description="the difference's standard uncertainty; null: unknown")
    u95: float | None = Field(description="its expanded uncertainty at 95 %; null: unknown")
    dof: float | None = Field(description="its effective degrees of freedom; null: infinite or unknown")
    beyond_noise: bool | None = Field(
        description="|diff| > u95: the 95 % interval leaves out 0; null: unknown"
    )


class DifferenceCounts(BaseModel):
    compared: int
    beyond_noise: int
    unknown: int


class ComparisonOut(BaseModel):
    """A - B for two sessions. What they share (one campaign: its reference and calibration)
    cancels in the differences; sessions of different campaigns share nothing."""

    a: str = Field(description="session A's id (the first of ?sessions=)")
    b: str = Field(description="session B's id")
    a_label: str
    b_label: str
    shared: list[str] = Field(description="the sources of uncertainty the two share: reference, calibration")
    counts: dict[str, DifferenceCounts] = Field(description="per part (flap, harmonics, cyclic)")
    flap: list[DifferenceRow] = Field(description="per azimuth and marker both have")
    harmonics: list[DifferenceRow] = Field(description="per marker, k and quantity both have")
    cyclic: list[DifferenceRow] = Field(
        description="both cyclic sessions' deltas at r/R per azimuth, then their sine fits' figures; empty "
        "unless both are cyclic sessions with fits"
    )


class CompareOut(BaseModel):
    sessions: list[CompareSession]
    differences: list[ComparisonOut] | None = Field(
        default=None,
        description="with diff=true: the first session minus each of the others (A - B), with combined U95",
    )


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


class Stage1Out(BaseModel):
    """What a stream client builds stage 1 from (flapscope.pipeline.Measurer)."""

    campaign_id: str
    campaign: dict[str, Any] = Field(description="campaign.json as uploaded")
    calibration: dict[str, Any] = Field(description="the solved calibration.json")
    scene: dict[str, Any] | None = Field(
        description="the scene prior kept with the calibration (ScenePrior.to_dict()); null only with "
        "?scene=optional while none is measured"
    )
    image_width: int
    image_height: int


class MeasurementsAccepted(BaseModel):
    session_id: str
    accepted: int = Field(description="pairs new to the session")
    replaced: int = Field(description="pairs that replaced what their slot held")
    unchanged: int = Field(description="pairs sent again as they were: nothing changed")
    complete: list[int] = Field(
        description="revolutions this batch completed, or closed by a pair of a later revolution while a "
        "pair of theirs is missing: their live fit is queued"
    )


class LiveAzimuthOut(BaseModel):
    blade: int
    azimuth_index: int
    psi_deg: float = Field(description="the blade's own azimuth")
    tip_flap_mm: float = Field(description="the revolution's flap mode at r/R = 1")
    station_flap_mm: float = Field(description="at the track station (station_r_over_R)")
    beta_deg: float = Field(description="atan2(station flap, r_s - e)")
    markers: int


class LiveRevolutionOut(BaseModel):
    """One revolution fitted alone (docs/platform.md, "Live streams"); ``error`` instead of the
    values when it could not be fitted."""

    revolution: int
    seq: int = Field(description="grows with every fit: the cursor ?since= compares with")
    frames: int
    failed_frames: int = 0
    missing_frames: int = Field(default=0, description="pairs of the revolution never received")
    completed_at: datetime = Field(description="when the revolution's last pair was stored")
    fitted_at: datetime
    fit_latency_s: float = Field(description="fitted_at - completed_at")
    error: str | None = None
    station_r_over_R: float | None = None
    cone_deg: float | None = None
    tilt_1c_deg: float | None = None
    tilt_1s_deg: float | None = None
    tilt_deg: float | None = None
    tilt_azimuth_deg: float | None = None
    blades: list[dict[str, float]] = Field(
        default_factory=list, description="per blade: cone, beta_1c, beta_1s"
    )
    azimuths: list[LiveAzimuthOut] = Field(default_factory=list)
    flap: list[dict[str, float]] = Field(
        default_factory=list, description="every marker's flap: marker_id, azimuth_index, r_mm, flap_mm"
    )


class LiveOut(BaseModel):
    session_id: str
    label: str
    open: bool
    status: SessionStatus
    azimuths_per_rev: int
    cursor: int = Field(description="the last fit's seq: poll with ?since= it for what is newer")
    waiting: str | None = Field(description="why no revolution is fitted yet, or null")
    revolutions: list[LiveRevolutionOut] = Field(description="the last revolutions fitted, oldest first")
