"""Jobs: progress of a session's or a calibration's processing, and retry."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query, status

from backend.api.common import CampaignFilter, JobId, PageDep, SessionFilter, errors
from backend.deps import PlatformDep, QueueReady, ReadToken, WriteToken
from backend.schemas import JobOut, JobPage
from backend.services import manage, results
from backend.states import JobKind, JobStatus, ReasonCode, Stage

router = APIRouter(prefix="/api/v1/jobs", tags=["jobs"])


@router.get(
    "",
    response_model=JobPage,
    responses=errors(401),
    summary="Jobs of any campaigns, filtered and paged: {items, total, limit, offset}, oldest first",
)
def list_jobs(
    platform: PlatformDep,
    _token: ReadToken,
    page: PageDep,
    campaign: CampaignFilter = None,
    session: SessionFilter = None,
    kind: Annotated[
        list[JobKind] | None, Query(description="only jobs of this kind; repeat for several")
    ] = None,
    status: Annotated[
        list[JobStatus] | None, Query(description="only jobs of this status; repeat for several")
    ] = None,
    stage: Annotated[
        list[Stage] | None, Query(description="only jobs at this stage (its code); repeat for several")
    ] = None,
    reason_code: Annotated[
        list[ReasonCode] | None, Query(description="only jobs with this reason code; repeat for several")
    ] = None,
) -> JobPage:
    with platform.database.transaction(read_only=True) as db:
        return results.find_jobs(
            db,
            page,
            campaign_id=campaign,
            session_id=session,
            kinds=kind or (),
            statuses=status or (),
            stages=stage or (),
            reason_codes=reason_code or (),
        )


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
    responses=errors(401, 404, 409, 503),
    dependencies=[QueueReady],
    summary="Run a failed (or stalled running) job again (failed frames are measured again)",
)
def retry_job(job_id: JobId, platform: PlatformDep, _token: WriteToken) -> JobOut:
    with platform.database.transaction() as db:
        job = manage.retry_job(db, job_id, stalled_after_s=platform.settings.stalled_job_after_s)
        return results.job_out(job)
