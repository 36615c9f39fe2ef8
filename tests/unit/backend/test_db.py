"""The unit of work: tasks are sent only after a commit, dropped on rollback, and writes
outside the database undone on rollback."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from backend import repository as repo
from backend.db import Database, TaskMessage, enqueue_after_commit, on_commit, on_rollback
from backend.migrate import upgrade
from backend.models import ApiToken
from backend.storage import Storage, StorageError, StoredBundle


def database(tmp_path: Path, sent: list[TaskMessage]) -> Database:
    url = f"sqlite:///{tmp_path / 'db.sqlite'}"
    upgrade(url)
    return Database.from_url(url, sent.append)


def test_tasks_are_sent_after_the_commit_and_never_on_rollback(tmp_path: Path) -> None:
    sent: list[TaskMessage] = []
    db = database(tmp_path, sent)
    with db.transaction() as s:
        repo.add(s, ApiToken(name="a", token_sha256="0" * 64))
        enqueue_after_commit(s, "flapscope.start_session", "job-1")
        assert sent == []  # not while the transaction is open
    assert sent == [TaskMessage("flapscope.start_session", ("job-1",))]
    with pytest.raises(RuntimeError), db.transaction() as s:
        enqueue_after_commit(s, "flapscope.start_session", "job-2")
        raise RuntimeError("boom")
    assert [m.args for m in sent] == [("job-1",)]
    db.dispose()


def test_writes_outside_the_database_are_undone_on_rollback(tmp_path: Path) -> None:
    storage = Storage(str(tmp_path / "storage"))
    db = database(tmp_path, [])
    with pytest.raises(RuntimeError), db.transaction() as s:
        storage.put("a/b.bin", b"x")
        on_rollback(s, lambda: storage.delete_prefix("a"))
        on_commit(s, lambda: storage.put("never.bin", b"y"))
        raise RuntimeError("boom")
    assert list(storage.keys()) == []
    with db.transaction() as s:
        on_commit(s, lambda: storage.put("after.bin", b"y"))
    assert list(storage.keys()) == ["after.bin"]
    db.dispose()


def test_stored_files_are_checked_against_their_checksum(tmp_path: Path) -> None:
    storage = Storage(str(tmp_path / "s"))
    sha = storage.put("x/y.png", b"pixels")
    assert storage.get("x/y.png", sha=sha) == b"pixels"
    storage.put("x/y.png", b"changed")
    with pytest.raises(StorageError, match="does not match its recorded SHA-256"):
        storage.get("x/y.png", sha=sha)
    with pytest.raises(StorageError, match="is missing"):
        storage.get("x/none.png")
    with pytest.raises(ValueError, match="leaves its folder"):
        storage.put("../escape", b"")
    bundle = StoredBundle(storage, {"calib/l.png": ("x/y.png", storage.put("x/y.png", b"p"))}, "cal")
    assert bundle.sub("calib").read_bytes("l.png") == b"p" and list(bundle.files()) == ["calib/l.png"]


def test_migrations_run_on_sqlite_with_foreign_keys_off(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from sqlalchemy import Engine, event

    import backend.db

    seen: list[int] = []  # PRAGMA foreign_keys at each CREATE TABLE of the migrations
    real = backend.db.make_engine

    def recording(url: str, **options: bool) -> Engine:
        engine = real(url, **options)

        @event.listens_for(engine, "before_cursor_execute")
        def _ddl(conn: Any, _cursor: Any, statement: str, *_args: Any) -> None:
            if statement.lstrip().upper().startswith("CREATE TABLE"):
                seen.append(conn.connection.dbapi_connection.execute("PRAGMA foreign_keys").fetchone()[0])

        return engine

    monkeypatch.setattr(backend.db, "make_engine", recording)  # migrations/env.py imports it when run
    url = f"sqlite:///{tmp_path / 'm.db'}"
    upgrade(url)
    assert len(seen) >= 10 and set(seen) == {0}  # ten tables and alembic_version, all with keys off
    monkeypatch.undo()
    app = backend.db.make_engine(url)
    try:
        with app.connect() as c:
            assert c.exec_driver_sql("PRAGMA foreign_keys").scalar() == 1  # the app's engine keeps them on
    finally:
        app.dispose()


def test_read_requests_begin_deferred_and_do_not_wait_for_a_writer(tmp_path: Path) -> None:
    import sqlite3

    from sqlalchemy import event
    from support.formats import write_campaign_folder
    from support.platform import make_api, zip_folder

    begins: list[str] = []
    for api in make_api(tmp_path / "api"):
        r = api.post_zip("/api/v1/campaigns", zip_folder(write_campaign_folder(tmp_path / "c")))
        assert r.status_code == 201, r.text
        cid = r.json()["id"]

        @event.listens_for(api.platform.database.engine, "before_cursor_execute")
        def _begins(_conn: Any, _cursor: Any, statement: str, *_args: Any) -> None:
            if statement.startswith("BEGIN"):
                begins.append(statement)

        writer = sqlite3.connect(api.platform.database.engine.url.database or "", isolation_level=None)
        try:
            writer.execute("BEGIN IMMEDIATE")  # another process holds the write lock
            for path in (f"/api/v1/campaigns/{cid}", "/api/v1/campaigns", "/api/v1/health"):
                r = api.client.get(path)  # no token: reads are open
                assert r.status_code == 200, r.text
        finally:
            writer.execute("ROLLBACK")
            writer.close()
        assert begins == ["BEGIN", "BEGIN", "BEGIN"]  # deferred: no write lock asked for
