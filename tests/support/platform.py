"""Helpers for the platform's tests: zipping folders, an in-process API with a task recorder."""

from __future__ import annotations

import io
import warnings
import zipfile
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from backend import tokens
from backend.app import create_app
from backend.db import TaskMessage
from backend.deps import Platform
from backend.migrate import upgrade
from backend.settings import Settings
from backend.states import TaskName

# Starlette's test client warns, once at import, that it prefers the httpx2 package to the
# locked httpx; the client works the same with either, so that one warning is silenced here.
with warnings.catch_warnings():
    warnings.filterwarnings("ignore", message=r"Using `httpx` with `starlette.testclient`")
    from fastapi.testclient import TestClient


def zip_folder(root: Path, *, prefix: str = "") -> bytes:
    """A zip of every file under ``root`` (paths relative to it, under ``prefix``)."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zf:
        for p in sorted(root.rglob("*")):
            if p.is_file():
                zf.write(p, prefix + p.relative_to(root).as_posix())
    return buf.getvalue()


@dataclass
class Recorder:
    """Stands in for the broker: keeps every task message sent after a commit."""

    sent: list[TaskMessage] = field(default_factory=list)

    def __call__(self, message: TaskMessage) -> None:
        self.sent.append(message)

    def names(self) -> list[str]:
        return [m.name for m in self.sent]


@dataclass
class Api:
    client: TestClient
    platform: Platform
    recorder: Recorder
    token: str

    @property
    def auth(self) -> dict[str, str]:
        return {"Authorization": f"Bearer {self.token}"}

    def post_zip(self, path: str, data: bytes, **kw: Any) -> Any:
        headers = {"Content-Type": "application/zip", **self.auth, **kw.pop("headers", {})}
        return self.client.post(path, content=data, headers=headers, **kw)

    def storage_files(self) -> list[str]:
        return list(self.platform.storage.keys())


def settings_for(home: Path, **overrides: Any) -> Settings:
    return Settings(home=home, _env_file=None, **overrides)  # type: ignore[call-arg]


def make_api(home: Path, **overrides: Any) -> Iterator[Api]:
    settings = settings_for(home, **overrides)
    upgrade(settings.resolved_database_url)
    recorder = Recorder()
    app = create_app(settings, sender=recorder)
    platform: Platform = app.state.platform
    with platform.database.transaction() as db:
        token = tokens.create(db, "tests")
    with TestClient(app) as client:
        yield Api(client, platform, recorder, token)
    platform.database.dispose()


def drain(api: Api, *, limit: int = 1000) -> list[str]:
    """Run every recorded task in this process, in order, until none is left (or ``limit``).

    Returns the names run. Tasks queued by tasks are run too; the order is first in, first
    out, as one worker would take them from the queue.
    """
    from backend.services import live, processing

    ctx = processing.Context(api.platform.database, api.platform.storage, api.platform.settings)
    steps = {
        TaskName.SOLVE_CALIBRATION: processing.solve_calibration,
        TaskName.START_SESSION: processing.start_session,
        TaskName.MEASURE_FRAMES: processing.measure_frames,
        TaskName.FIT_SESSION: processing.fit_session,
        TaskName.LIVE_FIT: live.live_fit,
    }
    ran: list[str] = []
    while api.recorder.sent and len(ran) < limit:
        message = api.recorder.sent.pop(0)
        steps[TaskName(message.name)](ctx, *message.args)
        ran.append(message.name)
    return ran


def install_fake_pipeline(monkeypatch: Any) -> Iterator[Any]:
    """Put support/fake_pipeline.py in the place of flapscope.pipeline for one test."""
    import importlib.util
    import sys

    import flapscope
    from backend.services import processing

    spec = importlib.util.spec_from_file_location(
        "fake_pipeline", Path(__file__).with_name("fake_pipeline.py")
    )
    assert spec is not None and spec.loader is not None
    fake = importlib.util.module_from_spec(spec)
    monkeypatch.setitem(sys.modules, "fake_pipeline", fake)
    spec.loader.exec_module(fake)
    monkeypatch.setitem(sys.modules, "flapscope.pipeline", fake)
    monkeypatch.setattr(flapscope, "pipeline", fake, raising=False)
    processing._MEASURERS.clear()
    yield fake
    processing._MEASURERS.clear()
