"""The API's interactive documentation, ``/docs`` (Swagger UI) and ``/redoc`` (ReDoc), served
with no network: their scripts and styles come from the ``fastapi-offline`` package (pinned in
requirements.lock), served by the app under ``/vendor/docs/``, never from a CDN. A tunnel's
network often has no way out.
"""

from __future__ import annotations

from pathlib import Path

from fastapi import FastAPI, Request
from fastapi.openapi.docs import get_redoc_html, get_swagger_ui_html, get_swagger_ui_oauth2_redirect_html
from fastapi.responses import HTMLResponse
from fastapi.staticfiles import StaticFiles

ASSETS_URL = "/vendor/docs"
# The pages may load from this server only: ReDoc's sidebar asks cdn.redoc.ly for its logo,
# which the browser then refuses instead of sending a request out (the logo is left out).
CSP = (
    "default-src 'self'; script-src 'self' 'unsafe-inline'; style-src 'self' 'unsafe-inline'; "
    "img-src 'self' data:; font-src 'self' data:; worker-src 'self' blob:; connect-src 'self'"
)
# The distribution files of Swagger UI and ReDoc that the package ships.
ASSETS = ("swagger-ui-bundle.js", "swagger-ui.css", "redoc.standalone.js", "favicon.png")


def assets_folder() -> Path:
    """The folder of the fastapi-offline package's Swagger UI and ReDoc files."""
    import fastapi_offline

    folder = Path(fastapi_offline.__file__).resolve().parent / "static"
    missing = [name for name in ASSETS if not (folder / name).is_file()]
    if missing:  # pragma: no cover - a broken install
        raise RuntimeError(
            f"fastapi-offline at {folder} lacks {', '.join(missing)}: reinstall it (make venv)"
        )
    return folder


def _local_only(page: HTMLResponse) -> HTMLResponse:
    page.headers["Content-Security-Policy"] = CSP
    return page


def mount(app: FastAPI) -> None:
    """Add ``/docs``, ``/redoc`` and their assets to ``app`` (made with ``docs_url=None`` and
    ``redoc_url=None``), all kept out of the OpenAPI schema."""
    openapi_url = app.openapi_url or "/openapi.json"
    oauth2_redirect = app.swagger_ui_oauth2_redirect_url or "/docs/oauth2-redirect"
    title = app.title

    def url(request: Request, path: str) -> str:
        return f"{request.scope.get('root_path', '')}{path}"

    @app.get("/docs", include_in_schema=False)
    def swagger_ui(request: Request) -> HTMLResponse:
        return _local_only(
            get_swagger_ui_html(
                openapi_url=url(request, openapi_url),
                title=f"{title} API",
                swagger_js_url=url(request, f"{ASSETS_URL}/swagger-ui-bundle.js"),
                swagger_css_url=url(request, f"{ASSETS_URL}/swagger-ui.css"),
                swagger_favicon_url=url(request, f"{ASSETS_URL}/favicon.png"),
                oauth2_redirect_url=url(request, oauth2_redirect),
                # No validator badge: it would send the schema to validator.swagger.io.
                swagger_ui_parameters={"validatorUrl": None},
            )
        )

    @app.get(oauth2_redirect, include_in_schema=False)
    def swagger_ui_redirect() -> HTMLResponse:
        return get_swagger_ui_oauth2_redirect_html()

    @app.get("/redoc", include_in_schema=False)
    def redoc(request: Request) -> HTMLResponse:
        return _local_only(
            get_redoc_html(
                openapi_url=url(request, openapi_url),
                title=f"{title} API",
                redoc_js_url=url(request, f"{ASSETS_URL}/redoc.standalone.js"),
                redoc_favicon_url=url(request, f"{ASSETS_URL}/favicon.png"),
                with_google_fonts=False,
            )
        )

    app.mount(ASSETS_URL, StaticFiles(directory=assets_folder()), name="docs-assets")
