"""A database outage injected for real: every connection to PostgreSQL refused (and those open
cut) for 30 s, through a TCP proxy the test controls, while the tiny campaign is measured and a
private Redis carries the messages. Meanwhile /health says the database is down and reads are a
JSON 503 with Retry-After; a failure sent to be recorded while the database is away is recorded
once it is back; and every session ends equal to `flapscope process` with no row twice."""

from __future__ import annotations

import time
from pathlib import Path

import pytest
from sqlalchemy.engine import make_url
from support.faults import FAST, PgProxy, PrivateRedis, assert_like_flapscope_process, wait_until
from support.formats import labelled, write_campaign_folder
from support.platform import settings_for, zip_folder
from support.stack import Stack, platform_env

from backend.db import TaskMessage
from backend.states import TaskName
from workers.celery_app import send

pytestmark = pytest.mark.integration

OUTAGE_S = 30.0


def test_postgresql_refusing_connections_for_30_s_loses_nothing(
    tmp_path: Path, fresh_pg_url: str, campaign_zip: bytes, processed: Path
) -> None:
    broker = PrivateRedis(tmp_path / "redis").start()
    proxy = PgProxy().start()
    via_proxy = proxy.url(str(make_url(fresh_pg_url).database))
    env = platform_env(tmp_path, database_url=via_proxy, broker_url=broker.url, **FAST)
    stack = Stack(tmp_path, env)
    try:
        stack.start()
        with stack.client() as c:
            # A stream left open: its job runs, waiting for the rig, when a failure of it is sent.
            small = c.post(
                "/api/v1/campaigns",
                content=zip_folder(write_campaign_folder(tmp_path / "small")),
                headers={"Content-Type": "application/zip", **stack.auth},
            ).json()["id"]
            stream = c.post(
                f"/api/v1/campaigns/{small}/streams",
                json={**labelled("s1"), "frames": []},
                headers=stack.auth,
            ).json()["id"]
            stream_job = c.get(f"/api/v1/sessions/{stream}").json()["job"]["id"]

            r = c.post(
                "/api/v1/campaigns",
                content=campaign_zip,
                headers={"Content-Type": "application/zip", **stack.auth},
            )
            assert r.status_code == 201, r.text
            created = r.json()

            def measured() -> int:
                return sum(
                    c.get(f"/api/v1/sessions/{s['id']}").json()["frames"]["measured"]
                    for s in created["sessions"]
                )

            wait_until("a first frame measured", lambda: measured() > 0, 120, stack.tails)
            at_outage = measured()
            proxy.refuse()
            t_down = time.monotonic()
            r = c.get("/api/v1/health")
            assert r.status_code == 503 and r.json()["down"] == ["database"], r.text
            for path in ("/api/v1/campaigns", f"/api/v1/sessions/{created['sessions'][0]['id']}/flap.csv"):
                r = c.get(path)
                assert r.status_code == 503 and r.headers["Retry-After"] == "5", r.text
                assert r.json()["detail"].startswith("the database cannot be reached just now")
            # What a task does when it fails and cannot record it: the failure goes to the broker.
            send(
                settings_for(tmp_path, broker_url=broker.url, queue=env["FLAPSCOPE_QUEUE"]),
                TaskMessage(
                    TaskName.RECORD_FAILURE.value, (stream_job, "failed while the database was away")
                ),
            )
            time.sleep(max(0.0, OUTAGE_S - (time.monotonic() - t_down)))
            proxy.accept_again()
            t_up = time.monotonic()
            stack.wait_jobs([s["job_id"] for s in created["sessions"]], timeout_s=300)
            done = time.monotonic() - t_up
            wait_until(
                "the deferred failure recorded",
                lambda: c.get(f"/api/v1/jobs/{stream_job}").json()["status"] == "failed",
                120,
                stack.tails,
            )
            assert c.get(f"/api/v1/jobs/{stream_job}").json()["error"] == "failed while the database was away"
            assert c.get("/api/v1/health").status_code == 200
        print(
            f"\n[faults] PostgreSQL refused for {t_up - t_down:.0f} s with {at_outage} frames measured: "
            f"campaign finished {done:.1f} s after it was back"
        )
        assert_like_flapscope_process(stack, created, processed, fresh_pg_url)
    finally:
        stack.stop()
        proxy.close()
        broker.stop()
