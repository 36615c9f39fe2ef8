"""The task chain on SQLite with a contract-shaped stand-in pipeline (fake_pipeline.py):
upload -> start -> chunks measured -> final fit; waiting for the reference; idempotent
chunks; failures recorded with their reason; retry, reprocess and delete.

Tasks are recorded instead of sent and run in this process (support.platform.drain), so
the order and count of what each step queues is checked exactly.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from sqlalchemy import func, select
from support.formats import CALIBRATION, CALIBRATION_IMAGES, labelled, write_campaign_folder
from support.platform import Api, drain, zip_folder

from backend import models
from backend.services import processing
from flapscope.formats import write_json
from flapscope.formats.images import encode_png

START, MEASURE, FIT = "flapscope.start_session", "flapscope.measure_frames", "flapscope.fit_session"


def grey(level: int) -> bytes:
    return encode_png(np.full((48, 64), level, dtype=np.uint8))


def set_level(folder: Path, level: int, *, only: str | None = None) -> None:
    """Make every image of a session folder (or only the one named) a uniform grey ``level``."""
    for p in sorted(folder.rglob("*.png")):
        if only is None or p.name == only:
            p.write_bytes(grey(level))


def upload(
    api: Api, tmp_path: Path, sessions: dict[str, dict[str, Any]], levels: dict[str, int]
) -> dict[str, Any]:
    root = write_campaign_folder(tmp_path / "c", sessions=sessions)
    for label, level in levels.items():
        set_level(root / "sessions" / label, level)
    r = api.post_zip("/api/v1/campaigns", zip_folder(root))
    assert r.status_code == 201, r.text
    return dict(r.json())


def session_ids(created: dict[str, Any]) -> dict[str, str]:
    return {s["label"]: s["id"] for s in created["sessions"]}


def test_an_uploaded_campaign_is_measured_in_chunks_then_fitted(
    api: Api, tmp_path: Path, fake_pipeline: Any
) -> None:
    api.platform.settings.chunk_frames = 4  # 6 frames a session: chunks of 4 and 2
    created = upload(
        api, tmp_path, {"ref": labelled("ref", "reference"), "m1": labelled("m1")}, {"ref": 30, "m1": 40}
    )
    ids = session_ids(created)
    ran = drain(api)
    # Per session: one start, two chunks, one final fit; m1 may wait for ref and be woken.
    assert ran.count(START) == 2
    assert ran.count(MEASURE) == 4
    assert fake_pipeline.CALLS["measure"] == 12
    for label in ("ref", "m1"):
        s = api.client.get(f"/api/v1/sessions/{ids[label]}").json()
        assert s["status"] == "succeeded"
        assert s["frames"] == {"total": 6, "pending": 0, "measured": 6, "failed": 0, "revolutions": 2}
        job = api.client.get(f"/api/v1/jobs/{s['job']['id']}").json()
        assert (job["status"], job["progress"], job["stage"], job["error"]) == (
            "succeeded",
            1.0,
            "done",
            None,
        )
    flap = api.client.get(f"/api/v1/sessions/{ids['m1']}/flap").json()
    assert len(flap) == 3 * 2  # azimuths x markers
    # The stand-in's flap: (40 - 30) grey levels x r / 1000, exactly.
    assert {(r["marker_id"], r["flap_mm"]) for r in flap} == {(1, 10 * 580 / 1000), (2, 10 * 670 / 1000)}
    csv = api.client.get(f"/api/v1/sessions/{ids['m1']}/flap.csv")
    assert csv.headers["content-type"].startswith("text/csv")
    lines = csv.text.splitlines()
    assert lines[0] == (
        "azimuth_index,azimuth_deg,marker_id,r_mm,r_over_R,flap_mm,flap_std_mm,n_used,n_rejected,"
        "flap_u_mm,flap_u95_mm"
    )
    assert len(lines) == 7


def test_a_chunk_run_twice_leaves_one_result_and_one_fit(
    api: Api, tmp_path: Path, fake_pipeline: Any
) -> None:
    created = upload(api, tmp_path, {"ref": labelled("ref", "reference")}, {"ref": 30})
    ctx = processing.Context(api.platform.database, api.platform.storage, api.platform.settings)
    job_id = created["sessions"][0]["job_id"]
    assert [m.name for m in api.recorder.sent] == [START]
    drain(api, limit=1)
    (chunk,) = api.recorder.sent
    assert chunk.name == MEASURE
    processing.measure_frames(ctx, *chunk.args)
    processing.measure_frames(ctx, *chunk.args)  # redelivered: its first delivery's fit may be lost
    processing.start_session(ctx, job_id)  # a redelivered start sends the fit again too
    with api.platform.database.transaction() as db:
        n_points = db.scalar(select(func.count()).select_from(models.FramePoints))
    assert n_points == 6
    assert [m.name for m in api.recorder.sent] == [MEASURE, FIT, FIT, FIT]
    api.recorder.sent.pop(0)
    drain(api)  # the first fit succeeds; the others find the job done and do nothing
    assert api.client.get(f"/api/v1/jobs/{job_id}").json()["status"] == "succeeded"
    with api.platform.database.transaction() as db:
        assert db.scalar(select(func.count()).select_from(models.Fit).where(models.Fit.kind == "result")) == 1


def test_a_measurement_waits_for_its_reference(api: Api, tmp_path: Path, fake_pipeline: Any) -> None:
    """Every frame of a campaign is measured with the scene of its reference's first frames:
    without a reference a measurement session's frames wait, unmeasured, then are measured."""
    created = upload(api, tmp_path, {"m1": labelled("m1")}, {"m1": 50})
    cid, job_id = created["id"], created["sessions"][0]["job_id"]
    drain(api)
    job = api.client.get(f"/api/v1/jobs/{job_id}").json()
    assert (job["status"], job["stage"], job["stage_label"], job["reason_code"]) == (
        "running",
        "waiting_reference_frames",
        "waiting for reference frames",
        "no_reference",
    )
    assert job["error"].startswith(
        "waiting for a reference session: none uploaded yet; its first frames give"
    )
    frames = api.client.get(f"/api/v1/sessions/{created['sessions'][0]['id']}").json()["frames"]
    assert frames["pending"] == frames["total"] == 6 and fake_pipeline.CALLS["measure"] == 0
    folder = (
        write_campaign_folder(tmp_path / "r", sessions={"ref": labelled("ref", "reference")}) / "sessions/ref"
    )
    set_level(folder, 20)
    r = api.post_zip(f"/api/v1/campaigns/{cid}/sessions", zip_folder(folder))
    assert r.status_code == 202, r.text
    drain(api)
    job = api.client.get(f"/api/v1/jobs/{job_id}").json()
    assert (job["status"], job["stage"]) == ("succeeded", "done")
    flap = api.client.get(f"/api/v1/sessions/{created['sessions'][0]['id']}/flap").json()
    assert {r["flap_mm"] for r in flap} == {30 * 580 / 1000, 30 * 670 / 1000}


def test_a_second_reference_is_refused(api: Api, tmp_path: Path) -> None:
    created = upload(api, tmp_path, {"ref": labelled("ref", "reference")}, {})
    folder = (
        write_campaign_folder(tmp_path / "r", sessions={"ref2": labelled("ref2", "reference")})
        / "sessions/ref2"
    )
    r = api.post_zip(f"/api/v1/campaigns/{created['id']}/sessions", zip_folder(folder))
    assert r.status_code == 409
    assert "already has a reference session ('ref')" in r.json()["detail"]


def test_a_bad_frame_is_reported_and_skipped(api: Api, tmp_path: Path, fake_pipeline: Any) -> None:
    root = write_campaign_folder(tmp_path / "c", sessions={"ref": labelled("ref", "reference")})
    set_level(root / "sessions/ref", 0, only="r0001_a02.png")  # black: the stand-in finds no marker
    created = api.post_zip("/api/v1/campaigns", zip_folder(root)).json()
    drain(api)
    sid = created["sessions"][0]["id"]
    s = api.client.get(f"/api/v1/sessions/{sid}").json()
    assert s["status"] == "succeeded"
    assert s["frames"]["failed"] == 1 and s["frames"]["measured"] == 5
    frames = api.client.get(f"/api/v1/sessions/{sid}/frames").json()
    (bad,) = [f for f in frames if f["status"] == "failed"]
    assert (bad["revolution"], bad["azimuth_index"]) == (1, 2)
    assert "no marker found" in bad["error"]


def test_a_session_that_cannot_be_fitted_fails_with_the_reason_and_can_be_retried(
    api: Api, tmp_path: Path, fake_pipeline: Any
) -> None:
    one_rev = labelled("ref", "reference")
    one_rev["frames"] = [f for f in one_rev["frames"] if f["revolution"] == 0]
    created = upload(api, tmp_path, {"ref": one_rev}, {})
    drain(api)
    job_id = created["sessions"][0]["job_id"]
    job = api.client.get(f"/api/v1/jobs/{job_id}").json()
    assert job["status"] == "failed"
    assert "the hub frame needs at least 2 revolutions, got 1" in job["error"]
    session = api.client.get(f"/api/v1/sessions/{created['sessions'][0]['id']}").json()
    assert session["status"] == "failed"
    r = api.client.post(f"/api/v1/jobs/{job_id}/retry", headers=api.auth)
    assert r.status_code == 202 and r.json()["status"] == "queued"
    assert [m.name for m in api.recorder.sent] == [START]
    drain(api)
    assert api.client.get(f"/api/v1/jobs/{job_id}").json()["attempts"] == 2
    assert api.client.get(f"/api/v1/jobs/{job_id}").json()["status"] == "failed"  # the same reason again


def test_a_task_failure_is_recorded_on_the_job(api: Api, tmp_path: Path) -> None:
    created = upload(api, tmp_path, {"ref": labelled("ref", "reference")}, {})
    ctx = processing.Context(api.platform.database, api.platform.storage, api.platform.settings)
    job_id = created["sessions"][0]["job_id"]
    processing.fail_job(ctx, job_id, "flapscope.measure_frames gave up after 3 retries: OperationalError")
    job = api.client.get(f"/api/v1/jobs/{job_id}").json()
    assert (job["status"], job["error"]) == (
        "failed",
        "flapscope.measure_frames gave up after 3 retries: OperationalError",
    )


def test_reprocess_measures_every_frame_again_as_a_new_job(
    api: Api, tmp_path: Path, fake_pipeline: Any
) -> None:
    created = upload(api, tmp_path, {"ref": labelled("ref", "reference")}, {"ref": 30})
    drain(api)
    sid = created["sessions"][0]["id"]
    r = api.client.post(f"/api/v1/sessions/{sid}/reprocess", headers=api.auth)
    assert r.status_code == 202
    new_job = r.json()["job_id"]
    assert new_job != created["sessions"][0]["job_id"]
    assert api.client.get(f"/api/v1/sessions/{sid}").json()["frames"]["pending"] == 6
    before = fake_pipeline.CALLS["measure"]
    drain(api)
    assert fake_pipeline.CALLS["measure"] - before == 6
    assert api.client.get(f"/api/v1/jobs/{new_job}").json()["status"] == "succeeded"
    assert api.client.get(f"/api/v1/sessions/{sid}").json()["job"]["id"] == new_job
    r = api.client.post(f"/api/v1/jobs/{new_job}/retry", headers=api.auth)
    assert r.status_code == 409
    assert (
        "is succeeded; only a failed (or a queued, or a stalled running) job can be retried"
        in r.json()["detail"]
    )


def test_delete_removes_rows_and_stored_files(api: Api, tmp_path: Path, fake_pipeline: Any) -> None:
    created = upload(api, tmp_path, {"ref": labelled("ref", "reference"), "m1": labelled("m1")}, {"m1": 40})
    drain(api)
    ids = session_ids(created)
    m1_prefix = f"campaigns/{created['id']}/sessions/{ids['m1']}/"
    assert any(k.startswith(m1_prefix) for k in api.storage_files())
    assert api.client.delete(f"/api/v1/sessions/{ids['m1']}", headers=api.auth).status_code == 204
    assert not any(k.startswith(m1_prefix) for k in api.storage_files())
    assert api.client.get(f"/api/v1/sessions/{ids['m1']}").status_code == 404
    assert api.client.delete(f"/api/v1/campaigns/{created['id']}", headers=api.auth).status_code == 204
    assert api.storage_files() == []
    with api.platform.database.transaction() as db:
        assert db.scalar(select(func.count()).select_from(models.Frame)) == 0
        assert db.scalar(select(func.count()).select_from(models.FlapRow)) == 0
    # A task whose job was deleted meanwhile ends quietly.
    ctx = processing.Context(api.platform.database, api.platform.storage, api.platform.settings)
    try:
        processing.start_session(ctx, created["sessions"][0]["job_id"])
    except processing.JobGone as exc:
        assert "no longer exists" in str(exc)


def upload_with_calibration_images(api: Api, tmp_path: Path) -> dict[str, Any]:
    """A campaign whose calibration is to be solved from images, with a reference session."""
    root = write_campaign_folder(tmp_path / "c", sessions={"ref": labelled("ref", "reference")})
    (root / "calibration.json").unlink()
    write_json(root / "calibration-images.json", CALIBRATION_IMAGES)
    campaign = (root / "campaign.json").read_text().replace("calibration.json", "calibration-images.json")
    (root / "campaign.json").write_text(campaign)
    (root / "calib").mkdir()
    for side in ("left", "right"):
        (root / f"calib/{side}_00.png").write_bytes(grey(90))
    r = api.post_zip("/api/v1/campaigns", zip_folder(root))
    assert r.status_code == 201, r.text
    return dict(r.json())


def test_a_calibration_is_solved_once_before_its_sessions(
    api: Api, tmp_path: Path, fake_pipeline: Any
) -> None:
    created = upload_with_calibration_images(api, tmp_path)
    assert [m.name for m in api.recorder.sent] == ["flapscope.solve_calibration"]
    c = api.client.get(f"/api/v1/campaigns/{created['id']}").json()
    assert (c["calibration"]["kind"], c["calibration"]["status"]) == ("images", "pending")
    job = c["sessions"][0]["job"]
    assert (job["stage"], job["stage_label"]) == ("waiting_calibration", "waiting for calibration")

    drain(api)  # the stand-in cannot solve yet: the calibration and its sessions fail, saying why
    c = api.client.get(f"/api/v1/campaigns/{created['id']}").json()
    assert c["calibration"]["status"] == "failed"
    assert "take more calibration pictures" in c["calibration"]["error"]
    assert "the campaign's calibration failed" in c["sessions"][0]["job"]["error"]

    fake_pipeline.SOLVED.update(CALIBRATION)
    r = api.client.post(f"/api/v1/jobs/{c['calibration']['job_id']}/retry", headers=api.auth)
    assert r.status_code == 202
    ran = drain(api)
    assert ran[0] == "flapscope.solve_calibration" and START in ran
    c = api.client.get(f"/api/v1/campaigns/{created['id']}").json()
    assert (c["calibration"]["status"], c["calibration"]["rms_px"]) == ("succeeded", 0.12)
    assert c["sessions"][0]["status"] == "succeeded"


def test_a_calibration_task_that_fails_unexpectedly_fails_the_calibration_and_its_sessions(
    api: Api, tmp_path: Path, fake_pipeline: Any, monkeypatch: pytest.MonkeyPatch
) -> None:
    created = upload_with_calibration_images(api, tmp_path)

    def broken(*_args: Any) -> None:
        raise RuntimeError("the solver crashed")

    monkeypatch.setattr(fake_pipeline, "solve_calibration", broken)
    ctx = processing.Context(api.platform.database, api.platform.storage, api.platform.settings)
    with pytest.raises(RuntimeError, match="the solver crashed"):
        drain(api)
    c = api.client.get(f"/api/v1/campaigns/{created['id']}").json()
    assert c["calibration"]["status"] == "pending"  # until the worker records the failure:
    reason = "flapscope.solve_calibration failed: RuntimeError: the solver crashed"
    processing.fail_job(ctx, c["calibration"]["job_id"], reason)
    c = api.client.get(f"/api/v1/campaigns/{created['id']}").json()
    assert c["calibration"]["status"] == "failed"
    assert c["calibration"]["error"] == f"the calibration could not be solved: {reason}"
    job = c["sessions"][0]["job"]
    assert (job["status"], job["error"]) == ("failed", f"the campaign's calibration failed: {reason}")
    assert c["sessions"][0]["status"] == "failed"


def test_a_redelivered_start_sends_the_chunks_whose_messages_were_lost(
    api: Api, tmp_path: Path, fake_pipeline: Any
) -> None:
    created = upload(api, tmp_path, {"ref": labelled("ref", "reference")}, {"ref": 30})
    ctx = processing.Context(api.platform.database, api.platform.storage, api.platform.settings)
    job_id = created["sessions"][0]["job_id"]
    drain(api, limit=1)  # the start commits "measuring" ...
    (lost,) = api.recorder.sent
    api.recorder.sent.clear()  # ... but its chunk never reaches the broker
    processing.start_session(ctx, job_id)  # the start is redelivered
    assert [(m.name, m.args) for m in api.recorder.sent] == [(MEASURE, lost.args)]
    drain(api)
    assert api.client.get(f"/api/v1/jobs/{job_id}").json()["status"] == "succeeded"


def test_a_redelivered_last_chunk_sends_the_fit_whose_message_was_lost(
    api: Api, tmp_path: Path, fake_pipeline: Any
) -> None:
    created = upload(api, tmp_path, {"ref": labelled("ref", "reference")}, {"ref": 30})
    ctx = processing.Context(api.platform.database, api.platform.storage, api.platform.settings)
    job_id = created["sessions"][0]["job_id"]
    drain(api, limit=1)
    (chunk,) = api.recorder.sent
    drain(api, limit=1)  # the only chunk: the stage is "fitting" ...
    assert api.client.get(f"/api/v1/jobs/{job_id}").json()["stage"] == "fitting"
    assert [m.name for m in api.recorder.sent] == [FIT]
    api.recorder.sent.clear()  # ... but the fit never reaches the broker
    processing.measure_frames(ctx, *chunk.args)  # the chunk is redelivered
    assert [(m.name, m.args) for m in api.recorder.sent] == [(FIT, (job_id, True))]
    drain(api)
    assert api.client.get(f"/api/v1/jobs/{job_id}").json()["status"] == "succeeded"


def test_a_running_job_that_stalled_can_be_retried(api: Api, tmp_path: Path, fake_pipeline: Any) -> None:
    from datetime import UTC, datetime, timedelta

    from sqlalchemy import update

    created = upload(api, tmp_path, {"ref": labelled("ref", "reference")}, {"ref": 30})
    job_id = created["sessions"][0]["job_id"]
    drain(api, limit=1)  # the start commits "measuring" ...
    api.recorder.sent.clear()  # ... and its chunk is lost: nothing will move the job on
    r = api.client.post(f"/api/v1/jobs/{job_id}/retry", headers=api.auth)
    assert r.status_code == 409
    assert "is running (stage 'measuring', last heard from " in r.json()["detail"]
    assert "heard from on it for 40 s (FLAPSCOPE_STALLED_JOB_AFTER_S" in r.json()["detail"]
    eleven_minutes_ago = datetime.now(UTC) - timedelta(minutes=11)
    with api.platform.database.transaction() as db:
        db.execute(update(models.Job).where(models.Job.id == job_id).values(updated_at=eleven_minutes_ago))
    r = api.client.post(f"/api/v1/jobs/{job_id}/retry", headers=api.auth)
    assert r.status_code == 202, r.text
    assert (r.json()["status"], r.json()["stage"]) == ("queued", "queued")
    assert [m.name for m in api.recorder.sent] == [START]
    drain(api)
    assert api.client.get(f"/api/v1/jobs/{job_id}").json()["status"] == "succeeded"
