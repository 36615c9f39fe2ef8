"""A clean stop: `flapscope serve`, `flapscope worker` and `make demo`, started for real, stop on
SIGTERM and on SIGHUP within 10 s with every process they started (the worker's Celery main
process and its pool, the demo's API and worker), busy or not. Each signal is sent as it comes
in life: SIGTERM to the process (a service manager, `kill`), SIGHUP to the terminal's process
group (a terminal closed)."""

from __future__ import annotations

import io
import json
import os
import shutil
import signal
import subprocess
import sys
import time
import zipfile
from collections.abc import Callable
from pathlib import Path

import httpx
import pytest
from support.formats import CALIBRATION, labelled, write_campaign_folder
from support.platform import zip_folder
from support.probes import blank_png
from support.stack import Stack, alive, descendants, free_port, platform_env

pytestmark = pytest.mark.integration

ROOT = Path(__file__).resolve().parents[2]
STOP_WITHIN_S = 10.0


def wait_for(what: str, ready: Callable[[], bool], log: Path, timeout_s: float = 90.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not ready():
        assert time.monotonic() < deadline, (
            f"{what} never happened; log:\n{log.read_text(errors='replace')[-3000:]}"
        )
        time.sleep(0.2)


def stops_with_everything(
    proc: subprocess.Popen[bytes], sig: int, log: Path, *, group: bool = False
) -> float:
    """Send ``sig`` (to the process group with ``group``); how long until the process and every
    process below it were gone. Fails past 10 s."""
    tree = descendants(proc.pid)
    assert tree, "nothing started below it"
    t0 = time.monotonic()
    if group:
        os.killpg(proc.pid, sig)
    else:
        proc.send_signal(sig)
    try:
        proc.wait(timeout=STOP_WITHIN_S)
    except subprocess.TimeoutExpired:
        proc.kill()
        raise AssertionError(f"still running {STOP_WITHIN_S} s after {signal.Signals(sig).name}") from None
    while any(alive(p) for p in tree) and time.monotonic() - t0 < STOP_WITHIN_S:
        time.sleep(0.05)
    left = sorted(p for p in tree if alive(p))
    for p in left:
        os.kill(p, signal.SIGKILL)
    assert not left, (
        f"left behind after {signal.Signals(sig).name}: {left}\n{log.read_text(errors='replace')[-2000:]}"
    )
    return time.monotonic() - t0


def spawn(
    argv: list[str], env: dict[str, str], log: Path, cwd: Path | None = None
) -> subprocess.Popen[bytes]:
    with log.open("wb") as fh:
        return subprocess.Popen(
            argv, env=env, stdout=fh, stderr=subprocess.STDOUT, start_new_session=True, cwd=cwd
        )


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP])
def test_flapscope_worker_stops_with_its_celery_worker_and_pool(tmp_path: Path, sig: int) -> None:
    env = platform_env(tmp_path)
    log = tmp_path / "worker.log"
    proc = spawn([sys.executable, "-m", "flapscope.cli", "worker", "--concurrency", "2"], env, log)
    wait_for("the worker's ready", lambda: "ready." in log.read_text(errors="replace"), log)
    wait_for("its pool", lambda: len(descendants(proc.pid)) >= 3, log)  # Celery main + 2 pool processes
    took = stops_with_everything(proc, sig, log, group=sig == signal.SIGHUP)
    print(f"\n[stop] flapscope worker, idle, {signal.Signals(sig).name}: gone in {took:.1f} s")


def test_a_busy_worker_stops_within_10_s_and_its_work_is_not_lost(
    tmp_path: Path, campaign_zip: bytes
) -> None:
    """SIGTERM while the pool measures: the tasks are given back (late acks), and a worker started
    again finishes the campaign."""
    stack = Stack(
        tmp_path, platform_env(tmp_path, stalled_job_after_s="6", job_heartbeat_s="2", reconcile_every_s="2")
    )
    stack.start()
    try:
        with stack.client() as c:
            r = c.post(
                "/api/v1/campaigns",
                content=campaign_zip,
                headers={"Content-Type": "application/zip", **stack.auth},
            )
            assert r.status_code == 201, r.text
            jobs = [s["job_id"] for s in r.json()["sessions"]]
            wait_for(
                "a job measuring",
                lambda: any(c.get(f"/api/v1/jobs/{j}").json()["stage"] == "measuring" for j in jobs),
                stack.log("worker"),
            )
        worker = stack.procs["worker"]
        took = stops_with_everything(worker, signal.SIGTERM, stack.log("worker"))
        print(f"\n[stop] flapscope worker, busy, SIGTERM: gone in {took:.1f} s")
        stack._spawn("worker", "worker", "--concurrency", "2", "--loglevel", "info")
        stack.wait_jobs(jobs, timeout_s=600)
    finally:
        stack.stop()


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP])
def test_flapscope_serve_stops_within_10_s_even_while_it_checks_an_upload(tmp_path: Path, sig: int) -> None:
    stack = Stack(tmp_path, platform_env(tmp_path))
    stack.start(worker=False, api_log_level="info")
    api = stack.procs["api"]
    try:
        root = write_campaign_folder(tmp_path / "c")
        (root / "calibration.json").write_text(json.dumps({**CALIBRATION, "image_size": [4096, 4096]}))
        with stack.client() as c:
            cid = c.post(
                "/api/v1/campaigns",
                content=zip_folder(root),
                headers={"Content-Type": "application/zip", **stack.auth},
            ).json()["id"]
        # A session whose 400 distinct 4096 x 4096 images take many seconds to decode.
        image = blank_png(4096, 4096, bit_depth=16)
        frames = [
            {"revolution": i // 3, "azimuth_index": i % 3, "left": f"l{i}.png", "right": f"r{i}.png"}
            for i in range(200)
        ]
        buf = io.BytesIO()
        with zipfile.ZipFile(buf, "w") as zf:
            zf.writestr("session.json", json.dumps({**labelled("slow"), "frames": frames}))
            for i in range(200):
                zf.writestr(f"l{i}.png", image)
                zf.writestr(f"r{i}.png", image)
        sender = subprocess.Popen(
            [
                sys.executable,
                "-c",
                "import sys, httpx; httpx.post(sys.argv[1], content=sys.stdin.buffer.read(), timeout=60, "
                "headers={'Content-Type': 'application/zip', 'Authorization': sys.argv[2]})",
                f"{stack.base_url}/api/v1/campaigns/{cid}/sessions",
                stack.auth["Authorization"],
            ],
            stdin=subprocess.PIPE,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        assert sender.stdin is not None
        sender.stdin.write(buf.getvalue())
        sender.stdin.close()
        time.sleep(2.0)  # the body is in; its images are being decoded
        if sig == signal.SIGTERM:
            api.send_signal(sig)
        else:
            os.killpg(api.pid, sig)
        t0 = time.monotonic()
        try:
            api.wait(timeout=STOP_WITHIN_S)
        except subprocess.TimeoutExpired:
            raise AssertionError(
                f"the API still runs {STOP_WITHIN_S} s after {signal.Signals(sig).name}"
            ) from None
        print(
            f"\n[stop] flapscope serve, checking an upload, {signal.Signals(sig).name}: gone in {time.monotonic() - t0:.1f} s"
        )
        sender.wait(timeout=60)
    finally:
        stack.stop()


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP])
def test_make_demo_stops_within_10_s_with_its_api_and_worker(
    tmp_path: Path, tiny_campaign: Path, sig: int
) -> None:
    home = tmp_path / "home"
    # The demo renders its campaign once into var/demo/campaign-small: the tiny one is there already.
    shutil.copytree(tiny_campaign, home / "var" / "demo" / "campaign-small")
    env = platform_env(home)
    port = free_port()
    log = tmp_path / "demo.log"
    proc = spawn(["make", "-s", "demo", f"DEMO_ARGS=--port {port} --concurrency 2"], env, log, cwd=ROOT)
    wait_for("the demo's upload", lambda: "uploading the campaign" in log.read_text(errors="replace"), log)
    with httpx.Client(base_url=f"http://127.0.0.1:{port}") as c:
        assert c.get("/api/v1/health").status_code == 200
    wait_for("its children", lambda: len(descendants(proc.pid)) >= 5, log)  # demo, API, worker, Celery, pool
    took = stops_with_everything(proc, sig, log, group=sig == signal.SIGHUP)
    print(f"\n[stop] make demo, {signal.Signals(sig).name}: gone in {took:.1f} s, with its API and worker")
