"""``make demo``: the whole platform on this machine, with nothing installed but Python.

Applies the migrations to the SQLite default, renders the ``small`` synthetic campaign
(once; kept under var/demo), starts a Celery worker (filesystem broker) and the API
(uvicorn) as child processes, uploads the campaign through the API with a token made for
the demo, prints the processing as it goes and the dashboard's address, and runs until
Ctrl-C (or SIGTERM, SIGHUP), which stops both children within 10 s. A child that dies is
started again; a demo killed outright takes its children with it.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import os
import signal
import socket
import subprocess
import sys
import time
import zipfile
from pathlib import Path
from typing import Any

import httpx

from backend import tokens
from backend.db import Database
from backend.migrate import upgrade
from backend.procs import STOP_SIGNALS, die_with_parent, stop_group
from backend.settings import Settings
from backend.states import CalibrationStatus, JobStatus, SessionStatus


def say(message: str) -> None:
    print(f"[demo] {message}", flush=True)


def zip_campaign(root: Path) -> bytes:
    """The campaign folder as a zip, without the synthetic rig's truth/ (not part of the spec)."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_STORED) as zf:  # PNGs do not compress further
        for p in sorted(root.rglob("*")):
            rel = p.relative_to(root).as_posix()
            if p.is_file() and not rel.startswith("truth/"):
                zf.write(p, rel)
    return buf.getvalue()


def render_campaign(folder: Path, revolutions: int | None) -> None:
    from flapscope.synth.campaign import write_campaign

    if (folder / "campaign.json").is_file():
        say(f"synthetic campaign already rendered in {folder}")
        return
    say(f"rendering the 'small' synthetic campaign into {folder} (once; takes a minute)")
    partial = folder.with_name(folder.name + ".partial")
    if partial.exists():
        import shutil

        shutil.rmtree(partial)
    write_campaign(partial, preset="small", revolutions=revolutions, seed=0, workers=None, progress=True)
    partial.rename(folder)


def port_free(host: str, port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((host, port))
        except OSError:
            return False
    return True


class Children:
    """The worker and API processes: started again if one dies, stopped together within 10 s
    (politely first), and never left behind: each dies with the demo even if it is killed."""

    MAX_RESTARTS = 5

    def __init__(self) -> None:
        self.procs: list[tuple[str, subprocess.Popen[bytes], Path]] = []
        self.launch: dict[str, tuple[list[str], dict[str, str]]] = {}
        self.restarts: dict[str, int] = {}

    def start(self, name: str, argv: list[str], env: dict[str, str], log: Path) -> subprocess.Popen[bytes]:
        with log.open("ab") as fh:  # the child keeps its own copy of the descriptor
            proc = subprocess.Popen(
                argv,
                env=env,
                stdout=fh,
                stderr=subprocess.STDOUT,
                start_new_session=True,  # Ctrl-C reaches the demo, which stops them in order
                preexec_fn=die_with_parent(signal.SIGTERM),
            )
        self.procs = [p for p in self.procs if p[0] != name] + [(name, proc, log)]
        self.launch[name] = (argv, env)
        say(f"{name} started (pid {proc.pid}, log {log})")
        return proc

    def check(self) -> None:
        """Start again a child that died (at most MAX_RESTARTS times each, then give up)."""
        for name, proc, log in list(self.procs):
            if proc.poll() is None:
                continue
            tail = log.read_text(errors="replace").splitlines()[-15:]
            n = self.restarts.get(name, 0)
            if n >= self.MAX_RESTARTS:
                raise RuntimeError(
                    f"the {name} stopped (exit {proc.returncode}) {n + 1} times; its log ends:\n"
                    + "\n".join(tail)
                )
            self.restarts[name] = n + 1
            say(f"the {name} stopped (exit {proc.returncode}); starting it again")
            argv, env = self.launch[name]
            self.start(name, argv, env, log)

    def stop(self) -> None:
        # A second signal while stopping must not leave the children behind.
        for sig in STOP_SIGNALS:
            signal.signal(sig, signal.SIG_IGN)
        for name, proc, _log in reversed(self.procs):
            if proc.poll() is None:
                say(f"stopping the {name} (pid {proc.pid})")
                with contextlib.suppress(ProcessLookupError):
                    proc.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + 9.0  # each stops itself within 8 s; then nothing is left
        for _name, proc, _log in self.procs:
            with contextlib.suppress(subprocess.TimeoutExpired):
                proc.wait(timeout=max(0.1, deadline - time.monotonic()))
            stop_group(proc, first=signal.SIGKILL, grace_s=0.0)


def wait_healthy(client: httpx.Client, children: Children, timeout_s: float = 60.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        children.check()
        try:
            if client.get("/api/v1/health").status_code == 200:
                return
        except httpx.TransportError:
            pass
        time.sleep(0.3)
    raise RuntimeError("the API did not answer within a minute")


def follow(client: httpx.Client, children: Children, campaign_id: str) -> dict[str, Any]:
    """Print each session's job as it changes until none is queued or running."""
    last: dict[str, str] = {}
    while True:
        children.check()
        campaign = client.get(f"/api/v1/campaigns/{campaign_id}").json()
        cal = campaign["calibration"]
        line = f"calibration: {cal['status']}"
        if last.get("calibration") != line:
            say(line + (f" ({cal['error']})" if cal.get("error") else ""))
            last["calibration"] = line
        busy = cal["status"] == CalibrationStatus.PENDING
        for s in campaign["sessions"]:
            job = s["job"] or {}
            status = job.get("status", "?")
            busy = busy or status in (JobStatus.QUEUED, JobStatus.RUNNING)
            stage = job.get("stage_label", job.get("stage", ""))
            line = f"{s['label']:<28} {status:<9} {stage:<30} {100 * job.get('progress', 0.0):5.1f} %"
            if last.get(s["id"]) != line:
                # A running job's error says what it waits for (a reference session not uploaded).
                note = "error" if status == JobStatus.FAILED else "waiting"
                say(line + (f"  {note}: {job['error']}" if job.get("error") else ""))
                last[s["id"]] = line
        if not busy:
            return dict(campaign)
        time.sleep(1.0)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m backend.demo", description=__doc__)
    parser.add_argument("--host", default="127.0.0.1")
    parser.add_argument("--port", type=int, default=8000)
    parser.add_argument(
        "--revolutions", type=int, default=None, help="revolutions a session (preset's default)"
    )
    parser.add_argument("--concurrency", type=int, default=0, help="worker processes (default: one per core)")
    parser.add_argument(
        "--no-wait", action="store_true", help="stop once processing is done (no Ctrl-C wait)"
    )
    args = parser.parse_args(argv)

    def on_signal(_signum: int, _frame: Any) -> None:
        raise KeyboardInterrupt

    # SIGTERM (make's, a service manager's) and SIGHUP (the terminal gone) stop it as Ctrl-C does.
    for sig in STOP_SIGNALS:
        signal.signal(sig, on_signal)
    try:
        return _run(args)
    except KeyboardInterrupt:
        say("stopped")
        return 0


def _run(args: argparse.Namespace) -> int:
    home = Path(os.environ.get("FLAPSCOPE_HOME", ".")).resolve()
    env = {**os.environ, "FLAPSCOPE_HOME": str(home)}
    settings = Settings(home=home)
    demo_dir = settings.var_dir / "demo"
    demo_dir.mkdir(parents=True, exist_ok=True)
    if not port_free(args.host, args.port):
        say(f"port {args.port} on {args.host} is taken; stop what runs there or pass --port")
        return 1

    say(f"database {settings.resolved_database_url}: applying migrations")
    upgrade(settings.resolved_database_url)
    render_campaign(demo_dir / "campaign-small", args.revolutions)
    database = Database.from_url(settings.resolved_database_url)
    with database.transaction() as db:
        token = tokens.create(db, f"demo-{time.strftime('%Y%m%d-%H%M%S')}")
    database.dispose()

    children = Children()
    python = sys.executable

    try:
        worker = [python, "-m", "flapscope.cli", "worker", "--loglevel", "info"]
        if args.concurrency:
            worker += ["--concurrency", str(args.concurrency)]
        children.start("worker", worker, env, demo_dir / "worker.log")
        children.start(
            "API",
            [
                python,
                "-m",
                "flapscope.cli",
                "serve",
                "--host",
                args.host,
                "--port",
                str(args.port),
                "--no-migrate",
            ],
            env,
            demo_dir / "api.log",
        )
        base = f"http://{args.host}:{args.port}"
        with httpx.Client(base_url=base, timeout=600.0) as client:
            wait_healthy(client, children)
            data = zip_campaign(demo_dir / "campaign-small")
            say(f"uploading the campaign ({len(data) / 1e6:.0f} MB) to {base}/api/v1/campaigns")
            r = client.post(
                "/api/v1/campaigns",
                files={"file": ("campaign-small.zip", data, "application/zip")},
                headers={"Authorization": f"Bearer {token}"},
            )
            if r.status_code != 201:
                say(f"upload refused: {r.status_code} {r.text}")
                return 1
            created = r.json()
            say(f"campaign {created['name']!r} is {created['id']} with {len(created['sessions'])} sessions")
            t0 = time.monotonic()
            campaign = follow(client, children, created["id"])
            failed = [s["label"] for s in campaign["sessions"] if s["status"] != SessionStatus.SUCCEEDED]
            say(
                f"processing finished in {time.monotonic() - t0:.0f} s"
                + (f"; failed: {failed}" if failed else "")
            )
        say(f"dashboard: {base}/   campaign: {base}/campaigns/{created['id']}   API docs: {base}/docs")
        if args.no_wait:
            return 1 if failed else 0
        say("running; press Ctrl-C to stop")
        while True:
            children.check()
            time.sleep(1.0)
    except KeyboardInterrupt:
        print(flush=True)
        say("stopping")
        return 0
    except RuntimeError as exc:
        say(str(exc))
        return 1
    finally:
        children.stop()
        say("stopped")


if __name__ == "__main__":
    sys.exit(main())
