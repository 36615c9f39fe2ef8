"""Nothing lost: the sweep sends again what the database says is in flight once no worker has
been heard from on it and the broker holds none of its messages; a task in progress touches its
job, so a live job is never taken for a lost one; /health says which of the database and the
broker is down, and a write that could not be queued is a 503 before anything is kept.

Messages are "lost" here by dropping what the recorder holds; the broker and database
outages themselves are injected for real in tests/integration/test_faults_*.py.
"""

from __future__ import annotations

import time
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

import pytest
from sqlalchemy import func, select, update
from support.formats import labelled, write_campaign_folder
from support.platform import Api, TestClient, drain, settings_for, zip_folder
from support.stack import free_port

from backend import models
from backend.app import create_app
from backend.migrate import upgrade
from backend.services import processing, reconcile

START, MEASURE, FIT = "flapscope.start_session", "flapscope.measure_frames", "flapscope.fit_session"


def ctx(api: Api) -> processing.Context:
    return processing.Context(api.platform.database, api.platform.storage, api.platform.settings)


def silence(api: Api, job_id: str, seconds: float = 120.0) -> None:
    """The job last heard from ``seconds`` ago (as if its worker had died that long ago)."""
    then = datetime.now(UTC) - timedelta(seconds=seconds)
    with api.platform.database.transaction() as db:
        db.execute(update(models.Job).where(models.Job.id == job_id).values(updated_at=then))


def upload(api: Api, tmp_path: Path, sessions: dict[str, dict[str, Any]]) -> dict[str, Any]:
    r = api.post_zip(
        "/api/v1/campaigns", zip_folder(write_campaign_folder(tmp_path / "c", sessions=sessions))
    )
    assert r.status_code == 201, r.text
    return dict(r.json())


def job(api: Api, job_id: str) -> dict[str, Any]:
    return dict(api.client.get(f"/api/v1/jobs/{job_id}").json())


def test_a_lost_start_is_sent_again_once_the_job_is_silent_and_not_in_the_broker(
    api: Api, tmp_path: Path, fake_pipeline: Any
) -> None:
    created = upload(api, tmp_path, {"ref": labelled("ref", "reference")})
    job_id = created["sessions"][0]["job_id"]
    api.recorder.sent.clear()  # the start never reached the broker
    assert reconcile.sweep(ctx(api), held=set()) == []  # heard from just now: not stalled yet
    silence(api, job_id)
    assert reconcile.sweep(ctx(api), held={job_id}) == []  # waiting its turn in the queue
    assert api.recorder.sent == []
    assert reconcile.sweep(ctx(api), held=set()) == [job_id]
    assert [(m.name, m.args) for m in api.recorder.sent] == [(START, (job_id,))]
    # Sent again just now: a second sweeper (another worker) sends nothing more.
    assert reconcile.sweep(ctx(api), held=set()) == []
    drain(api)
    assert job(api, job_id)["status"] == "succeeded"


def test_a_measuring_job_whose_chunks_were_lost_is_measured_to_the_same_end(
    api: Api, tmp_path: Path, fake_pipeline: Any
) -> None:
    api.platform.settings.chunk_frames = 2  # 6 frames: 3 chunks
    created = upload(api, tmp_path, {"ref": labelled("ref", "reference")})
    job_id, sid = created["sessions"][0]["job_id"], created["sessions"][0]["id"]
    drain(api, limit=2)  # the start, and one chunk measured ...
    assert [m.name for m in api.recorder.sent] == [MEASURE, MEASURE]
    api.recorder.sent.clear()  # ... the two other chunks lost with the broker
    assert job(api, job_id)["stage"] == "measuring"
    silence(api, job_id)
    assert reconcile.sweep(ctx(api), held=set()) == [job_id]
    ran = drain(api)
    assert ran == [START, MEASURE, MEASURE, FIT]  # only the pending chunks, then the fit
    assert fake_pipeline.CALLS["measure"] == 6  # every frame measured once, none twice
    assert job(api, job_id)["status"] == "succeeded"
    with api.platform.database.transaction() as db:
        rows = db.scalar(
            select(func.count()).select_from(models.FlapRow).where(models.FlapRow.session_id == sid)
        )
    assert rows == 3 * 2  # azimuths x markers: no duplicate rows


def test_a_chunk_delivered_twice_measures_nothing_twice(api: Api, tmp_path: Path, fake_pipeline: Any) -> None:
    created = upload(api, tmp_path, {"ref": labelled("ref", "reference")})
    job_id = created["sessions"][0]["job_id"]
    drain(api, limit=1)
    chunk = api.recorder.sent[0]
    drain(api)
    assert fake_pipeline.CALLS["measure"] == 6
    processing.measure_frames(ctx(api), *chunk.args)  # the broker gives it back after all
    assert fake_pipeline.CALLS["measure"] == 6
    assert job(api, job_id)["status"] == "succeeded"


def test_a_lost_wake_up_of_a_session_waiting_for_its_reference_is_sent(
    api: Api, tmp_path: Path, fake_pipeline: Any
) -> None:
    created = upload(api, tmp_path, {"ref": labelled("ref", "reference"), "m1": labelled("m1")})
    ids = {s["label"]: s["job_id"] for s in created["sessions"]}
    # Run everything but the fits of m1: its wake-up by the reference's fit is lost.
    ran = []
    while api.recorder.sent:
        m = api.recorder.sent.pop(0)
        if m.name == FIT and m.args[0] == ids["m1"]:
            continue
        drain_one(api, m)
        ran.append(m.name)
    assert job(api, ids["ref"])["status"] == "succeeded"
    assert (job(api, ids["m1"])["status"], job(api, ids["m1"])["stage"]) in {
        ("running", "waiting_reference"),
        ("running", "fitting"),
    }
    silence(api, ids["m1"])
    assert reconcile.sweep(ctx(api), held=set()) == [ids["m1"]]
    drain(api)
    assert job(api, ids["m1"])["status"] == "succeeded"


def drain_one(api: Api, message: Any) -> None:
    api.recorder.sent.insert(0, message)
    drain(api, limit=1)


def test_a_stream_whose_pair_was_lost_is_measured(api: Api, tmp_path: Path, fake_pipeline: Any) -> None:
    from support.formats import png_bytes

    cid = upload(api, tmp_path, {"ref": labelled("ref", "reference")})["id"]
    drain(api)
    sj = labelled("s1")
    sj["frames"] = []
    sid = api.client.post(f"/api/v1/campaigns/{cid}/streams", json=sj, headers=api.auth).json()["id"]
    files = {"left": ("l.png", png_bytes(), "image/png"), "right": ("r.png", png_bytes(), "image/png")}
    assert (
        api.client.put(f"/api/v1/sessions/{sid}/frames/0/0", files=files, headers=api.auth).status_code == 202
    )
    api.recorder.sent.clear()
    job_id = api.client.get(f"/api/v1/sessions/{sid}").json()["job"]["id"]
    silence(api, job_id)
    assert reconcile.sweep(ctx(api), held=set()) == [job_id]
    assert [m.name for m in api.recorder.sent] == [MEASURE]
    drain(api)
    assert api.client.get(f"/api/v1/sessions/{sid}").json()["frames"]["measured"] == 1
    # A stream with nothing pending is waiting for the rig, not stalled: nothing is sent.
    silence(api, job_id)
    assert reconcile.sweep(ctx(api), held=set()) == []


def test_a_task_in_progress_keeps_its_job_heard_from(api: Api, tmp_path: Path) -> None:
    api.platform.settings.job_heartbeat_s = 0.05
    job_id = upload(api, tmp_path, {"ref": labelled("ref", "reference")})["sessions"][0]["job_id"]
    silence(api, job_id)
    with reconcile.heartbeat(ctx(api), job_id):
        time.sleep(0.3)
        assert reconcile.sweep(ctx(api), held=set()) == []  # heard from: never taken for lost
    with api.platform.database.transaction() as db:
        updated = db.get(models.Job, job_id).updated_at  # type: ignore[union-attr]
    updated = updated if updated.tzinfo else updated.replace(tzinfo=UTC)
    assert datetime.now(UTC) - updated < timedelta(seconds=5)


@pytest.fixture
def dead_broker_api(tmp_path: Path) -> Any:
    """The API with its real Celery sender and check, on a Redis port nothing listens on."""
    settings = settings_for(tmp_path, broker_url=f"redis://127.0.0.1:{free_port()}/0")
    upgrade(settings.resolved_database_url)
    app = create_app(settings)
    with TestClient(app) as client:
        yield client, app.state.platform
    app.state.platform.database.dispose()


def test_health_names_the_broker_down_and_writes_are_refused_before_anything_is_kept(
    dead_broker_api: Any, tmp_path: Path
) -> None:
    from backend import tokens

    client, platform = dead_broker_api
    with platform.database.transaction() as db:
        token = tokens.create(db, "t")
    r = client.get("/api/v1/health")
    assert r.status_code == 503 and r.headers["Retry-After"] == "5"
    assert r.json() == {
        "status": "unavailable",
        "database": "sqlite",
        "broker": "redis",
        "down": ["broker"],
        "detail": "the broker cannot be reached",
    }
    data = zip_folder(write_campaign_folder(tmp_path / "c", sessions={"ref": labelled("ref", "reference")}))
    r = client.post(
        "/api/v1/campaigns",
        content=data,
        headers={"Content-Type": "application/zip", "Authorization": f"Bearer {token}"},
    )
    assert r.status_code == 503 and r.headers["Retry-After"] == "5"
    assert r.json()["detail"].startswith("the broker cannot be reached, so this cannot be queued")
    with platform.database.transaction() as db:
        assert db.scalar(select(func.count()).select_from(models.Campaign)) == 0
    assert list(platform.storage.keys()) == []
    assert client.get("/api/v1/campaigns").status_code == 200  # reads go on


def test_health_names_the_database_down(tmp_path: Path) -> None:
    from support.platform import Recorder

    dead = f"postgresql+psycopg://postgres@127.0.0.1:{free_port()}/x"
    app = create_app(settings_for(tmp_path, database_url=dead), sender=Recorder())
    with TestClient(app) as client:
        r = client.get("/api/v1/health")
    assert r.status_code == 503
    assert (r.json()["down"], r.json()["detail"]) == (["database"], "the database cannot be reached")


def test_health_is_ok_when_both_answer(api: Api) -> None:
    r = api.client.get("/api/v1/health")
    assert r.status_code == 200
    assert r.json() == {
        "status": "ok",
        "database": "sqlite",
        "broker": "filesystem",
        "down": [],
        "detail": None,
    }
