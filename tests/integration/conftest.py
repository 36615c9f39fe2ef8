"""Integration fixtures: a fresh PostgreSQL database and a Redis database for the run, and
platforms (API + Celery worker subprocesses) on them or on the embedded default."""

from __future__ import annotations

import random
import secrets
from collections.abc import Iterator
from pathlib import Path

import pytest
import redis
from sqlalchemy import create_engine, text
from support.stack import Stack, platform_env

PG_ADMIN = "postgresql+psycopg://postgres@127.0.0.1:5432/postgres"


@pytest.fixture(scope="session")
def pg_url() -> Iterator[str]:
    """A PostgreSQL database made for this run (flapscope_test_<random>), dropped after it."""
    name = f"flapscope_test_{secrets.token_hex(4)}"
    admin = create_engine(PG_ADMIN, isolation_level="AUTOCOMMIT")
    with admin.connect() as c:
        c.execute(text(f'CREATE DATABASE "{name}"'))
    try:
        yield f"postgresql+psycopg://postgres@127.0.0.1:5432/{name}"
    finally:
        with admin.connect() as c:
            c.execute(text(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)'))
        admin.dispose()


@pytest.fixture(scope="session")
def redis_url() -> Iterator[str]:
    """A Redis database number of its own for this run, emptied after it."""
    url = f"redis://127.0.0.1:6379/{random.randint(8, 15)}"
    client = redis.Redis.from_url(url)
    client.ping()
    try:
        yield url
    finally:
        client.flushdb()
        client.close()


@pytest.fixture(scope="session")
def pg_stack(tmp_path_factory: pytest.TempPathFactory, pg_url: str, redis_url: str) -> Iterator[Stack]:
    """API and worker on PostgreSQL and Redis (the deployment's kind)."""
    home = tmp_path_factory.mktemp("pg-stack")
    stack = Stack(home, platform_env(home, database_url=pg_url, broker_url=redis_url))
    try:
        yield stack.start()
    finally:
        stack.stop()


@pytest.fixture(scope="session")
def embedded_stack(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Stack]:
    """API and worker on the embedded default: SQLite, filesystem broker, storage folder."""
    home = tmp_path_factory.mktemp("embedded-stack")
    stack = Stack(home, platform_env(home))
    try:
        yield stack.start()
    finally:
        stack.stop()


@pytest.fixture
def fresh_pg_url(pg_url: str) -> Iterator[str]:
    """Another empty PostgreSQL database, for a test that migrates up and down."""
    name = f"flapscope_test_{secrets.token_hex(4)}"
    admin = create_engine(PG_ADMIN, isolation_level="AUTOCOMMIT")
    with admin.connect() as c:
        c.execute(text(f'CREATE DATABASE "{name}"'))
    try:
        yield f"postgresql+psycopg://postgres@127.0.0.1:5432/{name}"
    finally:
        with admin.connect() as c:
            c.execute(text(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)'))
        admin.dispose()


@pytest.fixture
def home(tmp_path: Path) -> Path:
    return tmp_path
