"""Reading back: campaigns, sessions, jobs and every kind of result, as JSON rows or CSV.

Result rows come from the tables (flap, points) or the stored fits (modes, time laws,
spectra, lead-lag); CSV flattens nested values into columns (``a.b``, ``c[0]``) and
expands lists of objects into one row each, so that any result opens in a spreadsheet.
"""

from __future__ import annotations

import csv
import io
import re
from collections.abc import Sequence
from typing import Any

from sqlalchemy.orm import Session as DB

from backend import repository as repo
from backend.errors import Conflict, InvalidContent, NotFound
from backend.models import Campaign, Job, Session
from backend.repository import PageRequest
from backend.schemas import (
    CalibrationOut,
    CampaignOut,
    CampaignSummary,
    CompareOut,
    CompareSession,
    FlapRow,
    FrameCounts,
    FrameOut,
    JobOut,
    JobPage,
    SessionOut,
    SessionPage,
)
from backend.states import FrameStatus, JobKind, JobStatus, ReasonCode, Role, SessionStatus, Stage
from flapscope.formats import parse_campaign

FIT_KINDS = ("modes", "laws", "leadlag", "summary")
MAX_COMPARE = 20


def job_out(job: Job) -> JobOut:
    return JobOut.model_validate(job, from_attributes=True)


def sessions_out(db: DB, sessions: Sequence[Session]) -> list[SessionOut]:
    """Each session with its frame counts, latest job and whether its results are provisional
    (a few queries for all of them, not a few per session)."""
    ids = [s.id for s in sessions]
    stats = repo.frame_stats(db, ids)
    jobs = repo.latest_jobs(db, ids)
    results = repo.fits_of_kind(db, ids, "result")
    out = []
    for session in sessions:
        counts, revolutions = stats[session.id]
        job = jobs.get(session.id)
        result = results.get(session.id)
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
                provisional=bool(result is not None and result.provisional),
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
            job_id=cal_job.id if cal_job is not None else None,
            scene=cal.scene,
            doctor=cal.doctor,
        ),
        sessions=sessions_out(db, sessions),
    )


def flap(db: DB, session_id: str) -> list[dict[str, Any]]:
    return repo.flap_rows(db, get_session(db, session_id).id)


def points(db: DB, session_id: str) -> list[dict[str, Any]]:
    return repo.point_rows(db, get_session(db, session_id).id)


def fit(db: DB, session_id: str, kind: str) -> Any:
    """A stored fit of a session; 409 while there is none yet, saying why."""
    session = get_session(db, session_id)
    row = repo.get_fit(db, session.id, kind)
    if row is None:
        if session.role == Role.REFERENCE and kind in ("modes", "laws", "leadlag"):
            raise Conflict(f"{session.label!r} is the reference session: it has no {kind} (its flap is zero)")
        raise Conflict(f"session {session.label!r} has no {kind} yet (status {session.status})")
    return row.data


def spectra(db: DB, session_id: str) -> list[dict[str, Any]]:
    """The FFT spectrum of each marker's time law: taken from the laws."""
    laws = fit(db, session_id, "laws")
    out = []
    for law in laws if isinstance(laws, list) else []:
        if isinstance(law, dict) and "spectrum" in law:
            keys = {k: v for k, v in law.items() if not isinstance(v, list | dict)}
            out.append({**keys, "spectrum": law["spectrum"]})
    return out


def cyclic(db: DB, campaign_id: str) -> list[dict[str, Any]]:
    """Cyclic-pitch deltas of a campaign, from its fitted measurement sessions."""
    campaign = get_campaign(db, campaign_id)
    sessions = [
        s
        for s in repo.list_sessions(db, campaign.id)
        if s.role == Role.MEASUREMENT and s.status == SessionStatus.SUCCEEDED
    ]
    fits = repo.fits_of_kind(db, [s.id for s in sessions], "result")
    if not fits:
        return []
    from backend.services.processing import _session_spec
    from flapscope import pipeline

    spec = parse_campaign(campaign.spec, "campaign.json")
    # Each stored result (SessionResult.to_dict) carries its full flap table.
    pairs = [(_session_spec(s, []), fits[s.id].data) for s in sessions if s.id in fits]
    return list(pipeline.cyclic_results(spec, pairs))


def compare(db: DB, ids: Sequence[str]) -> CompareOut:
    """Results of sessions from any campaigns, side by side."""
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
    out = []
    names = repo.campaign_names(db, [s.campaign_id for s in found])
    for s in found:
        fits = {k: repo.get_fit(db, s.id, k) for k in ("modes", "laws", "summary")}
        out.append(
            CompareSession(
                session=session_out(db, s),
                campaign_name=names.get(s.campaign_id, ""),
                flap=[FlapRow(**r) for r in repo.flap_rows(db, s.id)],
                modes=_list(fits["modes"].data if fits["modes"] else []),
                laws=_list(fits["laws"].data if fits["laws"] else []),
                summary=fits["summary"].data if fits["summary"] else None,
            )
        )
    return CompareOut(sessions=out)


def _list(value: Any) -> list[dict[str, Any]]:
    return [v for v in value if isinstance(v, dict)] if isinstance(value, list) else []


# CSV ------------------------------------------------------------------------------------


def _flatten(value: Any, prefix: str, out: dict[str, Any]) -> None:
    if isinstance(value, dict):
        for k, v in value.items():
            _flatten(v, f"{prefix}.{k}" if prefix else str(k), out)
    elif isinstance(value, list) and not any(isinstance(v, dict | list) for v in value):
        for i, v in enumerate(value):
            out[f"{prefix}[{i}]"] = v
    elif isinstance(value, list):
        out[prefix] = repr(value)
    else:
        out[prefix] = value


def _pop_path(row: dict[str, Any], path: str) -> Any:
    """Remove and return the value at a dotted ``path`` of a (copied) nested dict, or None."""
    *parents, last = path.split(".")
    node: Any = row
    for key in parents:
        if not isinstance(node, dict) or not isinstance(node.get(key), dict):
            return None
        node[key] = dict(node[key])
        node = node[key]
    return node.pop(last, None) if isinstance(node, dict) else None


def tabulate(rows: Any, explode: str | None = None, drop: tuple[str, ...] = ()) -> list[dict[str, Any]]:
    """Flat rows of a result: nested keys joined with '.', lists of numbers as ``name[i]``.

    ``explode`` (a dotted path) names a list of objects that becomes one row each, or an
    object of equal-length lists (a spectrum) that becomes one row per index; ``drop``
    leaves out top-level keys (long series that have their own table).
    """
    if isinstance(rows, dict):
        rows = [rows]
    flat: list[dict[str, Any]] = []
    for row in rows if isinstance(rows, list) else []:
        if not isinstance(row, dict):
            continue
        base = {k: v for k, v in row.items() if k not in drop}
        inner = _pop_path(base, explode) if explode else None
        head: dict[str, Any] = {}
        _flatten(base, "", head)
        if isinstance(inner, list) and inner and all(isinstance(i, dict) for i in inner):
            for item in inner:
                out = dict(head)
                _flatten(item, explode or "", out)
                flat.append(out)
        elif isinstance(inner, dict) and any(isinstance(v, list) for v in inner.values()):
            lists = {k: v for k, v in inner.items() if isinstance(v, list)}
            scalars = {f"{explode}.{k}": v for k, v in inner.items() if not isinstance(v, list | dict)}
            for i in range(max(len(v) for v in lists.values())):
                out = {**head, **scalars}
                for k, v in lists.items():
                    out[f"{explode}.{k}"] = v[i] if i < len(v) else None
                flat.append(out)
        else:
            if inner is not None:
                _flatten(inner, explode or "", head)
            flat.append(head)
    return flat


def to_csv(rows: Sequence[dict[str, Any]], columns: Sequence[str] | None = None) -> str:
    """CSV text of rows; columns in first-seen order unless given."""
    if columns is None:
        seen: dict[str, None] = {}
        for r in rows:
            for k in r:
                seen.setdefault(k, None)
        columns = list(seen)
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(columns), extrasaction="ignore", lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: _cell(r.get(k)) for k in columns})
    return buf.getvalue()


def _cell(v: Any) -> Any:
    if isinstance(v, float):
        return repr(v)
    return "" if v is None else v
