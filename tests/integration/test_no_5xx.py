"""No 5xx for any input, on the deployment's database (PostgreSQL refuses a NUL in text and
cannot encode a lone surrogate, where SQLite lets both through): every text field is checked
before it is used, a database that cannot be reached is a JSON 503 with Retry-After, and an
unexpected error is a JSON 500 that names no server path or exception class but carries the
request id that the server's log has too."""

from __future__ import annotations

import io
import json
import logging
import zipfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from sqlalchemy import text
from support.formats import labelled, session_dict, write_campaign_folder
from support.platform import Api, make_api, zip_folder
from support.stack import free_port

pytestmark = pytest.mark.integration

COUNTED = ("campaigns", "calibrations", "sessions", "frames", "jobs")
SURROGATE = "m\ud800"  # what the JSON text "m\\ud800" decodes to


@pytest.fixture
def pg_api(tmp_path: Path, fresh_pg_url: str) -> Iterator[Api]:
    yield from make_api(tmp_path / "home", database_url=fresh_pg_url)


def rows(api: Api) -> dict[str, int]:
    with api.platform.database.engine.connect() as c:
        return {t: int(c.execute(text(f"SELECT count(*) FROM {t}")).scalar_one()) for t in COUNTED}


def with_json(data: bytes, name: str, change: Any) -> bytes:
    """The zip ``data`` with its JSON entry ``name`` changed by ``change(obj)`` (JSON written
    with \\u escapes, as any JSON writer may)."""
    src = zipfile.ZipFile(io.BytesIO(data))
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as out:
        for n in src.namelist():
            body = src.read(n)
            if n == name:
                obj = json.loads(body)
                change(obj)
                body = json.dumps(obj).encode()
            out.writestr(n, body)
    return buf.getvalue()


def campaign_id(api: Api, tmp_path: Path) -> str:
    r = api.post_zip("/api/v1/campaigns", zip_folder(write_campaign_folder(tmp_path / "c")))
    assert r.status_code == 201, r.text
    return str(r.json()["id"])


def session_zip(tmp_path: Path, label: str) -> bytes:
    folder = write_campaign_folder(tmp_path / "s", sessions={"m1": labelled("m1")}) / "sessions" / "m1"
    return with_json(zip_folder(folder), "session.json", lambda s: s.update(label=label))


def assert_refused(r: Any, fragment: str) -> None:
    assert r.status_code == 422, r.text
    body = r.json()
    assert fragment in body["detail"], body
    assert body["request_id"] == r.headers["X-Request-ID"]


@pytest.mark.parametrize(
    ("label", "fragment"),
    [
        ("m\0", "session.json: label: contains a NUL character"),
        (SURROGATE, "session.json: label: contains a lone surrogate (U+D800)"),
    ],
)
def test_a_session_upload_with_a_label_the_database_cannot_keep_is_a_422(
    pg_api: Api, tmp_path: Path, label: str, fragment: str
) -> None:
    cid = campaign_id(pg_api, tmp_path)
    before_rows, before_files = rows(pg_api), pg_api.storage_files()
    r = pg_api.post_zip(f"/api/v1/campaigns/{cid}/sessions", session_zip(tmp_path, label))
    assert_refused(r, fragment)
    assert (rows(pg_api), pg_api.storage_files()) == (before_rows, before_files)


@pytest.mark.parametrize(
    ("file", "field", "fragment"),
    [
        ("campaign.json", "name", "campaign.json: name: contains a lone surrogate (U+D800)"),
        # A label must be its folder's name, which a zip cannot spell with a lone surrogate.
        ("sessions/ref/session.json", "label", "sessions/ref/session.json: label: 'm\\ud800' differs"),
        ("sessions/ref/session.json", "collective_approach", "collective_approach"),
    ],
)
def test_a_campaign_upload_with_a_lone_surrogate_is_a_422(
    pg_api: Api, tmp_path: Path, file: str, field: str, fragment: str
) -> None:
    sessions = {"ref": labelled("ref", "reference")} if file.startswith("sessions/") else None
    root = write_campaign_folder(tmp_path / "c", sessions=sessions)
    data = with_json(zip_folder(root), file, lambda o: o.update({field: SURROGATE}))
    r = pg_api.post_zip("/api/v1/campaigns", data)
    assert_refused(r, fragment)
    assert rows(pg_api) == dict.fromkeys(COUNTED, 0)
    assert pg_api.storage_files() == []


@pytest.mark.parametrize(
    ("field", "value", "fragment"),
    [
        ("label", SURROGATE, "session.json: label: contains a lone surrogate (U+D800)"),
        ("label", "m\0", "session.json: label: contains a NUL character"),
        ("campaign", SURROGATE, "session.json: campaign: contains a lone surrogate"),
        ("extra\ud83d", 1, "session.json: a key: contains a lone surrogate"),
    ],
)
def test_a_stream_opened_with_text_the_database_cannot_keep_is_a_422(
    pg_api: Api, tmp_path: Path, field: str, value: Any, fragment: str
) -> None:
    cid = campaign_id(pg_api, tmp_path)
    before = rows(pg_api)
    body = {**session_dict(), "frames": [], field: value}
    r = pg_api.client.post(
        f"/api/v1/campaigns/{cid}/streams",
        content=json.dumps(body).encode(),  # ASCII, with \\u escapes
        headers={"Content-Type": "application/json", **pg_api.auth},
    )
    assert_refused(r, fragment)
    assert rows(pg_api) == before


@pytest.mark.parametrize(
    ("route", "names"), [("/api/v1/uploads", "body"), ("/api/v1/campaigns/{cid}/streams", "session.json")]
)
@pytest.mark.parametrize("body", [b"\xff\xfe", b'{"kind": "campaign"', b""])
def test_a_json_body_that_is_not_json_text_is_a_documented_422(
    pg_api: Api, tmp_path: Path, route: str, names: str, body: bytes
) -> None:
    """Bytes that are not UTF-8 (which FastAPI alone answers with an undocumented 400), JSON cut
    short, and no body at all: each a 422 naming the body, nothing kept."""
    cid = campaign_id(pg_api, tmp_path)
    before = rows(pg_api)
    r = pg_api.client.post(
        route.format(cid=cid), content=body, headers={"Content-Type": "application/json", **pg_api.auth}
    )
    assert r.status_code == 422, r.text
    assert names in r.json()["detail"], r.json()
    assert r.json()["request_id"] == r.headers["X-Request-ID"]
    assert rows(pg_api) == before


def test_a_database_that_cannot_be_reached_is_a_json_503_with_retry_after(tmp_path: Path) -> None:
    """Every read and write while PostgreSQL refuses connections (nothing listens on the port)."""
    from support.platform import Recorder, TestClient, settings_for

    from backend.app import create_app

    dead = f"postgresql+psycopg://postgres@127.0.0.1:{free_port()}/flapscope?connect_timeout=2"
    app = create_app(settings_for(tmp_path, database_url=dead), sender=Recorder())
    with TestClient(app) as client:
        for method, path in (
            ("GET", "/api/v1/campaigns"),
            ("GET", "/api/v1/sessions"),
            ("GET", f"/api/v1/sessions/{'0' * 32}/flap.csv"),
            ("POST", "/api/v1/campaigns"),  # the token check reads the database first
        ):
            r = client.request(method, path, headers={"Authorization": "Bearer x"})
            assert r.status_code == 503, (path, r.text)
            assert r.headers["Retry-After"] == "5"
            body = r.json()
            assert body["detail"].startswith("the database cannot be reached just now"), body
            assert body["request_id"] == r.headers["X-Request-ID"]
            for leak in ("OperationalError", "psycopg", "127.0.0.1", str(tmp_path)):
                assert leak not in r.text


def test_an_unexpected_error_is_a_json_500_naming_only_its_request_id(
    pg_api: Api, monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    from support.platform import TestClient

    from backend.services import results

    def broken(*_a: Any, **_k: Any) -> Any:
        raise ZeroDivisionError("/srv/flapscope/var/storage/secret: boom")

    monkeypatch.setattr(results, "list_campaigns", broken)
    with (
        TestClient(pg_api.client.app, raise_server_exceptions=False) as client,
        caplog.at_level(logging.ERROR, logger="backend"),
    ):
        r = client.get("/api/v1/campaigns", headers={"X-Request-ID": "probe-42"})
    assert r.status_code == 500
    body = r.json()
    assert body["request_id"] == "probe-42" == r.headers["X-Request-ID"]
    assert "request id probe-42" in body["detail"]
    for leak in ("ZeroDivisionError", "/srv/flapscope", "secret", "Traceback"):
        assert leak not in r.text
    logged = [rec for rec in caplog.records if "probe-42" in rec.getMessage()]
    assert logged and logged[0].exc_info is not None
    assert "secret" in str(logged[0].exc_info[1])  # the cause is in the log, under the same id


def test_every_answer_carries_its_request_id(pg_api: Api) -> None:
    r = pg_api.client.get("/api/v1/campaigns", headers={"X-Request-ID": "abc.DEF-1"})
    assert (r.status_code, r.headers["X-Request-ID"]) == (200, "abc.DEF-1")
    # An id that is not sane (spaces, too long) is replaced by one of the server's own.
    for sent in ("has spaces", "x" * 65):
        r = pg_api.client.get(f"/api/v1/jobs/{'0' * 32}", headers={"X-Request-ID": sent})
        assert r.status_code == 404
        rid = r.headers["X-Request-ID"]
        assert rid != sent and len(rid) == 32
        assert r.json()["request_id"] == rid
