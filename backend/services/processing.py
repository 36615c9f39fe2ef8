"""What the workers do, one function per task: load by id, call flapscope.pipeline, save.

Every step is safe to run twice. Results of a frame are replaced, never added; the step
that moves a job on (last frame measured -> fit; reference fitted -> waiting sessions
fitted; reference failed -> waiting sessions failed) decides under the session's and the
job's row locks, so that two workers finishing at once queue the next step once; a
redelivered step sends again what the stored state says is next (its first delivery's
messages may be lost). Rows are locked in one order everywhere (the reference session, then
the session, then its job) so that no two steps can deadlock. How measurement sessions
follow their reference (wait, fail with it, restart with it) is in
:mod:`backend.services.reference`; the scene every frame is measured with, in
:mod:`backend.services.scene`; the context, locks and session spec the steps share, in
:mod:`backend.services.jobs`.

Long work (decoding, detection, fitting) runs outside any transaction: a step reads in one
short transaction, computes, and writes in another.
"""

from __future__ import annotations

import hashlib
import json
import logging
from collections import OrderedDict
from typing import Any

from sqlalchemy.orm import Session as DB

from backend import repository as repo
from backend.db import enqueue_after_commit
from backend.models import Job, Session, utcnow
from backend.services import reference
from backend.services.campaign_results import refresh_cyclic
from backend.services.jobs import Context, JobGone, locked, locked_job, locked_with_reference, session_spec
from backend.services.reference import mark_failed as _fail
from backend.services.scene import SceneUnmeasured, SceneWait, ensure_scene, hold_for_scene
from backend.states import (
    CalibrationStatus,
    FrameStatus,
    JobKind,
    JobStatus,
    ReasonCode,
    Role,
    SessionStatus,
    Stage,
    TaskName,
)
from backend.storage import StorageError, StoredBundle
from flapscope.formats import (
    parse_calibration,
    parse_calibration_images,
    parse_campaign,
)
from flapscope.pipeline.kinds import table_kind
from flapscope.pipeline.prefetch import prefetched

log = logging.getLogger(__name__)

MEASURED_SHARE = 0.9  # of a job's progress; the fit is the rest


_MEASURERS: OrderedDict[tuple[str, str, str], Any] = OrderedDict()


def _digest(obj: Any) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True).encode()).hexdigest()


def _measurer(campaign_spec: dict[str, Any], solved: dict[str, Any], scene: dict[str, Any]) -> Any:
    """A flapscope Measurer for this campaign, calibration and scene prior, built once per process."""
    from flapscope.pipeline import Measurer, ScenePrior

    key = (_digest(campaign_spec), _digest(solved), _digest(scene))
    if key not in _MEASURERS:
        campaign = parse_campaign(campaign_spec, "campaign.json")
        calibration = parse_calibration(solved, "calibration.json")
        _MEASURERS[key] = Measurer(campaign, calibration, ScenePrior.from_dict(scene))
        while len(_MEASURERS) > 4:
            _MEASURERS.popitem(last=False)
    _MEASURERS.move_to_end(key)
    return _MEASURERS[key]


def _rig(solved: dict[str, Any]) -> Any:
    """The stereo rig of a solved calibration (no scene needed), built once per process."""
    from flapscope.vision.measure import StereoRig

    key = ("rig", _digest(solved), "")
    if key not in _MEASURERS:
        _MEASURERS[key] = StereoRig.from_calibration(parse_calibration(solved, "calibration.json"))
        while len(_MEASURERS) > 4:
            _MEASURERS.popitem(last=False)
    return _MEASURERS[key]


def fail_job(ctx: Context, job_id: str, reason: str) -> None:
    """Record that a job failed, with a reason a person can act on; a reference's failure
    fails the measurement sessions waiting on it."""
    with ctx.database.transaction() as db:
        try:
            session, job = locked(db, job_id)
        except JobGone:
            return
        if job.status in (JobStatus.SUCCEEDED, JobStatus.FAILED):
            # Finished already (or superseded by a reprocess): a late report of a task of its
            # own changes nothing, and must not fail a session its newer job is processing.
            return
        _fail(job, session, reason)
        if session is not None and session.role == Role.REFERENCE:
            reference.fail_dependents(db, session, reference.failed_reason(db, session))
        if job.kind == JobKind.CALIBRATION:
            # Nothing else would ever settle the calibration or the sessions waiting on it.
            calibration = repo.get_calibration(db, job.campaign_id, lock=True)
            if calibration is not None and calibration.status == CalibrationStatus.PENDING:
                calibration.status = CalibrationStatus.FAILED
                calibration.error = f"the calibration could not be solved: {reason}"
                for j in repo.jobs_in_stage(db, job.campaign_id, Stage.WAITING_CALIBRATION):
                    s = repo.get_session(db, j.session_id) if j.session_id else None
                    _fail(j, s, f"the campaign's calibration failed: {reason}")


# Calibration -------------------------------------------------------------------------


def solve_calibration(ctx: Context, job_id: str) -> None:
    """Solve a campaign's calibration from its images, then start its waiting sessions."""
    from flapscope.pipeline import solve_calibration as solve

    with ctx.database.transaction() as db:
        job = locked_job(db, job_id)
        if job.status in (JobStatus.SUCCEEDED, JobStatus.FAILED):
            return
        calibration = repo.get_calibration(db, job.campaign_id, lock=True)
        if calibration is None:
            raise JobGone(f"campaign {job.campaign_id} no longer exists")
        job.status, job.stage, job.started_at = JobStatus.RUNNING, Stage.SOLVING, utcnow()
        job.attempts += 1
        images = parse_calibration_images(calibration.spec, calibration.path)
        base = calibration.path.rsplit("/", 1)[0] + "/" if "/" in calibration.path else ""
        files = {f["path"]: (f["key"], f["sha256"]) for f in calibration.files}
        name = base.rstrip("/")
    try:
        solved, report = solve(images, StoredBundle(ctx.storage, files, name))
        error = None
    except (ValueError, StorageError) as exc:
        solved, report, error = None, None, str(exc)
    with ctx.database.transaction() as db:
        job = locked_job(db, job_id)
        calibration = repo.get_calibration(db, job.campaign_id, lock=True)
        if calibration is None:
            raise JobGone(f"campaign {job.campaign_id} no longer exists")
        waiting = repo.jobs_in_stage(db, job.campaign_id, Stage.WAITING_CALIBRATION)
        if solved is None:
            reason = f"the calibration could not be solved: {error}"
            calibration.status, calibration.error = CalibrationStatus.FAILED, reason
            _fail(job, None, reason)
            for j in waiting:
                s = repo.get_session(db, j.session_id) if j.session_id else None
                _fail(j, s, f"the campaign's calibration failed: {error}")
            return
        calibration.solved, calibration.report, calibration.status = (
            solved.to_dict(),
            report,
            CalibrationStatus.SUCCEEDED,
        )
        job.status, job.stage, job.progress, job.finished_at = JobStatus.SUCCEEDED, Stage.DONE, 1.0, utcnow()
        for j in waiting:
            j.stage = Stage.QUEUED
            enqueue_after_commit(db, TaskName.START_SESSION, j.id)


# Sessions: start, measure, fit ------------------------------------------------------


def start_session(ctx: Context, job_id: str) -> None:
    """Queue detection of a session's pending frames in chunks (or its fit, if none are left)."""
    with ctx.database.transaction() as db:
        ref, session, job = locked_with_reference(db, job_id)
        if session is None or job.status in (JobStatus.SUCCEEDED, JobStatus.FAILED):
            return
        if job.status == JobStatus.RUNNING and job.stage != Stage.QUEUED:
            # Started already: a redelivered message. Send again what the stored state says is
            # next, in case the first delivery committed but its messages were lost.
            _resend(ctx, db, job, session)
            return
        calibration = repo.get_calibration(db, job.campaign_id, lock=True)
        if calibration is None or calibration.status == CalibrationStatus.PENDING:
            job.stage = Stage.WAITING_CALIBRATION
            return
        if calibration.status == CalibrationStatus.FAILED:
            _fail(job, session, f"the campaign's calibration failed: {calibration.error}")
            return
        if ref is not None and ref.status == SessionStatus.FAILED and not session.open:
            # Its fit could never run: say so now rather than after measuring every frame.
            _fail(job, session, reference.failed_reason(db, ref), reason_code=ReasonCode.REFERENCE_FAILED)
            return
        if not (job.status == JobStatus.RUNNING and job.started_at is not None):
            # A job sent on after its frames waited for the scene was started already.
            job.started_at = utcnow()
            job.attempts += 1
        job.status, job.stage = JobStatus.RUNNING, Stage.MEASURING
        session.status = SessionStatus.PROCESSING
        pending = repo.frame_ids(db, session.id, [FrameStatus.PENDING])
        n = ctx.settings.chunk_frames
        for i in range(0, len(pending), n):
            enqueue_after_commit(db, TaskName.MEASURE_FRAMES, job.id, pending[i : i + n])
        if not pending:
            job.stage = Stage.FITTING
            enqueue_after_commit(db, TaskName.FIT_SESSION, job.id, True)
        _progress(db, job, session)


def _resend(ctx: Context, db: DB, job: Job, session: Session) -> None:
    """The pending chunks of a measuring job, or the final fit of a fitting one with none pending."""
    if job.stage not in (Stage.MEASURING, Stage.FITTING):
        return  # streaming or waiting: the next step comes from elsewhere
    pending = repo.frame_ids(db, session.id, [FrameStatus.PENDING])
    if job.stage == Stage.MEASURING:
        n = ctx.settings.chunk_frames
        for i in range(0, len(pending), n):
            enqueue_after_commit(db, TaskName.MEASURE_FRAMES, job.id, pending[i : i + n])
        if pending:
            return
        job.stage = Stage.FITTING
    if not pending:
        enqueue_after_commit(db, TaskName.FIT_SESSION, job.id, True)


def _progress(db: DB, job: Job, session: Session) -> dict[FrameStatus, int]:
    counts = repo.frame_counts(db, session.id)
    total = sum(counts.values())
    if total and job.status == JobStatus.RUNNING:
        job.progress = round(
            MEASURED_SHARE * (counts[FrameStatus.MEASURED] + counts[FrameStatus.FAILED]) / total, 4
        )
    return counts


def measure_frames(ctx: Context, job_id: str, frame_ids: list[str]) -> None:
    """Detect, match and triangulate each frame (stage 1); move the job on when all are done."""
    from flapscope.pipeline import FrameError

    with ctx.database.transaction() as db:
        job = repo.get_job(db, job_id)
        if job is None:
            raise JobGone(f"job {job_id} no longer exists")
        if job.status != JobStatus.RUNNING:
            return  # superseded, failed or already finished
        campaign = repo.get_campaign(db, job.campaign_id)
        calibration = repo.get_calibration(db, job.campaign_id)
        if campaign is None or calibration is None:
            raise JobGone(f"campaign {job.campaign_id} no longer exists")
        if calibration.solved is None:
            return
        # Only the frames still pending: a chunk delivered again (a message sent again by the
        # sweep, then given back by the broker too) measures nothing twice.
        frames = [
            (f.id, f.revolution, f.azimuth_index, f.left_key, f.left_sha256, f.right_key, f.right_sha256)
            for f in repo.frames_by_ids(db, frame_ids)
            if f.status == FrameStatus.PENDING
        ]
        campaign_spec, solved = campaign.spec, calibration.solved
        own = repo.get_session(db, job.session_id) if job.session_id else None
        is_reference = own is not None and own.role == Role.REFERENCE
    results: list[tuple[str, str, dict[str, Any] | None, int | None, str | None]] = []
    scene: dict[str, Any] | None = None
    if frames:
        try:
            scene = ensure_scene(ctx, job_id)
        except (SceneWait, SceneUnmeasured) as exc:
            if not is_reference:
                hold_for_scene(ctx, job_id, frame_ids)
                return
            # The reference's own frames show nothing to measure the scene from: reported and
            # skipped, frame by frame, so that the job ends by the usual path (its fit says why).
            results = [(f[0], f[4] + f[6], None, None, str(exc)) for f in frames]
    if scene is not None:
        measurer = _measurer(campaign_spec, solved, scene)

        def load(f: tuple[str, int, int, str, str, str, str]) -> tuple[Any, Any]:
            return ctx.storage.get_buffer(f[3], sha=f[4]), ctx.storage.get_buffer(f[5], sha=f[6])

        # The next frames are read (and checked) while one is measured.
        for (fid, rev, az, _lk, lsha, _rk, rsha), loaded in prefetched(frames, load):
            name = f"revolution {rev}, azimuth {az}"
            try:
                if isinstance(loaded, Exception):
                    raise loaded  # a StorageError is the frame's; anything else is the task's
                fp = measurer.measure_bytes(*loaded, revolution=rev, azimuth_index=az, name=name)
                results.append((fid, lsha + rsha, fp.to_dict(), int(fp.n_points), None))
            except (FrameError, StorageError) as exc:
                results.append((fid, lsha + rsha, None, None, str(exc)))
    with ctx.database.transaction() as db:
        session, job = locked(db, job_id)
        if session is None or job.status != JobStatus.RUNNING:
            return
        revolutions = set()
        current = {f.id: f for f in repo.frames_by_ids(db, [r[0] for r in results])}
        for fid, shas, data, n_points, error in results:
            frame = current.get(fid)
            if frame is None:
                continue
            if frame.left_sha256 + frame.right_sha256 != shas:
                continue  # replaced by a newer PUT while measured: its own task measures it
            repo.save_frame_result(db, frame, data, n_points, error)
            revolutions.add(frame.revolution)
        counts = _progress(db, job, session)
        if session.streaming and session.open:
            every = ctx.settings.provisional_every_revolutions
            for rev in sorted(revolutions):
                complete = repo.revolution_done(db, session.id, rev) >= session.azimuths_per_rev
                if complete and (rev + 1) % every == 0:
                    enqueue_after_commit(db, TaskName.FIT_SESSION, job.id, False)
                    break
        elif job.stage in (Stage.MEASURING, Stage.FITTING) and counts[FrameStatus.PENDING] == 0:
            # Fitting already: a redelivered last chunk, whose first delivery may not have sent the
            # fit. A second fit replaces the first's results, and one after success does nothing.
            job.stage = Stage.FITTING
            enqueue_after_commit(db, TaskName.FIT_SESSION, job.id, True)


def typed_results(tables: dict[str, Any]) -> dict[str, Any]:
    """The JSON to store of each result kind of a session: the ``to_dict()`` of every table whose
    JSON is its own (a view, such as flap_full or spectrum, is rebuilt from its kind's)."""
    return {kind: t.to_dict() for kind, t in tables.items() if table_kind(kind).json == kind}


def fit_session(ctx: Context, job_id: str, final: bool) -> None:
    """Stage 2: flap, fits and points from the measured frames; final, or provisional (a stream)."""
    from flapscope import pipeline

    with ctx.database.transaction() as db:
        job = repo.get_job(db, job_id)
        if job is None or job.session_id is None:
            raise JobGone(f"job {job_id} no longer exists")
        session = repo.get_session(db, job.session_id)
        campaign = repo.get_campaign(db, job.campaign_id)
        if session is None or campaign is None:
            raise JobGone(f"the session of job {job_id} no longer exists")
        if job.status != JobStatus.RUNNING or (
            final and job.stage not in (Stage.FITTING, Stage.WAITING_REFERENCE)
        ):
            return
        if not final and not (session.streaming and session.open):
            return
        ref_data: dict[str, Any] | None = None
        ref_fit_id: int | None = None
        if session.role == Role.MEASUREMENT:
            ref = repo.reference_session(db, campaign.id)
            ref_fit = (
                repo.get_fit(db, ref.id, "result")
                if ref is not None and ref.status == SessionStatus.SUCCEEDED
                else None
            )
            ready = ref_fit is not None
            if ref_fit is not None:
                ref_data, ref_fit_id = ref_fit.data, ref_fit.id
        else:
            ready = True
        frames = repo.list_frames(db, session.id)
        spec = session_spec(session, frames)
        points = repo.frame_points(db, session.id)
        errors = [
            f"r{f.revolution} a{f.azimuth_index}: {f.error}" for f in frames if f.status == FrameStatus.FAILED
        ]
        failed = [
            (f"r{f.revolution} a{f.azimuth_index}", f.error or "failed")
            for f in frames
            if f.status == FrameStatus.FAILED
        ]
        every = session_spec(session, frames, every=True)
        campaign_obj = parse_campaign(campaign.spec, "campaign.json")
        calibration = repo.get_calibration(db, campaign.id)
        solved = calibration.solved if calibration is not None else None
        scene = calibration.scene if calibration is not None else None
    if not ready:
        if final:
            _follow_reference(ctx, job_id)
        return
    outcome: dict[str, Any] | None = None
    error: str | None = None
    try:
        if not points:
            raise pipeline.ProcessingError(
                "no frame could be measured"
                + (f"; first problems: {'; '.join(errors[:3])}" if errors else "")
            )
        fps = [pipeline.FramePoints.from_dict(d) for d in points]
        # The stereo rig corrects the centres' perspective bias, as `flapscope process` does.
        # Frames measured by a stream client may come before any scene is kept: the rig is the
        # calibration's either way.
        rig = (
            None
            if solved is None
            else _measurer(campaign.spec, solved, scene).rig
            if scene is not None
            else _rig(solved)
        )
        skipped = [pipeline.SkippedFrame(name, reason) for name, reason in failed]
        result: Any
        if session.role == Role.REFERENCE:
            result = pipeline.reference_result(campaign_obj, spec, fps, rig=rig)
            extra = {"hub_residuals": result.hub.to_dict(), "result": result.to_dict()}
        else:
            ref_result = pipeline.ReferenceResult.from_dict(ref_data or {})
            result = pipeline.session_result(campaign_obj, spec, fps, ref_result, rig=rig)
            extra = {}
        summary = pipeline.session_summary(every, result, frames_used=len(fps), skipped=skipped)
        outcome = {
            "flap": result.flap_table.rows(),
            "fits": {**typed_results(result.tables()), **extra, "summary": summary.to_dict()},
        }
    except ValueError as exc:  # ProcessingError: a reason a person can act on
        error = str(exc)
    with ctx.database.transaction() as db:
        ref, session_row, job = locked_with_reference(db, job_id)
        if session_row is None or job.status != JobStatus.RUNNING:
            return
        if session_row.role == Role.MEASUREMENT:
            current = (
                repo.get_fit(db, ref.id, "result")
                if ref is not None and ref.status == SessionStatus.SUCCEEDED
                else None
            )
            if current is None or current.id != ref_fit_id:
                # The reference changed while this fit ran (reprocessed, failed, deleted,
                # replaced): what was computed against the old one is not kept.
                if final and job.stage in (Stage.FITTING, Stage.WAITING_REFERENCE):
                    reference.follow(db, job, session_row, ref)
                return
        if not final:
            if session_row.open and outcome is not None:
                repo.replace_results(db, session_row.id, provisional=True, **outcome)
            return
        if outcome is None:
            _fail(job, session_row, f"session {session_row.label!r} could not be processed: {error}")
            if session_row.role == Role.REFERENCE:
                reference.fail_dependents(db, session_row, reference.failed_reason(db, session_row))
            return
        repo.replace_results(db, session_row.id, provisional=False, **outcome)
        job.status, job.stage, job.progress, job.finished_at = JobStatus.SUCCEEDED, Stage.DONE, 1.0, utcnow()
        job.error, job.reason_code = None, None
        session_row.status = SessionStatus.SUCCEEDED
        if session_row.role == Role.MEASUREMENT:
            refresh_cyclic(db, session_row.campaign_id)
        if session_row.role == Role.REFERENCE:
            for waiting in repo.jobs_in_stage(db, session_row.campaign_id, Stage.WAITING_REFERENCE):
                enqueue_after_commit(db, TaskName.FIT_SESSION, waiting.id, True)


def _follow_reference(ctx: Context, job_id: str) -> None:
    """A measured measurement session whose reference was not fitted: wait for it (its fit
    wakes the session), fail with it if it failed, or fit now if it was fitted meanwhile."""
    with ctx.database.transaction() as db:
        ref, session, job = locked_with_reference(db, job_id)
        if (
            session is None
            or job.status != JobStatus.RUNNING
            or job.stage not in (Stage.FITTING, Stage.WAITING_REFERENCE)
        ):
            return
        reference.follow(db, job, session, ref)


__all__ = [
    "Context",
    "JobGone",
    "fail_job",
    "fit_session",
    "measure_frames",
    "solve_calibration",
    "start_session",
]
