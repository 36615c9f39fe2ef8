"""A campaign's measurement sessions follow its reference session.

A measurement session is fitted against the hub frame of its campaign's reference session.
Once every frame of it is measured, its job

- is fitted, when the reference has succeeded;
- waits (stage ``waiting_reference``) while the reference is queued or running,
  and also while the campaign has no reference session at all (one may be uploaded later),
  then with reason code ``no_reference`` and ``error`` saying that none is uploaded yet;
- fails with reason code ``reference_failed`` and an error that quotes the reference's own
  error and says what to do, when the reference failed. The sessions already waiting fail
  the moment the reference fails, by whatever path: its fit, its job failing unexpectedly,
  or its deletion. A measurement session started after its reference failed fails at once.

A reference that starts again (a new one uploaded, the failed one reprocessed or its job
retried) restarts, in the same transaction, the jobs that failed because of the reference: those whose frames are all
measured go back to waiting, their stage-1 results kept (the calibration they were measured
with never changes once solved), and are fitted when the reference succeeds; the others
are started again.

Every function runs inside the caller's transaction and takes locks in the one order used
everywhere: the reference session, then a session, then its job (and the calibration last).
"""

from __future__ import annotations

from sqlalchemy.orm import Session as DB

from backend import repository as repo
from backend.db import enqueue_after_commit, on_commit
from backend.models import Job, Session, utcnow
from backend.states import FrameStatus, JobStatus, ReasonCode, SessionStatus, Stage, TaskName
from backend.storage import Storage


def mark_failed(
    job: Job, session: Session | None, reason: str, *, reason_code: ReasonCode | None = None
) -> None:
    """Record on the job (and its session) that it failed, with a reason a person can act on."""
    job.status = JobStatus.FAILED
    job.error = reason
    job.reason_code = reason_code
    job.finished_at = utcnow()
    if session is not None:
        session.status = SessionStatus.FAILED


def lock_reference(db: DB, campaign_id: str) -> Session | None:
    """The campaign's reference session, locked: take it before any other session's lock."""
    for _attempt in range(5):
        ref = repo.reference_session(db, campaign_id)
        if ref is None:
            return None
        locked = repo.get_session(db, ref.id, lock=True)
        if locked is not None:
            return locked
        # Deleted between the two reads: a new one may have come meanwhile.
    return None


def is_ready(db: DB, ref: Session | None) -> bool:
    """Whether measurement sessions can be fitted against ``ref`` now."""
    return (
        ref is not None
        and ref.status == SessionStatus.SUCCEEDED
        and repo.get_fit(db, ref.id, "result") is not None
    )


def failed_reason(db: DB, ref: Session) -> str:
    """Why a measurement session cannot be fitted against its failed reference, and what to do."""
    job = repo.latest_job(db, ref.id)
    error = (job.error if job is not None and job.error else "no error was recorded").rstrip(". ")
    retry = f" or retry its job (POST /api/v1/jobs/{job.id}/retry)" if job is not None else ""
    return (
        f"the campaign's reference session {ref.label!r} failed: {error}; upload a new reference session "
        f"(POST /api/v1/campaigns/{ref.campaign_id}/sessions: it replaces the failed one), or fix the reference and "
        f"reprocess it (POST /api/v1/sessions/{ref.id}/reprocess){retry}, and this session restarts by itself"
    )


def deleted_reason(ref: Session) -> str:
    return (
        f"the campaign's reference session {ref.label!r} was deleted while this session waited for it; "
        f"upload a new reference session (POST /api/v1/campaigns/{ref.campaign_id}/sessions) and this "
        "session restarts by itself"
    )


def no_reference_note(campaign_id: str) -> str:
    return (
        "waiting for a reference session: none uploaded yet; upload the campaign's reference session "
        f"(POST /api/v1/campaigns/{campaign_id}/sessions) and this session is fitted once it is processed"
    )


def follow(db: DB, job: Job, session: Session, ref: Session | None) -> None:
    """Move on a measurement session's running job, every frame of it measured, by the state of
    its campaign's reference ``ref`` (all three locked, ``ref`` first)."""
    if ref is None:
        job.stage, job.reason_code, job.error = (
            Stage.WAITING_REFERENCE,
            ReasonCode.NO_REFERENCE,
            no_reference_note(job.campaign_id),
        )
    elif is_ready(db, ref):
        job.stage, job.reason_code, job.error = Stage.FITTING, None, None
        enqueue_after_commit(db, TaskName.FIT_SESSION, job.id, True)
    elif ref.status == SessionStatus.FAILED:
        mark_failed(job, session, failed_reason(db, ref), reason_code=ReasonCode.REFERENCE_FAILED)
    else:
        job.stage, job.reason_code, job.error = Stage.WAITING_REFERENCE, None, None


def _waiting(
    db: DB,
    campaign_id: str,
    ref_id: str | None,
    stages: tuple[Stage, ...] = (Stage.WAITING_REFERENCE, Stage.WAITING_REFERENCE_FRAMES),
) -> list[tuple[Session, Job]]:
    """The campaign's jobs waiting for its reference (to be fitted, or for its scene to be
    measured with), each with its session, both locked."""
    out = []
    for stage in stages:
        for candidate in repo.jobs_in_stage(db, campaign_id, stage):
            if candidate.session_id is None or candidate.session_id == ref_id:
                continue
            session = repo.get_session(db, candidate.session_id, lock=True)
            job = repo.get_job(db, candidate.id, lock=True)
            if session is None or job is None or job.status != JobStatus.RUNNING or job.stage != stage:
                continue  # moved on meanwhile
            out.append((session, job))
    return out


def scene_note(campaign_id: str, ref: Session | None, *, uploaded: bool = False) -> str:
    """Why a measurement session's frames wait, and what to do (``uploaded``: a reference is
    being added in this transaction, so none is visible yet)."""
    if uploaded:
        return (
            "waiting for the first frames of the campaign's reference session, which give the scene "
            "(marker sizes, depths) that every frame is measured with"
        )
    if ref is None:
        return (
            "waiting for a reference session: none uploaded yet; its first frames give the scene "
            "(marker sizes, depths) that every frame is measured with; upload the campaign's reference "
            f"session (POST /api/v1/campaigns/{campaign_id}/sessions) and this session is measured then"
        )
    return f"waiting for the first frames of reference session {ref.label!r}, which give the scene"


def park_for_scene(job: Job, session: Session, ref: Session | None) -> None:
    """Hold a measurement session's frames until its reference's scene is measured (locked rows)."""
    job.stage = Stage.WAITING_REFERENCE_FRAMES
    job.reason_code = ReasonCode.NO_REFERENCE if ref is None else None
    job.error = scene_note(job.campaign_id, ref)


def wake_for_scene(db: DB, campaign_id: str, chunk_frames: int) -> int:
    """Send on the jobs whose frames waited for the campaign's scene, now measured: an open
    stream measures its pending frames, any other job starts again. Returns how many."""
    woken = _waiting(db, campaign_id, None, (Stage.WAITING_REFERENCE_FRAMES,))
    for session, job in woken:
        job.reason_code, job.error = None, None
        if session.streaming and session.open:
            job.stage = Stage.STREAMING
            pending = repo.frame_ids(db, session.id, [FrameStatus.PENDING])
            for i in range(0, len(pending), chunk_frames):
                enqueue_after_commit(db, TaskName.MEASURE_FRAMES, job.id, pending[i : i + chunk_frames])
        else:
            job.stage = Stage.QUEUED
            enqueue_after_commit(db, TaskName.START_SESSION, job.id)
    return len(woken)


def fail_dependents(db: DB, ref: Session, reason: str) -> int:
    """Fail every job waiting for the reference ``ref`` (locked by the caller) with ``reason``.

    Returns how many failed. Safe to run twice: the second run finds none waiting.
    """
    waiting = _waiting(db, ref.campaign_id, ref.id)
    for session, job in waiting:
        mark_failed(job, session, reason, reason_code=ReasonCode.REFERENCE_FAILED)
    return len(waiting)


def restart_dependents(db: DB, campaign_id: str, ref_id: str | None) -> int:
    """Restart the campaign's jobs that failed because of its reference, as the reference
    ``ref_id`` (locked by the caller) starts again or a new one is added (``None``), and drop
    the "none uploaded yet" note of those waiting. Returns how many restarted; running it
    twice restarts none the second time.

    A job restarts only if it is still its session's latest (a reprocess supersedes it).
    Those with every frame measured wait again, their frames kept, and are fitted once the
    reference succeeds (its fit wakes every waiting job); the others start again.
    """
    for _session, waiting in _waiting(db, campaign_id, ref_id):
        if waiting.reason_code == ReasonCode.NO_REFERENCE:
            waiting.reason_code = None
            waiting.error = (
                None
                if waiting.stage == Stage.WAITING_REFERENCE
                else scene_note(campaign_id, None, uploaded=True)
            )
    n = 0
    for candidate in repo.failed_jobs_with_reason(db, campaign_id, ReasonCode.REFERENCE_FAILED):
        if candidate.session_id is None or candidate.session_id == ref_id:
            continue
        session = repo.get_session(db, candidate.session_id, lock=True)
        job = repo.get_job(db, candidate.id, lock=True)
        if (
            session is None
            or job is None
            or job.status != JobStatus.FAILED
            or job.reason_code != ReasonCode.REFERENCE_FAILED
        ):
            continue
        latest = repo.latest_job(db, session.id)
        if latest is None or latest.id != job.id:
            continue
        job.error, job.reason_code, job.finished_at = None, None, None
        counts = repo.frame_counts(db, session.id)
        if counts[FrameStatus.PENDING] == 0 and counts[FrameStatus.MEASURED] + counts[FrameStatus.FAILED] > 0:
            job.status, job.stage = JobStatus.RUNNING, Stage.WAITING_REFERENCE
            session.status = SessionStatus.PROCESSING
        else:
            job.status, job.stage, job.progress = JobStatus.QUEUED, Stage.QUEUED, 0.0
            session.status = SessionStatus.PENDING
            enqueue_after_commit(db, TaskName.START_SESSION, job.id)
        n += 1
    return n


def replace_failed(db: DB, storage: Storage, campaign_id: str) -> None:
    """Remove the campaign's failed reference session (if any) for a new one, and restart the
    sessions that failed because of it; its files go once the transaction commits.

    A failed reference gave no hub frame to keep; the engineer's new reference takes its
    place (api.md: a campaign has one reference session at a time).
    """
    restart_dependents(db, campaign_id, None)
    failed = repo.reference_session(db, campaign_id)
    if failed is not None and failed.status == SessionStatus.FAILED:
        prefix = f"campaigns/{campaign_id}/sessions/{failed.id}"
        repo.delete_session(db, failed.id)
        on_commit(db, lambda: storage.delete_prefix(prefix))
