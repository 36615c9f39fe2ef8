"""Jobs: progress of a session's or a calibration's processing, and retry."""

from __future__ import annotations

from fastapi import APIRouter, status

from backend.api.common import JobId, errors
from backend.deps import PlatformDep, ReadToken, WriteToken
from backend.schemas import JobOut
from backend.services import manage, results

router = APIRouter(prefix="/api/v1/jobs", tags=["jobs"])


@router.get(
    "/{job_id}",
    response_model=JobOut,
    responses=errors(401, 404),
    summary="A job: status (queued, running, succeeded, failed), progress 0-1, stage, error",
)
def get_job(job_id: JobId, platform: PlatformDep, _token: ReadToken) -> JobOut:
    with platform.database.transaction(read_only=True) as db:
        return results.get_job(db, job_id)


@router.post(
    "/{job_id}/retry",
    status_code=status.HTTP_202_ACCEPTED,
    response_model=JobOut,
    responses=errors(401, 404, 409),
    summary="Run a failed (or stalled running) job again (failed frames are measured again)",
)
def retry_job(job_id: JobId, platform: PlatformDep, _token: WriteToken) -> JobOut:
    with platform.database.transaction() as db:
        job = manage.retry_job(db, job_id, stalled_after_s=platform.settings.stalled_job_after_s)
        return results.job_out(job)
