"""The embedded default's filesystem broker writes each message whole before a reader can see it.

kombu's own transport creates the message file under its final name, then writes it: a
polling worker could read it empty and stop on the JSON error. Ours writes it aside and
renames it: at the moment of the rename, the queue folder holds no message file yet.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import pytest
from kombu import Connection

import workers.broker as broker


def test_a_message_appears_whole_and_is_read_back(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    broker.install()
    queue = tmp_path / "queue"
    queue.mkdir()
    options = {"data_folder_in": str(queue), "data_folder_out": str(queue), "store_processed": False}
    seen: list[list[str]] = []
    real_replace = os.replace

    def watching_replace(src: Any, dst: Any) -> None:
        seen.append(sorted(os.listdir(queue)))
        real_replace(src, dst)

    monkeypatch.setattr(broker.os, "replace", watching_replace)
    with Connection("filesystem://", transport_options=options) as conn:
        assert isinstance(conn.transport, broker.Transport)
        channel = conn.channel()
        channel._put("q", {"body": "hello"})
        # Just before the rename only the .part file existed: nothing a reader would take.
        assert len(seen) == 1 and len(seen[0]) == 1 and seen[0][0].endswith(".q.msg.part")
        (name,) = os.listdir(queue)
        assert name.endswith(".q.msg")
        assert channel._get("q") == {"body": "hello"}
        assert os.listdir(queue) == []
