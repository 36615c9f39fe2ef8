"""A broker outage injected for real: the test's own redis-server is killed while the tiny
campaign is measured and started again empty (no persistence: every message it held is gone).
Meanwhile /health says the broker is down and a write is a 503 with Retry-After that keeps
nothing; afterwards the workers reconnect, the sweep sends again what the database says is in
flight, and every session ends equal to `flapscope process` with no row twice."""

from __future__ import annotations

import io
import json
import time
import zipfile
from pathlib import Path

import pytest
from support.faults import FAST, PrivateRedis, assert_like_flapscope_process, wait_until
from support.stack import Stack, platform_env

pytestmark = pytest.mark.integration


def test_a_broker_restarted_without_persistence_loses_nothing(
    tmp_path: Path, fresh_pg_url: str, campaign_zip: bytes, processed: Path
) -> None:
    broker = PrivateRedis(tmp_path / "redis").start()
    stack = Stack(tmp_path, platform_env(tmp_path, database_url=fresh_pg_url, broker_url=broker.url, **FAST))
    try:
        stack.start()
        with stack.client() as c:
            r = c.post(
                "/api/v1/campaigns",
                content=campaign_zip,
                headers={"Content-Type": "application/zip", **stack.auth},
            )
            assert r.status_code == 201, r.text
            created = r.json()
            cid = created["id"]

            def measured() -> int:
                return sum(
                    c.get(f"/api/v1/sessions/{s['id']}").json()["frames"]["measured"]
                    for s in created["sessions"]
                )

            wait_until("a first frame measured", lambda: measured() > 0, 120, stack.tails)
            broker.stop()
            t_down = time.monotonic()
            at_outage = measured()
            wait_until(
                "/health to see the broker down", lambda: c.get("/api/v1/health").status_code == 503, 10
            )
            health = c.get("/api/v1/health").json()
            assert (health["status"], health["down"]) == ("unavailable", ["broker"])
            one = _one_session_zip(campaign_zip)
            r = c.post(
                f"/api/v1/campaigns/{cid}/sessions",
                content=one,
                headers={"Content-Type": "application/zip", **stack.auth},
            )
            assert r.status_code == 503 and r.headers["Retry-After"] == "5"
            assert r.json()["detail"].startswith("the broker cannot be reached, so this cannot be queued")
            assert [s["label"] for s in c.get(f"/api/v1/campaigns/{cid}").json()["sessions"]] == [
                s["label"] for s in created["sessions"]
            ]  # nothing kept
            assert c.get(f"/api/v1/campaigns/{cid}").status_code == 200  # reads go on
            time.sleep(5.0)
            broker.start()  # the same port, empty
            t_up = time.monotonic()
            stack.wait_jobs([s["job_id"] for s in created["sessions"]], timeout_s=300)
            done = time.monotonic() - t_up
            assert c.get("/api/v1/health").status_code == 200
        print(
            f"\n[faults] Redis killed with {at_outage} frames measured, down {t_up - t_down:.1f} s, started again "
            f"empty: campaign finished {done:.1f} s after it came back"
        )
        assert "sent again the work of" in stack.log("worker").read_text(errors="replace")  # the sweep did it
        assert_like_flapscope_process(stack, created, processed, fresh_pg_url)
    finally:
        stack.stop()
        broker.stop()


def _one_session_zip(campaign_zip: bytes) -> bytes:
    """A session bundle taken from the campaign's zip (its last session), under another label."""
    src = zipfile.ZipFile(io.BytesIO(campaign_zip))
    sessions = sorted({n.split("/")[1] for n in src.namelist() if n.startswith("sessions/")})
    prefix = f"sessions/{sessions[-1]}/"
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_STORED) as out:
        for n in src.namelist():
            if n.startswith(prefix) and not n.endswith("/"):
                data = src.read(n)
                if n == prefix + "session.json":
                    sj = json.loads(data)
                    sj["label"] = "extra"
                    data = json.dumps(sj).encode()
                out.writestr(n[len(prefix) :], data)
    return buf.getvalue()
