"""The embedded default's broker: kombu's filesystem transport, with messages written atomically.

kombu's filesystem transport creates a message file under its final name and then writes
it; a worker polling the folder may take the file in between and read it empty, and its
JSON decoding error stops the worker (seen under load in the embedded-broker tests). Here a
message is written under a name the queue does not read (``.part``), then renamed to its
final name in one step (``os.replace``): a reader sees the whole message or none.
"""

from __future__ import annotations

import contextlib
import os
import uuid
from time import monotonic
from typing import Any

from kombu.exceptions import ChannelError
from kombu.transport import TRANSPORT_ALIASES, filesystem
from kombu.utils.encoding import str_to_bytes
from kombu.utils.json import dumps


class Channel(filesystem.Channel):  # type: ignore[misc]
    def _put(self, queue: str, payload: Any, **kwargs: Any) -> None:
        """Put ``payload`` onto ``queue``: written aside, then renamed into the queue folder."""
        name = f"{round(monotonic() * 1000)}_{uuid.uuid4()}.{queue}.msg"
        final = os.path.join(self.data_folder_out, name)
        part = f"{final}.part"  # ends in .part: never matched as a message of ``queue``
        try:
            with open(part, "wb") as fh:
                fh.write(str_to_bytes(dumps(payload)))
            os.replace(part, final)
        except OSError as exc:
            with contextlib.suppress(OSError):
                os.unlink(part)
            raise ChannelError(f"Cannot add file {final!r} to directory") from exc


class Transport(filesystem.Transport):  # type: ignore[misc]
    Channel = Channel


def install() -> None:
    """Make ``filesystem://`` mean this transport in this process (producer and worker alike)."""
    TRANSPORT_ALIASES["filesystem"] = "workers.broker:Transport"
