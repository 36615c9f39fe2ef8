"""What every task step shares: its context, the rows it locks (in the one order used
everywhere: the reference session, then the session, then its job) and the session as
flapscope sees it."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from sqlalchemy.orm import Session as DB

from backend import repository as repo
from backend.db import Database
from backend.models import Job, Session
from backend.services import reference
from backend.settings import Settings
from backend.states import FrameStatus, Role
from backend.storage import Storage
from flapscope.formats import Frame as FrameSpec
from flapscope.formats import Session as SessionSpec


class JobGone(LookupError):
    """The job (or its session or campaign) was deleted: the task has nothing to do."""


@dataclass
class Context:
    """What a task needs: the database, the storage and the settings of this process."""

    database: Database
    storage: Storage
    settings: Settings


def locked_job(db: DB, job_id: str) -> Job:
    job = repo.get_job(db, job_id, lock=True)
    if job is None:
        raise JobGone(f"job {job_id} no longer exists")
    return job


def locked(db: DB, job_id: str) -> tuple[Session | None, Job]:
    """The job's session then the job, both locked, in the one order used everywhere."""
    job = repo.get_job(db, job_id)
    if job is None:
        raise JobGone(f"job {job_id} no longer exists")
    session = repo.get_session(db, job.session_id, lock=True) if job.session_id else None
    if job.session_id and session is None:
        raise JobGone(f"the session of job {job_id} no longer exists")
    return session, locked_job(db, job_id)


def locked_with_reference(db: DB, job_id: str) -> tuple[Session | None, Session | None, Job]:
    """The campaign's reference session (for a measurement session's job), the job's session
    and the job, all locked in the one order."""
    job = repo.get_job(db, job_id)
    if job is None:
        raise JobGone(f"job {job_id} no longer exists")
    first = repo.get_session(db, job.session_id) if job.session_id else None
    ref = (
        reference.lock_reference(db, job.campaign_id)
        if first is not None and first.role != Role.REFERENCE
        else None
    )
    session, job = locked(db, job_id)
    return ref, session, job


def session_spec(session: Session, frames: list[Any], *, every: bool = False) -> SessionSpec:
    """The session as flapscope's Session, with its measured frames (or ``every`` frame)."""
    return SessionSpec(
        campaign=str(session.spec.get("campaign", "")),
        label=session.label,
        role="reference" if session.role == Role.REFERENCE else "measurement",
        rotor_speed_rpm=session.rotor_speed_rpm,
        collective_deg=session.collective_deg,
        cyclic_deg=session.cyclic_deg,
        azimuths_per_rev=session.azimuths_per_rev,
        frames=tuple(
            FrameSpec(f.revolution, f.azimuth_index, f.left_path, f.right_path, f.time_s)
            for f in frames
            if every or f.status == FrameStatus.MEASURED
        ),
        collective_approach="up"
        if session.collective_approach == "up"
        else ("down" if session.collective_approach == "down" else None),
    )
