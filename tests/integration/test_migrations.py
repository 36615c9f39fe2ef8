"""The Alembic migrations build exactly the models' schema, and come down again, on SQLite
and on PostgreSQL."""

from __future__ import annotations

from pathlib import Path

import pytest
from alembic.autogenerate import compare_metadata
from alembic.migration import MigrationContext
from sqlalchemy import inspect

from backend.db import make_engine
from backend.migrate import downgrade, upgrade
from backend.models import Base

pytestmark = pytest.mark.integration

TABLES = {
    "api_tokens",
    "calibrations",
    "campaigns",
    "fits",
    "flap_rows",
    "frame_points",
    "frames",
    "jobs",
    "points",
    "sessions",
}


def check_round_trip(url: str) -> None:
    upgrade(url)
    engine = make_engine(url)
    try:
        assert set(inspect(engine).get_table_names()) == TABLES | {"alembic_version"}
        with engine.connect() as c:
            diff = compare_metadata(MigrationContext.configure(c, opts={"compare_type": True}), Base.metadata)
        assert diff == [], f"the migrations and the models differ: {diff}"
        downgrade(url)
        assert set(inspect(engine).get_table_names()) == {"alembic_version"}
        upgrade(url)  # and up again from nothing
        assert set(inspect(engine).get_table_names()) == TABLES | {"alembic_version"}
    finally:
        engine.dispose()


def test_migrations_round_trip_on_sqlite(tmp_path: Path) -> None:
    check_round_trip(f"sqlite:///{tmp_path / 'm.db'}")


def test_migrations_round_trip_on_postgresql(fresh_pg_url: str) -> None:
    check_round_trip(fresh_pg_url)


@pytest.mark.parametrize("kind", ["sqlite", "postgresql"])
def test_the_sqlite_pragmas_hold_and_postgresql_needs_none(
    kind: str, tmp_path: Path, fresh_pg_url: str
) -> None:
    url = f"sqlite:///{tmp_path / 'p.db'}" if kind == "sqlite" else fresh_pg_url
    engine = make_engine(url)
    try:
        with engine.connect() as c:
            if kind == "sqlite":
                assert c.exec_driver_sql("PRAGMA journal_mode").scalar() == "wal"
                assert c.exec_driver_sql("PRAGMA foreign_keys").scalar() == 1
                assert c.exec_driver_sql("PRAGMA busy_timeout").scalar() == 30000
            else:
                assert c.exec_driver_sql("SELECT 1").scalar() == 1
    finally:
        engine.dispose()
