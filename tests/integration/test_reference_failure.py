"""On the real worker (PostgreSQL, Redis, a Celery worker process, the real pipeline): the
measurement sessions of a campaign whose reference session fails end `failed`, naming the
reference and quoting its error, instead of waiting for good; once a good reference comes,
they restart by themselves and end with the flap tables of `flapscope process`.

The tiny campaign is uploaded without its reference, so that its first measurement session
waits, unmeasured, for the scene of a reference's first frames (none uploaded yet); then a
reference whose every image is blank (the right size, no marker in it) is uploaded: no
scene can be measured from it, its frames are refused saying so, it fails and fails the
waiting session; a second measurement session uploaded after that fails at once,
unmeasured. The real reference is uploaded and replaces the blank one (a campaign has one
at a time): both sessions restart, are measured with its scene and fitted.
"""

from __future__ import annotations

import io
import time
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from support.flap_tables import assert_same_table, parse_flap_csv, zip_rendered
from support.stack import Stack

from flapscope.formats.images import decode_image, encode_png

pytestmark = pytest.mark.integration

REFERENCE, FIRST, SECOND = "50rpm-col0", "750rpm-col4-down", "750rpm-col4-down-cyc1.0"
WAITING_SCENE = "waiting_reference_frames"


def blank_session_zip(folder: Path) -> bytes:
    """The session bundle at ``folder`` with every image replaced by a black one of its size."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_STORED) as zf:
        for p in sorted(folder.rglob("*")):
            if not p.is_file():
                continue
            rel = p.relative_to(folder).as_posix()
            if p.suffix == ".png":
                zf.writestr(rel, encode_png(np.zeros_like(decode_image(p.read_bytes(), rel))))
            else:
                zf.write(p, rel)
    return buf.getvalue()


def wait_for(stack: Stack, job_id: str, done: Any, *, timeout_s: float = 120.0) -> dict[str, Any]:
    """The job once ``done(job)`` holds; AssertionError with the logs if time runs out."""
    deadline = time.monotonic() + timeout_s
    with stack.client() as c:
        while True:
            stack.check_alive()
            job = dict(c.get(f"/api/v1/jobs/{job_id}").json())
            if done(job):
                return job
            assert time.monotonic() < deadline, f"job {job_id} still {job}\n{stack.tails()}"
            time.sleep(0.3)


def ended(job: dict[str, Any]) -> bool:
    return job["status"] in ("succeeded", "failed")


def frame_states(c: Any, session_id: str) -> dict[tuple[int, int], tuple[str, int | None]]:
    """Each frame's status and points found, by (revolution, azimuth)."""
    frames = c.get(f"/api/v1/sessions/{session_id}/frames").json()
    return {(f["revolution"], f["azimuth_index"]): (f["status"], f["n_points"]) for f in frames}


def post_session(stack: Stack, campaign_id: str, data: bytes) -> dict[str, Any]:
    with stack.client() as c:
        r = c.post(
            f"/api/v1/campaigns/{campaign_id}/sessions",
            content=data,
            headers={"Content-Type": "application/zip", **stack.auth},
        )
    assert r.status_code == 202, r.text
    return dict(r.json())


def test_a_failed_reference_fails_its_sessions_and_a_good_one_restarts_them(
    pg_stack: Stack, tiny_campaign: Path, processed: Path
) -> None:
    sessions = tiny_campaign / "sessions"
    data = zip_rendered(tiny_campaign, skip=(f"sessions/{REFERENCE}/", f"sessions/{SECOND}/"))
    with pg_stack.client() as c:
        r = c.post(
            "/api/v1/campaigns", content=data, headers={"Content-Type": "application/zip", **pg_stack.auth}
        )
        assert r.status_code == 201, r.text
        created = r.json()
        cid = created["id"]
        ((first_id, first_job),) = [(s["id"], s["job_id"]) for s in created["sessions"]]

        # No reference yet: its frames wait for the scene, saying what is missing.
        job = wait_for(pg_stack, first_job, lambda j: j["stage"] == WAITING_SCENE or ended(j))
        assert (job["status"], job["reason_code"], job["progress"]) == ("running", "no_reference", 0.0), job[
            "error"
        ]
        assert job["error"].startswith("waiting for a reference session: none uploaded yet; its first frames")

        # A reference whose every frame is refused: it fails, and so does the waiting session.
        bad = post_session(pg_stack, cid, blank_session_zip(sessions / REFERENCE))
        ref_job = wait_for(pg_stack, bad["job_id"], ended)
        bad_frames = c.get(f"/api/v1/sessions/{bad['id']}").json()["frames"]
        assert ref_job["status"] == "failed"
        assert bad_frames["failed"] == bad_frames["total"] > 0
        assert ref_job["error"].startswith(
            f"session {REFERENCE!r} could not be processed: no frame could be measured; first problems: "
            "r0 a0: the scene (marker sizes, depths) could not be measured from reference session "
            f"{REFERENCE!r}: no stereo marker pair in 8 frames"
        ), ref_job["error"]
        reason_start = (
            f"the campaign's reference session {REFERENCE!r} failed: {ref_job['error'].rstrip('. ')}; "
        )
        job = wait_for(pg_stack, first_job, ended)
        first = c.get(f"/api/v1/sessions/{first_id}").json()
        assert (job["status"], job["reason_code"], first["status"]) == (
            "failed",
            "reference_failed",
            "failed",
        )
        assert job["error"].startswith(reason_start)
        assert job["error"].endswith(
            f"reprocess it (POST /api/v1/sessions/{bad['id']}/reprocess) or retry its job "
            f"(POST /api/v1/jobs/{bad['job_id']}/retry), and this session restarts by itself"
        )
        assert first["frames"]["pending"] == first["frames"]["total"] > 0  # never measured

        # A measurement session uploaded after the reference failed fails at once, unmeasured.
        second = post_session(pg_stack, cid, zip_rendered(sessions / SECOND))
        job = wait_for(pg_stack, second["job_id"], ended)
        assert (job["status"], job["reason_code"], job["attempts"]) == ("failed", "reference_failed", 0)
        assert job["error"].startswith(reason_start)
        frames = c.get(f"/api/v1/sessions/{second['id']}").json()["frames"]
        assert frames["pending"] == frames["total"] > 0

        # The real reference is uploaded and replaces the failed one: both sessions restart.
        good = post_session(pg_stack, cid, zip_rendered(sessions / REFERENCE))
        assert c.get(f"/api/v1/sessions/{bad['id']}").status_code == 404
        for job_id in (first_job, second["job_id"]):
            restarted = c.get(f"/api/v1/jobs/{job_id}").json()
            assert restarted["status"] in ("queued", "running") and restarted["reason_code"] is None

        done = pg_stack.wait_jobs([good["job_id"], first_job, second["job_id"]], timeout_s=120)
        assert [j["status"] for j in done] == ["succeeded"] * 3
        assert [j["reason_code"] for j in done] == [None] * 3
        assert done[1]["attempts"] == 2  # started, failed with the reference, started again
        assert {status for status, _n in frame_states(c, first_id).values()} == {"measured"}
        campaign = c.get(f"/api/v1/campaigns/{cid}").json()
        assert {s["label"]: s["status"] for s in campaign["sessions"]} == dict.fromkeys(
            (REFERENCE, FIRST, SECOND), "succeeded"
        )
        for label, sid in ((FIRST, first_id), (SECOND, second["id"])):
            got = parse_flap_csv(c.get(f"/api/v1/sessions/{sid}/flap.csv").text)
            want = parse_flap_csv((processed / label / "flap.csv").read_text())
            assert_same_table(got, want, label)
