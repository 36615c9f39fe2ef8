"""What clients are told about a failure names what they sent or what to do, never a server
path or an exception's class: a job's error when a task gives up, a frame's error when a stored
file is gone."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from sqlalchemy.exc import OperationalError
from support.formats import labelled, write_campaign_folder
from support.platform import Api, drain, zip_folder

from workers.tasks import failure_reason


def test_a_task_that_gives_up_says_where_to_look_without_its_exception() -> None:
    secret = FileNotFoundError(2, "No such file or directory", "/srv/flapscope/var/storage/x.png")
    reason = failure_reason("flapscope.fit_session", secret, task_id="t-1", job_id="j" * 32, retries=0)
    assert reason == (
        "flapscope.fit_session failed unexpectedly (worker log reference t-1: the traceback is there); "
        f"POST /api/v1/jobs/{'j' * 32}/retry once the cause is fixed"
    )
    db_down = OperationalError("SELECT 1", {}, ConnectionRefusedError("127.0.0.1:5432 refused"))
    reason = failure_reason("flapscope.measure_frames", db_down, task_id="t-2", job_id="j", retries=3)
    assert reason.startswith(
        "flapscope.measure_frames gave up after 3 retries: the database or the storage could not be reached "
        "(worker log reference t-2)"
    )
    for leak in ("OperationalError", "FileNotFoundError", "/srv", "127.0.0.1", "refused"):
        assert leak not in reason


def test_a_frame_whose_stored_file_is_gone_says_so_without_the_storage_root(
    api: Api, tmp_path: Path, fake_pipeline: Any
) -> None:
    root = write_campaign_folder(tmp_path / "c", sessions={"ref": labelled("ref", "reference")})
    r = api.post_zip("/api/v1/campaigns", zip_folder(root))
    assert r.status_code == 201, r.text
    sid = r.json()["sessions"][0]["id"]
    gone = next(k for k in api.storage_files() if k.endswith("/files/left/r0000_a01.png"))
    api.platform.storage.delete(gone)
    drain(api)
    frames = api.client.get(f"/api/v1/sessions/{sid}/frames").json()
    failed = [f for f in frames if f["status"] == "failed"]
    assert [(f["revolution"], f["azimuth_index"]) for f in failed] == [(0, 1)]
    assert failed[0]["error"] == f"stored file {gone!r} is missing from storage; re-upload it"
    assert api.platform.storage.root not in failed[0]["error"]


def test_a_failure_the_database_cannot_take_is_sent_on_to_be_recorded_and_a_transient_one_is_not(
    monkeypatch: Any,
) -> None:
    """A real failure (any error but a transient one) met by a database outage goes to the broker
    as a record_failure task (tests/integration/test_faults_database.py runs that task for real);
    an outage that outlasted a task's retries records nothing: the sweep resumes the job."""
    from backend.db import TaskMessage
    from workers import tasks

    def db_down(*_a: Any) -> None:
        raise OperationalError("UPDATE jobs", {}, ConnectionRefusedError("refused"))

    sent: list[TaskMessage] = []
    monkeypatch.setattr(tasks, "context", lambda: None)  # fail_job, which would use it, is the outage
    monkeypatch.setattr(tasks.processing, "fail_job", db_down)
    monkeypatch.setattr(tasks, "send", lambda _settings, message: sent.append(message))
    tasks.fit_session.on_failure(ValueError("a bug"), "t-9", ("j1", True), {}, None)
    assert [(m.name, m.args[0]) for m in sent] == [("flapscope.record_failure", "j1")]
    assert "failed unexpectedly (worker log reference t-9" in sent[0].args[1]
    sent.clear()
    tasks.fit_session.on_failure(db_down_error(), "t-10", ("j2", True), {}, None)
    assert sent == []


def db_down_error() -> OperationalError:
    return OperationalError("SELECT 1", {}, ConnectionRefusedError("refused"))
