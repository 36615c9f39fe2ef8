"""The Celery tasks: each takes ids, hands off to :mod:`backend.services.processing`, and
records a failure on the job when it gives up.

Transient errors (the database or storage unreachable) are retried a bounded number of
times with exponential backoff; a task whose job was deleted ends quietly; any other error
fails the job with the reason and what to do next. While a task runs it touches its job
(:func:`backend.services.reconcile.heartbeat`), so that the workers' sweep never takes it for
a lost one. A failure that cannot be recorded because the database is away is sent on as a
``record_failure`` task, retried until the database is back; a transient one is not recorded
at all: the job is then not heard from, and the sweep sends it again once the database is back.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any

from celery import Task
from sqlalchemy.exc import DBAPIError, OperationalError

from backend.db import Database, TaskMessage
from backend.errors import DB_UNAVAILABLE
from backend.services import live, processing, reconcile
from backend.services.processing import Context, JobGone
from backend.settings import get_settings
from backend.states import TaskName
from backend.storage import Storage
from workers.celery_app import app, send

log = logging.getLogger(__name__)

_settings = get_settings()
TRANSIENT: tuple[type[BaseException], ...] = (OperationalError, DBAPIError, ConnectionError, TimeoutError)
_context: Context | None = None


def context() -> Context:
    """This worker process's database, storage and settings (made after the pool forks)."""
    global _context
    if _context is None:
        settings = get_settings()

        def sender(message: TaskMessage) -> None:
            send(settings, message)

        _context = Context(
            Database.from_url(settings.resolved_database_url, sender),
            Storage(settings.resolved_storage_url, settings.storage_options),
            settings,
        )
    return _context


def failure_reason(task: str, exc: BaseException, *, task_id: str, job_id: str, retries: int) -> str:
    """The job's error for a task that gave up: what happened and where to look.

    It is shown to clients, so it never holds the exception's class or text (which may name
    server paths); the worker's log has both, under the task id quoted here.
    """
    if isinstance(exc, TRANSIENT):
        return (
            f"{task} gave up after {retries} retries: the database or the storage could not be reached "
            f"(worker log reference {task_id}). Check that they are reachable, then "
            f"POST /api/v1/jobs/{job_id}/retry"
        )
    return (
        f"{task} failed unexpectedly (worker log reference {task_id}: the traceback is there); "
        f"POST /api/v1/jobs/{job_id}/retry once the cause is fixed"
    )


class FlapscopeTask(Task):  # type: ignore[misc]
    """Bounded retries with backoff on transient errors; the job marked failed on giving up."""

    autoretry_for = TRANSIENT
    max_retries = _settings.task_max_retries
    retry_backoff = True
    retry_backoff_max = _settings.task_retry_backoff_max_s
    # No jitter: the retries must span an outage (1, 2, 4, ... s up to the cap), not end in seconds.
    retry_jitter = False
    acks_late = True
    reject_on_worker_lost = True

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        job_id = args[0] if args else kwargs.get("job_id")
        with reconcile.heartbeat(context(), job_id if isinstance(job_id, str) else None):
            return super().__call__(*args, **kwargs)

    def on_failure(self, exc: BaseException, task_id: str, args: Any, kwargs: Any, einfo: Any) -> None:
        job_id = args[0] if args else kwargs.get("job_id")
        if not job_id:
            return
        log.error("task %s of job %s failed (reference %s)", self.name, job_id, task_id, exc_info=exc)
        reason = failure_reason(self.name, exc, task_id=task_id, job_id=job_id, retries=self.request.retries)
        try:
            processing.fail_job(context(), job_id, reason)
        except DB_UNAVAILABLE:
            if isinstance(exc, TRANSIENT):
                # The outage outlasted the retries: nothing failed but the database. The job is not
                # heard from any more; once the database is back the sweep sends it again.
                log.warning("job %s: the database is away; the sweep resumes it once it is back", job_id)
                return
            defer_failure(job_id, reason)
        except Exception:
            log.exception("could not record the failure of job %s", job_id)


def defer_failure(job_id: str, reason: str) -> None:
    """Record a job's failure once the database is back: a task retried until it is."""
    try:
        send(_settings, TaskMessage(TaskName.RECORD_FAILURE.value, (job_id, reason), countdown=1.0))
        log.warning("the failure of job %s is recorded once the database is back", job_id)
    except Exception:
        log.exception("could not record the failure of job %s, nor send it on: %s", job_id, reason)


def _run(step: Callable[..., None], *args: Any) -> None:
    try:
        step(context(), *args)
    except JobGone as exc:
        log.info("nothing to do: %s", exc)


@app.task(base=FlapscopeTask, name=TaskName.SOLVE_CALIBRATION.value)
def solve_calibration(job_id: str) -> None:
    """Solve a campaign's calibration from its stored target images."""
    _run(processing.solve_calibration, job_id)


@app.task(base=FlapscopeTask, name=TaskName.START_SESSION.value)
def start_session(job_id: str) -> None:
    """Queue detection of a session's frames in chunks."""
    _run(processing.start_session, job_id)


@app.task(base=FlapscopeTask, name=TaskName.MEASURE_FRAMES.value)
def measure_frames(job_id: str, frame_ids: list[str]) -> None:
    """Stage 1 of a chunk of frames: detect, match, triangulate."""
    _run(processing.measure_frames, job_id, frame_ids)


@app.task(base=FlapscopeTask, name=TaskName.FIT_SESSION.value)
def fit_session(job_id: str, final: bool) -> None:
    """Stage 2 of a session: flap, fits and points (provisional while a stream runs)."""
    _run(processing.fit_session, job_id, final)


class LiveTask(FlapscopeTask):
    """A live fit: retried as the others, but its failure is logged, not the session's: the
    live view misses that revolution, and the final fit over every frame is unaffected."""

    max_retries = 2

    def on_failure(self, exc: BaseException, task_id: str, args: Any, kwargs: Any, einfo: Any) -> None:
        log.error("live fit %s of job %s failed (reference %s)", args[1:2], args[:1], task_id, exc_info=exc)


@app.task(base=LiveTask, name=TaskName.LIVE_FIT.value)
def live_fit(job_id: str, revolution: int, completed_at: float) -> None:
    """One revolution of a streamed session fitted alone, for the live view."""
    _run(live.live_fit, job_id, revolution, completed_at)


@app.task(
    name=TaskName.RECORD_FAILURE.value,
    autoretry_for=TRANSIENT,
    max_retries=None,  # until the database is back
    retry_backoff=True,
    retry_backoff_max=_settings.task_retry_backoff_max_s,
    retry_jitter=False,
    acks_late=True,
)
def record_failure(job_id: str, reason: str) -> None:
    """Record a failure that happened while the database was away (a job finished since, or gone,
    is left as it is)."""
    processing.fail_job(context(), job_id, reason)
