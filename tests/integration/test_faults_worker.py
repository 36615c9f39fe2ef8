"""Worker faults injected for real on PostgreSQL and a private Redis: kill -9 of the Celery
worker's main process (its unacknowledged messages held by Redis until the visibility timeout)
and of its pool processes, while the tiny campaign is measured. Each time every session ends
equal to `flapscope process` (flap.csv byte for byte) with no row twice, by itself: the
supervisor starts the worker again and the sweep sends on what no worker is on. Run with -s for
the recovery times (the settings are support.faults.FAST: a job is taken for lost after 8 s)."""

from __future__ import annotations

import os
import signal
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from support.faults import (
    FAST,
    PrivateRedis,
    assert_like_flapscope_process,
    celery_main,
    pool_children,
    wait_until,
)
from support.stack import Stack, alive, platform_env

pytestmark = pytest.mark.integration


@pytest.fixture
def platform(tmp_path: Path, fresh_pg_url: str) -> Iterator[tuple[Stack, str]]:
    broker = PrivateRedis(tmp_path / "redis").start()
    stack = Stack(tmp_path, platform_env(tmp_path, database_url=fresh_pg_url, broker_url=broker.url, **FAST))
    try:
        stack.start()
        yield stack, fresh_pg_url
    finally:
        stack.stop()
        broker.stop()


def upload(stack: Stack, data: bytes) -> dict[str, Any]:
    with stack.client() as c:
        r = c.post(
            "/api/v1/campaigns", content=data, headers={"Content-Type": "application/zip", **stack.auth}
        )
    assert r.status_code == 201, r.text
    return dict(r.json())


def measured(stack: Stack, created: dict[str, Any]) -> int:
    with stack.client() as c:
        return sum(
            c.get(f"/api/v1/sessions/{s['id']}").json()["frames"]["measured"] for s in created["sessions"]
        )


def test_kill_9_of_the_worker_main_process_is_recovered(
    platform: tuple[Stack, str], campaign_zip: bytes, processed: Path
) -> None:
    stack, db_url = platform
    created = upload(stack, campaign_zip)
    wait_until("a first frame measured", lambda: measured(stack, created) > 0, 120, stack.tails)
    supervisor = stack.procs["worker"].pid
    main = celery_main(supervisor)
    before = measured(stack, created)
    os.kill(main, signal.SIGKILL)
    t0 = time.monotonic()
    restarted = wait_until(
        "a Celery worker started again",
        lambda: not alive(main) and _has_main(supervisor, main),
        60,
        stack.tails,
    )
    jobs = [s["job_id"] for s in created["sessions"]]
    stack.wait_jobs(jobs, timeout_s=300)
    done = time.monotonic() - t0
    print(
        f"\n[faults] kill -9 of the Celery main process with {before} frames measured: worker started again "
        f"in {restarted:.1f} s, campaign finished {done:.1f} s after the kill"
    )
    assert "celery worker exited (-9)" in stack.log("worker").read_text(errors="replace")
    assert_like_flapscope_process(stack, created, processed, db_url)


def _has_main(supervisor: int, old: int) -> bool:
    try:
        return celery_main(supervisor) != old
    except (LookupError, OSError):
        return False


def test_kill_9_of_pool_processes_is_recovered(
    platform: tuple[Stack, str], campaign_zip: bytes, processed: Path
) -> None:
    stack, db_url = platform
    created = upload(stack, campaign_zip)
    main = celery_main(stack.procs["worker"].pid)
    killed = 0
    for _round in range(2):
        wait_until("a frame measured", lambda n=killed: measured(stack, created) > n, 120, stack.tails)
        for child in pool_children(main):
            os.kill(child, signal.SIGKILL)
            killed += 1
        time.sleep(1.0)
    t0 = time.monotonic()
    stack.wait_jobs([s["job_id"] for s in created["sessions"]], timeout_s=300)
    print(
        f"\n[faults] kill -9 of {killed} pool processes in two rounds: campaign finished {time.monotonic() - t0:.1f} s after"
    )
    assert celery_main(stack.procs["worker"].pid) == main  # the main process lived on and replaced its pool
    assert_like_flapscope_process(stack, created, processed, db_url)
