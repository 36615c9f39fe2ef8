"""Scale-out: two workers in separate folders, sharing only PostgreSQL, Redis and S3 storage,
process one campaign; the speed-up over one worker, in one run.

The platform here: a database of its own on the shared PostgreSQL (dropped after), a private
Redis server, moto's standalone S3 server as the object store (moto is a dev dependency; it
keeps objects in memory), the API on them. The sample's first FLAPSCOPE_BENCH_SCALEOUT_SESSIONS
(default 3) sessions of the paper campaign as PNG (bench/_campaigns.py) are uploaded once;
each worker is `flapscope worker --concurrency 1` in a folder of its own (its own
FLAPSCOPE_HOME and working folder: nothing on disk is shared). A warm-up run (both workers)
measures the scene and keeps it, as any first run does; then every session is reprocessed
from the stored images with one worker, then again with two, each timed from the workers'
start to the last job's end. The flap tables of the runs must agree.
"""

from __future__ import annotations

import contextlib
import os
import secrets
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx

from bench import _campaigns, _platform, _rates

SESSIONS = int(os.environ.get("FLAPSCOPE_BENCH_SCALEOUT_SESSIONS", "3"))


@contextlib.contextmanager
def moto_s3(folder: Path) -> Iterator[tuple[dict[str, Any], int]]:
    """moto's S3 server on a free loopback port: the fsspec options that reach it, its pid."""
    port = _platform.free_port()
    folder.mkdir(parents=True, exist_ok=True)
    proc = subprocess.Popen(
        [str(Path(sys.executable).with_name("moto_server")), "-H", "127.0.0.1", "-p", str(port)],
        stdout=(folder / "moto.log").open("wb"),
        stderr=subprocess.STDOUT,
    )
    url = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            with contextlib.suppress(httpx.TransportError):
                if httpx.get(f"{url}/moto-api/", timeout=2).status_code < 500:
                    break
            time.sleep(0.1)
        yield {
            "endpoint_url": url,
            "key": "bench",
            "secret": "bench",
            "client_kwargs": {"region_name": "eu-west-1"},
        }
    finally:
        proc.terminate()
        proc.wait(timeout=30)


def _worker_env(p: _platform.Platform, home: Path) -> dict[str, str]:
    env = dict(p.env)
    env["FLAPSCOPE_HOME"] = str(home)
    return env


def _cpu_of(pgids: set[int]) -> float:
    """CPU seconds (user + system) of the live processes of these process groups, from /proc."""
    tick = os.sysconf("SC_CLK_TCK")
    total = 0.0
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
            except OSError:
                continue
            fields = stat[stat.rindex(")") + 2 :].split()
            if int(fields[2]) in pgids:
                total += (int(fields[11]) + int(fields[12])) / tick
    return total


CPU: dict[str, float] = {}


def _run(
    p: _platform.Platform, job_ids: list[str], homes: list[Path], tag: str, moto_pid: int
) -> tuple[float, float]:
    """Start one worker a folder, wait for the jobs, stop the workers: seconds from their start,
    and from the first job's start to the last one's end. CPU seconds of each part in ``CPU``."""
    names = []
    api = {p.procs["api"].pid}
    api0, moto0 = _cpu_of(api), _cpu_of({os.getpgid(moto_pid)})
    t0 = time.perf_counter()
    for i, home in enumerate(homes):
        home.mkdir(parents=True, exist_ok=True)
        name = f"worker-{tag}-{i}"
        p.start_worker(name, concurrency=1, env=_worker_env(p, home), cwd=home)
        names.append(name)
    jobs = p.wait(job_ids)
    wall = time.perf_counter() - t0
    CPU.update(
        workers=_cpu_of({p.procs[n].pid for n in names}),
        api=_cpu_of(api) - api0,
        s3=_cpu_of({os.getpgid(moto_pid)}) - moto0,
    )
    for name in names:
        proc = p.procs.pop(name)
        os.killpg(proc.pid, 15)
        proc.wait(timeout=60)
    return wall, _platform.job_window_s(jobs)


def _reprocess(p: _platform.Platform, sessions: list[dict[str, Any]]) -> list[str]:
    with p.client() as c:
        return [c.post(f"/api/v1/sessions/{s['id']}/reprocess").json()["job_id"] for s in sessions]


def _flap(p: _platform.Platform, sessions: list[dict[str, Any]]) -> list[bytes]:
    with p.client() as c:
        return [c.get(f"/api/v1/sessions/{s['id']}/flap.csv").content for s in sessions]


def main() -> None:
    cores = os.cpu_count() or 1
    png = _campaigns.paper_png(_campaigns.revolutions())
    sub, labels = _platform.subset(png, SESSIONS)
    pairs = _rates.pairs_of(sub)
    print(f"scale-out: {sub.name}, {len(labels)} sessions, {pairs} pairs of 2048 x 2048 PNG; {cores} cores")
    print(f"load at the start: {_rates.load()}")
    with tempfile.TemporaryDirectory(dir=png.parent) as tmp:
        root = Path(tmp)
        with (
            _platform.postgres_database() as db,
            _platform.private_redis(root / "redis") as broker,
            moto_s3(root / "moto") as (s3, moto_pid),
        ):
            import json

            from backend.storage import Storage

            bucket = f"flapscope-bench-{secrets.token_hex(4)}"
            Storage(f"s3://{bucket}/raw", s3).prepare()
            p = _platform.Platform(
                root / "api",
                database_url=db,
                broker_url=broker,
                storage_url=f"s3://{bucket}/raw",
                storage_options=json.dumps(s3),
            )
            try:
                p.start_api()
                t0 = time.perf_counter()
                _cid, created = p.upload(sub, labels)
                print(f"uploaded to S3 through the API in {time.perf_counter() - t0:.0f} s")
                homes = [root / "worker-a", root / "worker-b"]
                wall, window = _run(p, [s["job_id"] for s in created], homes, "warm", moto_pid)
                print(f"  warm-up, 2 workers (the scene measured and kept): {wall:.1f} s")
                first = _flap(p, created)
                rows = []
                for n in (1, 2):
                    jobs = _reprocess(p, created)
                    wall, window = _run(p, jobs, homes[:n], f"{n}", moto_pid)
                    rows.append((n, wall, window))
                    same = _flap(p, created) == first
                    print(
                        f"  {n} worker(s), each in its own folder: {wall:.1f} s from their start"
                        f" ({pairs / wall:.1f} pairs/s), {window:.1f} s first job to last"
                        f" ({pairs / window:.1f} pairs/s); same flap tables: {same}   load {_rates.load()}",
                        flush=True,
                    )
                    print(
                        f"    CPU: workers {CPU['workers']:.0f} s, API {CPU['api']:.0f} s, S3 server {CPU['s3']:.0f} s"
                        f" ({(CPU['workers'] + CPU['api'] + CPU['s3']) / wall:.2f} of the {cores} cores over the run)"
                    )
            finally:
                p.stop()
    (_, w1, j1), (_, w2, j2) = rows
    print(f"speed-up of two workers over one: {w1 / w2:.2f} x (wall), {j1 / j2:.2f} x (jobs' window)")
    print(
        "what limits it here: the two workers share this machine's 2 cores with the API, PostgreSQL,"
        " Redis, moto's S3 server (which serves every image from Python) and the other sessions"
        " running on it; on machines of their own the same two workers share only the services."
    )


if __name__ == "__main__":
    main()
    sys.exit(0)
