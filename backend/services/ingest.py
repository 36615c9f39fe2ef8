"""Registering uploads: a whole campaign archive, or one session archive of a campaign.

Each upload is checked whole before anything is kept: the archive's entries
(:mod:`backend.uploads`), the interchange formats (``flapscope.formats``), and every
image pair decoded. Only then are the raw archive and each file written to storage and
the rows added; a rollback removes what was written (:func:`backend.db.on_rollback`).
The first tasks are queued to run after the commit.
"""

from __future__ import annotations

import zipfile
from dataclasses import dataclass
from pathlib import Path

from sqlalchemy.orm import Session as DB

from backend import repository as repo
from backend.db import enqueue_after_commit, on_rollback
from backend.errors import BadUpload, Conflict, InvalidContent, NotFound
from backend.models import Calibration, Campaign, Job, Session, new_id
from backend.services import reference
from backend.services.textcheck import check_campaign_text, check_session_text
from backend.settings import Settings
from backend.states import (
    CalibrationKind,
    CalibrationStatus,
    FrameStatus,
    JobKind,
    Role,
    SessionStatus,
    Stage,
    TaskName,
)
from backend.storage import Storage
from backend.uploads import CheckedZip, PairCheck, PairLoader, ZipLimits, check_pairs, open_checked_zip
from flapscope.formats import (
    Bundle,
    CalibrationImages,
    FormatError,
    ZipBundle,
    read_campaign,
    read_session,
)
from flapscope.formats import Session as SessionSpec
from flapscope.formats.bundle import enter_single_root


@dataclass(frozen=True)
class SessionCreated:
    id: str
    label: str
    job_id: str | None


@dataclass(frozen=True)
class CampaignCreated:
    id: str
    name: str
    sessions: list[SessionCreated]


def _format_error(what: str, exc: FormatError) -> InvalidContent:
    issues = [str(i) for i in exc.issues]
    return InvalidContent(
        f"{what} fails validation, {len(issues)} problem(s): " + "; ".join(issues), issues=issues
    )


def _bundle(data: bytes | Path, settings: Settings, what: str) -> tuple[CheckedZip, ZipBundle]:
    zf = open_checked_zip(data, ZipLimits.from_settings(settings), what)
    return zf, enter_single_root(ZipBundle(zf, ""))


def _put_archive(storage: Storage, key: str, data: bytes | Path) -> str:
    return storage.put_file(key, data) if isinstance(data, Path) else storage.put(key, data)


def _pair_loader(bundle: Bundle, left: str, right: str) -> PairLoader:
    return lambda: (bundle.read_bytes(left), bundle.read_bytes(right))


def _check_session_images(bundle: Bundle, spec: SessionSpec, image_size: tuple[int, int], where: str) -> None:
    if not spec.frames:
        raise InvalidContent(
            f"{where}: has no frames; to send frames one by one, open a stream "
            "(POST /api/v1/campaigns/{id}/streams)"
        )
    pairs = [
        (
            f"{where}: revolution {f.revolution}, azimuth {f.azimuth_index}",
            _pair_loader(bundle, f.left, f.right),
        )
        for f in spec.frames
    ]
    check_pairs(pairs, PairCheck(image_size))


def _store_session(
    db: DB, storage: Storage, campaign_id: str, spec: SessionSpec, bundle: Bundle, *, status: SessionStatus
) -> Session:
    """Write a session's images to storage and add its row and its frame rows (in bulk)."""
    sid = new_id()
    prefix = f"campaigns/{campaign_id}/sessions/{sid}"
    on_rollback(db, lambda: storage.delete_prefix(prefix))
    row = _session_row(sid, campaign_id, spec, status=status)
    repo.add(db, row)
    frames = []
    for f in spec.frames:
        keys = {}
        for side, path in (("left", f.left), ("right", f.right)):
            key = f"{prefix}/files/{path}"
            keys[side] = (key, storage.put(key, bundle.read_bytes(path)))
        frames.append(
            {
                "id": new_id(),
                "session_id": sid,
                "revolution": f.revolution,
                "azimuth_index": f.azimuth_index,
                "time_s": f.time_s,
                "left_path": f.left,
                "right_path": f.right,
                "left_key": keys["left"][0],
                "left_sha256": keys["left"][1],
                "right_key": keys["right"][0],
                "right_sha256": keys["right"][1],
                "status": FrameStatus.PENDING,
            }
        )
    repo.insert_frames(db, frames)
    return row


def _session_row(sid: str, campaign_id: str, spec: SessionSpec, *, status: SessionStatus) -> Session:
    return Session(
        id=sid,
        campaign_id=campaign_id,
        label=spec.label,
        role=Role(spec.role),
        rotor_speed_rpm=spec.rotor_speed_rpm,
        collective_deg=spec.collective_deg,
        collective_approach=spec.collective_approach,
        cyclic_deg=spec.cyclic_deg,
        azimuths_per_rev=spec.azimuths_per_rev,
        status=status,
        spec=spec.to_dict(),
    )


def _queue_session(db: DB, session: Session, calibration: Calibration) -> Job:
    """A job for the session; started now, or by the calibration task once it is solved."""
    job = Job(kind=JobKind.SESSION, campaign_id=session.campaign_id, session_id=session.id)
    if calibration.status == CalibrationStatus.PENDING:
        job.stage = Stage.WAITING_CALIBRATION
    repo.add(db, job)
    if calibration.status == CalibrationStatus.SUCCEEDED:
        enqueue_after_commit(db, TaskName.START_SESSION, job.id)
    return job


def register_campaign(db: DB, storage: Storage, settings: Settings, data: bytes | Path) -> CampaignCreated:
    """Check and keep a campaign archive (formats.md Exports layout; sessions/ optional): its
    bytes, or a zip file on disk."""
    zf, bundle = _bundle(data, settings, "the campaign archive")
    try:
        cb = read_campaign(bundle)
    except FormatError as exc:
        raise _format_error("the campaign", exc) from exc
    except (zipfile.BadZipFile, OSError, EOFError) as exc:
        raise BadUpload(f"the campaign archive cannot be read: {exc}") from exc
    cal = cb.calibration
    check_campaign_text(cb.campaign, cal, cb.campaign.calibration)
    for entry in cb.sessions:
        check_session_text(entry.session, f"{entry.folder}/session.json")
    size = (int(cal.image_size[0]), int(cal.image_size[1]))
    if isinstance(cal, CalibrationImages):
        check_pairs(
            [
                (
                    f"{cb.campaign.calibration}: pairs[{i}]",
                    _pair_loader(cb.calibration_bundle, p.left, p.right),
                )
                for i, p in enumerate(cal.pairs)
            ],
            PairCheck(size),
        )
    for entry in cb.sessions:
        _check_session_images(entry.bundle, entry.session, size, f"{entry.folder}")

    cid = new_id()
    prefix = f"campaigns/{cid}"
    on_rollback(db, lambda: storage.delete_prefix(prefix))
    archive_key = f"{prefix}/archive.zip"
    campaign = Campaign(
        id=cid,
        name=cb.campaign.name,
        spec=cb.campaign.to_dict(),
        archive_key=archive_key,
        archive_sha256=_put_archive(storage, archive_key, data),
    )
    files = []
    if isinstance(cal, CalibrationImages):
        for p in cal.pairs:
            for path in (p.left, p.right):
                key = f"{prefix}/calibration/{path}"
                files.append(
                    {
                        "path": path,
                        "key": key,
                        "sha256": storage.put(key, cb.calibration_bundle.read_bytes(path)),
                    }
                )
    calibration = Calibration(
        campaign_id=cid,
        kind=CalibrationKind.IMAGES if isinstance(cal, CalibrationImages) else CalibrationKind.SOLVED,
        path=cb.campaign.calibration,
        spec=cal.to_dict(),
        files=files,
        image_width=size[0],
        image_height=size[1],
        status=CalibrationStatus.PENDING
        if isinstance(cal, CalibrationImages)
        else CalibrationStatus.SUCCEEDED,
        solved=None if isinstance(cal, CalibrationImages) else cal.to_dict(),
    )
    repo.add(db, campaign, calibration)
    if isinstance(cal, CalibrationImages):
        cal_job = Job(kind=JobKind.CALIBRATION, campaign_id=cid, stage=Stage.QUEUED)
        repo.add(db, cal_job)
        enqueue_after_commit(db, TaskName.SOLVE_CALIBRATION, cal_job.id)
    created = []
    for entry in cb.sessions:
        row = _store_session(db, storage, cid, entry.session, entry.bundle, status=SessionStatus.PENDING)
        job = _queue_session(db, row, calibration)
        created.append(SessionCreated(row.id, row.label, job.id))
    zf.close()
    return CampaignCreated(cid, campaign.name, created)


def check_new_session(db: DB, campaign: Campaign, spec: SessionSpec, where: str) -> None:
    """Refuse a session that does not belong to this campaign or clashes with one it has."""
    issues = []
    if spec.campaign != campaign.name:
        issues.append(f"{where}: campaign: {spec.campaign!r} is not this campaign ({campaign.name!r})")
    apr = int(campaign.spec["azimuths_per_rev"])
    if spec.azimuths_per_rev != apr:
        issues.append(
            f"{where}: azimuths_per_rev: {spec.azimuths_per_rev} differs from campaign.json ({apr})"
        )
    if issues:
        raise InvalidContent(f"{where} does not fit the campaign: " + "; ".join(issues), issues=issues)
    ref = repo.reference_session(db, campaign.id) if Role(spec.role) is Role.REFERENCE else None
    # A failed reference gave nothing to keep: a new one replaces it (reference.replace_failed),
    # under its own label or another.
    replaced = ref is not None and ref.status == SessionStatus.FAILED
    same_label = repo.session_by_label(db, campaign.id, spec.label)
    if same_label is not None and not (replaced and ref is not None and same_label.id == ref.id):
        raise Conflict(
            f"the campaign already has a session labelled {spec.label!r}; delete it first or relabel"
        )
    if ref is not None and not replaced:
        raise Conflict(
            f"the campaign already has a reference session ({ref.label!r}); a campaign has one at a "
            "time: delete it first (a failed one is replaced by uploading a new one)"
        )


def campaign_calibration(db: DB, campaign_id: str, *, lock: bool = True) -> tuple[Campaign, Calibration]:
    campaign = repo.get_campaign(db, campaign_id)
    if campaign is None:
        raise NotFound(f"no campaign {campaign_id!r}")
    calibration = repo.get_calibration(db, campaign_id, lock=lock)
    if calibration is None:  # pragma: no cover - added with its campaign
        raise NotFound(f"campaign {campaign_id!r} has no calibration")
    if calibration.status == CalibrationStatus.FAILED:
        raise Conflict(f"the campaign's calibration failed ({calibration.error}); nothing can be measured")
    return campaign, calibration


def _read_session_upload(
    db: DB, settings: Settings, campaign_id: str, data: bytes | Path, *, lock: bool
) -> tuple[Campaign, Calibration, CheckedZip, Bundle, SessionSpec]:
    campaign, calibration = campaign_calibration(db, campaign_id, lock=lock)
    zf, bundle = _bundle(data, settings, "the session archive")
    try:
        spec = read_session(bundle, display="session.json")
    except FormatError as exc:
        raise _format_error("the session", exc) from exc
    except (zipfile.BadZipFile, OSError, EOFError) as exc:
        raise BadUpload(f"the session archive cannot be read: {exc}") from exc
    check_new_session(db, campaign, spec, "session.json")
    check_session_text(spec, "session.json")
    return campaign, calibration, zf, bundle, spec


def check_session_upload(db: DB, settings: Settings, campaign_id: str, data: bytes | Path) -> None:
    """The checks of :func:`register_session`, images decoded, taking no lock: run it in a
    read-only transaction before the write, so that decoding holds up no writer."""
    _campaign, calibration, zf, bundle, spec = _read_session_upload(
        db, settings, campaign_id, data, lock=False
    )
    _check_session_images(bundle, spec, (calibration.image_width, calibration.image_height), "session.json")
    zf.close()


def register_session(
    db: DB,
    storage: Storage,
    settings: Settings,
    campaign_id: str,
    data: bytes | Path,
    *,
    images_checked: bool = False,
) -> SessionCreated:
    """Check and keep one session archive (session.json and its images) of a campaign.

    ``images_checked``: :func:`check_session_upload` decoded the images already (against the
    calibration's image size, which never changes); the rest is checked again here.
    """
    campaign, calibration, zf, bundle, spec = _read_session_upload(
        db, settings, campaign_id, data, lock=False
    )
    if Role(spec.role) is Role.REFERENCE:
        # A new reference replaces a failed one and restarts the sessions that failed because
        # of it. Their sessions and jobs are locked before the calibration (the one order); a
        # refusal below rolls it all back with the rest.
        reference.replace_failed(db, storage, campaign.id)
    # The calibration's lock serialises the campaign's uploads (one reference at a time) and
    # its solving; under it, check again what was checked without it.
    campaign, calibration = campaign_calibration(db, campaign.id, lock=True)
    check_new_session(db, campaign, spec, "session.json")
    if not images_checked:
        _check_session_images(
            bundle, spec, (calibration.image_width, calibration.image_height), "session.json"
        )
    row = _store_session(db, storage, campaign.id, spec, bundle, status=SessionStatus.PENDING)
    key = f"campaigns/{campaign.id}/sessions/{row.id}/archive.zip"
    row.archive_key = key
    row.archive_sha256 = _put_archive(storage, key, data)
    job = _queue_session(db, row, calibration)
    zf.close()
    return SessionCreated(row.id, row.label, job.id)
