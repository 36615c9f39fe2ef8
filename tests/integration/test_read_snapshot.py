"""A read-only transaction reads one snapshot on PostgreSQL, whatever commits meanwhile.

The live view's route takes its ETag and then its rows and cursor in one read-only
transaction: under PostgreSQL's default (READ COMMITTED) each statement saw its own snapshot,
so a revolution fitted between the rows and the cursor moved the cursor past a revolution the
answer did not hold (bench/stream.py's poller saw 38 of 40 once). Here a second connection
commits rows between the statements of one read-only transaction, for real: the transaction
sees none of them, and a new one sees them all. A writing transaction keeps PostgreSQL's
default (it must see what commits, to lock it).
"""

from __future__ import annotations

from sqlalchemy import create_engine, text

from backend.db import Database


def test_a_read_only_transaction_sees_one_snapshot(fresh_pg_url: str) -> None:
    db = Database.from_url(fresh_pg_url)
    other = create_engine(fresh_pg_url)
    try:
        with other.begin() as c:
            c.execute(text("CREATE TABLE probe (id serial PRIMARY KEY)"))
            c.execute(text("INSERT INTO probe DEFAULT VALUES"))

        def commit_one() -> None:
            with other.begin() as c:
                c.execute(text("INSERT INTO probe DEFAULT VALUES"))

        with db.transaction(read_only=True) as s:
            first = s.execute(text("SELECT count(*) FROM probe")).scalar_one()
            commit_one()
            second = s.execute(text("SELECT count(*) FROM probe")).scalar_one()
            commit_one()
            top = s.execute(text("SELECT max(id) FROM probe")).scalar_one()
        assert (first, second, top) == (1, 1, 1)
        with db.transaction(read_only=True) as s:
            assert s.execute(text("SELECT count(*), max(id) FROM probe")).one() == (3, 3)
        # A writer reads at READ COMMITTED: the row another commits is there for its next statement.
        with db.transaction() as s:
            before = s.execute(text("SELECT count(*) FROM probe")).scalar_one()
            commit_one()
            after = s.execute(text("SELECT count(*) FROM probe")).scalar_one()
        assert (before, after) == (3, 4)
    finally:
        other.dispose()
        db.engine.dispose()
