"""Live streams: stage 1 next to the cameras, measurements posted, each revolution fitted alone.

`flapscope stream` (backend/stream_client.py) asks for what stage 1 needs
(:func:`stage1_context`), measures each pair itself and posts the measurements in batches
(:func:`post_measurements`): each item is checked (its slot, its points' shapes, its crops),
kept as a frame without images (``source`` points; its checksums the SHA-256 of the item as
received), and a pair sent again replaces its slot as a PUT does (the same item again changes
nothing, so a client may repeat a batch it is unsure of). When a revolution's last pair is
in, its live fit is queued (:func:`live_fit`, flapscope.pipeline.live) and served by
:func:`live_view`. Closing the session runs the ordinary final fit over every frame.
"""

from __future__ import annotations

import base64
import binascii
import functools
import hashlib
import json
import logging
import time
from collections import OrderedDict
from collections.abc import Mapping
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Any

from sqlalchemy import delete, func, insert, select
from sqlalchemy.orm import Session as DB

from backend import repository as repo
from backend.db import enqueue_after_commit, on_commit, on_rollback
from backend.errors import Conflict, InvalidContent, NotFound
from backend.models import Frame, FramePoints, LiveRevolution, new_id, utcnow
from backend.services.jobs import Context, JobGone
from backend.services.streaming import _open_stream_session
from backend.services.textcheck import check_json_text
from backend.settings import Settings
from backend.states import (
    CalibrationStatus,
    FrameSource,
    FrameStatus,
    JobStatus,
    Role,
    SessionStatus,
    TaskName,
)
from backend.storage import Storage, sha256
from flapscope.formats import parse_calibration, parse_campaign
from flapscope.formats.images import ImageError, image_header

log = logging.getLogger(__name__)

_ITEM_KEYS = {"revolution", "azimuth_index", "time_s", "points", "error", "crops"}
_MAX_ERROR_CHARS = 2000


# What stage 1 needs ------------------------------------------------------------------------


def stage1_context(db: DB, campaign_id: str) -> dict[str, Any]:
    """The campaign, its solved calibration and the scene prior kept with it: what a stream
    client builds its Measurer from. 409 while the calibration is unsolved; 409 while the
    scene is not measured yet (the body says the client measures it from its first frames)."""
    campaign = repo.get_campaign(db, campaign_id)
    if campaign is None:
        raise NotFound(f"no campaign {campaign_id!r}")
    calibration = repo.get_calibration(db, campaign_id)
    if calibration is None or calibration.status != CalibrationStatus.SUCCEEDED or calibration.solved is None:
        state = "missing" if calibration is None else calibration.status.value
        raise Conflict(
            f"the campaign's calibration is not solved ({state}); stage 1 needs it: try again when "
            f"GET /api/v1/campaigns/{campaign_id} shows calibration.status succeeded"
        )
    if calibration.scene is None:
        raise Conflict(
            "the campaign's scene (marker sizes, depths) is not measured yet: no reference frames were "
            "measured on the server; measure it from the stream's first frames "
            "(flapscope.pipeline.measure_scene, as the server would from the reference's) and send it "
            "with the first measurements (POST /api/v1/sessions/{id}/measurements, field 'scene')"
        )
    return {
        "campaign_id": campaign.id,
        "campaign": campaign.spec,
        "calibration": calibration.solved,
        "scene": calibration.scene,
        "image_width": calibration.image_width,
        "image_height": calibration.image_height,
    }


def stage1_parts(db: DB, campaign_id: str) -> dict[str, Any]:
    """As :func:`stage1_context` without the scene (None when not measured yet), for the
    client's own scene measurement after a 409."""
    try:
        return stage1_context(db, campaign_id)
    except Conflict:
        calibration = repo.get_calibration(db, campaign_id)
        campaign = repo.get_campaign(db, campaign_id)
        if calibration is None or campaign is None or calibration.solved is None:
            raise
        return {
            "campaign_id": campaign.id,
            "campaign": campaign.spec,
            "calibration": calibration.solved,
            "scene": None,
            "image_width": calibration.image_width,
            "image_height": calibration.image_height,
        }


# Measurements in ---------------------------------------------------------------------------


@dataclass(frozen=True)
class MeasurementsAccepted:
    session_id: str
    accepted: int
    replaced: int
    unchanged: int
    complete: list[int]  # revolutions whose last pair came with this batch: their live fit is queued


@dataclass(frozen=True)
class _Crop:
    side: str
    x: int
    y: int
    width: int
    height: int
    data: bytes
    sha: str


@dataclass(frozen=True)
class _Item:
    revolution: int
    azimuth_index: int
    time_s: float | None
    points: dict[str, Any] | None
    n_points: int | None
    error: str | None
    crops: tuple[_Crop, ...]
    sha: str


def _int(v: Any, where: str, name: str) -> int:
    if isinstance(v, bool) or not isinstance(v, int):
        raise InvalidContent(f"{where}: {name}: must be an integer")
    return v


def _crops(raw: Any, where: str, settings: Settings, size: tuple[int, int]) -> tuple[_Crop, ...]:
    if raw is None:
        return ()
    if not isinstance(raw, list):
        raise InvalidContent(f"{where}: crops: must be a list of {{side, x, y, png}}")
    if len(raw) > settings.max_crops_per_frame:
        raise InvalidContent(
            f"{where}: crops: has {len(raw)}; a pair may carry at most {settings.max_crops_per_frame} "
            "(FLAPSCOPE_MAX_CROPS_PER_FRAME)"
        )
    out = []
    for j, c in enumerate(raw):
        at = f"{where}: crops[{j}]"
        if not isinstance(c, dict) or set(c) - {"side", "x", "y", "png"}:
            raise InvalidContent(f"{at}: must be an object with side, x, y and png only")
        if c.get("side") not in ("left", "right"):
            raise InvalidContent(f"{at}: side: must be 'left' or 'right'")
        x, y = _int(c.get("x"), at, "x"), _int(c.get("y"), at, "y")
        if not isinstance(c.get("png"), str):
            raise InvalidContent(f"{at}: png: must be the crop's PNG, base64")
        if len(c["png"]) > 4 * (settings.max_crop_bytes // 3 + 1):
            raise InvalidContent(
                f"{at}: png: is over {settings.max_crop_bytes} bytes; a crop may be at most that "
                "(FLAPSCOPE_MAX_CROP_BYTES)"
            )
        try:
            data = base64.b64decode(c["png"], validate=True)
        except (binascii.Error, ValueError):
            raise InvalidContent(f"{at}: png: is not base64") from None
        if len(data) > settings.max_crop_bytes:
            raise InvalidContent(
                f"{at}: png: is {len(data)} bytes; a crop may be at most {settings.max_crop_bytes} "
                "(FLAPSCOPE_MAX_CROP_BYTES)"
            )
        if not data.startswith(b"\x89PNG\r\n\x1a\n"):
            raise InvalidContent(f"{at}: png: is not a PNG image")
        try:
            header = image_header(data, at)
        except ImageError as exc:
            raise InvalidContent(str(exc)) from None
        if header.pixels > settings.max_crop_pixels:
            raise InvalidContent(
                f"{at}: is {header.width} x {header.height} pixels; a crop may have at most "
                f"{settings.max_crop_pixels} (FLAPSCOPE_MAX_CROP_PIXELS)"
            )
        if x < 0 or y < 0 or x + header.width > size[0] or y + header.height > size[1]:
            raise InvalidContent(
                f"{at}: {header.width} x {header.height} at ({x}, {y}) is outside the "
                f"{size[0]} x {size[1]} image"
            )
        out.append(_Crop(c["side"], x, y, header.width, header.height, data, sha256(data)))
    return tuple(out)


def _item(raw: Any, i: int, settings: Settings, azimuths: int, size: tuple[int, int]) -> _Item:
    """One measured pair, checked; InvalidContent naming ``frames[i]`` and the field."""
    from flapscope.pipeline.live import parse_points

    where = f"frames[{i}]"
    if not isinstance(raw, dict):
        raise InvalidContent(f"{where}: must be an object {{revolution, azimuth_index, points | error}}")
    unknown = sorted(set(raw) - _ITEM_KEYS)
    if unknown:
        raise InvalidContent(f"{where}: unknown field(s) {', '.join(repr(k) for k in unknown)}")
    rev = _int(raw.get("revolution"), where, "revolution")
    az = _int(raw.get("azimuth_index"), where, "azimuth_index")
    where = f"frames[{i}] (revolution {rev}, azimuth {az})"
    if not 0 <= az < azimuths:
        raise InvalidContent(
            f"{where}: azimuth_index is out of range: 0 to {azimuths - 1} ({azimuths} azimuths a revolution)"
        )
    if not 0 <= rev <= settings.max_revolution:
        raise InvalidContent(
            f"{where}: revolution is out of range: 0 to {settings.max_revolution} (FLAPSCOPE_MAX_REVOLUTION)"
        )
    t = raw.get("time_s")
    if t is not None and (
        isinstance(t, bool) or not isinstance(t, int | float) or t != t or abs(t) == float("inf")
    ):
        raise InvalidContent(f"{where}: time_s: must be a finite number of seconds, or null")
    has_points, has_error = raw.get("points") is not None, raw.get("error") is not None
    if has_points == has_error:
        raise InvalidContent(
            f"{where}: needs exactly one of 'points' (the pair's stage 1: FramePoints.to_dict()) and "
            "'error' (why the client could not measure it)"
        )
    points: dict[str, Any] | None = None
    n_points: int | None = None
    error: str | None = None
    if has_points:
        try:
            fp = parse_points(raw["points"], revolution=rev, azimuth_index=az, where=where)
        except ValueError as exc:
            raise InvalidContent(str(exc)) from None
        points, n_points = fp.to_dict(), fp.n_points
    else:
        if not isinstance(raw["error"], str) or not raw["error"].strip():
            raise InvalidContent(f"{where}: error: must be a non-empty text")
        error = raw["error"][:_MAX_ERROR_CHARS]
    crops = _crops(raw.get("crops"), where, settings, size)
    digest = hashlib.sha256(json.dumps(raw, sort_keys=True, separators=(",", ":")).encode()).hexdigest()
    return _Item(rev, az, None if t is None else float(t), points, n_points, error, crops, digest)


def _scene(db: DB, campaign_id: str, raw: Any) -> None:
    """Keep the scene a stream client measured when the campaign has none yet (the first kept
    wins, as the workers' own does); a malformed one is a 422."""
    from flapscope.pipeline import ScenePrior

    if not isinstance(raw, dict):
        raise InvalidContent("scene: must be an object (ScenePrior.to_dict())")
    try:
        scene = ScenePrior.from_dict(raw).to_dict()
    except (KeyError, TypeError, ValueError) as exc:
        raise InvalidContent(f"scene: is not a scene prior (ScenePrior.to_dict()): {exc}") from None
    calibration = repo.get_calibration(db, campaign_id, lock=True)
    if calibration is not None and calibration.scene is None:
        calibration.scene = scene


def post_measurements(
    db: DB, storage: Storage, settings: Settings, session_id: str, body: Any
) -> MeasurementsAccepted:
    """Keep a batch of measured pairs of an open stream; queue the live fit of every revolution
    this batch completes. Every bad item is a 422 naming it, and nothing of the batch is kept."""
    if not isinstance(body, dict):
        raise InvalidContent("the body must be an object {frames: [...], scene?}")
    try:
        check_json_text(body, "the measurements")  # no NUL, no lone surrogate: the database stores them
    except RecursionError:
        raise InvalidContent("the measurements are nested too deep to be measurements") from None
    unknown = sorted(set(body) - {"frames", "scene"})
    if unknown:
        raise InvalidContent(
            f"unknown field(s) {', '.join(repr(k) for k in unknown)}: the body is {{frames, scene}}"
        )
    frames = body.get("frames")
    if not isinstance(frames, list) or not frames:
        raise InvalidContent("frames: must be a non-empty list of measured pairs")
    if len(frames) > settings.max_measurements:
        raise InvalidContent(
            f"frames: has {len(frames)} pairs; a request may carry at most {settings.max_measurements} "
            "(FLAPSCOPE_MAX_MEASUREMENTS): send them in several batches"
        )
    session = _open_stream_session(db, session_id)  # locked: batches of one session in turn
    if not session.open:
        raise Conflict(f"session {session.label!r} is closed; it takes no more measurements")
    calibration = repo.get_calibration(db, session.campaign_id)
    size = (0, 0) if calibration is None else (calibration.image_width, calibration.image_height)
    items = [_item(raw, i, settings, session.azimuths_per_rev, size) for i, raw in enumerate(frames)]
    seen: dict[tuple[int, int], int] = {}
    for i, it in enumerate(items):
        key = (it.revolution, it.azimuth_index)
        if key in seen:
            raise InvalidContent(
                f"frames[{i}] (revolution {key[0]}, azimuth {key[1]}): the same pair as frames[{seen[key]}]"
            )
        seen[key] = i
    if body.get("scene") is not None:
        _scene(db, session.campaign_id, body["scene"])
    total = repo.frame_counts(db, session.id)
    revs = sorted({it.revolution for it in items})
    existing = {
        (f.revolution, f.azimuth_index): f
        for f in db.scalars(select(Frame).where(Frame.session_id == session.id, Frame.revolution.in_(revs)))
    }
    new = sum(1 for k in seen if k not in existing)
    if sum(total.values()) + new > settings.max_session_frames:
        raise InvalidContent(
            f"the session would have {sum(total.values()) + new} frames; a session may have at most "
            f"{settings.max_session_frames} (FLAPSCOPE_MAX_SESSION_FRAMES)"
        )
    prefix = f"campaigns/{session.campaign_id}/sessions/{session.id}/frames"
    replaced = unchanged = 0
    touched: set[int] = set()
    rows: list[dict[str, Any]] = []
    changed: list[str] = []
    for it in items:
        frame = existing.get((it.revolution, it.azimuth_index))
        if frame is not None and (frame.left_sha256, frame.right_sha256) == (it.sha, it.sha):
            unchanged += 1  # the same item again: nothing changes, nothing is fitted twice
            continue
        slot = f"r{it.revolution:06d}_a{it.azimuth_index:03d}"
        crops = []
        for j, c in enumerate(it.crops):
            key = f"{prefix}/{slot}_crop{j:02d}_{c.side}_{c.sha[:16]}.png"
            storage.put(key, c.data)
            on_rollback(db, functools.partial(storage.delete, key))
            crops.append(
                {
                    "side": c.side,
                    "x": c.x,
                    "y": c.y,
                    "width": c.width,
                    "height": c.height,
                    "key": key,
                    "sha256": c.sha,
                }
            )
        keep = {c["key"] for c in crops}
        if frame is None:
            frame = Frame(
                id=new_id(), session_id=session.id, revolution=it.revolution, azimuth_index=it.azimuth_index
            )
            db.add(frame)
        else:
            replaced += 1
            changed.append(frame.id)
            old = {k for k in (frame.left_key, frame.right_key) if k} | {
                c["key"] for c in (frame.crops or []) if c["key"] not in keep
            }
            for k in old:
                on_commit(db, functools.partial(storage.delete, k))
        frame.source = FrameSource.POINTS
        frame.left_path = frame.right_path = f"{slot}.points"
        frame.left_key = frame.right_key = None
        frame.left_sha256 = frame.right_sha256 = it.sha
        frame.time_s = it.time_s
        frame.crops = crops or None
        frame.status = FrameStatus.MEASURED if it.error is None else FrameStatus.FAILED
        frame.error = it.error
        frame.n_points = it.n_points
        if it.points is not None:
            rows.append({"frame_id": frame.id, "session_id": session.id, "data": it.points})
        touched.add(it.revolution)
    db.flush()
    if changed:
        db.execute(delete(FramePoints).where(FramePoints.frame_id.in_(changed)))
    if rows:
        db.execute(insert(FramePoints), rows)
    complete = [
        r for r in sorted(touched) if repo.revolution_done(db, session.id, r) >= session.azimuths_per_rev
    ]
    # A pair of a later revolution closes the one before it when a pair of that one is missing
    # (the acquisition dropped it): it is fitted with what it has, once (a late pair fits it again).
    for rev in sorted(touched):
        before = rev - 1
        if before < 0 or before in complete or before in touched:
            continue
        has = db.scalar(
            select(func.count()).where(Frame.session_id == session.id, Frame.revolution == before)
        )
        fitted = db.scalar(
            select(func.count()).where(
                LiveRevolution.session_id == session.id, LiveRevolution.revolution == before
            )
        )
        short = repo.revolution_done(db, session.id, before) < session.azimuths_per_rev  # else queued already
        if has and short and not fitted:
            complete.append(before)
    job = repo.latest_job(db, session.id)
    now = time.time()
    if job is not None:
        for rev in sorted(complete):
            enqueue_after_commit(db, TaskName.LIVE_FIT, job.id, rev, now)
    complete.sort()
    return MeasurementsAccepted(session.id, len(items) - replaced - unchanged, replaced, unchanged, complete)


# The live fit ------------------------------------------------------------------------------

_CACHE: OrderedDict[tuple[Any, ...], Any] = OrderedDict()


def _cached(key: tuple[Any, ...], make: Any) -> Any:
    if key not in _CACHE:
        _CACHE[key] = make()
        while len(_CACHE) > 8:
            _CACHE.popitem(last=False)
    _CACHE.move_to_end(key)
    return _CACHE[key]


def _digest(obj: Any) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True).encode()).hexdigest()


def live_fit(ctx: Context, job_id: str, revolution: int, completed_at: float) -> None:
    """Fit one revolution of a streamed measurement session alone and keep it for the live
    view; nothing to do for a reference session or before the reference is fitted."""
    from flapscope.pipeline import FramePoints as FP
    from flapscope.pipeline import ProcessingError, ReferenceResult
    from flapscope.pipeline.live import live_revolution
    from flapscope.vision.measure import StereoRig

    with ctx.database.transaction(read_only=True) as db:
        job = repo.get_job(db, job_id)
        if job is None or job.session_id is None:
            raise JobGone(f"job {job_id} no longer exists")
        session = repo.get_session(db, job.session_id)
        campaign = repo.get_campaign(db, job.campaign_id)
        calibration = repo.get_calibration(db, job.campaign_id)
        if session is None or campaign is None or calibration is None:
            raise JobGone(f"the session of job {job_id} no longer exists")
        # A closed session's job may have finished its final fit before this revolution's live fit.
        finished = job.status not in (JobStatus.RUNNING, JobStatus.SUCCEEDED)
        if session.role != Role.MEASUREMENT or finished or calibration.solved is None:
            return
        ref = repo.reference_session(db, campaign.id)
        ref_id = (
            repo.fit_id(db, ref.id, "result")
            if ref is not None and ref.status == SessionStatus.SUCCEEDED
            else None
        )
        if ref_id is None:
            return  # the live view says it waits for the reference
        # The reference's result (large) is read when it is not in the cache, not every revolution.
        cdig = _digest(campaign.spec)
        ref_key = ("reference", ref_id, cdig)
        ref_data = None if ref_key in _CACHE else repo.fit_data(db, ref_id)
        stmt = (
            select(FramePoints.data)
            .join(Frame, Frame.id == FramePoints.frame_id)
            .where(
                Frame.session_id == session.id,
                Frame.revolution == revolution,
                Frame.status == FrameStatus.MEASURED,
            )
            .order_by(Frame.azimuth_index)
        )
        points = list(db.scalars(stmt))
        failed = db.scalar(
            select(func.count()).where(
                Frame.session_id == session.id,
                Frame.revolution == revolution,
                Frame.status == FrameStatus.FAILED,
            )
        )
        campaign_spec, solved = campaign.spec, calibration.solved
        session_id, azimuths = session.id, session.azimuths_per_rev
    # First, while the key read in the transaction is still in the cache (nothing put since).
    reference = _cached(ref_key, lambda: ReferenceResult.from_dict(ref_data))
    campaign_obj = _cached(("campaign", cdig), lambda: parse_campaign(campaign_spec, "campaign.json"))
    rig = _cached(
        ("rig", _digest(solved)),
        lambda: StereoRig.from_calibration(parse_calibration(solved, "calibration.json")),
    )
    try:
        if not points:
            raise ProcessingError(f"revolution {revolution}: no pair of it could be measured")
        live = live_revolution(campaign_obj, [FP.from_dict(d) for d in points], reference, rig=rig)
        data: dict[str, Any] = live.to_dict()
    except ValueError as exc:  # ProcessingError: a reason a person can act on
        data = {
            "format": "flapscope.live/1",
            "revolution": revolution,
            "frames": len(points),
            "error": str(exc),
        }
    data["failed_frames"] = int(failed or 0)
    data["missing_frames"] = max(0, azimuths - len(points) - int(failed or 0))
    data["reference_fit"] = ref_id
    with ctx.database.transaction() as db:
        if repo.get_session(db, session_id, lock=True) is None:
            raise JobGone(f"the session of job {job_id} no longer exists")
        db.execute(
            delete(LiveRevolution).where(
                LiveRevolution.session_id == session_id, LiveRevolution.revolution == revolution
            )
        )
        db.add(
            LiveRevolution(
                session_id=session_id,
                revolution=revolution,
                data=data,
                completed_at=datetime.fromtimestamp(completed_at, UTC),
                fitted_at=utcnow(),
            )
        )


# The live view -----------------------------------------------------------------------------


def live_tag(db: DB, session_id: str) -> str:
    """The live view's entity tag: changes whenever a revolution is fitted or the session moves on."""
    session = _open_stream_session(db, session_id, lock=False)
    last, n = db.execute(
        select(func.max(LiveRevolution.id), func.count()).where(LiveRevolution.session_id == session_id)
    ).one()
    return f'"live-{session.id}-{last or 0}-{n}-{int(session.open)}-{session.status.value}"'


def _aware(t: datetime) -> datetime:
    return t if t.tzinfo else t.replace(tzinfo=UTC)


def live_view(db: DB, session_id: str, *, since: int, limit: int) -> dict[str, Any]:
    """The last ``limit`` revolutions fitted after cursor ``since`` (0: from the start), oldest
    first, with the session's state and the cursor to poll from next."""
    session = _open_stream_session(db, session_id, lock=False)
    stmt = (
        select(LiveRevolution)
        .where(LiveRevolution.session_id == session.id, LiveRevolution.id > since)
        .order_by(LiveRevolution.revolution.desc())
        .limit(limit)
    )
    rows = sorted(db.scalars(stmt), key=lambda r: r.revolution)
    cursor = db.scalar(select(func.max(LiveRevolution.id)).where(LiveRevolution.session_id == session.id))
    waiting = None
    if session.role == Role.REFERENCE:
        waiting = "a reference session has no flap of its own: its live view stays empty"
    else:
        ref = repo.reference_session(db, session.campaign_id)
        if ref is None or ref.status != SessionStatus.SUCCEEDED:
            waiting = "the campaign's reference session is not fitted yet: revolutions are fitted once it is"
    revolutions = []
    for r in rows:
        completed, fitted = _aware(r.completed_at), _aware(r.fitted_at)
        revolutions.append(
            {
                **r.data,
                "revolution": r.revolution,
                "seq": r.id,
                "completed_at": completed.isoformat(),
                "fitted_at": fitted.isoformat(),
                "fit_latency_s": round((fitted - completed).total_seconds(), 4),
            }
        )
    return {
        "session_id": session.id,
        "label": session.label,
        "open": bool(session.open),
        "status": session.status.value,
        "azimuths_per_rev": session.azimuths_per_rev,
        "cursor": int(cursor or 0),
        "waiting": waiting,
        "revolutions": revolutions,
    }


def crops_of(db: DB, session_id: str, revolution: int, azimuth_index: int) -> list[Mapping[str, Any]]:
    """The audit crops kept of one measured pair (their storage keys and checksums)."""
    frame = repo.get_frame(db, session_id, revolution, azimuth_index)
    if frame is None:
        raise NotFound(
            f"session {session_id!r} has no pair at revolution {revolution}, azimuth {azimuth_index}"
        )
    return list(frame.crops or [])


__all__ = [
    "MeasurementsAccepted",
    "crops_of",
    "live_fit",
    "live_tag",
    "live_view",
    "post_measurements",
    "stage1_context",
    "stage1_parts",
]
