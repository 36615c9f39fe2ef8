"""A running platform for integration tests: the API (uvicorn) and a Celery worker as real
subprocesses, on the settings given in their environment, each logging to a file that is
kept (and quoted in failures)."""

from __future__ import annotations

import contextlib
import os
import secrets
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def platform_env(home: Path, **settings: str) -> dict[str, str]:
    """This process's environment without any FLAPSCOPE_* of its own, plus ``settings``."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("FLAPSCOPE_")}
    env["FLAPSCOPE_HOME"] = str(home)
    env["FLAPSCOPE_QUEUE"] = f"flapscope-test-{secrets.token_hex(4)}"
    env["FLAPSCOPE_BROKER_POLLING_INTERVAL_S"] = "0.1"
    env.update({f"FLAPSCOPE_{k.upper()}": v for k, v in settings.items()})
    return env


def flapscope(env: dict[str, str], *args: str, timeout: float = 120.0) -> str:
    r = subprocess.run(
        [sys.executable, "-m", "flapscope.cli", *args],
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout,
    )
    if r.returncode != 0:
        raise RuntimeError(f"flapscope {' '.join(args)} failed ({r.returncode}):\n{r.stderr}")
    return r.stdout


@dataclass
class Stack:
    home: Path
    env: dict[str, str]
    base_url: str = ""
    token: str = ""
    procs: dict[str, subprocess.Popen[bytes]] = field(default_factory=dict)

    def log(self, name: str) -> Path:
        return self.home / f"{name}.log"

    def tails(self, lines: int = 40) -> str:
        out = []
        for name in self.procs:
            text = self.log(name).read_text(errors="replace").splitlines()[-lines:]
            out.append(f"--- {name} log ({self.log(name)}) ---\n" + "\n".join(text))
        return "\n".join(out)

    def _spawn(self, name: str, *args: str) -> None:
        with self.log(name).open("wb") as fh:  # the child keeps its own copy of the descriptor
            self.procs[name] = subprocess.Popen(
                [sys.executable, "-m", "flapscope.cli", *args],
                env=self.env,
                stdout=fh,
                stderr=subprocess.STDOUT,
                start_new_session=True,
            )

    def start(self, *, concurrency: int = 2, worker: bool = True, api_log_level: str = "warning") -> Stack:
        self.home.mkdir(parents=True, exist_ok=True)
        self.token = flapscope(self.env, "token", "create", "integration-tests").strip()  # also migrates
        port = free_port()
        self.base_url = f"http://127.0.0.1:{port}"
        if worker:
            self._spawn("worker", "worker", "--concurrency", str(concurrency), "--loglevel", "info")
        else:
            Path(self.home, "var", "broker", "queue").mkdir(parents=True, exist_ok=True)
        self._spawn("api", "serve", "--port", str(port), "--no-migrate", "--log-level", api_log_level)
        deadline = time.monotonic() + 60.0
        api_up, worker_up = False, not worker
        while time.monotonic() < deadline and not (api_up and worker_up):
            self.check_alive()
            with contextlib.suppress(httpx.TransportError):
                api_up = api_up or httpx.get(f"{self.base_url}/api/v1/health", timeout=2.0).status_code == 200
            worker_up = worker_up or "ready." in self.log("worker").read_text(errors="replace")
            time.sleep(0.2)
        if not (api_up and worker_up):
            raise RuntimeError(f"the stack did not start within a minute\n{self.tails()}")
        return self

    def check_alive(self) -> None:
        for name, proc in self.procs.items():
            if proc.poll() is not None:
                raise RuntimeError(f"the {name} exited ({proc.returncode})\n{self.tails()}")

    def stop(self) -> None:
        for proc in self.procs.values():
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
        for proc in self.procs.values():
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()

    @property
    def auth(self) -> dict[str, str]:
        return {"Authorization": f"Bearer {self.token}"}

    def client(self) -> httpx.Client:
        return httpx.Client(base_url=self.base_url, timeout=300.0)

    def wait_jobs(self, job_ids: list[str], *, timeout_s: float = 600.0) -> list[dict[str, Any]]:
        """Each job once it has finished; AssertionError with the logs if one fails or time runs out."""
        deadline = time.monotonic() + timeout_s
        with self.client() as c:
            while True:
                self.check_alive()
                jobs = [c.get(f"/api/v1/jobs/{j}").json() for j in job_ids]
                failed = [j for j in jobs if j["status"] == "failed"]
                if failed:
                    raise AssertionError(f"job(s) failed: {failed}\n{self.tails()}")
                if all(j["status"] == "succeeded" for j in jobs):
                    return jobs
                if time.monotonic() > deadline:
                    raise AssertionError(
                        f"jobs still running after {timeout_s:.0f} s: {jobs}\n{self.tails()}"
                    )
                time.sleep(0.5)


def descendants(pid: int) -> set[int]:
    """Every process below ``pid`` (children, theirs, ...), from /proc."""
    children: dict[int, list[int]] = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        children.setdefault(int(fields[1]), []).append(int(stat.parent.name))
    found: set[int] = set()
    todo = [pid]
    while todo:
        for child in children.get(todo.pop(), []):
            if child not in found:
                found.add(child)
                todo.append(child)
    return found


def alive(pid: int) -> bool:
    """Whether ``pid`` is a running process (a zombie, dead but not reaped, is not)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"
