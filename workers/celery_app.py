"""The Celery app, on ``FLAPSCOPE_BROKER_URL``: Redis in deployment, kombu's filesystem
transport by default (folders under ``var/broker``, with a real worker process).

No result backend: progress and outcomes live in the database. Tasks are acknowledged
late and given back if their worker dies, one at a time per process, so a crash loses no
work (every task is idempotent). Eager mode is never used.
"""

from __future__ import annotations

from celery import Celery

from backend.db import TaskMessage
from backend.settings import Settings, get_settings
from backend.states import TaskName
from workers.broker import install as install_atomic_filesystem

install_atomic_filesystem()


def create_celery(settings: Settings) -> Celery:
    """A Celery app configured from ``settings``; tasks of :mod:`workers.tasks` registered."""
    app = Celery("flapscope", broker=settings.resolved_broker_url, include=["workers.tasks"])
    filesystem = settings.resolved_broker_url.startswith("filesystem")
    app.conf.update(
        task_acks_late=True,
        task_reject_on_worker_lost=True,
        worker_prefetch_multiplier=1,
        task_ignore_result=True,
        result_backend=None,
        task_default_queue=settings.queue,
        task_serializer="json",
        accept_content=["json"],
        broker_connection_retry_on_startup=True,
        # A broker restart or outage never ends a worker: it reconnects, however long it takes.
        broker_connection_retry=True,
        broker_connection_max_retries=None,
        broker_transport_options=settings.broker_transport_options(),
        task_always_eager=False,
        worker_hijack_root_logger=False,
        # The filesystem transport has no fan-out exchange: no remote control, no events.
        worker_enable_remote_control=not filesystem,
        worker_send_task_events=False,
        enable_utc=True,
    )
    return app


_APPS: dict[tuple[str, str, str], Celery] = {}


def _app_for(settings: Settings) -> Celery:
    key = (settings.resolved_broker_url, settings.queue, str(settings.var_dir))
    if key not in _APPS:
        settings.ensure_broker_folders()
        _APPS[key] = create_celery(settings)
    return _APPS[key]


#: Redis reads a queue's priority levels in order, 0 first: a chunk of frames to measure waits
#: behind every other task (a session's start, its fit), so that a fit never waits for the
#: frames of every session queued before it, and the workers measure on while it runs. The
#: filesystem broker has no priorities (its order is first in, first out).
PRIORITY = {TaskName.MEASURE_FRAMES.value: 6}


def send(settings: Settings, message: TaskMessage) -> None:
    """Send one task message to the queue of ``settings``."""
    _app_for(settings).send_task(
        message.name,
        args=list(message.args),
        queue=settings.queue,
        countdown=message.countdown,
        priority=PRIORITY.get(message.name, 0),
    )


app = create_celery(get_settings())
