"""The platform for the benchmarks: PostgreSQL (a database of its own on the shared server,
dropped after), a private Redis server on a free port, the API and Celery workers as real
subprocesses; campaigns uploaded session by session through the API.

``compare`` (bench/process.py): the same campaign processed by `flapscope process` and by the
platform's workers, uploaded first with no worker running, then timed from the workers' start
to the last job's end (and from the first job's start in the database to the last one's end).
"""

from __future__ import annotations

import contextlib
import json
import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import zipfile
from collections.abc import Callable, Iterator
from datetime import datetime
from pathlib import Path
from typing import Any

import httpx
from sqlalchemy import create_engine, text

PG_ADMIN = "postgresql+psycopg://postgres@127.0.0.1:5432/postgres"
#: Sessions of the sample the platform's comparison takes (the reference and the next ones):
#: every upload is stored again, so the whole sample would double its size on disk.
PLATFORM_SESSIONS = int(os.environ.get("FLAPSCOPE_BENCH_PLATFORM_SESSIONS", "5"))


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@contextlib.contextmanager
def postgres_database() -> Iterator[str]:
    name = f"flapscope_bench_{secrets.token_hex(4)}"
    admin = create_engine(PG_ADMIN, isolation_level="AUTOCOMMIT")
    with admin.connect() as c:
        c.execute(text(f'CREATE DATABASE "{name}"'))
    try:
        yield f"postgresql+psycopg://postgres@127.0.0.1:5432/{name}"
    finally:
        with admin.connect() as c:
            c.execute(text(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)'))
        admin.dispose()


@contextlib.contextmanager
def private_redis(folder: Path) -> Iterator[str]:
    """A Redis server of our own (no persistence), stopped after: the shared one is never touched."""
    port = free_port()
    folder.mkdir(parents=True, exist_ok=True)
    proc = subprocess.Popen(
        ["redis-server", "--port", str(port), "--bind", "127.0.0.1", "--save", "", "--appendonly", "no"],
        cwd=folder,
        stdout=(folder / "redis.log").open("wb"),
        stderr=subprocess.STDOUT,
    )
    try:
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline:
            with contextlib.suppress(OSError), socket.create_connection(("127.0.0.1", port), timeout=0.5):
                break
            time.sleep(0.05)
        yield f"redis://127.0.0.1:{port}/0"
    finally:
        proc.terminate()
        proc.wait(timeout=10)


class Platform:
    """API and workers on the given settings; each process logs to a file under ``home``."""

    def __init__(self, home: Path, **settings: str) -> None:
        self.home = home
        home.mkdir(parents=True, exist_ok=True)
        env = {k: v for k, v in os.environ.items() if not k.startswith("FLAPSCOPE_")}
        env["FLAPSCOPE_HOME"] = str(home)
        env["FLAPSCOPE_QUEUE"] = f"flapscope-bench-{secrets.token_hex(4)}"
        env.update({f"FLAPSCOPE_{k.upper()}": v for k, v in settings.items()})
        self.env = env
        self.procs: dict[str, subprocess.Popen[bytes]] = {}
        self.base_url = ""
        self.token = ""

    def _cli(self, *args: str) -> str:
        r = subprocess.run(
            [sys.executable, "-m", "flapscope.cli", *args], env=self.env, capture_output=True, text=True
        )
        if r.returncode != 0:
            raise RuntimeError(f"flapscope {' '.join(args)}: {r.stderr}")
        return r.stdout

    def spawn(
        self, name: str, *args: str, env: dict[str, str] | None = None, cwd: Path | None = None
    ) -> None:
        log = (self.home / f"{name}.log").open("wb")
        self.procs[name] = subprocess.Popen(
            [sys.executable, "-m", "flapscope.cli", *args],
            env=env or self.env,
            cwd=cwd,
            stdout=log,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )

    def start_api(self) -> Platform:
        self.token = self._cli("token", "create", "bench").strip()  # migrates the database too
        port = free_port()
        self.base_url = f"http://127.0.0.1:{port}"
        self.spawn("api", "serve", "--port", str(port), "--no-migrate", "--log-level", "warning")
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            with contextlib.suppress(httpx.TransportError):
                if httpx.get(f"{self.base_url}/api/v1/health", timeout=2).status_code == 200:
                    return self
            time.sleep(0.2)
        raise RuntimeError(f"the API did not start: {(self.home / 'api.log').read_text()[-2000:]}")

    def start_worker(
        self,
        name: str = "worker",
        *,
        concurrency: int,
        env: dict[str, str] | None = None,
        cwd: Path | None = None,
    ) -> None:
        self.spawn(
            name,
            "worker",
            "--concurrency",
            str(concurrency),
            "--loglevel",
            "warning",
            "--hostname",
            f"{name}@%h",
            env=env,
            cwd=cwd,
        )

    def stop(self) -> None:
        for p in self.procs.values():
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGTERM)
        for p in self.procs.values():
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()

    def client(self) -> httpx.Client:
        return httpx.Client(
            base_url=self.base_url, timeout=900, headers={"Authorization": f"Bearer {self.token}"}
        )

    def upload(self, campaign: Path, sessions: list[str]) -> tuple[str, list[dict[str, Any]]]:
        """The campaign (campaign.json and its calibration), then each session's zip (stored,
        not deflated); its id and the sessions created."""
        with self.client() as c, tempfile.TemporaryDirectory(dir=self.home) as tmp:
            z = Path(tmp) / "campaign.zip"
            with zipfile.ZipFile(z, "w") as zf:
                zf.write(campaign / "campaign.json", "campaign.json")
                spec = json.loads((campaign / "campaign.json").read_text())
                zf.write(campaign / spec["calibration"], spec["calibration"])
            r = c.post(
                "/api/v1/campaigns", content=z.read_bytes(), headers={"Content-Type": "application/zip"}
            )
            r.raise_for_status()
            cid = r.json()["id"]
            created = []
            for label in sessions:
                z = Path(tmp) / f"{label}.zip"
                folder = campaign / "sessions" / label
                with zipfile.ZipFile(z, "w", zipfile.ZIP_STORED) as zf:
                    for p in sorted(folder.rglob("*")):
                        if p.is_file():
                            zf.write(p, p.relative_to(folder).as_posix())
                with z.open("rb") as fh:
                    r = c.post(
                        f"/api/v1/campaigns/{cid}/sessions",
                        content=fh,
                        headers={"Content-Type": "application/zip", "Content-Length": str(z.stat().st_size)},
                    )
                if r.status_code != 202:
                    raise RuntimeError(f"upload of {label}: {r.status_code} {r.text[:500]}")
                created.append(r.json())
                z.unlink()
        return cid, created

    def wait(self, job_ids: list[str], *, timeout_s: float = 3600) -> list[dict[str, Any]]:
        deadline = time.monotonic() + timeout_s
        with self.client() as c:
            while True:
                for name, p in self.procs.items():
                    if p.poll() is not None:
                        raise RuntimeError(
                            f"{name} exited: {(self.home / f'{name}.log').read_text()[-3000:]}"
                        )
                jobs = [c.get(f"/api/v1/jobs/{j}").json() for j in job_ids]
                if any(j["status"] == "failed" for j in jobs):
                    raise RuntimeError(f"a job failed: {[j['error'] for j in jobs if j['error']]}")
                if all(j["status"] == "succeeded" for j in jobs):
                    return jobs
                if time.monotonic() > deadline:
                    raise RuntimeError(f"jobs unfinished after {timeout_s} s: {jobs}")
                time.sleep(0.25)


def job_window_s(jobs: list[dict[str, Any]]) -> float:
    """Seconds from the first job's start to the last one's end, as the database recorded them."""
    start = min(datetime.fromisoformat(j["started_at"]) for j in jobs)
    end = max(datetime.fromisoformat(j["finished_at"]) for j in jobs)
    return (end - start).total_seconds()


def subset(campaign: Path, n: int) -> tuple[Path, list[str]]:
    """The campaign's reference and next ``n - 1`` sessions, hard-linked into a folder of their own."""
    cb_sessions = sorted(p.name for p in (campaign / "sessions").iterdir())
    ref = next(
        s
        for s in cb_sessions
        if json.loads((campaign / "sessions" / s / "session.json").read_text())["role"] == "reference"
    )
    labels = [ref, *[s for s in cb_sessions if s != ref][: n - 1]]
    root = campaign.with_name(f"{campaign.name}-{n}s")
    if not (root / "campaign.json").is_file():
        tmp = root.with_name(root.name + ".tmp")
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir(parents=True)
        for name in ("campaign.json", "calibration.json"):
            shutil.copy(campaign / name, tmp / name)
        for label in labels:
            shutil.copytree(campaign / "sessions" / label, tmp / "sessions" / label, copy_function=os.link)
        tmp.rename(root)
    return root, labels


def flap_tables_equal(platform: Platform, created: list[dict[str, Any]], out: Path) -> bool:
    with platform.client() as c:
        for s in created:
            if (
                c.get(f"/api/v1/sessions/{s['id']}/flap.csv").content
                != (out / s["label"] / "flap.csv").read_bytes()
            ):
                return False
    return True


def compare(campaign: Path, load: Callable[[], str]) -> None:
    """`flapscope process` and the platform's workers on the same sessions of ``campaign``."""
    from bench import _rates

    cores = os.cpu_count() or 1
    sub, labels = subset(campaign, PLATFORM_SESSIONS)
    pairs = _rates.pairs_of(sub)
    print(
        f"\nthe platform's workers beside `flapscope process`: {sub.name}, {len(labels)} sessions, {pairs} pairs"
    )
    with tempfile.TemporaryDirectory(dir=campaign.parent) as tmp:
        out = Path(tmp) / "out"
        r = _rates.timed(pairs, lambda: _process(sub, out, cores))
        print(
            f"  flapscope process, {cores} workers: {r.wall_s:.1f} s, {r.rate:.1f} pairs/s,"
            f" {r.cpu_ms:.1f} ms CPU a pair   load {load()}",
            flush=True,
        )
        home = Path(tmp) / "platform"
        with postgres_database() as db, private_redis(home / "redis") as broker:
            p = Platform(home, database_url=db, broker_url=broker)
            try:
                p.start_api()
                t0 = time.perf_counter()
                _cid, created = p.upload(sub, labels)
                print(
                    f"  uploaded through the API in {time.perf_counter() - t0:.0f} s (not timed below)",
                    flush=True,
                )
                c0, t0 = _children_cpu(p), time.perf_counter()
                p.start_worker(concurrency=cores)
                jobs = p.wait([s["job_id"] for s in created])
                wall = time.perf_counter() - t0
                window = job_window_s(jobs)
                cpu = _children_cpu(p) - c0
                print(
                    f"  platform, one worker of {cores} processes (PostgreSQL, Redis, storage folder):"
                    f" {wall:.1f} s from its start ({pairs / wall:.1f} pairs/s), {window:.1f} s first job"
                    f" start to last job end ({pairs / window:.1f} pairs/s); {1e3 * cpu / pairs:.1f} ms CPU a"
                    f" pair in the workers and API   load {load()}",
                    flush=True,
                )
                print(f"  same flap tables as flapscope process: {flap_tables_equal(p, created, out)}")
            finally:
                p.stop()


def _process(campaign: Path, out: Path, workers: int) -> None:
    from flapscope.process import process_campaign

    process_campaign(campaign, out, workers=workers, progress=False)


def _children_cpu(p: Platform) -> float:
    """CPU seconds of the platform's processes and their children, from /proc (still running)."""
    total = 0.0
    tick = os.sysconf("SC_CLK_TCK")
    pids = {proc.pid for proc in p.procs.values()}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
        except OSError:
            continue
        fields = stat[stat.rindex(")") + 2 :].split()
        pgid = int(fields[2])
        if pgid in pids:
            total += (int(fields[11]) + int(fields[12])) / tick
    return total
