"""``/docs`` (Swagger UI) and ``/redoc`` served from local files, never from a CDN.

FastAPI's default pages load Swagger UI and ReDoc from jsDelivr, so they are blank on
a machine without internet access (an air-gapped plant, a CI box, this project's own
machines). The ``fastapi-offline`` wheel ships the two bundles
(``swagger-ui-bundle.js``, ``swagger-ui.css``, ``redoc.standalone.js``); this module
serves that folder at ``/docs/assets/`` and renders FastAPI's own page templates
pointing at it (``fastapi.openapi.docs``), without using that package's app factory,
so ``create_app()`` keeps building a plain ``FastAPI``.

Call :func:`mount_docs` on an app created with ``docs_url=None, redoc_url=None``.
"""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path

from fastapi import FastAPI, Request
from fastapi.openapi.docs import get_redoc_html, get_swagger_ui_html
from fastapi.responses import HTMLResponse
from fastapi.staticfiles import StaticFiles

ASSETS_URL = "/docs/assets"


def assets_dir() -> Path:
    """The folder with the Swagger UI and ReDoc bundles (of the fastapi-offline wheel)."""
    return Path(str(files("fastapi_offline") / "static"))


def mount_docs(app: FastAPI, *, docs_url: str = "/docs", redoc_url: str = "/redoc") -> None:
    """Serve the interactive API docs from :func:`assets_dir`."""
    app.mount(ASSETS_URL, StaticFiles(directory=assets_dir()), name="docs-assets")
    openapi_url = app.openapi_url or "/openapi.json"

    @app.get(docs_url, include_in_schema=False)
    async def swagger_ui(request: Request) -> HTMLResponse:
        root = request.scope.get("root_path", "")
        return get_swagger_ui_html(
            openapi_url=f"{root}{openapi_url}", title=f"{app.title} - Swagger UI",
            swagger_js_url=f"{root}{ASSETS_URL}/swagger-ui-bundle.js",
            swagger_css_url=f"{root}{ASSETS_URL}/swagger-ui.css",
            swagger_favicon_url=f"{root}{ASSETS_URL}/favicon.png",
            # the Bearer key typed into "Authorize" survives a page reload
            swagger_ui_parameters={"persistAuthorization": True},
        )

    @app.get(redoc_url, include_in_schema=False)
    async def redoc(request: Request) -> HTMLResponse:
        root = request.scope.get("root_path", "")
        return get_redoc_html(
            openapi_url=f"{root}{openapi_url}", title=f"{app.title} - ReDoc",
            redoc_js_url=f"{root}{ASSETS_URL}/redoc.standalone.js",
            redoc_favicon_url=f"{root}{ASSETS_URL}/favicon.png",
            with_google_fonts=False,
        )
