"""The suite's groups for parallel runs (pytest-xdist, ``--dist loadgroup``): the tests that share
an expensive session fixture run in one worker, so that it is made once; every other test runs
with the rest of its file (whose module fixtures it shares)."""

from __future__ import annotations

import pytest

#: Session fixtures worth one worker each, in order of precedence: a test using several joins
#: the first one's group.
SHARED_FIXTURES = ("pg_stack", "embedded_stack", "processed", "small_campaign", "tiny_campaign", "s3_server")


def _group(item: pytest.Item) -> str:
    path = str(item.fspath).replace("\\", "/")
    if "/tests/e2e/" in path:
        return "e2e"  # one platform and one browser for every page test
    names = set(getattr(item, "fixturenames", ()))
    for fixture in SHARED_FIXTURES:
        if fixture in names:
            return fixture
    return path.rsplit("/tests/", 1)[-1]


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        item.add_marker(pytest.mark.xdist_group(_group(item)))
