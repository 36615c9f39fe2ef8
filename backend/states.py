"""The names the API, the services and the workers share: states, stages, kinds, task names.

Each is an :class:`enum.StrEnum`, so a member *is* its string: the values are what the
database stores and what the JSON carries (api.md's ``status`` values, the job's ``stage``
code), and comparing a member with a plain string read back from either works.

A job's stage is a short stable code (``waiting_reference``) for scripts; its
:attr:`Stage.label` is the sentence a person reads (``waiting for reference session``),
served beside it as the job's ``stage_label``. Until migration ``0004`` the database
stored the sentences.
"""

from __future__ import annotations

from enum import StrEnum


class JobStatus(StrEnum):
    """api.md's job ``status``."""

    QUEUED = "queued"
    RUNNING = "running"
    SUCCEEDED = "succeeded"
    FAILED = "failed"

    @property
    def finished(self) -> bool:
        """Succeeded or failed: nothing more happens to the job unless it is retried."""
        return self in (JobStatus.SUCCEEDED, JobStatus.FAILED)


class SessionStatus(StrEnum):
    """api.md's session ``status``."""

    PENDING = "pending"
    PROCESSING = "processing"
    SUCCEEDED = "succeeded"
    FAILED = "failed"


class FrameStatus(StrEnum):
    """A frame's stage-1 state."""

    PENDING = "pending"
    MEASURED = "measured"
    FAILED = "failed"


class FrameSource(StrEnum):
    """Where a frame's stage 1 ran: the platform's workers on its stored images, or the stream
    client next to the cameras (POST /api/v1/sessions/{id}/measurements: no images kept)."""

    IMAGES = "images"
    POINTS = "points"


class CalibrationStatus(StrEnum):
    """A campaign's calibration: solved as uploaded or from its images, still to solve, or failed."""

    PENDING = "pending"
    SUCCEEDED = "succeeded"
    FAILED = "failed"


class CalibrationKind(StrEnum):
    """What the campaign's calibration file is: solved already, or target images to solve."""

    SOLVED = "solved"
    IMAGES = "images"


class Role(StrEnum):
    """A session's role (formats.md session.json ``role``)."""

    REFERENCE = "reference"
    MEASUREMENT = "measurement"


class JobKind(StrEnum):
    """What a job processes."""

    SESSION = "session"
    CALIBRATION = "calibration"


_STAGE_LABELS: dict[str, str] = {
    "queued": "queued",
    "waiting_calibration": "waiting for calibration",
    "solving": "solving calibration",
    "measuring": "measuring",
    "streaming": "streaming",
    "waiting_reference_frames": "waiting for reference frames",
    "waiting_reference": "waiting for reference session",
    "fitting": "fitting",
    "done": "done",
}


class Stage(StrEnum):
    """Where a job is: the code stored and served as ``stage``; :attr:`label` says it in words."""

    QUEUED = "queued"
    WAITING_CALIBRATION = "waiting_calibration"
    SOLVING = "solving"
    MEASURING = "measuring"
    STREAMING = "streaming"
    # A measurement session's frames wait to be measured: every frame of a campaign is
    # measured with the scene (marker sizes, depths) measured from its reference's first frames.
    WAITING_REFERENCE_FRAMES = "waiting_reference_frames"
    # A measured measurement session waits for its reference session to be fitted.
    WAITING_REFERENCE = "waiting_reference"
    FITTING = "fitting"
    DONE = "done"

    @property
    def label(self) -> str:
        """The stage in words, as the dashboard shows it."""
        return _STAGE_LABELS[self.value]


class ReasonCode(StrEnum):
    """Why a job waits or failed, for machines, when the cause lies outside the job itself."""

    # A measurement session waits: its campaign has no reference session at all (yet).
    NO_REFERENCE = "no_reference"
    # A measurement session failed because its campaign's reference session failed (or was
    # deleted while the session waited on it); a new or reprocessed reference restarts it.
    REFERENCE_FAILED = "reference_failed"


class TaskName(StrEnum):
    """The Celery tasks' registered names: what the API and the services send, what workers run."""

    SOLVE_CALIBRATION = "flapscope.solve_calibration"
    START_SESSION = "flapscope.start_session"
    MEASURE_FRAMES = "flapscope.measure_frames"
    FIT_SESSION = "flapscope.fit_session"
    # One revolution of a streamed session fitted alone, as soon as its last pair is measured.
    LIVE_FIT = "flapscope.live_fit"
    # A failure that could not be recorded when it happened (the database away): recorded later.
    RECORD_FAILURE = "flapscope.record_failure"


__all__ = [
    "CalibrationKind",
    "CalibrationStatus",
    "FrameSource",
    "FrameStatus",
    "JobKind",
    "JobStatus",
    "ReasonCode",
    "Role",
    "SessionStatus",
    "Stage",
    "TaskName",
]
