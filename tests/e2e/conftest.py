"""Browser-test fixtures: a small synthetic campaign rendered once, the real platform (API and
Celery worker subprocesses on the embedded default: SQLite, filesystem broker, storage
folder) with that campaign uploaded and processed, and headless Debian Chromium pages that
fail the test on any page error or console error.

The campaign is the ``small`` preset's rig with four states and two revolutions: the
reference, 4 deg collective approached from below and from above, and 4 deg (down) with
1 deg cyclic (so the campaign has cyclic deltas and the sweep has both approaches). A fifth
state, 8 deg collective, is rendered beside it but not uploaded: the upload test sends it
through the page. Screenshots go to test-artifacts/e2e/ at the repository root.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx
import pytest
from e2e.campaign import UPLOADED, write_e2e_campaign, zip_tree
from support.stack import Stack, platform_env

ROOT = Path(__file__).resolve().parents[2]
ARTIFACTS = ROOT / "test-artifacts" / "e2e"
CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]
VIEWPORT = {"width": 1366, "height": 768}  # a laptop screen


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        if "tests/e2e/" in str(item.fspath).replace("\\", "/"):
            item.add_marker(pytest.mark.e2e)


@dataclass
class Platform:
    """The running platform with the e2e campaign processed: ids by session label."""

    stack: Stack
    folder: Path
    campaign_id: str
    sessions: dict[str, str] = field(default_factory=dict)

    @property
    def base_url(self) -> str:
        return self.stack.base_url

    def get(self, path: str) -> Any:
        r = httpx.get(f"{self.base_url}{path}", timeout=60.0)
        r.raise_for_status()
        return r.json()


@pytest.fixture(scope="session")
def campaign_folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_e2e_campaign(tmp_path_factory.mktemp("e2e-campaign") / "campaign")


@pytest.fixture(scope="session")
def platform(campaign_folder: Path, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Platform]:
    """The API and a worker on SQLite and the filesystem broker, the campaign uploaded and processed."""
    home = tmp_path_factory.mktemp("e2e-stack")
    stack = Stack(home, platform_env(home))
    try:
        stack.start(concurrency=2)
        data = zip_tree(campaign_folder, skip=(f"sessions/{UPLOADED}/",))
        r = httpx.post(
            f"{stack.base_url}/api/v1/campaigns",
            content=data,
            headers={"Content-Type": "application/zip", **stack.auth},
            timeout=300.0,
        )
        assert r.status_code == 201, r.text
        created = r.json()
        stack.wait_jobs([s["job_id"] for s in created["sessions"] if s["job_id"]])
        yield Platform(
            stack, campaign_folder, created["id"], {s["label"]: s["id"] for s in created["sessions"]}
        )
    finally:
        stack.stop()


@pytest.fixture(scope="session")
def browser() -> Iterator[Any]:
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=CHROMIUM, headless=True, args=CHROMIUM_ARGS)
        try:
            yield b
        finally:
            b.close()


@dataclass
class Watched:
    """A page and every console error and uncaught page error it reported."""

    page: Any
    base_url: str
    errors: list[str] = field(default_factory=list)

    def goto(self, path: str) -> None:
        response = self.page.goto(f"{self.base_url}{path}", wait_until="load")
        assert response is not None and response.status == 200, f"{path}: {response and response.status}"

    def plot_data(self, element_id: str) -> list[dict[str, Any]]:
        """The traces plotly holds for the element (its ``data``), as JSON."""
        data: list[dict[str, Any]] = self.page.evaluate(
            "(id) => JSON.parse(JSON.stringify(document.getElementById(id).data || []))", element_id
        )
        return data

    def trace(self, element_id: str, meta: str) -> dict[str, Any]:
        """The one trace of the plot whose ``meta`` is ``meta``."""
        found = [t for t in self.plot_data(element_id) if t.get("meta") == meta]
        assert len(found) == 1, f"{element_id}: {len(found)} traces with meta {meta!r}"
        return found[0]

    def wait_plotted(self, element_id: str, *, after: int = 0, timeout_ms: float = 30_000) -> int:
        """Wait until the plot has been drawn more than ``after`` times; its draw count."""
        self.page.wait_for_function(
            "([id, n]) => { const el = document.getElementById(id);"
            " return el && el.dataset.state === 'plotted' && Number(el.dataset.revision) > n; }",
            arg=[element_id, after],
            timeout=timeout_ms,
        )
        return int(self.page.get_attribute(f"#{element_id}", "data-revision") or 0)

    def screenshot(self, name: str) -> Path:
        ARTIFACTS.mkdir(parents=True, exist_ok=True)
        path = ARTIFACTS / f"{name}.png"
        self.page.screenshot(path=str(path), full_page=True)
        return path


@pytest.fixture
def page(browser: Any, platform: Platform) -> Iterator[Watched]:
    """A fresh 1366 x 768 page on the platform; the test fails on any console or page error."""
    context = browser.new_context(viewport=VIEWPORT)
    pg = context.new_page()
    watched = Watched(pg, platform.base_url)
    pg.on(
        "console",
        lambda m: watched.errors.append(f"console {m.type}: {m.text}") if m.type == "error" else None,
    )
    pg.on("pageerror", lambda e: watched.errors.append(f"page error: {e}"))
    try:
        yield watched
    finally:
        context.close()
    assert watched.errors == [], "\n".join(watched.errors)
