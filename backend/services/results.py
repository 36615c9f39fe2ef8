"""Reading back: campaigns, sessions, jobs, and sessions compared side by side.

Each result kind, as JSON, CSV or a zip of them, is read by :mod:`backend.services.kinds`.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from typing import Any

from sqlalchemy.orm import Session as DB

from backend import repository as repo
from backend.errors import InvalidContent, NotFound
from backend.models import Campaign, Job, Session
from backend.repository import PageRequest
from backend.result_schemas import ModeSetOut, SessionSummaryOut, TimeLawsOut
from backend.schemas import (
    CalibrationOut,
    CampaignOut,
    CampaignSummary,
    CompareOut,
    CompareSession,
    ComparisonOut,
    FlapRow,
    FrameCounts,
    FrameOut,
    JobOut,
    JobPage,
    SessionOut,
    SessionPage,
)
from backend.states import FrameStatus, JobKind, JobStatus, ReasonCode, Role, SessionStatus, Stage
from flapscope.analysis.compare import compare_results
from flapscope.analysis.cyclic_results import CyclicResults
from flapscope.analysis.laws import TimeLaws
from flapscope.rotor.flap import FlapTable

MAX_COMPARE = 20


def job_out(job: Job) -> JobOut:
    return JobOut.model_validate(job, from_attributes=True)


def sessions_out(db: DB, sessions: Sequence[Session]) -> list[SessionOut]:
    """Each session with its frame counts, latest job and whether its results are provisional
    (a few queries for all of them, not a few per session)."""
    ids = [s.id for s in sessions]
    stats = repo.frame_stats(db, ids)
    jobs = repo.latest_jobs(db, ids)
    provisional = repo.provisional_flags(db, ids, "flap")
    out = []
    for session in sessions:
        counts, revolutions = stats[session.id]
        job = jobs.get(session.id)
        out.append(
            SessionOut(
                id=session.id,
                campaign_id=session.campaign_id,
                label=session.label,
                role=session.role,
                status=session.status,
                rotor_speed_rpm=session.rotor_speed_rpm,
                collective_deg=session.collective_deg,
                collective_approach=session.collective_approach,  # type: ignore[arg-type]
                cyclic_deg=session.cyclic_deg,
                azimuths_per_rev=session.azimuths_per_rev,
                streaming=session.streaming,
                open=session.open,
                provisional=provisional.get(session.id, False),
                frames=FrameCounts(total=sum(counts.values()), revolutions=revolutions, **counts),
                job=job_out(job) if job is not None else None,
                created_at=session.created_at,
            )
        )
    return out


def session_out(db: DB, session: Session) -> SessionOut:
    return sessions_out(db, [session])[0]


def get_session(db: DB, session_id: str) -> Session:
    session = repo.get_session(db, session_id)
    if session is None:
        raise NotFound(f"no session {session_id!r}")
    return session


def get_campaign(db: DB, campaign_id: str) -> Campaign:
    campaign = repo.get_campaign(db, campaign_id)
    if campaign is None:
        raise NotFound(f"no campaign {campaign_id!r}")
    return campaign


def get_job(db: DB, job_id: str) -> JobOut:
    job = repo.get_job(db, job_id)
    if job is None:
        raise NotFound(f"no job {job_id!r}")
    return job_out(job)


def list_campaigns(
    db: DB, *, name: str | None = None, page: PageRequest = repo.EVERY
) -> tuple[list[CampaignSummary], int]:
    rows, total = repo.list_campaigns(db, name=name, page=page)
    summaries = [
        CampaignSummary(id=c.id, name=c.name, session_count=n, created_at=c.created_at) for c, n in rows
    ]
    return summaries, total


def find_sessions(
    db: DB,
    page: PageRequest,
    *,
    campaign_id: str | None = None,
    label: str | None = None,
    statuses: Sequence[SessionStatus] = (),
    role: Role | None = None,
) -> SessionPage:
    rows, total = repo.find_sessions(
        db, campaign_id=campaign_id, label=label, statuses=statuses, role=role, page=page
    )
    return SessionPage(items=sessions_out(db, rows), total=total, limit=page.limit or 0, offset=page.offset)


def campaign_sessions(
    db: DB,
    campaign_id: str,
    page: PageRequest,
    *,
    label: str | None = None,
    statuses: Sequence[SessionStatus] = (),
    role: Role | None = None,
) -> SessionPage:
    """A campaign's sessions, filtered and paged; 404 for no such campaign."""
    campaign = get_campaign(db, campaign_id)
    return find_sessions(db, page, campaign_id=campaign.id, label=label, statuses=statuses, role=role)


def find_jobs(
    db: DB,
    page: PageRequest,
    *,
    campaign_id: str | None = None,
    session_id: str | None = None,
    kinds: Sequence[JobKind] = (),
    statuses: Sequence[JobStatus] = (),
    stages: Sequence[Stage] = (),
    reason_codes: Sequence[ReasonCode] = (),
) -> JobPage:
    rows, total = repo.find_jobs(
        db,
        campaign_id=campaign_id,
        session_id=session_id,
        kinds=kinds,
        statuses=statuses,
        stages=stages,
        reason_codes=reason_codes,
        page=page,
    )
    return JobPage(items=[job_out(j) for j in rows], total=total, limit=page.limit or 0, offset=page.offset)


def frames(
    db: DB, session_id: str, page: PageRequest, *, statuses: Sequence[FrameStatus] = ()
) -> tuple[list[FrameOut], int]:
    """A session's frames (of ``statuses``), paged; 404 for no such session."""
    session = get_session(db, session_id)
    rows, total = repo.find_frames(db, session.id, statuses=statuses, page=page)
    return [FrameOut.model_validate(f, from_attributes=True) for f in rows], total


def calibration_std(solved: dict[str, Any] | None) -> dict[str, float] | None:
    """A solved calibration.json's parameter standard deviations: its ``std``, or the square roots
    of its ``covariance``'s diagonal (docs/calibration.md); None with neither."""
    if not solved:
        return None
    std = solved.get("std")
    if isinstance(std, dict) and std:
        return {str(k): float(v) for k, v in std.items()}
    cov = solved.get("covariance")
    if isinstance(cov, dict) and cov.get("parameters"):
        names, matrix = cov["parameters"], cov["matrix"]
        return {str(n): float(max(matrix[i][i], 0.0)) ** 0.5 for i, n in enumerate(names)}
    return None


def campaign_out(db: DB, campaign_id: str) -> CampaignOut:
    campaign = get_campaign(db, campaign_id)
    cal = repo.get_calibration(db, campaign.id)
    if cal is None:  # pragma: no cover - added with its campaign
        raise NotFound(f"campaign {campaign_id!r} has no calibration")
    cal_job = repo.calibration_job(db, campaign.id)
    rms = (cal.solved or {}).get("rms_px")
    sessions = repo.list_sessions(db, campaign.id)
    return CampaignOut(
        id=campaign.id,
        name=campaign.name,
        created_at=campaign.created_at,
        spec=campaign.spec,
        calibration=CalibrationOut(
            kind=cal.kind,
            status=cal.status,
            image_size=[cal.image_width, cal.image_height],
            rms_px=float(rms) if isinstance(rms, int | float) else None,
            error=cal.error,
            report=cal.report,
            std=calibration_std(cal.solved),
            job_id=cal_job.id if cal_job is not None else None,
            scene=cal.scene,
            doctor=cal.doctor,
        ),
        sessions=sessions_out(db, sessions),
    )


def _difference(db: DB, a: Session, b: Session) -> ComparisonOut:
    """A - B of two sessions' stored flap, laws and (both cyclic) cyclic deltas, with combined U95."""

    def fit(s: Session, kind: str) -> Any:
        f = repo.get_fit(db, s.id, kind)
        return None if f is None else f.data

    flaps = [fit(s, "flap") for s in (a, b)]
    laws = [fit(s, "laws") for s in (a, b)]
    cyclic = []
    for s in (a, b):
        stored = repo.get_campaign_result(db, s.campaign_id, "cyclic")
        entries = [] if stored is None else CyclicResults.from_dict(stored.data).results
        cyclic.append(next((e for e in entries if e.label == s.label and e.paired), None))
    cyc_pair = (cyclic[0], cyclic[1]) if cyclic[0] is not None and cyclic[1] is not None else None
    comp = compare_results(
        a.id,
        b.id,
        flap=(FlapTable.from_dict(flaps[0]), FlapTable.from_dict(flaps[1])) if None not in flaps else None,
        laws=(TimeLaws.from_dict(laws[0]), TimeLaws.from_dict(laws[1])) if None not in laws else None,
        cyclic=cyc_pair,
    )
    return ComparisonOut.model_validate({**comp.to_dict(), "a_label": a.label, "b_label": b.label})


def compare(db: DB, ids: Sequence[str], *, diff: bool = False) -> CompareOut:
    """Results of sessions from any campaigns, side by side; with ``diff``, the first minus each other."""
    ids = [i for i in dict.fromkeys(x.strip() for x in ids) if i]
    if not ids:
        raise InvalidContent("sessions: give one or more session ids, comma separated (?sessions=ID,ID)")
    if len(ids) > MAX_COMPARE:
        raise InvalidContent(
            f"sessions: at most {MAX_COMPARE} sessions can be compared at once, not {len(ids)}"
        )
    malformed = [i for i in ids if not re.fullmatch(r"[0-9a-f]{32}", i)]
    if malformed:
        raise InvalidContent(
            f"sessions: {', '.join(repr(m) for m in malformed[:5])} are not session ids (32 hex digits)"
        )
    found = repo.sessions_by_ids(db, ids)
    missing = sorted(set(ids) - {s.id for s in found})
    if missing:
        raise NotFound(f"no session {', '.join(repr(m) for m in missing)}")
    if diff and len(ids) < 2:
        raise InvalidContent("diff=true: give two or more session ids; the first is compared with each other")
    out = []
    names = repo.campaign_names(db, [s.campaign_id for s in found])
    for s in found:
        fits = {k: repo.get_fit(db, s.id, k) for k in ("modes", "laws", "summary")}
        out.append(
            CompareSession(
                session=session_out(db, s),
                campaign_name=names.get(s.campaign_id, ""),
                flap=[FlapRow(**r) for r in repo.flap_rows(db, s.id)],
                modes=None if fits["modes"] is None else ModeSetOut.model_validate(fits["modes"].data),
                laws=None if fits["laws"] is None else TimeLawsOut.model_validate(fits["laws"].data),
                summary=None
                if fits["summary"] is None
                else SessionSummaryOut.model_validate(fits["summary"].data),
            )
        )
    differences = None
    if diff:
        by_id = {s.id: s for s in found}
        first = by_id[ids[0]]
        differences = [_difference(db, first, by_id[i]) for i in ids[1:]]
    return CompareOut(sessions=out, differences=differences)
