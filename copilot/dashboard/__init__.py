"""The dashboard: static pages served by the API, fed by ``WS /stream``: the instructor's at ``/``
and ``/progress``, the trainee's chase view at ``/fly`` (three.js, vendored).

``add_pages(app)`` adds the pages (``PAGES``), ``/conventions.json`` (the constants they draw
with, from ``copilot.conventions``) and ``/static``. These carry no flight data, so they need no
Bearer token (``is_public``; ``copilot.api_security.BearerAuth`` lets them through): a browser
cannot send one when it opens a page, nor with the scripts that page loads. Every request the
page then makes for data sends the token (``static/api.js``), which it reads from the address's
fragment (``/#token=...``, never sent to the server) or asks for.
"""

from __future__ import annotations

from pathlib import Path

from starlette.responses import FileResponse, JSONResponse
from starlette.staticfiles import StaticFiles

from copilot.conventions import DT, MODES, SCORE_THRESHOLDS, SUBSKILLS
from copilot.skills.decision import PLAN_MODE

__all__ = ["PAGES", "STATIC", "add_pages", "is_public"]

STATIC = Path(__file__).parent / "static"

PAGES = {"/": "index.html", "/progress": "progress.html", "/fly": "fly.html"}
"""Route -> page in ``STATIC``."""

PAGE_HEADERS = {  # scripts and styles only from the co-pilot itself; not framed; no referrer leaves
    "Content-Security-Policy": "default-src 'self'; img-src 'self' data:; object-src 'none'; base-uri 'none'; "
                               "frame-ancestors 'none'; form-action 'self'",
    "Referrer-Policy": "no-referrer",
    "X-Content-Type-Options": "nosniff",
    "Cache-Control": "no-cache",
}

CONVENTIONS = {"subskills": SUBSKILLS, "score_thresholds": SCORE_THRESHOLDS, "modes": (*MODES, PLAN_MODE), "tick_s": DT}


def is_public(path: str) -> bool:
    """Whether a GET of ``path`` is the dashboard's (a page, its constants, a file under ``/static/``)."""
    return path in PAGES or path == "/conventions.json" or path.startswith("/static/")


def _page(name: str):
    async def page(request):
        return FileResponse(STATIC / name, headers=PAGE_HEADERS)
    return page


async def _conventions(request):
    return JSONResponse(CONVENTIONS)


def add_pages(app) -> None:
    """Serve the dashboard on ``app``: plain Starlette routes, outside the API's token dependency and schema."""
    for path, name in PAGES.items():
        app.add_route(path, _page(name), methods=["GET"], include_in_schema=False)
    app.add_route("/conventions.json", _conventions, methods=["GET"], include_in_schema=False)
    app.mount("/static", StaticFiles(directory=STATIC), name="static")
