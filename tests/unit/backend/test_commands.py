"""The platform's commands and the Celery app's configuration."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from support.platform import settings_for

from backend.db import TaskMessage
from flapscope.cli import build_parser
from workers.celery_app import create_celery


def test_serve_worker_and_token_are_flapscope_commands() -> None:
    parser = build_parser()
    serve = parser.parse_args(["serve"])
    assert (serve.host, serve.port, serve.no_migrate) == ("127.0.0.1", 8000, False)
    worker = parser.parse_args(["worker", "-c", "3", "-Q", "q1", "--", "--max-tasks-per-child", "10"])
    assert (worker.concurrency, worker.queues, worker.celery_args) == (
        3,
        "q1",
        ["--", "--max-tasks-per-child", "10"],
    )
    token = parser.parse_args(["token", "create", "rig-7"])
    assert token.name == "rig-7"


def test_token_create_prints_a_token_once_and_stores_its_hash(tmp_path: Path) -> None:
    env = {"FLAPSCOPE_HOME": str(tmp_path), "PATH": "/usr/bin:/bin"}
    r = subprocess.run(
        [sys.executable, "-m", "flapscope.cli", "token", "create", "rig-7"],
        env=env,
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stderr
    token = r.stdout.strip()
    assert token.startswith("fst_") and "shown only this once" in r.stderr
    db = (tmp_path / "var" / "flapscope.db").read_bytes()
    assert token.encode() not in db
    listed = subprocess.run(
        [sys.executable, "-m", "flapscope.cli", "token", "list"], env=env, capture_output=True, text=True
    )
    assert listed.stdout.startswith("rig-7\t") and token not in listed.stdout


def test_the_celery_app_acks_late_one_task_at_a_time_and_is_never_eager(tmp_path: Path) -> None:
    app = create_celery(settings_for(tmp_path, queue="q-test"))
    conf = app.conf
    assert conf.task_acks_late and conf.task_reject_on_worker_lost
    assert conf.worker_prefetch_multiplier == 1
    assert conf.task_always_eager is False and conf.task_ignore_result is True
    assert conf.task_default_queue == "q-test"
    assert conf.broker_url == "filesystem://"
    assert conf.broker_transport_options["data_folder_in"] == str((tmp_path / "var/broker/queue").resolve())
    redis_app = create_celery(
        settings_for(tmp_path, broker_url="redis://127.0.0.1:6379/9", visibility_timeout_s=120)
    )
    # Redis gives an unacknowledged message to another worker after the visibility timeout, a setting.
    assert redis_app.conf.broker_transport_options == {"visibility_timeout": 120}
    assert redis_app.conf.worker_enable_remote_control
    assert redis_app.conf.broker_connection_max_retries is None  # a broker restart never stops a worker


def test_the_tasks_retry_with_backoff_a_bounded_number_of_times() -> None:
    from workers import tasks

    for task in (tasks.start_session, tasks.measure_frames, tasks.fit_session, tasks.solve_calibration):
        # 1, 2, 4, ... 60 s without jitter: eight retries span about three minutes of outage.
        assert task.max_retries == 8 and task.retry_backoff and not task.retry_jitter and task.acks_late
        assert task.name.startswith("flapscope.")
    assert TaskMessage("flapscope.start_session", ("j",)).countdown is None
