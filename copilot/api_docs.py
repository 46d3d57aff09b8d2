"""``GET /docs``: FastAPI's Swagger UI page, its script and styles from the package, not a CDN.

A training lab is often offline, and FastAPI's default page loads Swagger UI from jsDelivr (and
its favicon from fastapi.tiangolo.com), so there it stays blank. The page here points at the
copies in ``static/vendor/`` instead and asks for no favicon. The page itself stays behind the
token like any API route (``copilot.api_security``); the files it loads are the dashboard's
public ``/static/``. A browser opens it as ``/docs?access_token=...``, so the page fetches the
schema with the same query (URL-encoded: nothing the query carries reaches the page's script as
code). ReDoc is not served: it would need a second vendored bundle.
"""

from __future__ import annotations

from urllib.parse import urlencode

from fastapi import Request
from fastapi.openapi.docs import get_swagger_ui_html

__all__ = ["add_docs"]

VENDOR = "/static/vendor"
NO_FAVICON = "data:,"  # an empty icon: the browser asks nobody for one


def add_docs(app) -> None:
    """Serve Swagger UI at ``/docs`` on ``app``, made with ``docs_url=None, redoc_url=None``."""

    @app.get("/docs", include_in_schema=False)
    async def docs(request: Request):
        token = request.query_params.get("access_token")
        schema = app.openapi_url if token is None else f"{app.openapi_url}?{urlencode({'access_token': token})}"
        return get_swagger_ui_html(openapi_url=schema, title=f"{app.title} - API",
                                   swagger_js_url=f"{VENDOR}/swagger-ui-bundle.js",
                                   swagger_css_url=f"{VENDOR}/swagger-ui.css", swagger_favicon_url=NO_FAVICON)
