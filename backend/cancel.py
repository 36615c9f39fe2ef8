"""Work of a request given up when its client leaves or the server stops.

A long check (decoding every image pair of an upload) runs in a thread; it calls
:meth:`CancelToken.check` between pieces of work, which raises :class:`Cancelled` once the
client has disconnected (:func:`watch_disconnect`) or the process is stopping (``STOPPING``,
set by ``flapscope serve`` on SIGTERM or SIGHUP), so that neither ties the API up.
"""

from __future__ import annotations

import asyncio
import contextlib
import threading
from collections.abc import AsyncIterator
from dataclasses import dataclass, field

from starlette.requests import Request

STOPPING = threading.Event()


class Cancelled(Exception):
    """The client left, or the server is stopping: the work was given up."""


@dataclass
class CancelToken:
    event: threading.Event = field(default_factory=threading.Event)

    @property
    def cancelled(self) -> bool:
        return self.event.is_set() or STOPPING.is_set()

    def check(self) -> None:
        if self.cancelled:
            raise Cancelled("the client left or the server is stopping")


NEVER = CancelToken()  # for callers with no client to lose (tests, the worker)


@contextlib.asynccontextmanager
async def watch_disconnect(request: Request, *, every_s: float = 0.25) -> AsyncIterator[CancelToken]:
    """A token cancelled once the client of ``request`` disconnects (its body already read)."""
    token = CancelToken()

    async def watch() -> None:
        while not token.event.is_set():
            if await request.is_disconnected():
                token.event.set()
                return
            await asyncio.sleep(every_s)

    task = asyncio.create_task(watch())
    try:
        yield token
    finally:
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task
