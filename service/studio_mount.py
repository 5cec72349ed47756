"""Serve Lineup Studio (the single-page web front end) from the FastAPI app.

The studio is plain static files in ``service/studio/`` (ES modules, no build step).
three.js is *not* copied into the repo: it comes from the npm registry through the
project's ``package.json`` / ``package-lock.json`` (``npm ci``) and is served at run time
straight out of ``node_modules/three``:

======================================  ======================================
URL                                     served from
======================================  ======================================
``/studio/``                            ``service/studio/`` (``index.html``)
``/studio/vendor/three/build/``         ``node_modules/three/build/``
``/studio/vendor/three/examples/jsm/``  ``node_modules/three/examples/jsm/``
======================================  ======================================

``index.html`` holds an import map that points the bare specifiers ``three`` and
``three/addons/`` at the two vendor URLs (relative to the page, so the studio also works
behind a path prefix). The URLs mirror the package's own layout (``build/``,
``examples/jsm/``), so the same import map works wherever the package is served from.
Only those two folders are exposed, nothing else of ``node_modules``.

When ``node_modules/three`` is missing (``npm ci`` was not run) the page is replaced by
an HTML error page (HTTP 503) that says which folder is missing and the command that
fixes it, instead of a blank page with a module-loading error in the console.

The location of ``node_modules`` is, in order: the ``node_modules`` argument, the
``LINEUP_NODE_MODULES`` environment variable, then ``<repo root>/node_modules``.
"""

from __future__ import annotations

import html
import os
from pathlib import Path

from fastapi import FastAPI
from fastapi.responses import HTMLResponse, PlainTextResponse, RedirectResponse
from fastapi.staticfiles import StaticFiles
from starlette.requests import Request

#: The studio's own static files (index.html, studio.js, studio.css).
STUDIO_DIR = Path(__file__).resolve().parent / "studio"
#: ``node_modules`` of a source checkout: the repo root holds package.json.
REPO_NODE_MODULES = Path(__file__).resolve().parents[1] / "node_modules"
#: The file whose presence says three.js is installed.
THREE_ENTRY = Path("three") / "build" / "three.module.js"


def find_node_modules(node_modules: str | Path | None = None) -> Path:
    """Where ``node_modules`` is: the argument, ``$LINEUP_NODE_MODULES``, or the repo's."""
    if node_modules is not None:
        return Path(node_modules).resolve()
    env = os.environ.get("LINEUP_NODE_MODULES")
    if env:
        return Path(env).resolve()
    return REPO_NODE_MODULES


def three_missing_reason(node_modules: Path) -> str | None:
    """Why three.js cannot be served from ``node_modules``, or ``None`` when it can."""
    entry = node_modules / THREE_ENTRY
    if not entry.is_file():
        return (
            f"three.js is not installed: {entry} does not exist. Run `npm ci` in the "
            "project root (the directory with package.json), or point LINEUP_NODE_MODULES "
            "at a node_modules folder that contains the 'three' package, then restart "
            "the service."
        )
    if not (node_modules / "three" / "examples" / "jsm").is_dir():
        return f"three.js add-ons are missing: {node_modules / 'three/examples/jsm'}"
    return None


def _error_page(reason: str) -> str:
    """A small self-contained HTML page that explains why the studio cannot start."""
    return f"""<!doctype html>
<html lang="en"><head><meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>Lineup Studio is not available</title>
<style>body{{font:16px/1.5 system-ui,sans-serif;max-width:44rem;margin:3rem auto;padding:0 1rem}}
code{{background:#eee;padding:.1rem .3rem;border-radius:3px}}</style></head>
<body><main><h1>Lineup Studio is not available</h1>
<p role="alert">{html.escape(reason)}</p>
<p>The API itself (<code>/v1/…</code>) is not affected.</p></main></body></html>"""


def mount_studio(
    app: FastAPI, *, prefix: str = "/studio", node_modules: str | Path | None = None
) -> None:
    """Mount Lineup Studio on ``app`` at ``prefix`` (default ``/studio``).

    Call it once from ``create_app()``, after the API routes (order does not matter for
    ``/v1`` because the studio only claims paths under ``prefix``).

    Args:
        app: the FastAPI application.
        prefix: URL path of the studio, without a trailing slash.
        node_modules: folder holding the npm ``three`` package; see the module docstring
            for the default.
    """
    prefix = "/" + prefix.strip("/")
    modules = find_node_modules(node_modules)
    reason = three_missing_reason(modules)

    # `/studio` -> `/studio/`, so the page's relative URLs (studio.js, vendor/...) resolve
    # under the prefix.
    async def to_slash(request: Request) -> RedirectResponse:
        return RedirectResponse(url=str(request.url.replace(path=prefix + "/")), status_code=307)

    app.add_route(prefix, to_slash, methods=["GET", "HEAD"], include_in_schema=False)

    if reason is None:
        three = modules / "three"
        # The more specific mounts come first: Starlette matches routes in order.
        app.mount(
            f"{prefix}/vendor/three/build",
            StaticFiles(directory=three / "build"),
            name="studio-three",
        )
        app.mount(
            f"{prefix}/vendor/three/examples/jsm",
            StaticFiles(directory=three / "examples" / "jsm"),
            name="studio-three-addons",
        )
    else:
        page = _error_page(reason)

        async def missing_page(request: Request) -> HTMLResponse:
            return HTMLResponse(page, status_code=503)

        async def missing_vendor(request: Request) -> PlainTextResponse:
            return PlainTextResponse(reason, status_code=503)

        # Registered before the static mount so they win over index.html.
        for path in (prefix + "/", prefix + "/index.html"):
            app.add_route(path, missing_page, methods=["GET", "HEAD"], include_in_schema=False)
        app.add_route(
            prefix + "/vendor/{rest:path}",
            missing_vendor,
            methods=["GET", "HEAD"],
            include_in_schema=False,
        )

    app.mount(prefix, StaticFiles(directory=STUDIO_DIR, html=True), name="studio")
