"""Reads under load: identical GETs share one answer while it is being made, and every answer
carries an ETag that a client may send back (If-None-Match) for a bodiless 304.

Many readers polling the same campaign or session (a wall of dashboards, a data system's
threads) ask the same question again and again. Each GET of the API's JSON and CSV routes is
keyed by its path, query, ``Authorization`` and ``Accept``; while one request of a key is
being answered (the *leader*), the others of that key that arrive wait for its answer instead
of reading the database again. A waiter never gets an answer older than its own arrival by
more than the leader's run, and never one made before a write that this process finished
before it arrived: every write request that ends moves a generation on, and a GET joins only
a leader of the current generation (so a client's POST then GET reads its own write). Writes
made by workers are seen as soon as a leader starts after them, as they would be without
sharing.

An answer larger than ``max_bytes`` (an export, a frame's image) is not shared: the leader
streams it as it comes, and its waiters ask again on their own. Nothing is kept once the
leader's answer is sent: this is not a cache of stale results.

ETags: the route's own when it sets one, else a hash of the body (a weak validator, as the
bytes of a CSV or JSON answer are a pure function of what is stored). Answers of these routes
say ``Cache-Control: no-cache``: a browser may keep them but asks again (a 304 when nothing
changed), so the dashboard polls for the price of the headers.
"""

from __future__ import annotations

import asyncio
import hashlib
import re
from dataclasses import dataclass, field

from starlette.types import ASGIApp, Message, Receive, Scope, Send

#: The GET routes whose answers are shared and tagged: the API's JSON and CSV reads and the
#: dashboard's pages. Not the zips of exports nor the frames' images (large, and streamed).
SHARED = re.compile(
    r"^/api/v1/(campaigns|sessions|jobs)(/[^/]+(/[A-Za-z0-9_.]+)?)?$"
    r"|^/api/v1/health$"
    r"|^/(campaigns|sessions)/[^/]+$|^/$|^/compare$"
)
NOT_SHARED = re.compile(r"\.zip$|/frames/|/images?/")
_KEY_HEADERS = (b"authorization", b"accept", b"accept-encoding")
_WRITE_METHODS = frozenset({"POST", "PUT", "PATCH", "DELETE"})


@dataclass
class _Answer:
    status: int
    headers: list[tuple[bytes, bytes]]
    body: bytes


@dataclass
class _Leader:
    generation: int
    done: asyncio.Future[_Answer | None] = field(
        default_factory=lambda: asyncio.get_running_loop().create_future()
    )


def _tagged(headers: list[tuple[bytes, bytes]], body: bytes) -> list[tuple[bytes, bytes]]:
    """The headers with an ETag (the route's own, else a hash of the body) and Cache-Control
    (the route's own, else ``no-cache``)."""
    names = {k.lower() for k, _ in headers}
    out = list(headers)
    if b"etag" not in names:
        out.append((b"etag", b'W/"' + hashlib.blake2b(body, digest_size=12).hexdigest().encode() + b'"'))
    if b"cache-control" not in names:
        out.append((b"cache-control", b"no-cache"))
    return out


def etag_matches(if_none_match: bytes | str, tag: bytes | str) -> bool:
    """RFC 9110's weak comparison: ``*`` or any listed tag with the same opaque part."""
    inm = if_none_match.encode() if isinstance(if_none_match, str) else if_none_match
    want = (tag.encode() if isinstance(tag, str) else tag).removeprefix(b"W/")
    if inm.strip() == b"*":
        return True
    return any(t.strip().removeprefix(b"W/") == want for t in inm.split(b","))


class ReadShareMiddleware:
    """Shares identical GETs' answers while they are made, and answers If-None-Match (see the
    module docstring)."""

    def __init__(self, app: ASGIApp, *, max_bytes: int = 8 * 1024 * 1024) -> None:
        self.app = app
        self.max_bytes = max_bytes
        self.generation = 0
        self.leaders: dict[tuple[object, ...], _Leader] = {}

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        method, path = scope["method"], scope["path"]
        if method in _WRITE_METHODS:
            try:
                await self.app(scope, receive, send)
            finally:
                self.generation += 1
            return
        if method != "GET" or not SHARED.match(path) or NOT_SHARED.search(path):
            await self.app(scope, receive, send)
            return
        headers = dict(scope.get("headers") or [])
        key = (path, scope.get("query_string", b""), *(headers.get(h, b"") for h in _KEY_HEADERS))
        if_none_match = headers.get(b"if-none-match")
        leader = self.leaders.get(key)
        if leader is None or leader.generation != self.generation:
            await self._lead(key, scope, receive, send, if_none_match)
            return
        answer = await asyncio.shield(leader.done)
        if answer is None:
            # Not a 200, too large to share, or the leader failed: asked again, on its own (an
            # error's body names its own request id).
            await self.app(scope, receive, send)
            return
        await _send(send, answer, if_none_match)

    async def _lead(
        self, key: tuple[object, ...], scope: Scope, receive: Receive, send: Send, if_none_match: bytes | None
    ) -> None:
        leader = _Leader(self.generation)
        self.leaders[key] = leader
        start: Message | None = None
        chunks: list[bytes] = []
        size = 0
        streaming = False  # too large: passed through as it comes

        async def capture(message: Message) -> None:
            nonlocal start, size, streaming
            if streaming:
                await send(message)
                return
            if message["type"] == "http.response.start":
                start = message
                return
            if message["type"] != "http.response.body":
                await send(message)
                return
            chunks.append(message.get("body", b""))
            size += len(chunks[-1])
            if size > self.max_bytes and message.get("more_body", False):
                streaming = True
                self._release(key, leader, None)
                assert start is not None
                await send(start)
                await send({"type": "http.response.body", "body": b"".join(chunks), "more_body": True})

        answer: _Answer | None = None
        try:
            await self.app(scope, receive, capture)
            if not streaming and start is not None:
                answer = _Answer(int(start["status"]), list(start.get("headers", [])), b"".join(chunks))
                if answer.status == 200:
                    answer.headers = _tagged(answer.headers, answer.body)
        finally:
            self._release(key, leader, answer if answer is not None and answer.status == 200 else None)
        if answer is not None:
            await _send(send, answer, if_none_match)

    def _release(self, key: tuple[object, ...], leader: _Leader, answer: _Answer | None) -> None:
        if self.leaders.get(key) is leader:
            del self.leaders[key]
        if not leader.done.done():
            leader.done.set_result(answer)


async def _send(send: Send, answer: _Answer, if_none_match: bytes | None) -> None:
    if answer.status == 200 and if_none_match is not None:
        tag = next((v for k, v in answer.headers if k.lower() == b"etag"), None)
        if tag is not None and etag_matches(if_none_match, tag):
            kept = [(k, v) for k, v in answer.headers if k.lower() in (b"etag", b"cache-control", b"vary")]
            await send({"type": "http.response.start", "status": 304, "headers": kept})
            await send({"type": "http.response.body", "body": b""})
            return
    await send({"type": "http.response.start", "status": answer.status, "headers": answer.headers})
    await send({"type": "http.response.body", "body": answer.body})
