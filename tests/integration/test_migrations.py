"""The Alembic migrations build exactly the models' schema, and come down again, on SQLite
and on PostgreSQL; 0004 turns the stored stage sentences into codes, and back; 0005 turns a
measurement session's former result into the typed kinds it held."""

from __future__ import annotations

from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import pytest
from alembic.autogenerate import compare_metadata
from alembic.migration import MigrationContext
from sqlalchemy import insert as sa_insert
from sqlalchemy import inspect, select, text

from backend.db import Database, make_engine
from backend.migrate import downgrade, upgrade
from backend.models import Base, Fit, Job
from backend.states import Stage

pytestmark = pytest.mark.integration

TABLES = {
    "api_tokens",
    "calibrations",
    "campaign_results",
    "campaigns",
    "fits",
    "flap_rows",
    "frame_points",
    "frames",
    "jobs",
    "live_revolutions",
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


# What 0003 stored (the sentences the dashboard showed) and what 0004 stores instead.
STORED_BEFORE_AND_AFTER_0004 = {
    "queued": "queued",
    "waiting for calibration": "waiting_calibration",
    "solving calibration": "solving",
    "measuring": "measuring",
    "streaming": "streaming",
    "waiting for reference frames": "waiting_reference_frames",
    "waiting for reference session": "waiting_reference",
    "fitting": "fitting",
    "done": "done",
}


def stages(url: str) -> dict[str, str]:
    engine = make_engine(url)
    try:
        with engine.connect() as c:
            return {str(i): str(s) for i, s in c.execute(text("SELECT id, stage FROM jobs")).all()}
    finally:
        engine.dispose()


@pytest.mark.parametrize("kind", ["sqlite", "postgresql"])
def test_stage_sentences_become_codes_and_back(kind: str, tmp_path: Path, fresh_pg_url: str) -> None:
    url = f"sqlite:///{tmp_path / 's.db'}" if kind == "sqlite" else fresh_pg_url
    upgrade(url, "0003")
    engine = make_engine(url)
    try:
        with engine.begin() as c:
            c.execute(
                text("INSERT INTO campaigns (id, name, spec, created_at) VALUES ('c', 'c', '{}', :t)"),
                {"t": "2026-12-01T00:00:00+00:00"},
            )
            for i, sentence in enumerate(STORED_BEFORE_AND_AFTER_0004):
                c.execute(
                    text(
                        "INSERT INTO jobs (id, kind, campaign_id, status, stage, progress, attempts, "
                        "created_at, updated_at) VALUES (:id, 'session', 'c', 'running', :stage, 0, 0, :t, :t)"
                    ),
                    {"id": f"j{i}", "stage": sentence, "t": "2026-12-01T00:00:00+00:00"},
                )
    finally:
        engine.dispose()
    before = stages(url)
    upgrade(url)
    after = stages(url)
    assert {before[j]: after[j] for j in before} == STORED_BEFORE_AND_AFTER_0004
    # Every stored value is a Stage the models read back, with the old sentence as its label.
    database = Database.from_url(url)
    try:
        with database.transaction(read_only=True) as db:
            jobs = {j.id: j.stage for j in db.scalars(select(Job))}
        assert all(isinstance(stage, Stage) for stage in jobs.values())
        assert {before[j]: jobs[j].label for j in before} == {s: s for s in STORED_BEFORE_AND_AFTER_0004}
    finally:
        database.dispose()
    downgrade(url, "0003")
    assert stages(url) == before


T0 = "2026-12-01T00:00:00+00:00"


def fits(url: str) -> dict[tuple[str, str], Any]:
    engine = make_engine(url)
    try:
        with engine.connect() as c:
            rows = c.execute(select(Fit.session_id, Fit.kind, Fit.data)).all()
            return {(str(s), str(k)): d for s, k, d in rows}
    finally:
        engine.dispose()


@pytest.mark.parametrize("kind", ["sqlite", "postgresql"])
def test_a_former_result_becomes_the_typed_kinds_it_held(
    kind: str, tmp_path: Path, fresh_pg_url: str
) -> None:
    url = f"sqlite:///{tmp_path / 'r.db'}" if kind == "sqlite" else fresh_pg_url
    upgrade(url, "0004")
    flap = {"tip_radius_mm": 2100.0, "azimuth_index": [0], "flap_mm": [1.5]}
    modes = {"fits": [], "failures": [], "order": 4}
    laws = [{"marker_id": 1}]
    leadlag = {"azimuth_index": [0], "lag_deg": [0.1]}
    hub = {"format": "flapscope.hub-frame/1", "residuals": []}
    engine = make_engine(url)
    try:
        with engine.begin() as c:
            c.execute(
                text("INSERT INTO campaigns (id, name, spec, created_at) VALUES ('c', 'c', '{}', :t)"),
                {"t": T0},
            )
            for sid, role in (("ref", "reference"), ("m", "measurement")):
                c.execute(
                    text(
                        "INSERT INTO sessions (id, campaign_id, label, role, rotor_speed_rpm, collective_deg, "
                        "cyclic_deg, azimuths_per_rev, status, streaming, open, spec, created_at, updated_at) "
                        "VALUES (:id, 'c', :id, :role, 750, 4, 0, 18, 'succeeded', false, false, '{}', :t, :t)"
                    ),
                    {"id": sid, "role": role, "t": T0},
                )
            old = {
                ("ref", "result"): {"label": "ref", "hub": hub, "heights": {}},
                ("ref", "summary"): {"role": "reference"},
                ("m", "result"): {"flap_table": flap, "modes": modes, "laws": laws, "leadlag": leadlag},
                ("m", "modes"): [{"azimuth_index": 0}],
                ("m", "laws"): laws,
                ("m", "leadlag"): [{"azimuth_index": 0}],
                ("m", "summary"): {"role": "measurement"},
            }
            for (sid, k), data in old.items():
                c.execute(
                    sa_insert(Fit.__table__).values(
                        session_id=sid, kind=k, provisional=False, data=data, created_at=datetime.now(UTC)
                    )
                )
    finally:
        engine.dispose()
    upgrade(url)
    assert fits(url) == {
        ("ref", "result"): old[("ref", "result")],
        ("ref", "hub_residuals"): hub,
        ("m", "flap"): flap,
        ("m", "modes"): modes,
        ("m", "laws"): {"laws": laws},
        ("m", "leadlag"): leadlag,
    }
    downgrade(url, "0004")
    assert fits(url) == {("ref", "result"): old[("ref", "result")]}
