from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
from support.platform import Api, make_api


@pytest.fixture
def api(tmp_path: Path) -> Iterator[Api]:
    """The API on a fresh SQLite file and storage folder, tasks recorded instead of sent."""
    yield from make_api(tmp_path)


@pytest.fixture
def fake_pipeline(monkeypatch: pytest.MonkeyPatch) -> Iterator[object]:
    """flapscope.pipeline replaced by the contract-shaped stand-in of fake_pipeline.py."""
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
