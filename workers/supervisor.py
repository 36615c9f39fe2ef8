"""``flapscope worker``: a Celery worker, kept running, and the sweep that loses nothing.

The command is a small supervisor. It runs the Celery worker as a child process (in a process
group of its own, with its pool processes) and

- starts it again when it dies unexpectedly (a broker restart can end a Celery worker with an
  "Unrecoverable error"; a kill -9), after 1, 2, 4 ... 30 s;
- every ``FLAPSCOPE_RECONCILE_EVERY_S`` sweeps for stalled jobs
  (:func:`backend.services.reconcile.sweep`): what the database says is in flight, no worker
  has been heard from on, and the broker holds no message of, is sent again;
- on SIGTERM, SIGINT or SIGHUP stops the worker within 10 s: a warm shutdown first (running
  tasks get ``FLAPSCOPE_WORKER_STOP_GRACE_S`` to finish), then a cold one (their messages go
  back to the broker: tasks are acknowledged late), then SIGKILL to what is left of its group.
"""

from __future__ import annotations

import logging
import signal
import subprocess
import sys
import threading
import time
from types import FrameType

from backend.procs import STOP_SIGNALS, die_with_parent, stop_group
from backend.settings import Settings

log = logging.getLogger("workers.supervisor")

MAX_BACKOFF_S = 30.0
STEADY_S = 60.0  # a worker that ran this long before dying is restarted at once


def _say(message: str) -> None:
    print(f"[flapscope worker] {message}", file=sys.stderr, flush=True)


class Sweeper(threading.Thread):
    """Sweeps for stalled jobs every ``reconcile_every_s`` until stopped."""

    def __init__(self, settings: Settings) -> None:
        super().__init__(name="sweeper", daemon=True)
        self.settings = settings
        self.stopped = threading.Event()

    def run(self) -> None:
        from backend.db import Database, TaskMessage
        from backend.services.jobs import Context
        from backend.services.reconcile import sweep
        from backend.storage import Storage
        from workers.broker_state import held_job_ids
        from workers.celery_app import send

        s = self.settings

        def sender(message: TaskMessage) -> None:
            send(s, message)

        ctx = Context(Database.from_url(s.resolved_database_url, sender), Storage(s.resolved_storage_url), s)
        while not self.stopped.wait(s.reconcile_every_s):
            try:
                held = held_job_ids(s, recent_s=s.stalled_job_after_s)
                sent = sweep(ctx, held)
                if sent:
                    _say(f"sent again the work of {len(sent)} stalled job(s): {', '.join(sent)}")
            except Exception as exc:  # the database or the broker away: next time
                _say(f"sweep skipped: {type(exc).__name__}: {exc}")
        ctx.database.dispose()


class Supervisor:
    def __init__(self, argv: list[str], settings: Settings, *, restart: bool = True) -> None:
        self.argv = argv
        self.settings = settings
        self.restart = restart
        self.stop_signal: int | None = None
        self.child: subprocess.Popen[bytes] | None = None

    def _on_signal(self, signum: int, _frame: FrameType | None) -> None:
        self.stop_signal = signum

    def _start(self) -> subprocess.Popen[bytes]:
        proc = subprocess.Popen(
            [sys.executable, "-m", "workers.child", *self.argv],
            start_new_session=True,  # its own group: stopped as one, with its pool processes
            preexec_fn=die_with_parent(signal.SIGTERM),
        )
        _say(f"celery worker started (pid {proc.pid})")
        return proc

    def run(self) -> int:
        for sig in STOP_SIGNALS:
            signal.signal(sig, self._on_signal)
        sweeper = Sweeper(self.settings)
        sweeper.start()
        backoff = 1.0
        started = time.monotonic()
        self.child = self._start()
        code = 0
        try:
            while self.stop_signal is None:
                try:
                    code = self.child.wait(timeout=0.2)
                except subprocess.TimeoutExpired:
                    continue
                if self.stop_signal is not None:
                    break
                if not self.restart:
                    _say(f"celery worker exited ({code}); not restarted (--no-restart)")
                    return code
                ran = time.monotonic() - started
                backoff = 1.0 if ran > STEADY_S else min(backoff * 2, MAX_BACKOFF_S)
                _say(f"celery worker exited ({code}) after {ran:.0f} s; starting it again in {backoff:.0f} s")
                deadline = time.monotonic() + backoff
                while self.stop_signal is None and time.monotonic() < deadline:
                    time.sleep(0.1)
                if self.stop_signal is not None:
                    break
                started = time.monotonic()
                self.child = self._start()
            name = signal.Signals(self.stop_signal).name if self.stop_signal else "exit"
            _say(f"{name}: stopping the celery worker")
            return 0
        finally:
            sweeper.stopped.set()
            if self.child is not None and self.child.poll() is None:
                stop_group(
                    self.child,
                    first=signal.SIGTERM,
                    grace_s=self.settings.worker_stop_grace_s,
                    then=signal.SIGQUIT,
                )
            elif self.child is not None:
                stop_group(self.child, first=signal.SIGKILL, grace_s=0.0)
            _say("stopped")
