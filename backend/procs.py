"""Child processes that never outlive their parent, and a stop that is over within seconds.

Shared by ``flapscope worker`` (which supervises its Celery worker) and ``make demo`` (which
supervises the worker and the API).
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable

STOP_SIGNALS = (signal.SIGTERM, signal.SIGINT, signal.SIGHUP)
_PR_SET_PDEATHSIG = 1


def die_with_parent(sig: int = signal.SIGTERM) -> Callable[[], None] | None:
    """A ``preexec_fn`` that has the kernel send ``sig`` to the child when its parent dies (Linux;
    elsewhere nothing), so that a parent killed outright leaves no orphan behind."""
    if not sys.platform.startswith("linux"):
        return None
    libc_name = ctypes.util.find_library("c")
    if libc_name is None:
        return None
    libc = ctypes.CDLL(libc_name, use_errno=True)

    def set_pdeathsig() -> None:
        libc.prctl(_PR_SET_PDEATHSIG, sig, 0, 0, 0)

    return set_pdeathsig


def stop_group(proc: subprocess.Popen[bytes], *, first: int, grace_s: float, then: int | None = None) -> int:
    """Stop ``proc`` and its process group: ``first`` signal, ``grace_s`` to go by itself, then
    ``then`` (if given) and 2 s more, then SIGKILL to the whole group. Returns its exit code."""
    steps: list[tuple[int, float]] = [(first, grace_s)]
    if then is not None:
        steps.append((then, 2.0))
    for sig, wait_s in steps:
        if proc.poll() is not None:
            break
        with contextlib.suppress(ProcessLookupError):
            proc.send_signal(sig)
        deadline = time.monotonic() + wait_s
        while proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(proc.pid, signal.SIGKILL)  # its pool children too, whatever became of it
    return proc.wait()
