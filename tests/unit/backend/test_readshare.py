"""Identical GETs share one answer while it is made, never across a write this process finished,
never an error (each names its own request id), never an answer too large to hold; and every
shared answer carries an ETag that a 304 honours (backend/readshare.py)."""

from __future__ import annotations

import asyncio
import threading
from pathlib import Path
from typing import Any

import httpx
import pytest
from fastapi import FastAPI
from fastapi.responses import JSONResponse, StreamingResponse
from support.formats import write_campaign_folder
from support.platform import make_api, zip_folder

from backend.readshare import ReadShareMiddleware
from backend.requestid import RequestIdMiddleware


class Counted:
    """A small app whose reads take ``delay_s`` and count their runs; its POST changes the value."""

    def __init__(self, delay_s: float = 0.2) -> None:
        self.delay_s = delay_s
        self.runs = 0
        self.value = 1
        app = FastAPI()

        @app.get("/api/v1/campaigns/{cid}")
        async def read(cid: str) -> Any:
            self.runs += 1
            value = self.value  # read at the start, as a database read would be
            await asyncio.sleep(self.delay_s)
            if cid == "missing":
                return JSONResponse({"detail": "no such campaign"}, status_code=404)
            return {"id": cid, "value": value}

        @app.post("/api/v1/campaigns/{cid}/value")
        async def write(cid: str) -> Any:
            self.value += 1
            return {"value": self.value}

        @app.get("/api/v1/sessions/{sid}/flap.csv")
        async def big(sid: str) -> StreamingResponse:
            self.runs += 1

            async def body() -> Any:
                await asyncio.sleep(self.delay_s)
                for _ in range(4):
                    yield b"x" * 1000

            return StreamingResponse(body(), media_type="text/csv")

        app.add_middleware(ReadShareMiddleware, max_bytes=2500)
        app.add_middleware(RequestIdMiddleware)
        self.app = app

    def client(self) -> httpx.AsyncClient:
        return httpx.AsyncClient(transport=httpx.ASGITransport(app=self.app), base_url="http://t")


def run(coro: Any) -> Any:
    """``coro`` run to its end on a loop of its own, in a thread of its own: another test of the
    same process may hold a running loop in this thread (Playwright's sync API does)."""
    out: list[Any] = []
    failed: list[BaseException] = []

    def target() -> None:
        try:
            out.append(asyncio.run(coro))
        except BaseException as exc:  # raised again in the test's own thread
            failed.append(exc)

    thread = threading.Thread(target=target)
    thread.start()
    thread.join(timeout=60)
    if failed:
        raise failed[0]
    assert out, "the requests did not finish within 60 s"
    return out[0]


def test_identical_concurrent_reads_run_once_and_each_names_its_own_request() -> None:
    app = Counted()

    async def go() -> list[httpx.Response]:
        async with app.client() as c:
            return list(await asyncio.gather(*(c.get("/api/v1/campaigns/a") for _ in range(20))))

    answers = run(go())
    assert app.runs == 1  # 20 readers within one 0.2 s read: one run
    assert {r.status_code for r in answers} == {200}
    assert {r.text for r in answers} == {'{"id":"a","value":1}'}
    assert len({r.headers["X-Request-ID"] for r in answers}) == 20
    assert len({r.headers["ETag"] for r in answers}) == 1
    assert {r.headers["Cache-Control"] for r in answers} == {"no-cache"}


def test_different_reads_are_not_shared() -> None:
    app = Counted()

    async def go() -> list[httpx.Response]:
        async with app.client() as c:
            paths = ["/api/v1/campaigns/a", "/api/v1/campaigns/b", "/api/v1/campaigns/a?x=1"]
            return list(await asyncio.gather(*(c.get(p) for p in paths)))

    answers = run(go())
    assert app.runs == 3
    assert [r.json()["id"] for r in answers] == ["a", "b", "a"]


def test_a_read_after_a_write_of_this_process_never_joins_a_read_begun_before_it() -> None:
    app = Counted(delay_s=0.3)

    async def go() -> tuple[httpx.Response, httpx.Response]:
        async with app.client() as c:
            early = asyncio.create_task(c.get("/api/v1/campaigns/a"))
            await asyncio.sleep(0.05)  # the early read is under way, having read value 1
            assert (await c.post("/api/v1/campaigns/a/value")).json() == {"value": 2}
            late = await c.get("/api/v1/campaigns/a")  # would get value 1 if it joined
            return await early, late

    early, late = run(go())
    assert early.json()["value"] == 1
    assert late.json()["value"] == 2
    assert app.runs == 2
    assert early.headers["ETag"] != late.headers["ETag"]


def test_errors_are_not_shared_each_carries_its_own_request_id() -> None:
    app = Counted()

    async def go() -> list[httpx.Response]:
        async with app.client() as c:
            return list(await asyncio.gather(*(c.get("/api/v1/campaigns/missing") for _ in range(3))))

    answers = run(go())
    assert {r.status_code for r in answers} == {404}
    assert app.runs == 3
    assert "ETag" not in answers[0].headers


def test_an_answer_too_large_to_share_is_streamed_and_the_others_ask_on_their_own() -> None:
    app = Counted()

    async def go() -> list[httpx.Response]:
        async with app.client() as c:
            return list(await asyncio.gather(*(c.get("/api/v1/sessions/s/flap.csv") for _ in range(3))))

    answers = run(go())
    assert [len(r.content) for r in answers] == [4000, 4000, 4000]  # above max_bytes (2500)
    assert app.runs == 3


def test_if_none_match_is_a_bodiless_304_until_the_answer_changes() -> None:
    app = Counted(delay_s=0.0)

    async def go() -> list[httpx.Response]:
        async with app.client() as c:
            first = await c.get("/api/v1/campaigns/a")
            tag = first.headers["ETag"]
            same = await c.get("/api/v1/campaigns/a", headers={"If-None-Match": tag})
            listed = await c.get("/api/v1/campaigns/a", headers={"If-None-Match": f'"other", {tag}'})
            await c.post("/api/v1/campaigns/a/value")
            changed = await c.get("/api/v1/campaigns/a", headers={"If-None-Match": tag})
            return [first, same, listed, changed]

    first, same, listed, changed = run(go())
    assert (same.status_code, same.content, same.headers["ETag"]) == (304, b"", first.headers["ETag"])
    assert listed.status_code == 304
    assert (changed.status_code, changed.json()["value"]) == (200, 2)
    assert changed.headers["ETag"] != first.headers["ETag"]


@pytest.fixture
def api(tmp_path: Path) -> Any:
    yield from make_api(tmp_path / "home")


def test_the_platform_tags_its_reads_and_pages_and_a_delete_is_read_at_once(api: Any, tmp_path: Path) -> None:
    r = api.post_zip("/api/v1/campaigns", zip_folder(write_campaign_folder(tmp_path / "c")))
    assert r.status_code == 201, r.text
    cid = r.json()["id"]
    for path in (f"/api/v1/campaigns/{cid}", "/api/v1/campaigns", f"/campaigns/{cid}", "/"):
        first = api.client.get(path)
        assert first.status_code == 200, path
        again = api.client.get(path, headers={"If-None-Match": first.headers["ETag"]})
        assert (again.status_code, again.content) == (304, b""), path
    assert api.client.delete(f"/api/v1/campaigns/{cid}", headers=api.auth).status_code in (200, 202, 204)
    assert api.client.get(f"/api/v1/campaigns/{cid}").status_code == 404
