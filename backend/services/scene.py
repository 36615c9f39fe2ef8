"""The scene every frame of a campaign is measured with: measured once, from the first frames
of its reference session (as `flapscope process` measures it), and kept with the calibration
together with flapscope's check of the campaign (docs/platform.md, "The scene")."""

from __future__ import annotations

from typing import Any

from sqlalchemy.orm import Session as DB

from backend import repository as repo
from backend.db import enqueue_after_commit
from backend.models import Session
from backend.services import reference
from backend.services.jobs import Context, JobGone, locked_with_reference, session_spec
from backend.services.reference import mark_failed
from backend.states import JobStatus, ReasonCode, SessionStatus, TaskName
from backend.storage import StorageError
from flapscope.formats import Frame as FrameSpec
from flapscope.formats import parse_calibration, parse_campaign


class SceneUnmeasured(ValueError):
    """The scene could not be measured from the probed frames; the message says why."""


class SceneWait(LookupError):
    """The campaign's reference session has no frame yet to measure the scene from."""


def _probe_frames(db: DB, ref: Session) -> list[tuple[str, str, str, str, str]]:
    """The reference's frames to measure the scene from, chosen as `flapscope process` chooses
    them: (name, left key, left sha, right key, right sha)."""
    from flapscope.pipeline import probe_frames

    # Frames the stream client measured have no images to measure a scene from.
    rows = [f for f in repo.list_frames(db, ref.id) if f.left_key is not None and f.right_key is not None]
    specs = [FrameSpec(f.revolution, f.azimuth_index, f.left_path, f.right_path, f.time_s) for f in rows]
    chosen = {(f.revolution, f.azimuth_index) for f in probe_frames(specs, ref.azimuths_per_rev)}
    return [
        (f.left_path, str(f.left_key), f.left_sha256, str(f.right_key), f.right_sha256)
        for f in rows
        if (f.revolution, f.azimuth_index) in chosen
    ]


def ensure_scene(ctx: Context, job_id: str) -> dict[str, Any]:
    """The campaign's scene prior, measured once, from a few first frames of its reference
    session (as `flapscope process` measures it, so that both measure every frame alike),
    and checked by flapscope's doctor; the check is kept for the campaign page.

    The first worker to need it measures it; the first to finish keeps it (two would keep the
    same) and sends on the jobs whose frames waited for it. Raises JobGone; SceneWait while
    the campaign has no reference session with a frame; SceneUnmeasured when no probed frame
    shows a stereo marker pair.
    """
    from flapscope.formats.images import ImageError, decode_image
    from flapscope.pipeline import diagnose

    with ctx.database.transaction() as db:
        job = repo.get_job(db, job_id)
        if job is None:
            raise JobGone(f"job {job_id} no longer exists")
        calibration = repo.get_calibration(db, job.campaign_id)
        campaign = repo.get_campaign(db, job.campaign_id)
        if calibration is None or campaign is None:
            raise JobGone(f"campaign {job.campaign_id} no longer exists")
        if calibration.scene is not None:
            return dict(calibration.scene)
        if calibration.solved is None:
            raise SceneWait("the campaign's calibration is not solved")
        ref = repo.reference_session(db, job.campaign_id)
        probe = [] if ref is None else _probe_frames(db, ref)
        if ref is None or not probe:
            raise SceneWait("the campaign's reference session has no frame yet")
        label = ref.label
        ref_spec = session_spec(ref, repo.list_frames(db, ref.id), every=True)
        campaign_obj = parse_campaign(campaign.spec, "campaign.json")
        cal_obj = parse_calibration(calibration.solved, "calibration.json")
    pairs = []
    unreadable = []
    for name, lkey, lsha, rkey, rsha in probe:
        try:
            left = decode_image(ctx.storage.get(lkey, sha=lsha), f"{label}/{name} (left)")
            right = decode_image(ctx.storage.get(rkey, sha=rsha), f"{label}/{name} (right)")
            pairs.append((name, left, right))
        except (ImageError, StorageError) as exc:
            unreadable.append(str(exc))
    diagnosis = diagnose(campaign_obj, cal_obj, ref_spec, pairs)
    report = {**diagnosis.to_dict(), "unreadable": unreadable, "session": label}
    with ctx.database.transaction() as db:
        calibration = repo.get_calibration(db, job.campaign_id, lock=True)
        if calibration is None:
            raise JobGone(f"campaign {job.campaign_id} no longer exists")
        if calibration.scene is None:
            calibration.doctor = report  # on the campaign page, whether or not a scene came of it
            if diagnosis.scene is not None:
                calibration.scene = diagnosis.scene.to_dict()
        scene = None if calibration.scene is None else dict(calibration.scene)
    if scene is not None:
        # Its own transaction: sessions and jobs are locked before the calibration everywhere.
        with ctx.database.transaction() as db:
            reference.wake_for_scene(db, job.campaign_id, ctx.settings.chunk_frames)
        return scene
    errors = [f.what for f in diagnosis.findings if f.severity == "error"]
    raise SceneUnmeasured(
        f"the scene (marker sizes, depths) could not be measured from reference session {label!r}: "
        + ("; ".join(errors) or "no frame could be read: " + "; ".join(unreadable[:3]))
    )


def hold_for_scene(ctx: Context, job_id: str, frame_ids: list[str]) -> None:
    """Park a measurement session's job until the reference's scene is measured; fail it if the
    reference has failed; measure the chunk again if the scene came meanwhile."""
    with ctx.database.transaction() as db:
        ref, session, job = locked_with_reference(db, job_id)
        if session is None or job.status != JobStatus.RUNNING:
            return
        calibration = repo.get_calibration(db, job.campaign_id)
        if calibration is not None and calibration.scene is not None:
            enqueue_after_commit(db, TaskName.MEASURE_FRAMES, job.id, frame_ids)
        elif ref is not None and ref.status == SessionStatus.FAILED:
            mark_failed(
                job, session, reference.failed_reason(db, ref), reason_code=ReasonCode.REFERENCE_FAILED
            )
        else:
            reference.park_for_scene(job, session, ref)
