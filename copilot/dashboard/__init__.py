"""The dashboard: static pages served by the API, fed by ``WS /stream``: the instructor's at ``/``
and ``/progress``, the trainee's chase view at ``/fly`` (three.js, vendored).

``add_pages(app)`` adds the pages (``PAGES``, each with the shared ``HEADER`` in its slot), ``/conventions.json`` (the constants they draw
with, from ``copilot.conventions``) and ``/static``. These carry no flight data, so they need no
Bearer token (``is_public``; ``copilot.api_security.BearerAuth`` lets them through): a browser
cannot send one when it opens a page, nor with the scripts that page loads. Every request the
page then makes for data sends the token (``static/api.js``), which it reads from the address's
fragment (``/#token=...``, never sent to the server) or asks for.
"""

from __future__ import annotations

from pathlib import Path

from starlette.responses import HTMLResponse, JSONResponse
from starlette.staticfiles import StaticFiles

from copilot.conventions import DT, MODES, SCORE_THRESHOLDS, SUBSKILLS
from copilot.skills.decision import PLAN_MODE

__all__ = ["PAGES", "STATIC", "add_pages", "is_public"]

STATIC = Path(__file__).parent / "static"

PAGES = {"/": ("index.html", "Live"), "/progress": ("progress.html", "Progress"), "/fly": ("fly.html", "Fly")}
"""Route -> (page in ``STATIC``, its name in every page's navigation)."""

HEADER_SLOT = "  <!-- the pages and the token form: copilot.dashboard.HEADER -->\n"
HEADER = """  <nav aria-label="pages">
{links}
  </nav>
  <span class="spacer"></span>
  <form id="token-form" hidden>
    <label>API token <input type="password" autocomplete="off" required></label>
    <button type="submit">Connect</button>
  </form>
"""
"""What every page's header holds (``static/api.js`` shows the form when the API wants a token)."""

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


def render_page(route: str) -> str:
    """The page at ``route`` with the shared header in its slot, its own link marked current."""
    current = ' aria-current="page"'
    links = "\n".join(f'    <a href="{path}"{current if path == route else ""}>{name}</a>' for path, (_, name) in PAGES.items())
    file = PAGES[route][0]
    text = (STATIC / file).read_text()
    if HEADER_SLOT not in text:
        raise ValueError(f"{file} has no header slot")
    return text.replace(HEADER_SLOT, HEADER.format(links=links))


def _page(route: str):
    body = render_page(route)  # once: the pages are files of the package

    async def page(request):
        return HTMLResponse(body, headers=PAGE_HEADERS)
    return page


async def _conventions(request):
    return JSONResponse(CONVENTIONS)


def add_pages(app) -> None:
    """Serve the dashboard on ``app``: plain Starlette routes, outside the API's token dependency and schema."""
    for path in PAGES:
        app.add_route(path, _page(path), methods=["GET"], include_in_schema=False)
    app.add_route("/conventions.json", _conventions, methods=["GET"], include_in_schema=False)
    app.mount("/static", StaticFiles(directory=STATIC), name="static")
