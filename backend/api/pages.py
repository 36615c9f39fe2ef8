"""The dashboard's pages and files (frontend/, another module's work), served by the API.

``/``, ``/campaigns/{id}``, ``/sessions/{id}`` and ``/compare`` answer with the page of
that name in frontend/ (``campaigns.html`` ...) or else ``index.html``; the folder is
also served whole under ``/static``, and plotly.js from the plotly package under
``/vendor/plotly.min.js`` (no CDN, no build step). Without a frontend/ folder the pages
say where the API and its documentation are.
"""

from __future__ import annotations

from pathlib import Path

from fastapi import APIRouter, FastAPI
from fastapi.responses import FileResponse, HTMLResponse, Response
from fastapi.staticfiles import StaticFiles

FRONTEND = Path(__file__).resolve().parents[2] / "frontend"

_PLACEHOLDER = """<!doctype html><html lang="en"><head><meta charset="utf-8"><title>Flapscope</title></head>
<body><h1>Flapscope</h1><p>The dashboard is not installed here. The REST API is at
<a href="/api/v1/campaigns">/api/v1/campaigns</a>; its documentation at <a href="/docs">/docs</a>.</p>
</body></html>"""


def _plotly_js() -> Path | None:
    try:
        import plotly
    except ImportError:  # pragma: no cover - plotly is a dependency
        return None
    path = Path(plotly.__file__).parent / "package_data" / "plotly.min.js"
    return path if path.is_file() else None


_PAGES: dict[Path, tuple[tuple[int, int], bytes]] = {}


def _page_bytes(path: Path) -> bytes | None:
    """The page's bytes, read again only when the file changes (its mtime and size)."""
    try:
        st = path.stat()
    except OSError:
        return None
    stamp = (st.st_mtime_ns, st.st_size)
    kept = _PAGES.get(path)
    if kept is not None and kept[0] == stamp:
        return kept[1]
    try:
        body = path.read_bytes()
    except OSError:
        return None
    _PAGES[path] = (stamp, body)
    return body


def _page(name: str, folder: Path) -> Response:
    for candidate in (folder / f"{name}.html", folder / "index.html"):
        body = _page_bytes(candidate)
        if body is not None:
            return Response(body, media_type="text/html")
    return HTMLResponse(_PLACEHOLDER)


def mount(app: FastAPI, folder: Path = FRONTEND) -> None:
    """Add the dashboard's routes to ``app`` (kept out of the OpenAPI schema)."""
    router = APIRouter(include_in_schema=False)

    @router.get("/")
    async def index() -> Response:
        return _page("index", folder)

    @router.get("/campaigns/{campaign_id}")
    async def campaign_page(campaign_id: str) -> Response:
        return _page("campaign", folder)

    @router.get("/sessions/{session_id}")
    async def session_page(session_id: str) -> Response:
        return _page("session", folder)

    @router.get("/compare")
    async def compare_page() -> Response:
        return _page("compare", folder)

    plotly_js = _plotly_js()
    if plotly_js is not None:

        @router.get("/vendor/plotly.min.js")
        def plotly() -> Response:
            return FileResponse(plotly_js, media_type="text/javascript")

    app.include_router(router)
    if folder.is_dir():
        app.mount("/static", StaticFiles(directory=folder), name="static")
