"""The embedded default carries tasks from the API to a real worker process: SQLite and
kombu's filesystem transport, no server. A hand-made campaign of uniform grey frames (no
markers in them) goes through the real pipeline: the worker tries to measure the scene
from its first frames and finds no marker pair at any size, so every frame is refused with
that reason and the job fails, saying so; it ends by itself and no message stays in the
queue."""

from __future__ import annotations

import time
from pathlib import Path

import pytest
from support.formats import labelled, write_campaign_folder
from support.platform import zip_folder
from support.stack import Stack

pytestmark = pytest.mark.integration


def test_tasks_travel_through_the_filesystem_broker_to_the_worker(
    embedded_stack: Stack, tmp_path: Path
) -> None:
    root = write_campaign_folder(tmp_path / "c", sessions={"ref": labelled("ref", "reference")})
    with embedded_stack.client() as c:
        r = c.post(
            "/api/v1/campaigns",
            files={"file": ("c.zip", zip_folder(root), "application/zip")},
            headers=embedded_stack.auth,
        )
        assert r.status_code == 201, r.text
        (session,) = r.json()["sessions"]
        deadline = time.monotonic() + 120
        while True:
            embedded_stack.check_alive()
            job = c.get(f"/api/v1/jobs/{session['job_id']}").json()
            if job["status"] in ("succeeded", "failed"):
                break
            assert time.monotonic() < deadline, f"{job}\n{embedded_stack.tails()}"
            time.sleep(0.3)
        s = c.get(f"/api/v1/sessions/{session['id']}").json()
        frames = c.get(f"/api/v1/sessions/{session['id']}/frames").json()
    assert (job["status"], job["attempts"], job["stage"], job["stage_label"]) == (
        "failed",
        1,
        "fitting",
        "fitting",
    )
    assert job["error"].startswith("session 'ref' could not be processed: no frame could be measured"), job
    assert (
        "the scene (marker sizes, depths) could not be measured from reference session 'ref'" in job["error"]
    )
    assert "no stereo marker pair" in job["error"]
    # Every frame ended refused, each with the reason.
    assert s["status"] == "failed" and s["frames"]["total"] == s["frames"]["failed"] == 6
    assert all(f["status"] == "failed" and "no stereo marker pair" in f["error"] for f in frames)
    # Every message was taken and acknowledged (late: just after the task's last commit).
    queue = embedded_stack.home / "var" / "broker" / "queue"
    deadline = time.monotonic() + 30
    while any(queue.iterdir()) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert queue.is_dir() and not any(queue.iterdir())
