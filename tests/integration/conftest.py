"""Integration fixtures: a fresh PostgreSQL database and a Redis database for the run,
platforms (API + Celery worker subprocesses) on them or on the embedded default, and the
tiny synthetic campaign with `flapscope process`'s tables on it (rendered and processed once)."""

from __future__ import annotations

import os
import random
import secrets
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest
import redis
from sqlalchemy import create_engine, text
from support.flap_tables import zip_rendered
from support.s3 import S3Server, moto_server
from support.stack import Stack, platform_env
from support.tiny import write_tiny_campaign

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
    """A Redis database number of its own for this run (each parallel worker its own), emptied
    after it."""
    worker = os.environ.get("PYTEST_XDIST_WORKER", "")  # gw0, gw1, ... under pytest-xdist
    number = (
        8 + int(worker[2:]) if worker.startswith("gw") and worker[2:].isdigit() else random.randint(12, 15)
    )
    url = f"redis://127.0.0.1:6379/{number}"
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


@pytest.fixture(scope="session")
def tiny_campaign(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_tiny_campaign(tmp_path_factory.mktemp("tiny") / "campaign")


@pytest.fixture(scope="session")
def processed(tiny_campaign: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """`flapscope process` on the tiny campaign: the reference tables."""
    out = tmp_path_factory.mktemp("processed") / "out"
    r = subprocess.run(
        [sys.executable, "-m", "flapscope.cli", "process", str(tiny_campaign), "--out", str(out), "--quiet"],
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert r.returncode == 0, r.stderr
    return out


@pytest.fixture(scope="session")
def campaign_zip(tiny_campaign: Path) -> bytes:
    return zip_rendered(tiny_campaign)


@pytest.fixture(scope="session")
def s3_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[S3Server]:
    """moto's standalone S3 server, a real server process on a free port, for the run."""
    with moto_server(tmp_path_factory.mktemp("moto")) as server:
        yield server
