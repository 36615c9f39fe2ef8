"""What the broker can say for itself: whether it takes messages now, and which jobs it holds a
message for (so that the workers' sweep sends again only what it lost).

Redis: the queue's lists (one per priority step, as kombu's Redis transport names them) and
the messages delivered to a worker but not acknowledged, counted only while they are recent (a
worker killed with its messages never acknowledges them; kombu gives them back only after the
visibility timeout). The filesystem broker: the message files of the queue folder. Another
transport cannot be looked into: ``None``.
"""

from __future__ import annotations

import base64
import json
import logging
import os
import time
from pathlib import Path
from typing import Any

from backend.settings import Settings

log = logging.getLogger(__name__)

_PRIORITY_STEPS = (0, 3, 6, 9)  # kombu.transport.redis.PRIORITY_STEPS
_SEP = "\x06\x16"  # kombu's Redis channel .sep


def _redis(settings: Settings) -> Any:
    import redis

    t = settings.dependency_timeout_s
    return redis.Redis.from_url(settings.resolved_broker_url, socket_connect_timeout=t, socket_timeout=t)


def probe(settings: Settings) -> str | None:
    """None if the broker takes messages now, else why it does not (said without its address)."""
    url = settings.resolved_broker_url
    try:
        if url.startswith("filesystem"):
            folder = Path(settings.broker_transport_options()["data_folder_in"])
            if not folder.is_dir() or not os.access(folder, os.W_OK):
                return "the filesystem broker's queue folder is missing or not writable"
            return None
        if url.startswith(("redis://", "rediss://")):
            client = _redis(settings)
            try:
                client.ping()
            finally:
                client.close()
            return None
        from workers.celery_app import _app_for

        with _app_for(settings).connection_for_write() as conn:
            conn.ensure_connection(max_retries=1, timeout=settings.dependency_timeout_s)
        return None
    except Exception as exc:
        log.warning("the broker cannot be reached: %s", exc)
        return "the broker cannot be reached"


def _job_of(payload: Any) -> str | None:
    """The job id (the first argument) of a kombu message payload, or None."""
    try:
        body = payload["body"]
        if payload.get("properties", {}).get("body_encoding") == "base64":
            body = base64.b64decode(body)
        args = json.loads(body)[0]
        return str(args[0]) if args else None
    except (KeyError, IndexError, TypeError, ValueError):
        return None


def _redis_held(settings: Settings, recent_s: float) -> set[str]:
    client = _redis(settings)
    queue = settings.queue
    try:
        held: set[str] = set()
        for pri in _PRIORITY_STEPS:
            key = f"{queue}{_SEP}{pri}" if pri else queue
            for raw in client.lrange(key, 0, -1):
                job = _job_of(json.loads(raw))
                if job:
                    held.add(job)
        since = time.time() - recent_s
        for tag in client.zrangebyscore("unacked_index", since, "+inf"):
            raw = client.hget("unacked", tag)
            if raw:
                message, _exchange, routing_key = json.loads(raw)
                if routing_key == queue and (job := _job_of(message)):
                    held.add(job)
        return held
    finally:
        client.close()


def _folder_held(settings: Settings) -> set[str]:
    folder = Path(settings.broker_transport_options()["data_folder_in"])
    held: set[str] = set()
    for path in folder.glob(f"*.{settings.queue}.msg"):
        try:
            job = _job_of(json.loads(path.read_bytes()))
        except (OSError, ValueError):
            continue  # taken by a worker meanwhile
        if job:
            held.add(job)
    return held


def held_job_ids(settings: Settings, *, recent_s: float) -> set[str] | None:
    """The jobs the broker holds a message for: waiting in the queue, or delivered within the
    last ``recent_s`` and not acknowledged yet. ``None`` if it cannot be looked into.
    Raises if the broker cannot be reached (nothing can be sent then anyway)."""
    url = settings.resolved_broker_url
    if url.startswith("filesystem"):
        return _folder_held(settings)
    if url.startswith(("redis://", "rediss://")):
        return _redis_held(settings, recent_s)
    return None
