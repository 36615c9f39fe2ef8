"""Deleting, reprocessing and retrying: each a state change plus the tasks it queues.

Deleting a reference session fails the measurement sessions waiting on it; reprocessing a
reference or retrying its job restarts those that failed because of it
(:mod:`backend.services.reference`).
"""

from __future__ import annotations

from datetime import UTC

from sqlalchemy.orm import Session as DB

from backend import repository as repo
from backend.db import enqueue_after_commit, on_commit
from backend.errors import Conflict, NotFound
from backend.models import Job, Session, utcnow
from backend.services import reference
from backend.services.campaign_results import refresh_cyclic
from backend.states import (
    CalibrationStatus,
    FrameStatus,
    JobKind,
    JobStatus,
    Role,
    SessionStatus,
    Stage,
    TaskName,
)
from backend.storage import Storage


def _session(db: DB, session_id: str) -> Session:
    session = repo.get_session(db, session_id, lock=True)
    if session is None:
        raise NotFound(f"no session {session_id!r}")
    return session


def delete_campaign(db: DB, storage: Storage, campaign_id: str) -> None:
    """Remove a campaign, everything it holds, and its files (once the delete has committed)."""
    if repo.get_campaign(db, campaign_id) is None:
        raise NotFound(f"no campaign {campaign_id!r}")
    repo.delete_campaign(db, campaign_id)
    on_commit(db, lambda: storage.delete_prefix(f"campaigns/{campaign_id}"))


def delete_session(db: DB, storage: Storage, session_id: str) -> None:
    """Remove a session, its results and its files; a reference's waiting sessions fail, saying so."""
    session = _session(db, session_id)
    if session.role == Role.REFERENCE:
        reference.fail_dependents(db, session, reference.deleted_reason(session))
    prefix = f"campaigns/{session.campaign_id}/sessions/{session.id}"
    campaign_id, was_fitted = session.campaign_id, session.role == Role.MEASUREMENT
    repo.delete_session(db, session.id)
    if was_fitted:
        refresh_cyclic(db, campaign_id)  # the campaign's cyclic deltas without it
    on_commit(db, lambda: storage.delete_prefix(prefix))


def _start(db: DB, job: Job) -> None:
    calibration = repo.get_calibration(db, job.campaign_id, lock=True)
    if calibration is not None and calibration.status == CalibrationStatus.PENDING:
        job.stage = Stage.WAITING_CALIBRATION
    else:
        enqueue_after_commit(db, TaskName.START_SESSION, job.id)


def reprocess_session(db: DB, session_id: str) -> Job:
    """Measure and fit a session again from its stored images, as a new job."""
    session = _session(db, session_id)
    if session.streaming and session.open:
        raise Conflict(f"session {session.label!r} is still streaming; close it before reprocessing")
    previous = repo.latest_job(db, session.id)
    job = Job(kind=JobKind.SESSION, campaign_id=session.campaign_id, session_id=session.id)
    repo.add(db, job)
    if previous is not None and previous.status in (JobStatus.QUEUED, JobStatus.RUNNING):
        previous = repo.get_job(db, previous.id, lock=True) or previous
        previous.status, previous.error = JobStatus.FAILED, f"superseded by job {job.id} (reprocess)"
    repo.reset_frames(db, session.id, list(FrameStatus))
    repo.delete_results(db, session.id)
    session.status = SessionStatus.PENDING
    if session.role == Role.REFERENCE:
        # Sessions that failed because of it wait for it again (before the calibration's lock:
        # the one order).
        reference.restart_dependents(db, session.campaign_id, session.id)
    else:
        refresh_cyclic(db, session.campaign_id)  # its flap is gone until it is fitted again
    _start(db, job)
    return job


def _stalled_for(job: Job) -> float:
    """Seconds since the job was last heard from (its row changed, or a worker's heartbeat)."""
    updated = job.updated_at if job.updated_at.tzinfo else job.updated_at.replace(tzinfo=UTC)
    return (utcnow() - updated).total_seconds()


def retry_job(db: DB, job_id: str, *, stalled_after_s: float = 600.0) -> Job:
    """Run a failed job again (a queued one is sent again); failed frames are measured again.

    A running job not heard from for ``stalled_after_s`` (no change, no worker's heartbeat) is
    retried too: its messages were lost, and measured frames are kept.
    """
    job = repo.get_job(db, job_id)
    if job is None:
        raise NotFound(f"no job {job_id!r}")
    session = _session(db, job.session_id) if job.session_id else None
    job = repo.get_job(db, job_id, lock=True) or job
    if job.status == JobStatus.RUNNING:
        if session is not None and session.streaming and session.open:
            raise Conflict(f"job {job.id} is streaming; close the stream first")
        idle = _stalled_for(job)
        if idle < stalled_after_s:
            raise Conflict(
                f"job {job.id} is running (stage {job.stage.value!r}, last heard from {idle:.0f} s ago); a "
                f"running job can be retried once no worker has been heard from on it for {stalled_after_s:g} s "
                "(FLAPSCOPE_STALLED_JOB_AFTER_S; the workers' sweep sends it on by itself then)"
            )
    elif job.status not in (JobStatus.FAILED, JobStatus.QUEUED):
        raise Conflict(
            f"job {job.id} is {job.status}; only a failed (or a queued, or a stalled running) job can be retried"
        )
    if session is not None:
        latest = repo.latest_job(db, session.id)
        if latest is not None and latest.id != job.id:
            raise Conflict(f"job {job.id} was superseded by job {latest.id}; retry that one")
    job.status, job.stage, job.error, job.progress = JobStatus.QUEUED, Stage.QUEUED, None, 0.0
    job.reason_code = None
    if job.kind == JobKind.CALIBRATION:
        calibration = repo.get_calibration(db, job.campaign_id, lock=True)
        if calibration is not None:
            calibration.status, calibration.error = CalibrationStatus.PENDING, None
        for s in repo.list_sessions(db, job.campaign_id):
            sj = repo.latest_job(db, s.id)
            if sj is not None and sj.status == JobStatus.FAILED:
                sj.status, sj.stage, sj.error, sj.reason_code = (
                    JobStatus.QUEUED,
                    Stage.WAITING_CALIBRATION,
                    None,
                    None,
                )
                s.status = SessionStatus.PENDING
        enqueue_after_commit(db, TaskName.SOLVE_CALIBRATION, job.id)
        return job
    if session is not None:
        repo.reset_frames(db, session.id, [FrameStatus.FAILED])
        session.status = SessionStatus.PENDING
        if session.role == Role.REFERENCE:
            # Sessions that failed because of it wait for it again (before the calibration's
            # lock: the one order).
            reference.restart_dependents(db, session.campaign_id, session.id)
    else:
        refresh_cyclic(db, session.campaign_id)  # its flap is gone until it is fitted again
    _start(db, job)
    return job
