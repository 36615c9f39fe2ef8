"""Reads under load (issue 11): 50 concurrent readers of the flap, campaign and page routes of a
real `flapscope serve` on PostgreSQL and Redis, while a session processes on a real worker.

Each reader is a closed loop on its own keep-alive connection (one request, its whole answer,
the next): the latency of every request is kept, and p50, p95 and p99 printed per route. The
readers are asyncio streams in one process, which spends far less CPU a request than the
server (their cost is printed too). Four rounds, in this run:

- ``health``: /api/v1/health alone, the floor of the server's own per-request cost;
- ``baseline``: every route read whole each time from a second API that does not share
  identical reads (FLAPSCOPE_READ_SHARE=false), on the same database;
- ``plain``: every route read whole each time (what a data system without a cache does);
- ``revalidated``: the same with If-None-Match, as a browser polling the dashboard does.

Each round runs while one session of the campaign is being processed (its upload's job is
started just before the round and timed). FLAPSCOPE_BENCH_READERS (default 50) and
FLAPSCOPE_BENCH_LOAD_S (default 20, seconds a round) change the load. Issue 11's target: p99
under 200 ms for every route with 50 readers, on this 2-core machine, while a session processes.

Measured here, quiet, FLAPSCOPE_BENCH_LOAD_S=10 (two runs): baseline 98-103 requests/s, p99
0.9-1.2 s on the API's routes; plain 1342-1495/s, p99 76-151 ms on every route; revalidated
1335-1613/s, p99 43-125 ms; target met. Before `flapscope serve` froze start-up's objects out
of the collector (gc.freeze), plain and revalidated missed it on two routes (p99 202-233 ms).
"""

from __future__ import annotations

import asyncio
import json
import os
import resource
import shutil
import statistics
import tempfile
import threading
import time
import urllib.request
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

from bench import _platform, _rates
from flapscope.synth.campaign import write_campaign

READERS = int(os.environ.get("FLAPSCOPE_BENCH_READERS", "50"))
ROUND_S = float(os.environ.get("FLAPSCOPE_BENCH_LOAD_S", "20"))
TARGET_P99_MS = 200.0
CAMPAIGN = Path("var/bench/load-small")


def _campaign() -> tuple[Path, list[str]]:
    """The small preset (five states, two revolutions, 1024 x 1024 PNG) with its true calibration,
    rendered once; its session labels, the reference first."""
    if not (CAMPAIGN / "campaign.json").is_file():
        if CAMPAIGN.exists():
            shutil.rmtree(CAMPAIGN)
        print(f"rendering the small campaign into {CAMPAIGN} (once) ...", flush=True)
        write_campaign(CAMPAIGN, preset="small", revolutions=2, seed=0, workers=None, progress=False)
    spec = json.loads((CAMPAIGN / "campaign.json").read_text())
    spec["calibration"] = "calibration.json"
    (CAMPAIGN / "campaign.json").write_text(json.dumps(spec, indent=2) + "\n")
    labels = sorted(p.name for p in (CAMPAIGN / "sessions").iterdir())
    roles = {
        lb: json.loads((CAMPAIGN / "sessions" / lb / "session.json").read_text())["role"] for lb in labels
    }
    return CAMPAIGN, sorted(labels, key=lambda lb: (roles[lb] != "reference", lb))


@dataclass
class Route:
    name: str
    path: str
    etag: str | None = None
    latencies: list[float] = field(default_factory=list)
    statuses: dict[int, int] = field(default_factory=dict)


async def _read(reader: asyncio.StreamReader) -> tuple[int, dict[str, str]]:
    head = await reader.readuntil(b"\r\n\r\n")
    lines = head.decode("latin-1").split("\r\n")
    status = int(lines[0].split()[1])
    headers = {}
    for line in lines[1:]:
        if ":" in line:
            k, v = line.split(":", 1)
            headers[k.strip().lower()] = v.strip()
    if headers.get("transfer-encoding") == "chunked":
        while True:
            size = int((await reader.readline()).strip(), 16)
            await reader.readexactly(size + 2)
            if size == 0:
                break
    else:
        await reader.readexactly(int(headers.get("content-length", "0")))
    return status, headers


async def _reader(
    host: str, port: int, token: str, routes: list[Route], offset: int, until: float, conditional: bool
) -> None:
    reader, writer = await asyncio.open_connection(host, port)
    i = offset
    try:
        while time.monotonic() < until:
            route = routes[i % len(routes)]
            i += 1
            extra = f"If-None-Match: {route.etag}\r\n" if conditional and route.etag else ""
            request = (
                f"GET {route.path} HTTP/1.1\r\nHost: {host}\r\nAuthorization: Bearer {token}\r\n{extra}\r\n"
            )
            t0 = time.perf_counter()
            writer.write(request.encode())
            status, headers = await _read(reader)
            route.latencies.append(time.perf_counter() - t0)
            route.statuses[status] = route.statuses.get(status, 0) + 1
            if status == 200 and "etag" in headers:
                route.etag = headers["etag"]
    finally:
        writer.close()


def _percentile(values: list[float], q: float) -> float:
    s = sorted(values)
    return s[min(len(s) - 1, int(q * len(s)))] * 1000.0


async def _round(base_url: str, token: str, routes: list[Route], seconds: float, conditional: bool) -> None:
    u = urlsplit(base_url)
    host, port = u.hostname or "127.0.0.1", int(u.port or 80)
    until = time.monotonic() + seconds
    await asyncio.gather(*(_reader(host, port, token, routes, k, until, conditional) for k in range(READERS)))


def _cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def _report(title: str, routes: list[Route], seconds: float, cpu_s: float) -> bool:
    total = sum(len(r.latencies) for r in routes)
    print(
        f"  {title}: {total} requests in {seconds:.0f} s ({total / seconds:.0f}/s), readers' CPU {cpu_s:.1f} s"
    )
    ok = True
    for r in routes:
        p50, p95, p99 = (_percentile(r.latencies, q) for q in (0.5, 0.95, 0.99))
        met = p99 < TARGET_P99_MS
        ok = ok and (met or r.name == "health")
        statuses = ", ".join(f"{k}: {v}" for k, v in sorted(r.statuses.items()))
        print(
            f"    {r.name:<22} p50 {p50:7.1f} ms  p95 {p95:7.1f} ms  p99 {p99:7.1f} ms"
            f"  {'meets' if met else 'misses'} p99 < {TARGET_P99_MS:.0f} ms   ({statuses})"
        )
    return ok


class _Processing:
    """One session (not the one read) reprocessed again and again for as long as the round lasts,
    from a thread: a session is always being processed while the readers read."""

    def __init__(self, p: _platform.Platform, session_id: str) -> None:
        self.p, self.session_id = p, session_id
        self.stop = threading.Event()
        self.times: list[float] = []
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.error: BaseException | None = None

    def _run(self) -> None:
        try:
            while not self.stop.is_set():
                with self.p.client() as c:
                    r = c.post(f"/api/v1/sessions/{self.session_id}/reprocess")
                if r.status_code != 202:
                    raise RuntimeError(f"reprocess: {r.status_code} {r.text[:300]}")
                self.times.append(_wait(self.p, [str(r.json()["job_id"])]))
        except BaseException as exc:  # reported by __exit__
            self.error = exc

    @property
    def runs(self) -> int:
        return len(self.times)

    @property
    def seconds(self) -> float:
        return statistics.median(self.times) if self.times else float("nan")

    def __enter__(self) -> _Processing:
        self.thread.start()
        time.sleep(1.0)  # the first job under way
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop.set()
        self.thread.join()
        if self.error is not None:
            raise RuntimeError(f"the processing meanwhile failed: {self.error}") from self.error


def _wait(p: _platform.Platform, job_ids: list[str], timeout_s: float = 900.0) -> float:
    t0 = time.monotonic()
    with p.client() as c:
        while time.monotonic() - t0 < timeout_s:
            jobs = [c.get(f"/api/v1/jobs/{j}").json() for j in job_ids]
            if any(j["status"] == "failed" for j in jobs):
                raise RuntimeError(f"a job failed: {jobs}")
            if all(j["status"] == "succeeded" for j in jobs):
                return time.monotonic() - t0
            time.sleep(0.25)
    raise RuntimeError(f"jobs still running after {timeout_s:.0f} s")


def main() -> None:
    root, labels = _campaign()
    print(
        f"reads under load: {READERS} readers, {ROUND_S:.0f} s a round; {os.cpu_count()} cores; load {_rates.load()}"
    )
    with tempfile.TemporaryDirectory(dir=root.parent) as tmp:
        home = Path(tmp)
        with _platform.postgres_database() as db, _platform.private_redis(home / "redis") as broker:
            p = _platform.Platform(home / "api", database_url=db, broker_url=broker)
            try:
                p.start_api()
                print(f"  API pid {p.procs['api'].pid} (for a profiler)", flush=True)
                p.start_worker(concurrency=2)
                cid, created = p.upload(root, labels[:3])
                took = _wait(p, [s["job_id"] for s in created])
                print(f"  {len(created)} sessions processed in {took:.0f} s before the rounds")
                sid = str(created[1]["id"])
                rows = len(json.loads(p.client().get(f"/api/v1/sessions/{sid}/flap").text))
                print(f"  the session read: {rows} flap rows")
                baseline_url = _baseline_api(p)
                ok = True
                for title, url, paths, conditional in (
                    ("health", p.base_url, [("health", "/api/v1/health")], False),
                    ("baseline: plain, no sharing", baseline_url, _paths(cid, sid), False),
                    ("plain", p.base_url, _paths(cid, sid), False),
                    ("revalidated", p.base_url, _paths(cid, sid), True),
                ):
                    routes = [Route(n, path) for n, path in paths]
                    with _Processing(p, str(created[2]["id"])) as busy:
                        cpu0, t0 = _cpu_s(), time.monotonic()
                        asyncio.run(_round(url, p.token, routes, ROUND_S, conditional))
                        seconds = time.monotonic() - t0
                    met = _report(title, routes, seconds, _cpu_s() - cpu0)
                    ok = ok and (met or title == "health" or title.startswith("baseline"))
                    print(
                        f"    meanwhile the session was processed {busy.runs} time(s) over and over,"
                        f" {busy.seconds:.1f} s each (median)"
                    )
            finally:
                p.stop()
    print(
        f"issue 11's target (p99 < {TARGET_P99_MS:.0f} ms on every route, {READERS} readers): {'met' if ok else 'NOT met'}"
    )


def _baseline_api(p: _platform.Platform) -> str:
    """A second API on the same database, broker and storage, without the sharing of identical
    reads (FLAPSCOPE_READ_SHARE=false): the baseline. Its URL."""
    port = _platform.free_port()
    p.spawn(
        "api-baseline",
        "serve",
        "--port",
        str(port),
        "--no-migrate",
        "--log-level",
        "warning",
        env={**p.env, "FLAPSCOPE_READ_SHARE": "false"},
    )
    url = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        try:
            with urllib.request.urlopen(f"{url}/api/v1/health", timeout=2) as r:
                if r.status == 200:
                    return url
        except OSError:
            time.sleep(0.2)
    raise RuntimeError("the baseline API did not start")


def _paths(cid: str, sid: str) -> list[tuple[str, str]]:
    return [
        ("session flap", f"/api/v1/sessions/{sid}/flap"),
        ("session flap.csv", f"/api/v1/sessions/{sid}/flap.csv"),
        ("session", f"/api/v1/sessions/{sid}"),
        ("campaign", f"/api/v1/campaigns/{cid}"),
        ("campaigns", "/api/v1/campaigns"),
        ("page: session", f"/sessions/{sid}"),
        ("page: campaign", f"/campaigns/{cid}"),
    ]


if __name__ == "__main__":
    main()


__all__: list[Any] = ["main"]
