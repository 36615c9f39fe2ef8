"""Faults injected for real, on services the test owns: a private redis-server (stopped and
started again without persistence), a TCP proxy in front of the shared PostgreSQL that the test
makes refuse connections, and the worker's processes found from /proc to be killed."""

from __future__ import annotations

import contextlib
import select
import signal
import socket
import subprocess
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import redis as redis_py

from support.stack import Stack, descendants, free_port


@dataclass
class PrivateRedis:
    """A redis-server of the test's own, on a free port, keeping nothing on disk."""

    folder: Path
    port: int = field(default_factory=free_port)
    proc: subprocess.Popen[bytes] | None = None

    @property
    def url(self) -> str:
        return f"redis://127.0.0.1:{self.port}/0"

    def start(self) -> PrivateRedis:
        self.folder.mkdir(parents=True, exist_ok=True)
        with (self.folder / "redis.log").open("ab") as log:  # the server keeps its own descriptor
            self.proc = subprocess.Popen(
                [
                    "redis-server",
                    "--port",
                    str(self.port),
                    "--bind",
                    "127.0.0.1",
                    "--save",
                    "",
                    "--appendonly",
                    "no",
                    "--dir",
                    str(self.folder),
                ],
                stdout=log,
                stderr=subprocess.STDOUT,
            )
        deadline = time.monotonic() + 10.0
        while True:
            try:
                redis_py.Redis(port=self.port, socket_connect_timeout=0.5).ping()
                return self
            except redis_py.ConnectionError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.05)

    def stop(self) -> None:
        """Stop it as an outage does: whatever it held is gone (no persistence)."""
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGKILL)
            self.proc.wait()
        self.proc = None


class PgProxy:
    """A TCP proxy to PostgreSQL that the test can make refuse every connection for a while:
    the listening socket closed (new connections refused) and every open one cut."""

    def __init__(self, upstream: tuple[str, int] = ("127.0.0.1", 5432)) -> None:
        self.upstream = upstream
        self.port = free_port()
        self._lock = threading.Lock()
        self._pairs: list[tuple[socket.socket, socket.socket]] = []
        self._listener: socket.socket | None = None
        self._stop = threading.Event()
        self._accepting = threading.Event()
        self._thread = threading.Thread(target=self._serve, daemon=True)

    def url(self, database: str) -> str:
        return f"postgresql+psycopg://postgres@127.0.0.1:{self.port}/{database}"

    def start(self) -> PgProxy:
        self._open()
        self._thread.start()
        return self

    def _open(self) -> None:
        s = socket.socket()
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        s.bind(("127.0.0.1", self.port))
        s.listen(64)
        s.settimeout(0.2)
        self._listener = s
        self._accepting.set()

    def refuse(self) -> None:
        """From now on every connection is refused, and those open are cut."""
        self._accepting.clear()
        with self._lock:
            if self._listener is not None:
                self._listener.close()
                self._listener = None
            for a, b in self._pairs:
                for sock in (a, b):
                    with contextlib.suppress(OSError):
                        sock.shutdown(socket.SHUT_RDWR)
                    sock.close()
            self._pairs.clear()

    def accept_again(self) -> None:
        with self._lock:
            self._open()

    def close(self) -> None:
        self._stop.set()
        self.refuse()

    def _serve(self) -> None:
        while not self._stop.is_set():
            if not self._accepting.wait(0.2):
                continue
            with self._lock:
                listener = self._listener
            if listener is None:
                continue
            try:
                client, _ = listener.accept()
            except (TimeoutError, OSError):
                continue
            try:
                server = socket.create_connection(self.upstream, timeout=5)
            except OSError:
                client.close()
                continue
            with self._lock:
                self._pairs.append((client, server))
            threading.Thread(target=self._pump, args=(client, server), daemon=True).start()

    def _pump(self, a: socket.socket, b: socket.socket) -> None:
        try:
            while True:
                ready, _, _ = select.select([a, b], [], [], 0.5)
                for src in ready:
                    data = src.recv(65536)
                    if not data:
                        return
                    (b if src is a else a).sendall(data)
        except (OSError, ValueError):
            return
        finally:
            for sock in (a, b):
                with contextlib.suppress(OSError):
                    sock.close()
            with self._lock:
                if (a, b) in self._pairs:
                    self._pairs.remove((a, b))


def celery_main(supervisor_pid: int) -> int:
    """The Celery worker's main process under `flapscope worker` (its only direct child)."""
    for pid in sorted(descendants(supervisor_pid)):
        if Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[1] == str(supervisor_pid):
            return pid
    raise LookupError(f"no Celery worker under {supervisor_pid}")


def pool_children(main_pid: int) -> list[int]:
    """The Celery main process's pool processes."""
    return sorted(
        pid
        for pid in descendants(main_pid)
        if Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[1] == str(main_pid)
    )


# Short timeouts, so that a fault is recovered in seconds rather than a minute: a job not heard
# from for 8 s is taken for lost, the sweep runs every 2 s; 30 retries 1, 2, 4, 4 ... s apart
# span any outage the tests make; chunks of 6 frames keep several tasks in flight.
FAST = {
    "stalled_job_after_s": "8",
    "job_heartbeat_s": "2",
    "reconcile_every_s": "2",
    "visibility_timeout_s": "60",
    "task_retry_backoff_max_s": "4",
    "task_max_retries": "30",
    "chunk_frames": "6",
    "dependency_timeout_s": "1",
}


def wait_until(
    what: str, ready: Callable[[], bool], timeout_s: float, tails: Callable[[], str] = lambda: ""
) -> float:
    """Poll ``ready()`` until it is true; the seconds it took. AssertionError after ``timeout_s``."""
    t0 = time.monotonic()
    while not ready():
        if time.monotonic() - t0 > timeout_s:
            raise AssertionError(f"{what}: not within {timeout_s:.0f} s\n{tails()}")
        time.sleep(0.25)
    return time.monotonic() - t0


def assert_like_flapscope_process(
    stack: Stack, created: dict[str, Any], processed: Path, database_url: str
) -> None:
    """Every session's flap.csv byte for byte the one `flapscope process` wrote, and no row of any
    session's flap table, stage-1 results or fits twice."""
    from sqlalchemy import create_engine, text

    with stack.client() as c:
        for s in created["sessions"]:
            r = c.get(f"/api/v1/sessions/{s['id']}/flap.csv")
            assert r.status_code == 200, r.text
            assert r.content == (processed / s["label"] / "flap.csv").read_bytes(), s["label"]
    engine = create_engine(database_url)
    try:
        with engine.connect() as conn:
            doubled = conn.execute(
                text(
                    "SELECT session_id, azimuth_index, marker_id, count(*) FROM flap_rows "
                    "GROUP BY session_id, azimuth_index, marker_id HAVING count(*) > 1"
                )
            ).all()
            assert doubled == [], doubled
            for s in created["sessions"]:
                rows = conn.execute(
                    text("SELECT count(*) FROM flap_rows WHERE session_id = :s"), {"s": s["id"]}
                ).scalar_one()
                want = len((processed / s["label"] / "flap.csv").read_text().splitlines()) - 1
                assert rows == want, (s["label"], rows, want)
                points = conn.execute(
                    text("SELECT count(*) FROM frame_points WHERE session_id = :s"), {"s": s["id"]}
                ).scalar_one()
                frames = conn.execute(
                    text("SELECT count(*) FROM frames WHERE session_id = :s AND status = 'measured'"),
                    {"s": s["id"]},
                ).scalar_one()
                assert points == frames, (s["label"], points, frames)
    finally:
        engine.dispose()
