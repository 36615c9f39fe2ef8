"""/docs (Swagger UI) and /redoc (ReDoc) work with no network: in Chromium, with every request
to another host than this machine blocked, each renders every operation of the API's own
schema, nothing even tries to leave (their pages' Content-Security-Policy keeps ReDoc's
sidebar logo from asking its CDN), and Swagger UI's "Try it out" calls the API."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any
from urllib.parse import urlparse

import pytest
from e2e.conftest import ARTIFACTS, VIEWPORT

pytestmark = pytest.mark.e2e

LOCAL = {"127.0.0.1", "localhost", "::1", "[::1]"}
# ReDoc 2's sidebar always asks cdn.redoc.ly for its logo (and hides it when that fails); the
# page's policy refuses it before any request is made, which Chromium reports thus.
REDOC_LOGO_REFUSED = "Loading the image 'https://cdn.redoc.ly/redoc/logo-mini.svg' violates"


@dataclass
class Offline:
    page: Any
    base_url: str
    left: list[str] = field(default_factory=list)  # requests for other hosts (all blocked)
    errors: list[str] = field(default_factory=list)


@pytest.fixture
def offline(browser: Any, platform: Any) -> Iterator[Offline]:
    context = browser.new_context(viewport=VIEWPORT)
    pg = context.new_page()
    watched = Offline(pg, platform.base_url)

    def only_local(route: Any) -> None:
        if urlparse(route.request.url).hostname in LOCAL:
            route.continue_()
        else:
            watched.left.append(route.request.url)
            route.abort()

    context.route("**/*", only_local)
    pg.on("console", lambda m: watched.errors.append(m.text) if m.type == "error" else None)
    pg.on("pageerror", lambda e: watched.errors.append(f"page error: {e}"))
    try:
        yield watched
    finally:
        context.close()


def _artifact(name: str) -> Any:
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    return ARTIFACTS / f"{name}.png"


def schema_operations(platform: Any) -> tuple[set[tuple[str, str]], set[str]]:
    schema = platform.get("/openapi.json")
    operations = {(m, p) for p, ops in schema["paths"].items() for m in ops}
    ids = {op["operationId"] for ops in schema["paths"].values() for op in ops.values()}
    return operations, ids


def test_swagger_ui_renders_every_operation_and_calls_the_api_offline(
    offline: Offline, platform: Any
) -> None:
    operations, _ids = schema_operations(platform)
    offline.page.goto(f"{offline.base_url}/docs", wait_until="load")
    offline.page.wait_for_selector(".opblock", timeout=60_000)
    shown = offline.page.evaluate(
        "() => [...document.querySelectorAll('.opblock')].map(o => ["
        "o.querySelector('.opblock-summary-method').textContent.toLowerCase(),"
        "o.querySelector('.opblock-summary-path').getAttribute('data-path')])"
    )
    assert len(shown) == len(operations) and {tuple(o) for o in shown} == operations
    assert ("get", "/api/v1/campaigns/{campaign_id}/sessions") in operations
    # Try it out: the UI sends the request to this server and shows the answer.
    health = offline.page.locator("#operations-health-health_api_v1_health_get")
    health.locator(".opblock-summary").click()
    health.get_by_role("button", name="Try it out").click()
    health.get_by_role("button", name="Execute").click()
    status = health.locator(".live-responses-table .response .response-col_status")
    status.first.wait_for(timeout=30_000)
    assert status.first.text_content().strip() == "200"
    assert '"status": "ok"' in health.locator(".live-responses-table .microlight").first.text_content()
    offline.page.screenshot(path=str(_artifact("docs-swagger-ui")), full_page=False)
    assert offline.left == [] and offline.errors == []


def test_redoc_renders_every_operation_offline(offline: Offline, platform: Any) -> None:
    _operations, ids = schema_operations(platform)
    offline.page.goto(f"{offline.base_url}/redoc", wait_until="load")
    offline.page.wait_for_selector("[data-section-id*='/operation/']", timeout=60_000)
    sections = offline.page.evaluate(
        "() => [...document.querySelectorAll('[data-section-id*=\"/operation/\"]')]"
        ".map(e => e.getAttribute('data-section-id').split('/operation/')[1])"
    )
    assert len(sections) == len(ids) and set(sections) == ids
    assert (
        offline.page.get_by_text("Upload a campaign (a zip of a campaign folder; sessions/ optional)").count()
        >= 1
    )
    offline.page.screenshot(path=str(_artifact("docs-redoc")), full_page=False)
    assert offline.left == []
    assert all(e.startswith(REDOC_LOGO_REFUSED) for e in offline.errors), offline.errors
