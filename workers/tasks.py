"""The Celery tasks: each takes ids, hands off to :mod:`backend.services.processing`, and
records a failure on the job when it gives up.

Transient errors (the database or storage unreachable) are retried a bounded number of
times with exponential backoff; a task whose job was deleted ends quietly; any other error
fails the job with the reason and what to do next.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any

from celery import Task
from sqlalchemy.exc import DBAPIError, OperationalError

from backend.db import Database, TaskMessage
from backend.services import processing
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


class FlapscopeTask(Task):  # type: ignore[misc]
    """Bounded retries with backoff on transient errors; the job marked failed on giving up."""

    autoretry_for = TRANSIENT
    max_retries = _settings.task_max_retries
    retry_backoff = True
    retry_backoff_max = _settings.task_retry_backoff_max_s
    retry_jitter = True
    acks_late = True
    reject_on_worker_lost = True

    def on_failure(self, exc: BaseException, task_id: str, args: Any, kwargs: Any, einfo: Any) -> None:
        job_id = args[0] if args else kwargs.get("job_id")
        if not job_id:
            return
        if isinstance(exc, TRANSIENT):
            reason = (
                f"{self.name} gave up after {self.request.retries} retries: {type(exc).__name__}: {exc}. "
                f"Check that the database and storage are reachable, then POST /api/v1/jobs/{job_id}/retry"
            )
        else:
            reason = (
                f"{self.name} failed: {type(exc).__name__}: {exc}. The worker's log has the traceback; "
                f"POST /api/v1/jobs/{job_id}/retry once the cause is fixed"
            )
        try:
            processing.fail_job(context(), job_id, reason)
        except Exception:
            log.exception("could not record the failure of job %s", job_id)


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
