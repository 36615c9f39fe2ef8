from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
from support.platform import Api, install_fake_pipeline, make_api


@pytest.fixture
def api(tmp_path: Path) -> Iterator[Api]:
    """The API on a fresh SQLite file and storage folder, tasks recorded instead of sent."""
    yield from make_api(tmp_path)


@pytest.fixture
def fake_pipeline(monkeypatch: pytest.MonkeyPatch) -> Iterator[object]:
    """flapscope.pipeline replaced by the contract-shaped stand-in of support/fake_pipeline.py."""
    yield from install_fake_pipeline(monkeypatch)
