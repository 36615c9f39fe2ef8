"""Nothing in flight is lost for good: the database's jobs reconciled with what the broker holds.

Every task in progress touches its job every ``FLAPSCOPE_JOB_HEARTBEAT_S`` (:func:`heartbeat`),
so a queued or running job not heard from for ``FLAPSCOPE_STALLED_JOB_AFTER_S`` has no worker
on it. If the broker holds no message of it either (a broker restarted without persistence, a
message refused during an outage, a worker killed with its messages), nothing ever would move
it on: :func:`sweep` sends again what its stored state implies, as a redelivered step does
(docs/platform.md, "Faults and recovery"). Every step is safe to run twice, so a message sent
again that was not lost after all costs a repeat, never a wrong or doubled result.
"""

from __future__ import annotations

import contextlib
import logging
import threading
from collections.abc import Iterator
from datetime import datetime, timedelta

from sqlalchemy.orm import Session as DB

from backend import repository as repo
from backend.db import enqueue_after_commit
from backend.models import Job, utcnow
from backend.services import reference
from backend.services.jobs import Context
from backend.states import CalibrationStatus, FrameStatus, JobKind, JobStatus, SessionStatus, Stage, TaskName

log = logging.getLogger(__name__)


Steps = list[tuple[TaskName, tuple[object, ...]]]
WAKE = "wake"  # the scene is kept but the wake-up of the jobs waiting for it was lost


def _next_steps(db: DB, ctx: Context, job: Job) -> Steps | str:
    """The messages that move ``job`` on from its stored state; or :data:`WAKE`; or what the job
    legitimately waits for (nothing is sent)."""
    if job.kind == JobKind.CALIBRATION:
        return [(TaskName.SOLVE_CALIBRATION, (job.id,))]
    session = repo.get_session(db, job.session_id) if job.session_id else None
    if session is None:
        return "its session is gone"
    if job.stage == Stage.WAITING_CALIBRATION:
        calibration = repo.get_calibration(db, job.campaign_id)
        if calibration is not None and calibration.status == CalibrationStatus.PENDING:
            return "the calibration, which has a job of its own"
        return [(TaskName.START_SESSION, (job.id,))]  # solved or failed meanwhile: start says which
    if job.status == JobStatus.QUEUED or job.stage in (Stage.QUEUED, Stage.MEASURING, Stage.FITTING):
        # A start sent again re-sends what the state implies: the pending chunks, or the fit.
        return [(TaskName.START_SESSION, (job.id,))]
    if job.stage == Stage.WAITING_REFERENCE:
        ref = repo.reference_session(db, job.campaign_id)
        if ref is None or ref.status not in (SessionStatus.SUCCEEDED, SessionStatus.FAILED):
            return "its reference session"
        return [(TaskName.FIT_SESSION, (job.id, True))]  # fitted, or failed with it
    if job.stage == Stage.WAITING_REFERENCE_FRAMES:
        calibration = repo.get_calibration(db, job.campaign_id)
        if calibration is None or calibration.scene is None:
            return "the reference's first frames"
        return WAKE
    if job.stage == Stage.STREAMING:
        pending = repo.frame_ids(db, session.id, [FrameStatus.PENDING])
        n = ctx.settings.chunk_frames
        if not pending:
            return "the rig's next frame"
        return [(TaskName.MEASURE_FRAMES, (job.id, pending[i : i + n])) for i in range(0, len(pending), n)]
    return f"stage {job.stage.value}"


def resend(ctx: Context, job_id: str, *, stalled_before: datetime) -> bool:
    """Send again what a stalled job's state implies; True if anything was sent."""
    wake_campaign = None
    with ctx.database.transaction() as db:
        job = repo.lock_stalled_job(db, job_id, stalled_before)
        if job is None:
            return False  # moved on, heard from, or another sweeper has it
        steps = _next_steps(db, ctx, job)
        if isinstance(steps, str) and steps != WAKE:
            log.debug("job %s waits for %s", job.id, steps)
            return False
        job.updated_at = utcnow()  # not again before another stalled period
        if isinstance(steps, str):
            wake_campaign = job.campaign_id
        else:
            for name, args in steps:
                enqueue_after_commit(db, name, *args)
            log.warning(
                "job %s (%s, stage %s) was not heard from and the broker held none of its messages: "
                "sent again %s",
                job.id,
                job.status.value,
                job.stage.value,
                ", ".join(sorted({n.value for n, _a in steps})),
            )
    if wake_campaign is not None:
        # Its own transaction: sessions and jobs are locked in the one order there.
        with ctx.database.transaction() as db:
            n = reference.wake_for_scene(db, wake_campaign, ctx.settings.chunk_frames)
        log.warning(
            "campaign %s: %d job(s) waiting for the scene sent on (their wake-up was lost)", wake_campaign, n
        )
    return True


def sweep(ctx: Context, held: set[str] | None, *, limit: int = 2000) -> list[str]:
    """Send again what every stalled job's state implies, unless the broker holds a message of it.

    ``held``: the job ids the broker has a message for (``None``: the broker cannot be looked
    into, so only jobs silent for the visibility timeout are taken for lost). Returns the ids of
    the jobs whose messages were sent again.
    """
    s = ctx.settings
    silent = s.stalled_job_after_s if held is not None else float(s.visibility_timeout_s)
    before = utcnow() - timedelta(seconds=silent)
    with ctx.database.transaction(read_only=True) as db:
        candidates = repo.stalled_jobs(db, before, limit=limit)
    sent = []
    for job_id in candidates:
        if held is not None and job_id in held:
            continue  # waiting its turn in the queue
        if resend(ctx, job_id, stalled_before=before):
            sent.append(job_id)
    return sent


@contextlib.contextmanager
def heartbeat(ctx: Context, job_id: str | None) -> Iterator[None]:
    """While the block runs, touch the job every ``FLAPSCOPE_JOB_HEARTBEAT_S``: a job heard from
    is never taken for a lost one. A touch that fails (the database away) is let go."""
    if not job_id:
        yield
        return
    stop = threading.Event()

    def beat() -> None:
        while True:
            try:
                with ctx.database.transaction() as db:
                    repo.touch_job(db, job_id)
            except Exception as exc:  # the task itself meets the outage and retries
                log.debug("heartbeat of job %s failed: %s", job_id, exc)
            if stop.wait(ctx.settings.job_heartbeat_s):
                return

    thread = threading.Thread(target=beat, name=f"heartbeat-{job_id[:8]}", daemon=True)
    thread.start()
    try:
        yield
    finally:
        stop.set()
        thread.join(timeout=5.0)
