"""Streamed sessions: opened with a session.json without frames, fed pair by pair, closed.

Each pair is checked (decodable, one size, the calibration's size, revolution and azimuth
in range), kept in storage and queued for detection at once; a pair sent again for the
same revolution and azimuth replaces the first (same keys, its result dropped and
measured again), so a rig may repeat a PUT it is unsure of. Provisional flap tables are
fitted as revolutions complete (:mod:`backend.services.processing`); closing queues the
final fit once every pair is measured.
"""

from __future__ import annotations

import functools
import time
from dataclasses import dataclass
from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session as DB

from backend import repository as repo
from backend.db import enqueue_after_commit, on_commit, on_rollback
from backend.errors import Conflict, InvalidContent, NotFound
from backend.models import Frame, Job, LiveRevolution, Session, new_id, utcnow
from backend.services import reference
from backend.services.ingest import _format_error, _session_row, campaign_calibration, check_new_session
from backend.services.textcheck import check_json_text, check_session_text
from backend.settings import Settings
from backend.states import (
    CalibrationStatus,
    FrameSource,
    FrameStatus,
    JobKind,
    JobStatus,
    Role,
    SessionStatus,
    Stage,
    TaskName,
)
from backend.storage import Storage, sha256
from backend.uploads import PairCheck, check_pair
from flapscope.formats import FormatError, parse_session

_EXTENSIONS = ((b"\x89PNG", ".png"), (b"II*\x00", ".tif"), (b"MM\x00*", ".tif"), (b"\xff\xd8\xff", ".jpg"))


@dataclass(frozen=True)
class FrameAccepted:
    session_id: str
    revolution: int
    azimuth_index: int
    replaced: bool
    status: FrameStatus


def open_stream(db: DB, storage: Storage, campaign_id: str, obj: Any) -> tuple[Session, Job]:
    """A session open for streaming, from a session.json whose ``frames`` is empty; a streamed
    reference replaces a failed one, as an uploaded one does."""
    campaign, calibration = campaign_calibration(db, campaign_id)  # a failed calibration: 409
    if calibration.status != CalibrationStatus.SUCCEEDED:
        # Frames are measured as they arrive, which needs the solved calibration.
        raise Conflict(
            "the campaign's calibration is not solved yet (it is being solved from its images); "
            "a stream can be opened once it is: try again when it is solved "
            f"(GET /api/v1/campaigns/{campaign_id} shows calibration.status)"
        )
    if not isinstance(obj, dict):
        raise InvalidContent("the body must be a session.json object")
    check_json_text(obj, "session.json")  # before any of it is used
    try:
        spec = parse_session(obj, "session.json")
    except FormatError as exc:
        raise _format_error("the session", exc) from exc
    if spec.frames:
        raise InvalidContent(
            f"session.json: frames: has {len(spec.frames)} frame(s); a stream opens with none: "
            "PUT each pair to /api/v1/sessions/{id}/frames/{revolution}/{azimuth_index}"
        )
    check_session_text(spec, "session.json")
    check_new_session(db, campaign, spec, "session.json")
    if Role(spec.role) is Role.REFERENCE:
        reference.replace_failed(db, storage, campaign.id)
    row = _session_row(new_id(), campaign.id, spec, status=SessionStatus.PROCESSING)
    row.streaming = True
    row.open = True
    job = Job(
        kind=JobKind.SESSION,
        campaign_id=campaign.id,
        session_id=row.id,
        status=JobStatus.RUNNING,
        stage=Stage.STREAMING,
        attempts=1,
        started_at=utcnow(),
    )
    repo.add(db, row, job)
    return row, job


def _extension(data: bytes) -> str:
    for magic, ext in _EXTENSIONS:
        if data.startswith(magic):
            return ext
    return ".img"


def _open_stream_session(db: DB, session_id: str, *, lock: bool = True) -> Session:
    session = repo.get_session(db, session_id, lock=lock)
    if session is None:
        raise NotFound(f"no session {session_id!r}")
    if not session.streaming:
        raise Conflict(f"session {session.label!r} was uploaded whole, not opened as a stream")
    return session


def _stream_checks(
    db: DB, settings: Settings, session_id: str, revolution: int, azimuth_index: int, *, lock: bool
) -> tuple[Session, tuple[int, int] | None]:
    """The open stream session a pair is for, its slot checked; and the calibration's image size."""
    session = _open_stream_session(db, session_id, lock=lock)
    if not session.open:
        raise Conflict(f"session {session.label!r} is closed; it takes no more frames")
    if not 0 <= azimuth_index < session.azimuths_per_rev:
        raise InvalidContent(
            f"azimuth_index {azimuth_index} is out of range: 0 to {session.azimuths_per_rev - 1} "
            f"({session.azimuths_per_rev} azimuths a revolution)"
        )
    if not 0 <= revolution <= settings.max_revolution:
        raise InvalidContent(
            f"revolution {revolution} is out of range: 0 to {settings.max_revolution} (FLAPSCOPE_MAX_REVOLUTION)"
        )
    calibration = repo.get_calibration(db, session.campaign_id)
    size = None if calibration is None else (calibration.image_width, calibration.image_height)
    return session, size


def _decode_check(
    settings: Settings,
    left: bytes,
    right: bytes,
    revolution: int,
    azimuth_index: int,
    size: tuple[int, int] | None,
) -> None:
    for side, data in (("left", left), ("right", right)):
        if len(data) > settings.max_image_bytes:
            raise InvalidContent(
                f"revolution {revolution}, azimuth {azimuth_index} {side}: is {len(data)} bytes; an image "
                f"may be at most {settings.max_image_bytes} (FLAPSCOPE_MAX_IMAGE_BYTES)"
            )
    check = PairCheck(size, max_pixels=settings.max_image_pixels)
    reason = check_pair(left, right, f"revolution {revolution}, azimuth {azimuth_index}", check)
    if reason is not None:
        raise InvalidContent(reason)


def check_frame(
    db: DB,
    settings: Settings,
    session_id: str,
    revolution: int,
    azimuth_index: int,
    left: bytes,
    right: bytes,
) -> None:
    """The checks of :func:`put_frame`, the pair decoded, taking no lock: run it in a read-only
    transaction before the write, so that decoding holds up no writer."""
    _session, size = _stream_checks(db, settings, session_id, revolution, azimuth_index, lock=False)
    _decode_check(settings, left, right, revolution, azimuth_index, size)


def put_frame(
    db: DB,
    storage: Storage,
    settings: Settings,
    session_id: str,
    revolution: int,
    azimuth_index: int,
    left: bytes,
    right: bytes,
    *,
    time_s: float | None = None,
    pair_checked: bool = False,
) -> FrameAccepted:
    """Keep one pair of a streamed session and queue its detection.

    ``pair_checked``: :func:`check_frame` decoded the pair already; the calibration's image
    size it checked against never changes, and the slot is checked again here, under the lock.
    """
    session, size = _stream_checks(db, settings, session_id, revolution, azimuth_index, lock=True)
    if not pair_checked:
        _decode_check(settings, left, right, revolution, azimuth_index, size)
    frame = repo.get_frame(db, session.id, revolution, azimuth_index)
    shas = {"left": sha256(left), "right": sha256(right)}
    if frame is not None and (frame.left_sha256, frame.right_sha256) == (shas["left"], shas["right"]):
        # The same pair again: nothing changes, nothing is measured twice.
        return FrameAccepted(session.id, revolution, azimuth_index, True, frame.status)
    # Keys carry the checksum, so a replacement never overwrites what the committed row names:
    # a rollback drops the new files, a commit drops the old ones.
    prefix = (
        f"campaigns/{session.campaign_id}/sessions/{session.id}/frames/r{revolution:06d}_a{azimuth_index:03d}"
    )
    keys = {}
    current = set() if frame is None else {frame.left_key, frame.right_key}
    for side, data in (("left", left), ("right", right)):
        keys[side] = f"{prefix}_{side}_{shas[side][:16]}{_extension(data)}"
        if keys[side] in current:
            continue  # this side is unchanged: its file is the committed row's, kept on a rollback
        storage.put(keys[side], data)
        on_rollback(db, functools.partial(storage.delete, keys[side]))
    replaced = frame is not None
    if frame is None:
        frame = Frame(id=new_id(), session_id=session.id, revolution=revolution, azimuth_index=azimuth_index)
        db.add(frame)
    else:
        # A pair measured by the stream client before has no images, perhaps crops: dropped too.
        dropped = {k for k in (frame.left_key, frame.right_key) if k} | {c["key"] for c in frame.crops or []}
        for old in dropped - set(keys.values()):
            on_commit(db, functools.partial(storage.delete, old))
    frame.left_path = keys["left"].rsplit("/", 1)[1]
    frame.right_path = keys["right"].rsplit("/", 1)[1]
    frame.left_key, frame.right_key = keys["left"], keys["right"]
    frame.source, frame.crops = FrameSource.IMAGES, None
    frame.left_sha256, frame.right_sha256 = shas["left"], shas["right"]
    frame.status = FrameStatus.PENDING
    frame.error = None
    frame.time_s = time_s
    db.flush()
    repo.save_frame_result(db, frame, None, None, None)
    frame.status = FrameStatus.PENDING
    job = repo.latest_job(db, session.id)
    if job is not None:
        enqueue_after_commit(db, TaskName.MEASURE_FRAMES, job.id, [frame.id])
    return FrameAccepted(session.id, revolution, azimuth_index, replaced, FrameStatus.PENDING)


def close_stream(db: DB, session_id: str) -> Job:
    """No more frames: measure what is left, then fit for good. Closing twice is harmless."""
    session = _open_stream_session(db, session_id)
    job = repo.latest_job(db, session.id)
    if job is None:  # pragma: no cover - every stream has its job
        raise NotFound(f"session {session.label!r} has no job")
    if not session.open:
        return job
    counts = repo.frame_counts(db, session.id)
    if sum(counts.values()) == 0:
        raise Conflict(f"session {session.label!r} has no frames yet; PUT some before closing it")
    job = repo.get_job(db, job.id, lock=True) or job
    session.open = False
    # The revolutions the live view has not fitted (the last one, a pair short): fitted now.
    fitted = select(LiveRevolution.revolution).where(LiveRevolution.session_id == session.id)
    unfitted = db.scalars(
        select(Frame.revolution)
        .where(
            Frame.session_id == session.id,
            Frame.source == FrameSource.POINTS,
            Frame.revolution.not_in(fitted),
        )
        .distinct()
    ).all()
    now = time.time()
    for rev in sorted(unfitted):
        enqueue_after_commit(db, TaskName.LIVE_FIT, job.id, int(rev), now)
    if job.stage == Stage.WAITING_REFERENCE_FRAMES:
        return job  # its frames wait for the reference's scene; then it starts, and finishes, as an upload
    job.stage = Stage.MEASURING
    if counts[FrameStatus.PENDING] == 0:
        job.stage = Stage.FITTING
        enqueue_after_commit(db, TaskName.FIT_SESSION, job.id, True)
    return job
