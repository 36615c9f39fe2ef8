"""Every result kind, read back as stored: its JSON, its table, its CSV, its file name, and zips.

Each kind is a typed result of flapscope (docs/results.md); the fit stored its ``to_dict()``
once (``fits`` per session, ``campaign_results`` per campaign), and here
``flapscope.pipeline.kinds.table_from_dict(kind, stored)`` rebuilds its table, whose
``csv_text`` is byte for byte the file `flapscope process` writes. Nothing is computed
on a read beyond that.

The JSON a route serves: a kind whose JSON is its own, as stored (``to_dict()``); the flap
table and the kinds that are views of another kind's JSON (flap_full, spectrum, paper_fit,
series, cyclic_fits, ...), as their table's rows (:mod:`backend.result_schemas`).
"""

from __future__ import annotations

import re
import zipfile
from collections.abc import Iterator
from dataclasses import dataclass
from typing import IO, Any

from sqlalchemy.orm import Session as DB

from backend import repository as repo
from backend.errors import Conflict, NotFound
from backend.models import Campaign, Session
from backend.services.campaign_results import CYCLIC, TPP
from backend.states import CalibrationKind, FrameStatus, Role, SessionStatus
from flapscope.formats import parse_campaign
from flapscope.formats.exports import FLAP_COLUMNS, csv_text, rows_csv_text
from flapscope.formats.tables import Table
from flapscope.pipeline.kinds import table_from_dict, table_kind
from flapscope.pipeline.summary import RunSummary, SessionSummary, SkippedFrame

#: The kinds of one session, in the order of a session's folder in an export.
SESSION_KINDS: tuple[str, ...] = (
    "flap",
    "flap_full",
    "points",
    "modes",
    "laws",
    "spectrum",
    "paper_fit",
    "series",
    "leadlag",
    "torsion",
    "hub_residuals",
    "summary",
    "blades",
    "flap_blades",
    "modes_blades",
    "laws_blades",
    "leadlag_blades",
    "rotor",
    "track",
    "track_harmonics",
)
#: Kinds only a measurement session has; hub_residuals only the reference has.
MEASUREMENT_KINDS = frozenset(
    {
        "modes",
        "laws",
        "spectrum",
        "paper_fit",
        "series",
        "leadlag",
        "torsion",
        "modes_blades",
        "laws_blades",
        "rotor",
        "track",
        "track_harmonics",
    }
)
REFERENCE_KINDS = frozenset({"hub_residuals"})
#: Kinds only a campaign whose marker layout has what they need has (TableKind.layout).
LAYOUT_KINDS = frozenset(k for k in SESSION_KINDS if table_kind(k).layout is not None)
#: The kinds of a whole campaign (hub_residuals: its reference's), as `flapscope process` writes them.
CAMPAIGN_KINDS: tuple[str, ...] = (
    "hub_residuals",
    "cyclic",
    "cyclic_fits",
    "cyclic_marker_fits",
    "cyclic_marker_deltas",
    "tpp",
    "sessions",
)
#: The old names of routes that stay working: spectra is the spectrum kind.
ALIASES = {"spectra": "spectrum"}

_UNSAFE = re.compile(r"[^A-Za-z0-9._-]+")


def safe_name(text: str) -> str:
    """``text`` as a file name part: letters, digits, ``.``, ``_`` and ``-``, the rest ``_``."""
    name = _UNSAFE.sub("_", text).strip("._")
    return name or "unnamed"


def file_name(campaign: Campaign, session: Session | None, kind: str, ext: str = "csv") -> str:
    """``<campaign>_<session>_<kind>.csv`` (``<campaign>_<kind>.csv`` for a campaign's kind)."""
    parts = [campaign.name] + ([session.label] if session is not None else []) + [kind]
    return "_".join(safe_name(p) for p in parts) + f".{ext}"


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


def layout_has(campaign: Campaign, kind: str) -> bool:
    """Whether the campaign's marker layout gives sessions ``kind`` (docs/results.md: a kind that
    needs torsion stations, markers[].chord_mm, has none without them)."""
    return table_kind(kind).applies_to(parse_campaign(campaign.spec, "campaign.json"))


def has_kind(session: Session, kind: str, campaign: Campaign | None = None) -> bool:
    """Whether a session of its role (and, given, its campaign's layout) has ``kind`` at all (not
    whether it is stored yet)."""
    if campaign is not None and kind in LAYOUT_KINDS and not layout_has(campaign, kind):
        return False
    if session.role == Role.REFERENCE:
        return kind not in MEASUREMENT_KINDS
    return kind not in REFERENCE_KINDS


def _missing(session: Session, kind: str, campaign: Campaign | None = None) -> Conflict:
    if campaign is not None and kind in LAYOUT_KINDS and not layout_has(campaign, kind):
        return Conflict(
            f"campaign {campaign.name!r} has no {kind}: its marker layout has no torsion station (markers "
            "of one blade at two chord positions, campaign.json markers[].chord_mm, docs/formats.md)"
        )
    if session.role == Role.REFERENCE and kind in MEASUREMENT_KINDS:
        return Conflict(f"{session.label!r} is the reference session: it has no {kind} (its flap is zero)")
    if kind in REFERENCE_KINDS:
        return Conflict(
            f"{session.label!r} is a measurement session: {kind} is the reference session's; "
            f"GET /api/v1/campaigns/{session.campaign_id}/{kind}"
        )
    why = f"session {session.label!r} has no {kind} yet (status {session.status})"
    if session.status == SessionStatus.SUCCEEDED:
        why += (
            "; it was fitted before this kind was stored: reprocess it "
            f"(POST /api/v1/sessions/{session.id}/reprocess)"
        )
    return Conflict(why)


def failed_summary(db: DB, session: Session) -> SessionSummary:
    """The summary of a session that could not be processed: its state, its frames, the error."""
    frames = repo.list_frames(db, session.id)
    job = repo.latest_job(db, session.id)
    return SessionSummary(
        label=session.label,
        role=str(session.role),
        rotor_speed_rpm=session.rotor_speed_rpm,
        collective_deg=session.collective_deg,
        collective_approach=session.collective_approach,
        cyclic_deg=session.cyclic_deg,
        frames_total=len(frames),
        frames_used=sum(1 for f in frames if f.status == FrameStatus.MEASURED),
        frames_skipped=tuple(
            SkippedFrame(f"r{f.revolution} a{f.azimuth_index}", f.error or "failed")
            for f in frames
            if f.status == FrameStatus.FAILED
        ),
        error=(job.error if job is not None and job.error else "the session could not be processed"),
    )


def stored(db: DB, session: Session, kind: str) -> Any:
    """The stored JSON that ``kind`` is rebuilt from (``table_kind(kind).json``'s); 409 if none."""
    campaign = get_campaign(db, session.campaign_id) if kind in LAYOUT_KINDS else None
    if not has_kind(session, kind, campaign):
        raise _missing(session, kind, campaign)
    json_kind = table_kind(kind).json
    row = repo.get_fit(db, session.id, json_kind)
    if row is not None:
        return row.data
    if json_kind == "summary" and session.status == SessionStatus.FAILED:
        return failed_summary(db, session).to_dict()
    raise _missing(session, kind)


def session_table(db: DB, session: Session, kind: str) -> Table:
    return table_from_dict(kind, stored(db, session, kind))


def session_json(db: DB, session_id: str, kind: str) -> Any:
    """What ``GET /api/v1/sessions/{id}/{kind}`` answers (the module docstring says which form)."""
    session = get_session(db, session_id)
    kind = ALIASES.get(kind, kind)
    if kind == "flap":
        return repo.flap_rows(db, session.id)
    if table_kind(kind).json == kind:
        return stored(db, session, kind)
    return session_table(db, session, kind).rows()


def session_csv_text(db: DB, session: Session, kind: str) -> str:
    if kind == "flap" and repo.get_fit(db, session.id, "flap") is None:
        # Fitted before the flap table's JSON was stored: its rows are the same numbers.
        return rows_csv_text(FLAP_COLUMNS, repo.flap_rows(db, session.id))
    return csv_text(session_table(db, session, kind))


def session_csv(db: DB, session_id: str, kind: str) -> tuple[str, str]:
    """The CSV of a session's ``kind`` and its file name."""
    session = get_session(db, session_id)
    kind = ALIASES.get(kind, kind)
    campaign = get_campaign(db, session.campaign_id)
    return session_csv_text(db, session, kind), file_name(campaign, session, kind)


# The campaign's kinds --------------------------------------------------------------------


def _ordered_sessions(db: DB, campaign: Campaign) -> list[Session]:
    """The reference first, then the measurement sessions by label (as `flapscope process`)."""
    sessions = repo.list_sessions(db, campaign.id)
    return sorted(sessions, key=lambda s: (s.role != Role.REFERENCE, s.label))


def _cyclic(db: DB, campaign: Campaign) -> Any:
    row = repo.get_campaign_result(db, campaign.id, CYCLIC)
    if row is not None:
        return row.data
    fitted = [
        s
        for s in repo.list_sessions(db, campaign.id)
        if s.role == Role.MEASUREMENT and s.status == SessionStatus.SUCCEEDED
    ]
    if not fitted:
        return {"cyclic": []}
    raise Conflict(
        f"campaign {campaign.name!r} has no cyclic deltas stored: its sessions were fitted before they "
        f"were; reprocess one of them (POST /api/v1/sessions/{fitted[0].id}/reprocess)"
    )


def _tpp(db: DB, campaign: Campaign) -> Any:
    row = repo.get_campaign_result(db, campaign.id, TPP)
    if row is not None:
        return row.data
    fitted = [
        s
        for s in repo.list_sessions(db, campaign.id)
        if s.role == Role.MEASUREMENT and s.status == SessionStatus.SUCCEEDED
    ]
    if not fitted:
        return {"format": "flapscope.tpp/1", "sessions": []}
    raise Conflict(
        f"campaign {campaign.name!r} has no tip-path planes stored: its sessions were fitted before they "
        f"were; reprocess one of them (POST /api/v1/sessions/{fitted[0].id}/reprocess)"
    )


def run_summary(db: DB, campaign: Campaign) -> dict[str, Any]:
    """summary.json of the campaign as it stands (``RunSummary.to_dict()``): each session's stored
    summary (a failed one's error), the calibration, the scene, the cyclic fits."""
    sessions = _ordered_sessions(db, campaign)
    summaries = repo.fits_of_kind(db, [s.id for s in sessions], "summary")
    entries: list[dict[str, Any]] = []
    for s in sessions:
        if s.id in summaries:
            entries.append(summaries[s.id].data)
        elif s.status == SessionStatus.FAILED:
            entries.append(failed_summary(db, s).to_dict())
    cal = repo.get_calibration(db, campaign.id)
    data = {
        "campaign": campaign.name,
        "out": f"/api/v1/campaigns/{campaign.id}",
        "calibration": {
            "solved_from_images": cal is not None and cal.kind == CalibrationKind.IMAGES,
            "report": None if cal is None else cal.report,
        },
        "scene": {} if cal is None or cal.scene is None else cal.scene,
        "sessions": entries,
        "cyclic": _cyclic(db, campaign)["cyclic"],
        "workers": 0,
        "wall_s": 0.0,
    }
    return RunSummary.from_dict(data).to_dict()


def campaign_stored(db: DB, campaign: Campaign, kind: str) -> Any:
    """The stored JSON ``kind`` of the campaign is rebuilt from; 409 if there is none yet."""
    json_kind = table_kind(kind).json
    if json_kind == "hub_residuals":
        ref = repo.reference_session(db, campaign.id)
        if ref is None:
            raise Conflict(f"campaign {campaign.name!r} has no reference session: it gives the hub frame")
        return stored(db, ref, kind)
    if json_kind == CYCLIC:
        return _cyclic(db, campaign)
    if json_kind == TPP:
        return _tpp(db, campaign)
    return run_summary(db, campaign)


def campaign_json(db: DB, campaign_id: str, kind: str) -> Any:
    campaign = get_campaign(db, campaign_id)
    data = campaign_stored(db, campaign, kind)
    return data if table_kind(kind).json == kind else table_from_dict(kind, data).rows()


def campaign_csv(db: DB, campaign_id: str, kind: str) -> tuple[str, str]:
    campaign = get_campaign(db, campaign_id)
    return csv_text(table_from_dict(kind, campaign_stored(db, campaign, kind))), file_name(
        campaign, None, kind
    )


# Exports -----------------------------------------------------------------------------------


@dataclass(frozen=True)
class ExportFile:
    """One CSV of an export: its path in the zip, its kind and its table."""

    path: str
    kind: str
    table: Table


def _session_files(db: DB, session: Session, *, folder: str, with_hub: bool) -> Iterator[ExportFile]:
    for kind in SESSION_KINDS:
        if not has_kind(session, kind) or (kind in REFERENCE_KINDS and not with_hub):
            continue
        try:
            table = session_table(db, session, kind)
        except Conflict:
            continue  # not stored (a session still processing, or fitted before 0005)
        yield ExportFile(f"{folder}/{kind}.csv", kind, table)


def _session_ready(session: Session) -> bool:
    return session.status in (SessionStatus.SUCCEEDED, SessionStatus.FAILED) or bool(session.open)


def readme(title: str, files: list[ExportFile], notes: list[str]) -> str:
    """README.md of an export: what each CSV holds, column by column (docs/results.md's lists)."""
    out = [
        f"# {title}",
        "",
        "Exported by Flapscope. Each CSV is one result table, the same bytes as the file of the same",
        "name that `flapscope process` writes: UTF-8, `\\n` line ends, a header line of the column",
        "names, then one line a row; a float is the shortest text that reads back to the same double,",
        "a flag `true`/`false`, a missing value an empty cell. Lengths are mm, angles deg; units: `1`",
        "dimensionless, `-` an identifier, a count, a flag or a text. docs/results.md has every kind.",
        "",
    ]
    out += [f"- {n}" for n in notes] + ([""] if notes else [])
    for f in files:
        k = table_kind(f.kind)
        out += [
            f"## {f.path}",
            "",
            f"{f.kind}: {k.about}",
            "",
            "| column | unit | meaning |",
            "|---|---|---|",
        ]
        out += [f"| `{c.name}` | {c.unit or '-'} | {c.description} |" for c in f.table.columns()]
        out.append("")
    return "\n".join(out)


def _write_zip(target: IO[bytes], title: str, files: Iterator[ExportFile], notes: list[str]) -> None:
    """Write every file's CSV, one at a time, then README.md, into a zip on ``target``."""
    listed: list[ExportFile] = []
    with zipfile.ZipFile(target, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for f in files:
            zf.writestr(f.path, csv_text(f.table))
            listed.append(f)
        zf.writestr("README.md", readme(title, listed, notes))


def export_session(db: DB, session_id: str, target: IO[bytes]) -> str:
    """Write the zip of every CSV of a session (under ``<session>/``) to ``target``; its file name."""
    session = get_session(db, session_id)
    campaign = get_campaign(db, session.campaign_id)
    folder = safe_name(session.label)
    notes = [] if _session_ready(session) else [f"{session.label}: still {session.status}, results so far"]
    title = f"{campaign.name}: session {session.label}"
    _write_zip(target, title, _session_files(db, session, folder=folder, with_hub=True), notes)
    return f"{safe_name(campaign.name)}_{folder}.zip"


def export_campaign(db: DB, campaign_id: str, target: IO[bytes]) -> str:
    """Write the zip of a campaign (laid out as `flapscope process`'s OUT_DIR) to ``target``."""
    campaign = get_campaign(db, campaign_id)
    sessions = _ordered_sessions(db, campaign)
    notes = [f"{s.label}: {s.status}, no results" for s in sessions if not repo.get_fit(db, s.id, "flap")]

    def files() -> Iterator[ExportFile]:
        for kind in CAMPAIGN_KINDS:
            try:
                table = table_from_dict(kind, campaign_stored(db, campaign, kind))
            except Conflict:
                continue
            yield ExportFile(f"{kind}.csv", kind, table)
        for s in sessions:
            yield from _session_files(db, s, folder=safe_name(s.label), with_hub=False)

    _write_zip(target, f"{campaign.name}: campaign", files(), notes)
    return f"{safe_name(campaign.name)}.zip"
