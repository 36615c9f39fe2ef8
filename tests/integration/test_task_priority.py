"""On Redis, a session's fit (or start) is taken before the chunks of frames queued earlier: the
workers never leave a fit waiting behind every other session's frames, and measure on while
it runs. The filesystem broker keeps its first-in, first-out order (no priorities) to the millisecond: kombu names each message file
by the millisecond it was sent, then a random id, so two sent within one millisecond may swap."""

from __future__ import annotations

import secrets
import time
from pathlib import Path

import pytest
from kombu import Connection

from backend.db import TaskMessage
from backend.settings import Settings
from backend.states import TaskName
from workers.celery_app import send

pytestmark = pytest.mark.integration


def _taken(settings: Settings) -> list[tuple[str, list[object]]]:
    """The queue's messages in the order a worker takes them: (task name, its arguments)."""
    got = []
    with Connection(
        settings.resolved_broker_url, transport_options=settings.broker_transport_options()
    ) as conn:
        channel = conn.channel()
        while (m := channel.basic_get(settings.queue, no_ack=True)) is not None:
            body = m.decode()
            got.append((m.headers["task"], body[0]))
    return got


def _send_all(settings: Settings, gap_s: float = 0.0) -> None:
    """Send six messages, ``gap_s`` apart."""
    messages = [TaskMessage(TaskName.MEASURE_FRAMES.value, ("job-a", [f"frame-{i}"])) for i in range(3)]
    messages += [
        TaskMessage(TaskName.FIT_SESSION.value, ("job-ref", True)),
        TaskMessage(TaskName.MEASURE_FRAMES.value, ("job-b", ["frame-9"])),
        TaskMessage(TaskName.START_SESSION.value, ("job-c",)),
    ]
    for message in messages:
        send(settings, message)
        time.sleep(gap_s)


def test_on_redis_a_fit_and_a_start_go_before_the_chunks_queued_earlier(
    redis_url: str, tmp_path: Path
) -> None:
    settings = Settings(home=tmp_path, broker_url=redis_url, queue=f"flapscope-test-{secrets.token_hex(4)}")
    _send_all(settings)
    taken = _taken(settings)
    assert taken == [
        (TaskName.FIT_SESSION.value, ["job-ref", True]),
        (TaskName.START_SESSION.value, ["job-c"]),
        (TaskName.MEASURE_FRAMES.value, ["job-a", ["frame-0"]]),
        (TaskName.MEASURE_FRAMES.value, ["job-a", ["frame-1"]]),
        (TaskName.MEASURE_FRAMES.value, ["job-a", ["frame-2"]]),
        (TaskName.MEASURE_FRAMES.value, ["job-b", ["frame-9"]]),
    ]


def test_the_filesystem_broker_keeps_the_order_of_sending(tmp_path: Path) -> None:
    settings = Settings(home=tmp_path, queue=f"flapscope-test-{secrets.token_hex(4)}")
    settings.ensure_broker_folders()
    _send_all(settings, gap_s=0.003)  # over kombu's millisecond file names
    assert [name for name, _ in _taken(settings)] == [
        TaskName.MEASURE_FRAMES.value,
        TaskName.MEASURE_FRAMES.value,
        TaskName.MEASURE_FRAMES.value,
        TaskName.FIT_SESSION.value,
        TaskName.MEASURE_FRAMES.value,
        TaskName.START_SESSION.value,
    ]
