"""Measurement sessions follow their campaign's reference session to an end: their frames wait
for the scene measured from its first frames (saying so when there is none yet), they wait
for its fit, fail with it by whatever path it fails (its fit, its job failing unexpectedly,
its deletion), fail at once when they come after it failed, and restart by themselves when
a new reference is uploaded or the failed one is reprocessed or retried, their measured
frames kept so that only the fit runs again.

On SQLite with the stand-in pipeline (fake_pipeline.py: a reference needs
``REFERENCE_NEEDS["revolutions"]`` revolutions, 2 unless a test changes it); tasks are
recorded and run in this process in the order sent (support.platform.drain).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from support.formats import labelled, write_campaign_folder
from support.platform import Api, drain, zip_folder

from backend.services import processing
from flapscope.formats.images import encode_png

START, MEASURE, FIT = "flapscope.start_session", "flapscope.measure_frames", "flapscope.fit_session"
WAITING = "waiting_reference"
WAITING_SCENE = "waiting_reference_frames"


def grey(level: int) -> bytes:
    return encode_png(np.full((48, 64), level, dtype=np.uint8))


def session_folder(tmp_path: Path, label: str, role: str, level: int, *, revolutions: int = 2) -> Path:
    """A session bundle folder of the stand-in campaign, every image a uniform grey ``level``."""
    sj = labelled(label, role)
    sj["frames"] = [f for f in sj["frames"] if f["revolution"] < revolutions]
    folder = write_campaign_folder(tmp_path / f"bundle-{label}", sessions={label: sj}) / "sessions" / label
    for p in folder.rglob("*.png"):
        p.write_bytes(grey(level))
    return folder


def new_campaign(api: Api, tmp_path: Path, *sessions: tuple[str, str, int, int]) -> dict[str, Any]:
    """Upload a campaign with sessions given as (label, role, grey level, revolutions)."""
    specs = {}
    for label, role, _level, revolutions in sessions:
        sj = labelled(label, role)
        sj["frames"] = [f for f in sj["frames"] if f["revolution"] < revolutions]
        specs[label] = sj
    root = write_campaign_folder(tmp_path / "campaign", sessions=specs)
    for label, _role, level, _revs in sessions:
        for p in (root / "sessions" / label).rglob("*.png"):
            p.write_bytes(grey(level))
    r = api.post_zip("/api/v1/campaigns", zip_folder(root))
    assert r.status_code == 201, r.text
    return dict(r.json())


def add_session(api: Api, campaign_id: str, folder: Path) -> dict[str, Any]:
    r = api.post_zip(f"/api/v1/campaigns/{campaign_id}/sessions", zip_folder(folder))
    assert r.status_code == 202, r.text
    return dict(r.json())


def session(api: Api, sid: str) -> dict[str, Any]:
    r = api.client.get(f"/api/v1/sessions/{sid}")
    assert r.status_code == 200, r.text
    return dict(r.json())


def state(api: Api, sid: str) -> tuple[str, str, str, str | None]:
    """(session status, job status, job stage, job reason code) of a session's latest job."""
    s = session(api, sid)
    return s["status"], s["job"]["status"], s["job"]["stage"], s["job"]["reason_code"]


def ref_failed(ref_label: str, ref_id: str, ref_job: str, error: str, campaign_id: str) -> str:
    return (
        f"the campaign's reference session {ref_label!r} failed: {error}; upload a new reference session "
        f"(POST /api/v1/campaigns/{campaign_id}/sessions: it replaces the failed one), or fix the reference and "
        f"reprocess it (POST /api/v1/sessions/{ref_id}/reprocess) or retry its job "
        f"(POST /api/v1/jobs/{ref_job}/retry), and this session restarts by itself"
    )


def run_job(api: Api, job_id: str) -> list[str]:
    """Run, in order, the recorded tasks of one job only (and those they send for it)."""
    steps = {
        START: processing.start_session,
        MEASURE: processing.measure_frames,
        FIT: processing.fit_session,
    }
    ctx = processing.Context(api.platform.database, api.platform.storage, api.platform.settings)
    ran = []
    while mine := [m for m in api.recorder.sent if m.args[0] == job_id]:
        api.recorder.sent.remove(mine[0])
        steps[mine[0].name](ctx, *mine[0].args)
        ran.append(mine[0].name)
    return ran


def flap_levels(api: Api, sid: str) -> set[tuple[int, float]]:
    """(marker, flap_mm) of a session's flap table: the stand-in's (level - reference level) x r / 1000."""
    rows = api.client.get(f"/api/v1/sessions/{sid}/flap").json()
    assert len(rows) == 3 * 2, rows  # azimuths x markers
    return {(r["marker_id"], r["flap_mm"]) for r in rows}


def flap_of(difference: int) -> set[tuple[int, float]]:
    return {(1, difference * 580 / 1000), (2, difference * 670 / 1000)}


def test_without_a_reference_a_measurement_waits_and_says_none_is_uploaded(
    api: Api, tmp_path: Path, fake_pipeline: Any
) -> None:
    created = new_campaign(api, tmp_path, ("m1", "measurement", 50, 2))
    cid, m1 = created["id"], created["sessions"][0]["id"]
    drain(api)
    job = session(api, m1)["job"]
    assert (job["status"], job["stage"], job["reason_code"]) == ("running", WAITING_SCENE, "no_reference")
    assert job["error"] == (
        "waiting for a reference session: none uploaded yet; its first frames give the scene (marker sizes, "
        "depths) that every frame is measured with; upload the campaign's reference session "
        f"(POST /api/v1/campaigns/{cid}/sessions) and this session is measured then"
    )
    assert session(api, m1)["status"] == "processing" and session(api, m1)["frames"]["pending"] == 6

    add_session(api, cid, session_folder(tmp_path, "ref", "reference", 20))
    # A reference exists now: still waiting, but no longer for "none uploaded yet".
    job = session(api, m1)["job"]
    assert (job["status"], job["stage"], job["reason_code"], job["error"]) == (
        "running",
        WAITING_SCENE,
        None,
        "waiting for the first frames of the campaign's reference session, which give the scene "
        "(marker sizes, depths) that every frame is measured with",
    )
    drain(api)
    assert state(api, m1) == ("succeeded", "succeeded", "done", None)
    assert flap_levels(api, m1) == flap_of(30)


def test_a_failing_reference_fails_the_sessions_waiting_on_it_and_a_new_one_restarts_them(
    api: Api, tmp_path: Path, fake_pipeline: Any
) -> None:
    created = new_campaign(api, tmp_path, ("m1", "measurement", 50, 2), ("m2", "measurement", 60, 2))
    cid = created["id"]
    ms = {s["label"]: s["id"] for s in created["sessions"]}
    jobs = {s["label"]: s["job_id"] for s in created["sessions"]}
    drain(api)
    assert {state(api, sid) for sid in ms.values()} == {
        ("processing", "running", WAITING_SCENE, "no_reference")
    }

    bad = add_session(api, cid, session_folder(tmp_path, "ref", "reference", 20, revolutions=1))
    drain(api)
    ref_job = api.client.get(f"/api/v1/jobs/{bad['job_id']}").json()
    ref_error = "session 'ref' could not be processed: ref: the hub frame needs at least 2 revolutions, got 1"
    assert (ref_job["status"], ref_job["error"], ref_job["reason_code"]) == ("failed", ref_error, None)
    reason = ref_failed("ref", bad["id"], bad["job_id"], ref_error, cid)
    for label, sid in ms.items():
        s = session(api, sid)
        assert (s["status"], s["job"]["id"], s["job"]["status"]) == ("failed", jobs[label], "failed")
        assert (s["job"]["error"], s["job"]["reason_code"]) == (reason, "reference_failed")
        assert s["frames"]["measured"] == 6  # measured with its scene, then waited: kept for the restart

    # One reference at a time: a new upload replaces the failed one (its files go too).
    good = session_folder(tmp_path, "ref-2", "reference", 20)
    measured_before = fake_pipeline.CALLS["measure"]
    add_session(api, cid, good)
    assert api.client.get(f"/api/v1/sessions/{bad['id']}", headers=api.auth).status_code == 404
    refs = [
        s for s in api.client.get(f"/api/v1/campaigns/{cid}").json()["sessions"] if s["role"] == "reference"
    ]
    assert [s["label"] for s in refs] == ["ref-2"]
    # Restarted at once, the same jobs, back to waiting; nothing sent for them yet.
    for label, sid in ms.items():
        s = session(api, sid)
        assert (s["status"], s["job"]["id"], s["job"]["status"], s["job"]["stage"]) == (
            "processing",
            jobs[label],
            "running",
            WAITING,
        )
        assert (s["job"]["error"], s["job"]["reason_code"]) == (None, None)
    assert [m.name for m in api.recorder.sent] == [START]  # the new reference's
    ran = drain(api)
    assert ran.count(START) == 1 and ran.count(MEASURE) == 1 and ran.count(FIT) == 3
    assert fake_pipeline.CALLS["measure"] - measured_before == 6  # the new reference's frames only
    for sid in ms.values():
        assert state(api, sid) == ("succeeded", "succeeded", "done", None)
        assert session(api, sid)["job"]["attempts"] == 1  # started once: only the fit ran again
    assert flap_levels(api, ms["m1"]) == flap_of(30)
    assert flap_levels(api, ms["m2"]) == flap_of(40)


def test_sessions_coming_after_the_reference_failed_fail_at_once_and_a_reprocess_restarts_them(
    api: Api, tmp_path: Path, fake_pipeline: Any
) -> None:
    created = new_campaign(api, tmp_path, ("ref", "reference", 20, 1), ("m1", "measurement", 50, 2))
    cid = created["id"]
    ids = {s["label"]: s["id"] for s in created["sessions"]}
    jobs = {s["label"]: s["job_id"] for s in created["sessions"]}
    ref_job = jobs["ref"]
    assert drain(api, limit=2) == [START, START]  # both measuring
    assert run_job(api, ref_job) == [MEASURE, FIT]  # the reference is measured and fitted first: fails
    assert state(api, ids["ref"]) == ("failed", "failed", "fitting", None)
    assert state(api, ids["m1"]) == ("processing", "running", "measuring", None)  # not waiting: untouched
    # m1's fit comes after the reference failed: it fails then, without waiting.
    assert run_job(api, jobs["m1"]) == [MEASURE, FIT]
    ref_error = "session 'ref' could not be processed: ref: the hub frame needs at least 2 revolutions, got 1"
    reason = ref_failed("ref", ids["ref"], ref_job, ref_error, cid)
    s = session(api, ids["m1"])
    assert (s["status"], s["job"]["error"], s["job"]["reason_code"]) == ("failed", reason, "reference_failed")
    assert s["frames"]["measured"] == 6

    # Uploaded after the reference failed: fails at its start, before measuring anything.
    m2 = add_session(api, cid, session_folder(tmp_path, "m2", "measurement", 60))
    assert drain(api) == [START]
    s = session(api, m2["id"])
    assert (s["status"], s["job"]["error"], s["job"]["reason_code"]) == ("failed", reason, "reference_failed")
    assert (s["frames"]["pending"], s["frames"]["measured"]) == (6, 0)

    # The pipeline is fixed (one revolution is enough now); the reference is reprocessed.
    fake_pipeline.REFERENCE_NEEDS["revolutions"] = 1
    r = api.client.post(f"/api/v1/sessions/{ids['ref']}/reprocess", headers=api.auth)
    assert r.status_code == 202, r.text
    assert state(api, ids["m1"]) == ("processing", "running", WAITING, None)  # measured: waits again
    assert state(api, m2["id"]) == ("pending", "queued", "queued", None)  # never measured: starts again
    assert sorted(m.name for m in api.recorder.sent) == [START, START]
    measured_before = fake_pipeline.CALLS["measure"]
    drain(api)
    assert fake_pipeline.CALLS["measure"] - measured_before == 3 + 6  # the reference's and m2's, not m1's
    assert state(api, ids["ref"]) == ("succeeded", "succeeded", "done", None)
    for sid in (ids["m1"], m2["id"]):
        assert state(api, sid) == ("succeeded", "succeeded", "done", None)
    assert flap_levels(api, ids["m1"]) == flap_of(30)
    assert flap_levels(api, m2["id"]) == flap_of(40)


def test_a_reference_job_failing_unexpectedly_fails_its_waiting_sessions_and_a_retry_restarts_them(
    api: Api, tmp_path: Path, fake_pipeline: Any, monkeypatch: pytest.MonkeyPatch
) -> None:
    created = new_campaign(api, tmp_path, ("m1", "measurement", 50, 2))
    cid, m1, m1_job = created["id"], created["sessions"][0]["id"], created["sessions"][0]["job_id"]
    drain(api)
    ref = add_session(api, cid, session_folder(tmp_path, "ref", "reference", 20))

    def crash(*_args: Any, **_kwargs: Any) -> None:
        raise RuntimeError("the hub solver crashed")

    fixed = fake_pipeline.reference_result
    monkeypatch.setattr(fake_pipeline, "reference_result", crash)
    # The reference measured (its scene sends m1 on), m1 measured and waiting, then the fit crashes.
    assert drain(api, limit=2) == [START, MEASURE]
    assert run_job(api, m1_job) == [START, MEASURE, FIT]  # its fit finds the reference running: waits
    with pytest.raises(RuntimeError, match="the hub solver crashed"):
        drain(api)
    assert state(api, m1) == ("processing", "running", WAITING, None)  # until the worker reports it:
    ctx = processing.Context(api.platform.database, api.platform.storage, api.platform.settings)
    task_error = "flapscope.fit_session failed: RuntimeError: the hub solver crashed"
    processing.fail_job(ctx, ref["job_id"], task_error)
    reason = ref_failed("ref", ref["id"], ref["job_id"], task_error, cid)
    s = session(api, m1)
    assert (s["status"], s["job"]["status"], s["job"]["error"], s["job"]["reason_code"]) == (
        "failed",
        "failed",
        reason,
        "reference_failed",
    )
    # A second report of the same failure (a redelivered task failing again) changes nothing.
    processing.fail_job(ctx, ref["job_id"], "flapscope.fit_session gave up after 3 retries")
    assert api.client.get(f"/api/v1/jobs/{ref['job_id']}").json()["error"] == task_error
    assert session(api, m1)["job"]["error"] == reason

    monkeypatch.setattr(fake_pipeline, "reference_result", fixed)  # the cause is fixed
    r = api.client.post(f"/api/v1/jobs/{ref['job_id']}/retry", headers=api.auth)
    assert r.status_code == 202, r.text
    assert state(api, m1) == ("processing", "running", WAITING, None)
    assert session(api, m1)["job"]["id"] == m1_job
    drain(api)
    assert state(api, ref["id"]) == ("succeeded", "succeeded", "done", None)
    assert state(api, m1) == ("succeeded", "succeeded", "done", None)
    assert flap_levels(api, m1) == flap_of(30)


def test_deleting_the_reference_fails_the_sessions_waiting_on_it_until_a_new_one_comes(
    api: Api, tmp_path: Path, fake_pipeline: Any
) -> None:
    created = new_campaign(api, tmp_path, ("m1", "measurement", 50, 2))
    cid, m1 = created["id"], created["sessions"][0]["id"]
    drain(api)
    ref = add_session(api, cid, session_folder(tmp_path, "ref", "reference", 20))
    assert state(api, m1) == ("processing", "running", WAITING_SCENE, None)
    assert api.client.delete(f"/api/v1/sessions/{ref['id']}", headers=api.auth).status_code == 204
    s = session(api, m1)
    assert (s["status"], s["job"]["status"], s["job"]["reason_code"]) == (
        "failed",
        "failed",
        "reference_failed",
    )
    assert s["job"]["error"] == (
        "the campaign's reference session 'ref' was deleted while this session waited for it; upload a new "
        f"reference session (POST /api/v1/campaigns/{cid}/sessions) and this session restarts by itself"
    )
    # The deleted reference's own start ends quietly on a worker; here it is simply dropped.
    assert [m.name for m in api.recorder.sent] == [START]
    api.recorder.sent.clear()
    with pytest.raises(processing.JobGone):
        processing.start_session(
            processing.Context(api.platform.database, api.platform.storage, api.platform.settings),
            ref["job_id"],
        )

    add_session(api, cid, session_folder(tmp_path, "ref", "reference", 25))
    assert state(api, m1) == ("pending", "queued", "queued", None)  # never measured: starts again
    drain(api)
    assert state(api, m1) == ("succeeded", "succeeded", "done", None)
    assert flap_levels(api, m1) == flap_of(25)


def test_every_step_of_a_reference_failure_is_safe_to_run_twice(
    api: Api, tmp_path: Path, fake_pipeline: Any
) -> None:
    created = new_campaign(api, tmp_path, ("m1", "measurement", 50, 2))
    cid, m1, m1_job = created["id"], created["sessions"][0]["id"], created["sessions"][0]["job_id"]
    drain(api)
    assert api.recorder.sent == []  # waiting: nothing to send until a reference is fitted
    bad = add_session(api, cid, session_folder(tmp_path, "ref", "reference", 20, revolutions=1))
    drain(api)
    failed = session(api, m1)["job"]
    assert (failed["status"], failed["reason_code"]) == ("failed", "reference_failed")

    ctx = processing.Context(api.platform.database, api.platform.storage, api.platform.settings)
    # Redelivered steps of the failed session change nothing and send nothing.
    processing.fit_session(ctx, m1_job, True)
    processing.start_session(ctx, m1_job)
    assert session(api, m1)["job"] == failed
    assert api.recorder.sent == []
    # The reference's failure recorded twice: its dependents are failed once, their reason kept.
    processing.fail_job(ctx, bad["job_id"], "a late report")
    assert session(api, m1)["job"] == failed

    # Two reprocess requests of the reference: the first restarts m1, the second finds nothing to
    # restart; m1 is fitted once the newest reference job succeeds.
    fake_pipeline.REFERENCE_NEEDS["revolutions"] = 1
    for _ in range(2):
        assert api.client.post(f"/api/v1/sessions/{bad['id']}/reprocess", headers=api.auth).status_code == 202
        assert state(api, m1) == ("processing", "running", WAITING, None)
    assert [m.name for m in api.recorder.sent] == [START, START]  # one per reference job
    drain(api)
    assert state(api, m1) == ("succeeded", "succeeded", "done", None)
    assert session(api, m1)["job"]["id"] == m1_job


def test_a_fit_computed_against_a_reference_that_changed_meanwhile_is_not_kept(
    api: Api, tmp_path: Path, fake_pipeline: Any, monkeypatch: pytest.MonkeyPatch
) -> None:
    created = new_campaign(api, tmp_path, ("ref", "reference", 20, 2), ("m1", "measurement", 50, 2))
    ids = {s["label"]: s["id"] for s in created["sessions"]}
    drain(api)
    assert state(api, ids["m1"]) == ("succeeded", "succeeded", "done", None)
    r = api.client.post(f"/api/v1/sessions/{ids['m1']}/reprocess", headers=api.auth)
    assert r.status_code == 202
    session_result = fake_pipeline.session_result
    reprocessed: list[int] = []

    def reference_reprocessed_meanwhile(*args: Any, **kwargs: Any) -> Any:
        if not reprocessed:  # while m1's fit computes, the reference is reprocessed
            r = api.client.post(f"/api/v1/sessions/{ids['ref']}/reprocess", headers=api.auth)
            reprocessed.append(r.status_code)
        return session_result(*args, **kwargs)

    monkeypatch.setattr(fake_pipeline, "session_result", reference_reprocessed_meanwhile)
    assert drain(api, limit=3) == [START, MEASURE, FIT]
    assert reprocessed == [202]
    # Fitted against a reference that is being processed again: nothing kept, m1 waits for it.
    assert state(api, ids["m1"]) == ("processing", "running", WAITING, None)
    assert api.client.get(f"/api/v1/sessions/{ids['m1']}/flap").json() == []
    drain(api)
    assert state(api, ids["ref"]) == ("succeeded", "succeeded", "done", None)
    assert state(api, ids["m1"]) == ("succeeded", "succeeded", "done", None)
    assert flap_levels(api, ids["m1"]) == flap_of(30)
