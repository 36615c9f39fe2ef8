"""Engines and the unit of work: the one place where a transaction commits or rolls back.

SQLite (the embedded default) runs in WAL mode with a busy timeout and foreign keys on,
and every transaction starts with ``BEGIN IMMEDIATE``: a transaction that reads and then
writes cannot then fail on a snapshot another process moved on, and writers queue on the
busy timeout instead. PostgreSQL needs none of this.

Tasks to send after the commit are collected on the ORM session (:func:`enqueue_after_commit`)
and sent by :meth:`Database.transaction` once the commit has succeeded; a rollback drops
them. A worker therefore never looks for a row that is not committed yet.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from sqlalchemy import Engine, create_engine, event
from sqlalchemy.engine import make_url
from sqlalchemy.orm import Session, sessionmaker

from backend.states import TaskName

log = logging.getLogger(__name__)

_OUTBOX = "flapscope_outbox"
_UNDO = "flapscope_undo"
_DONE = "flapscope_done"


@dataclass(frozen=True)
class TaskMessage:
    """A task to send: its registered name, its arguments, an optional delay."""

    name: str
    args: tuple[Any, ...] = ()
    countdown: float | None = None


Sender = Callable[[TaskMessage], None]


READ_ONLY = "flapscope_read_only"  # the execution option of a read-only transaction


def make_engine(url: str, *, foreign_keys: bool = True, pool_size: int | None = None) -> Engine:
    """An engine for ``url``; a SQLite file's folder is created.

    ``pool_size``: a server database's connections kept open, and never more (the API's
    threads wait for one rather than open and close connections past it under load: each new
    PostgreSQL connection starts a server process). None: SQLAlchemy's default (5, and 10 more
    opened and closed as needed).

    ``foreign_keys=False`` leaves SQLite's foreign keys off (for migrations: batch mode copies
    tables, and dropping the old copy would cascade). The pragma must be set on connect: it
    does nothing inside a transaction, and every transaction here begins at once.
    """
    u = make_url(url)
    if u.get_backend_name() == "sqlite":
        if u.database:
            Path(u.database).parent.mkdir(parents=True, exist_ok=True)
        engine = create_engine(url, connect_args={"timeout": 30.0, "check_same_thread": False})

        @event.listens_for(engine, "connect")
        def _sqlite_pragmas(dbapi_conn: Any, _record: Any) -> None:
            dbapi_conn.isolation_level = None  # SQLAlchemy's "begin" event emits BEGIN itself
            cur = dbapi_conn.cursor()
            cur.execute("PRAGMA journal_mode=WAL")
            cur.execute("PRAGMA busy_timeout=30000")
            cur.execute(f"PRAGMA foreign_keys={'ON' if foreign_keys else 'OFF'}")
            cur.execute("PRAGMA synchronous=NORMAL")
            cur.close()

        @event.listens_for(engine, "begin")
        def _sqlite_begin(conn: Any) -> None:
            # A writer takes the write lock at once (no deadlock upgrading a read); a reader
            # takes none, so reads never wait for a writer nor hold writers up.
            read = conn.get_execution_options().get(READ_ONLY, False)
            conn.exec_driver_sql("BEGIN" if read else "BEGIN IMMEDIATE")

        return engine
    if pool_size is None:
        return create_engine(url, pool_pre_ping=True)
    return create_engine(url, pool_pre_ping=True, pool_size=pool_size, max_overflow=0, pool_timeout=60)


@dataclass
class Database:
    """An engine, its session factory, and where after-commit tasks go."""

    engine: Engine
    sender: Sender | None = None
    factory: sessionmaker[Session] = field(init=False)

    def __post_init__(self) -> None:
        self.factory = sessionmaker(self.engine, expire_on_commit=False)

    @classmethod
    def from_url(cls, url: str, sender: Sender | None = None, *, pool_size: int | None = None) -> Database:
        return cls(make_engine(url, pool_size=pool_size), sender)

    @contextmanager
    def transaction(self, *, read_only: bool = False) -> Iterator[Session]:
        """A session in one transaction: committed on success, rolled back on any error.

        ``read_only`` transactions must not write: on SQLite they begin deferred, taking no
        write lock (a write in one could fail at once if another writer came first). Every
        statement of one reads the same snapshot of the database: SQLite's transaction does,
        and on PostgreSQL it runs at REPEATABLE READ (its default, READ COMMITTED, gives each
        statement its own: an ETag and the body it tags, or a page's rows and their count,
        could disagree when a write commits between them). A read-only transaction is never
        refused for it (only writes meet serialization failures).

        After a commit, the tasks queued with :func:`enqueue_after_commit` are sent and the
        :func:`on_commit` callbacks run; after a rollback, the :func:`on_rollback` callbacks
        run (newest first) and the queued tasks are dropped.
        """
        s = self.factory()
        try:
            if read_only:
                options: dict[str, Any] = {READ_ONLY: True}
                if self.engine.dialect.name == "postgresql":
                    options["isolation_level"] = "REPEATABLE READ"
                s.connection(execution_options=options)
            yield s
            s.commit()
        except BaseException:
            s.rollback()
            _drop(s.info, _OUTBOX)
            _drop(s.info, _DONE)
            _run(
                reversed(_drop(s.info, _UNDO)), "could not undo a write outside the database after a rollback"
            )
            raise
        else:
            _drop(s.info, _UNDO)
            for m in _drop(s.info, _OUTBOX):
                self._send(m)
            _run(_drop(s.info, _DONE), "an after-commit clean-up failed")
        finally:
            s.close()

    def _send(self, m: TaskMessage) -> None:
        if self.sender is None:
            log.warning("no task sender configured; dropped %s%r", m.name, m.args)
            return
        try:
            self.sender(m)
        except Exception:  # the rows are committed: a lost message is re-sent by a job retry
            log.exception("could not send %s%r; POST /api/v1/jobs/{id}/retry re-sends it", m.name, m.args)

    def dispose(self) -> None:
        self.engine.dispose()


def enqueue_after_commit(db: Session, name: TaskName, *args: Any, countdown: float | None = None) -> None:
    """Send task ``name`` once this session's transaction has committed (never before)."""
    db.info.setdefault(_OUTBOX, []).append(TaskMessage(TaskName(name).value, args, countdown))


def on_rollback(db: Session, callback: Callable[[], None]) -> None:
    """Run ``callback`` if this session's transaction rolls back (undo writes outside the DB)."""
    db.info.setdefault(_UNDO, []).append(callback)


def on_commit(db: Session, callback: Callable[[], None]) -> None:
    """Run ``callback`` once this session's transaction has committed (e.g. drop replaced files)."""
    db.info.setdefault(_DONE, []).append(callback)


def _drop(info: dict[Any, Any], key: str) -> list[Any]:
    items: list[Any] = info.pop(key, [])
    return items


def _run(callbacks: Iterable[Callable[[], None]], what: str) -> None:
    for callback in callbacks:
        try:
            callback()
        except Exception:
            log.exception(what)
