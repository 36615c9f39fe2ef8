from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
from support.platform import Api, make_api


@pytest.fixture
def api(tmp_path: Path) -> Iterator[Api]:
    """The API on a fresh SQLite file and storage folder, tasks recorded instead of sent."""
    yield from make_api(tmp_path)
