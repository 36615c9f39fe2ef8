"""Live at the rig's rate (issue 14, item 5): `flapscope stream`'s sustained pairs a second and
the latency from a revolution's last pair to its live fit being served, against a real API
(PostgreSQL, a private Redis) and a real Celery worker.

The campaign is a preset's rig (``paper`` by default, 2048 x 2048 frames: the rate the issue
asks for, 225 pairs/s on two cores) with its reference session rendered and uploaded (two
revolutions, measured and fitted by the worker, which measures the scene from it). Then, in
this run:

1. baseline: stage 1 alone with the frames in memory, in the same pool of ``WORKERS``
   processes the stream uses, nothing posted (what the machine can measure);
2. the stream: the same frames (``distinct`` 1: one rendered revolution replayed as
   ``REVOLUTIONS`` revolutions) measured and posted, each revolution's live fit queued when its
   last pair is in; a poller reads GET .../live (?since= and If-None-Match, every 0.1 s) and
   notes when each revolution is first served.

3. the server's side alone, as at a rig where the stream runs on its own machine next to the
   cameras: the baseline's measured items posted as the stream posts them (a revolution in a
   batch), first at the rig's rate (a revolution every 18 / 225 s), then flat out, each into a
   session of its own, with the machine's busy CPU a pair (/proc/stat: the API, PostgreSQL,
   Redis, the worker, and this replay and poller).

Printed: the rates and their ratio, and the latency's median, 95th percentile and maximum
(issue 14's target: within 1 s). FLAPSCOPE_BENCH_STREAM_PRESET, _REVOLUTIONS and _WORKERS
change the preset (``small``: 1024 x 1024), the revolutions streamed (default 40) and the
processes (default 2). The machine may be shared: the load average is printed.

Measured here (paper preset, 40 revolutions, load 1.5-2.3, two runs): stage 1 alone 241-262
pairs/s (the rig's 225 on two cores, frames in memory; 211-287 over six runs); the stream 111-113
pairs/s sustained, the API, PostgreSQL, Redis and the worker's live fits sharing the same two
cores (at a rig they are on another machine); latency median 0.36-0.41 s, p95 0.48-0.59 s,
max 0.63 s. The server alone, the items replayed at the rig's rate: every revolution accepted
(215-221 pairs/s against the pacing's 221 over its 3.26 s), latency median 0.23-0.56 s, p95
0.31-0.82 s, 7.2-8.3 ms of machine CPU a pair; flat out it takes 252-308 pairs/s, the fits
then queueing (latency 1.7-1.9 s median). Before the live fit's bias correction was batched
(87 -> 35 ms a revolution) the stream's latency was median 1.08-1.36 s, p95 1.53-1.80 s.
"""

from __future__ import annotations

import json
import multiprocessing
import os
import sys
import tempfile
import threading
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import httpx
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from support.flap_tables import zip_rendered
from support.stack import Stack, platform_env

from backend.stream_client import (
    Poster,
    StreamReport,
    Synthetic,
    _chunks,
    _init,
    measure_pairs,
    stream,
    warm_up,
)
from backend.upload_client import Client
from bench._platform import postgres_database, private_redis
from bench._rates import load
from flapscope.synth.campaign import write_campaign
from flapscope.synth.measured import session_of
from flapscope.synth.rig import SyntheticRig

PRESET = os.environ.get("FLAPSCOPE_BENCH_STREAM_PRESET", "paper")
REVOLUTIONS = int(os.environ.get("FLAPSCOPE_BENCH_STREAM_REVOLUTIONS", "40"))
WORKERS = int(os.environ.get("FLAPSCOPE_BENCH_STREAM_WORKERS", "2"))
STATE = "750rpm-col4-down"
TARGET_RATE = 225.0
POLL_S = 0.1  # the poller's pause: latencies are to within it (a browser's page polls every 0.5 s)
TARGET_LATENCY_S = 1.0


def _campaign(root: Path) -> SyntheticRig:
    full = SyntheticRig.from_preset(PRESET, seed=0)
    only_ref = SyntheticRig(
        full.rig, full.rotor, full.flap, (full.reference,), seed=0, name=full.name, options=full.options
    )
    write_campaign(root, preset=PRESET, revolutions=2, seed=0, workers=WORKERS, rig=only_ref)
    spec = json.loads((root / "campaign.json").read_text())
    spec["calibration"] = "calibration.json"
    (root / "campaign.json").write_text(json.dumps(spec))
    return full


def _baseline(stage1: dict[str, Any], synthetic: Synthetic) -> tuple[float, list[dict[str, Any]]]:
    """Pairs a second of stage 1 alone: the stream's pool, frames in memory, nothing posted;
    and the items it measured (the replay's)."""
    chunks = list(_chunks(synthetic.pairs(), 4, synthetic.azimuths_per_rev))
    n = sum(len(c) for c in chunks)
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(
        WORKERS, mp_context=ctx, initializer=_init, initargs=(stage1, synthetic, False)
    ) as pool:
        warm_up(pool, WORKERS)
        t0 = time.monotonic()
        items = [it for r in pool.map(measure_pairs, chunks) for it in r]
        dt = time.monotonic() - t0
    assert len(items) == n
    return n / dt, items


def _busy_s() -> float:
    """CPU seconds this machine has been busy (every process, /proc/stat: all but idle and iowait)."""
    with open("/proc/stat") as fh:
        fields = [int(v) for v in fh.readline().split()[1:8]]
    return (sum(fields) - fields[3] - fields[4]) / os.sysconf("SC_CLK_TCK")


def _replay(
    client: Client, session_id: str, items: list[dict[str, Any]], rate: float | None, azimuths: int
) -> StreamReport:
    """Stage 1 done elsewhere: the baseline's items posted as `flapscope stream` posts them (a
    revolution's pairs in one batch as its last pair is in), one revolution every
    ``azimuths / rate`` seconds (``rate`` None: as fast as the server takes them)."""
    report = StreamReport(session_id)
    poster = Poster(client, session_id, report, give_up_s=120.0)
    poster.start()
    revs: dict[int, list[dict[str, Any]]] = {}
    for it in items:
        revs.setdefault(int(it["revolution"]), []).append(it)
    t0 = time.monotonic()
    for k, rev in enumerate(sorted(revs)):
        if rate is not None:
            time.sleep(max(0.0, t0 + (k + 1) * azimuths / rate - time.monotonic()))
        now = time.monotonic()
        report.last_pair_at[rev] = now
        body = json.dumps({"frames": revs[rev]}, separators=(",", ":")).encode()
        poster.batches.put((body, now, [rev]))
        if poster.error is not None:
            raise poster.error
    poster.batches.put(None)
    poster.join()
    if poster.error is not None:
        raise poster.error
    report.pairs = len(items)
    report.seconds = time.monotonic() - t0
    return report


def _open_stream(client: Client, campaign_id: str, spec: dict[str, Any], label: str) -> str:
    _, opened = client.json(
        "POST", f"/api/v1/campaigns/{campaign_id}/streams", {**spec, "label": label, "frames": []}
    )
    return str(opened["id"])


def _watched(
    stack: Stack, client: Client, campaign_id: str, spec: dict[str, Any], label: str, run: Any
) -> tuple[StreamReport, np.ndarray[Any, Any], Poller, float]:
    """Open a stream session ``label``, ``run(session_id)`` it while a poller reads its live
    view; the report, each revolution's latency (its last pair to its fit first served), the
    poller, and the machine's busy CPU seconds during the run."""
    sid = _open_stream(client, campaign_id, spec, label)
    poller = Poller(stack, sid)
    poller.start()
    busy0 = _busy_s()
    report: StreamReport = run(sid)
    busy = _busy_s() - busy0
    deadline = time.monotonic() + 30
    while len(poller.seen) < REVOLUTIONS and time.monotonic() < deadline:
        time.sleep(0.05)
    poller.stop.set()
    poller.join()
    lat = np.array([poller.seen[r] - report.last_pair_at[r] for r in sorted(poller.seen)])
    return report, lat, poller, busy


def _print_latency(lat: np.ndarray[Any, Any], report: StreamReport, what: str) -> None:
    posted = np.array(list(report.posted_after_s.values()))
    print(
        f"  latency, {what} to its fit served ({len(lat)} of {REVOLUTIONS} revolutions): median "
        f"{np.median(lat):.3f} s, p95 {np.percentile(lat, 95):.3f} s, max {lat.max():.3f} s (target "
        f"{TARGET_LATENCY_S:.0f} s); of which posted (accepted) after median {np.median(posted):.3f} s",
        flush=True,
    )


class Poller(threading.Thread):
    """Reads the live view as a browser would, noting when each revolution is first served."""

    def __init__(self, stack: Stack, session_id: str) -> None:
        super().__init__(daemon=True)
        self.stack, self.session_id = stack, session_id
        self.seen: dict[int, float] = {}
        self.polls = self.not_modified = 0
        self.stop = threading.Event()

    def run(self) -> None:
        cursor, tag = 0, ""
        with httpx.Client(base_url=self.stack.base_url, timeout=30.0) as c:
            while not self.stop.is_set():
                headers = {**self.stack.auth, **({"If-None-Match": tag} if tag else {})}
                r = c.get(
                    f"/api/v1/sessions/{self.session_id}/live", params={"since": cursor}, headers=headers
                )
                now = time.monotonic()
                self.polls += 1
                if r.status_code == 304:
                    self.not_modified += 1
                elif r.status_code == 200:
                    view = r.json()
                    tag, cursor = r.headers.get("ETag", ""), view["cursor"]
                    for rev in view["revolutions"]:
                        self.seen.setdefault(rev["revolution"], now)
                time.sleep(POLL_S)


def main() -> None:

    with tempfile.TemporaryDirectory() as tmp, postgres_database() as pg, private_redis(Path(tmp)) as redis:
        home = Path(tmp) / "home"
        home.mkdir()
        t0 = time.perf_counter()
        rig = _campaign(Path(tmp) / "campaign")
        print(f"{PRESET} preset: reference rendered in {time.perf_counter() - t0:.1f} s", flush=True)
        stack = Stack(home, platform_env(home, database_url=pg, broker_url=redis)).start(concurrency=1)
        try:
            with stack.client() as c:
                r = c.post(
                    "/api/v1/campaigns",
                    content=zip_rendered(Path(tmp) / "campaign"),
                    headers={"Content-Type": "application/zip", **stack.auth},
                )
                assert r.status_code == 201, r.text
                created = r.json()
            stack.wait_jobs([s["job_id"] for s in created["sessions"]])
            client = Client(stack.base_url, stack.token, backoff_s=0.2)
            _, stage1 = client.call("GET", f"/api/v1/campaigns/{created['id']}/stage1")
            synthetic = Synthetic.parse(
                f"preset={PRESET},seed=0,state={STATE},revolutions={REVOLUTIONS},distinct=1"
            )
            base, items = _baseline(stage1, synthetic)
            print(
                f"baseline: stage 1 alone, frames in memory, {WORKERS} processes: {base:.1f} pairs/s",
                flush=True,
            )
            spec = session_of(rig, rig.state(STATE)).to_dict()
            label = str(spec["label"])
            n_az = synthetic.azimuths_per_rev
            report, lat, poller, _ = _watched(
                stack,
                client,
                created["id"],
                spec,
                label,
                lambda sid: stream(
                    synthetic.pairs(), client, sid, created["id"], synthetic=synthetic, workers=WORKERS
                ),
            )
            stack.wait_jobs([report.closed_job or ""])
            print(
                f"stream: {report.pairs} pairs in {report.seconds:.2f} s: {report.rate:.1f} pairs/s sustained "
                f"({report.rate / base:.2f} of the baseline; target {TARGET_RATE:.0f}), {report.batches} batches, "
                f"{report.resent} resent, {report.failed} not measurable",
                flush=True,
            )
            _print_latency(lat, report, "a revolution's last pair measured")
            print(f"  polls: {poller.polls}, {poller.not_modified} answered 304 Not Modified", flush=True)
            # The server's side alone: stage 1 done on another machine (at a rig, next to the
            # cameras), its items replayed from the baseline, at the rig's rate then flat out.
            cores = os.cpu_count() or 1
            for name, rate in (("at the rig's rate", TARGET_RATE), ("flat out", None)):
                rep, lat, _, busy = _watched(
                    stack,
                    client,
                    created["id"],
                    spec,
                    f"{label}-replay-{'rig' if rate else 'max'}",
                    lambda sid, rate=rate: _replay(client, sid, items, rate, n_az),
                )
                _, job = client.call("POST", f"/api/v1/sessions/{rep.session_id}/close")
                stack.wait_jobs([job["job_id"]])
                ms = busy * 1e3 / rep.pairs
                print(
                    f"server alone, stage 1's items posted {name}: {rep.pairs} pairs in {rep.seconds:.2f} s, "
                    f"{rep.rate:.1f} pairs/s accepted (target {TARGET_RATE:.0f}); machine CPU {ms:.1f} ms a "
                    f"pair (API, worker, PostgreSQL, Redis, this replay and poller), that is "
                    f"{cores * 1e3 / ms:.0f} pairs/s on {cores} cores",
                    flush=True,
                )
                _print_latency(lat, rep, "a revolution's batch sent")
            print(f"load {load()}", flush=True)
        finally:
            stack.stop()


if __name__ == "__main__":
    main()
