"""What stands between an API client and the co-pilot: the bearer token, the body limit, a stalled reader.

Two plain ASGI middlewares wrap the whole app, so they cover every route, FastAPI's own
(``/docs``, ``/openapi.json``), mounted static files and unknown paths alike, where a FastAPI
dependency would miss all but the declared routes:

- ``BearerAuth`` answers 401 unless the request carries ``Authorization: Bearer <token>``
  (compared in constant time). A browser cannot set that header on a page load or a WebSocket,
  so a GET or a WebSocket handshake may carry the token as ``?access_token=`` instead
  (RFC 6750 section 2.3); a change (POST, PUT, DELETE) needs the header. The paths ``public``
  names (the dashboard's pages and scripts, which carry no data) are served to any GET: a page
  cannot put the token in the URLs of the scripts it loads.
- ``BodyLimit`` answers 413 to a body over the limit: a declared ``Content-Length`` is refused
  unread, a chunked body is read only up to the limit.

``cut_stalled_writers`` gives uvicorn's WebSocket protocol a write deadline: a client that
stops reading is disconnected once the server's write buffer has stayed full for
``STALL_S``, instead of holding the connection (and its buffers) for ever.
"""

from __future__ import annotations

import hmac
import json
import re
from urllib.parse import parse_qsl

__all__ = ["BearerAuth", "BodyLimit", "check_api_token", "cut_stalled_writers", "document_bearer"]

MIN_TOKEN_LENGTH = 16
MIN_TOKEN_SYMBOLS = 8  # distinct characters: refuses "aaaaaaaaaaaaaaaa" and "abababababababab"
TOKEN68 = re.compile(r"[A-Za-z0-9._~+/-]+=*")  # what a Bearer header can carry (RFC 6750 section 2.1)
MAKE_ONE = "make one with: python -c 'import secrets; print(secrets.token_urlsafe(24))'"
STALL_S = 5.0  # s a WebSocket client may leave the server's write buffer full


def check_api_token(token: str | None) -> str | None:
    """``token`` if it is fit to guard the API (None: no token), else ValueError saying why."""
    if token is None:
        return None
    if len(token) < MIN_TOKEN_LENGTH or len(set(token)) < MIN_TOKEN_SYMBOLS:
        raise ValueError(f"--api-token is too weak: give at least {MIN_TOKEN_LENGTH} characters with "
                         f"{MIN_TOKEN_SYMBOLS} different ones ({MAKE_ONE})")
    if not TOKEN68.fullmatch(token):
        raise ValueError(f"--api-token must be letters, digits and -._~+/ as a Bearer header carries it ({MAKE_ONE})")
    return token


async def _answer(send, status: int, detail: str, headers: tuple[tuple[bytes, bytes], ...] = ()) -> None:
    body = json.dumps({"detail": detail}).encode()
    await send({"type": "http.response.start", "status": status,
                "headers": [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode()),
                            *headers]})
    await send({"type": "http.response.body", "body": body})


def _header(scope, name: bytes) -> bytes | None:
    return next((value for key, value in scope["headers"] if key == name), None)


class BearerAuth:
    """Every HTTP request and WebSocket handshake needs the token (module docstring)."""

    REASON = "missing or wrong bearer token"

    def __init__(self, app, token: str, public=lambda path: False):
        self.app, self.public = app, public
        self.header, self.token = f"Bearer {token}".encode(), token.encode()

    def _authorised(self, scope) -> bool:
        if scope["type"] == "http" and scope["method"] in ("GET", "HEAD") and self.public(scope["path"]):
            return True
        header = _header(scope, b"authorization")
        if header is not None:
            return hmac.compare_digest(header, self.header)
        if scope["type"] == "websocket" or scope["method"] in ("GET", "HEAD"):
            query = parse_qsl(scope["query_string"].decode("latin-1"))
            given = next((value for key, value in query if key == "access_token"), None)
            return given is not None and hmac.compare_digest(given.encode(), self.token)
        return False

    async def __call__(self, scope, receive, send):
        if scope["type"] not in ("http", "websocket") or self._authorised(scope):
            return await self.app(scope, receive, send)
        if scope["type"] == "http":
            return await _answer(send, 401, self.REASON, ((b"www-authenticate", b"Bearer"),))
        if "websocket.http.response" in scope.get("extensions", {}):  # a 401 for the handshake
            return await _answer(lambda message: send({**message, "type": "websocket." + message["type"]}),
                                 401, self.REASON, ((b"www-authenticate", b"Bearer"),))
        await send({"type": "websocket.close", "code": 1008})  # the server answers the handshake 403


class BodyLimit:
    """A request body over ``limit`` bytes gets 413 and the connection is closed (module docstring)."""

    def __init__(self, app, limit: int):
        self.app, self.limit = app, limit

    async def _too_large(self, send) -> None:
        await _answer(send, 413, f"request body over {self.limit} bytes", ((b"connection", b"close"),))

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        length = _header(scope, b"content-length")
        if length is not None:  # uvicorn (h11) has checked it is a number and will not pass more
            if int(length) > self.limit:
                return await self._too_large(send)
            return await self.app(scope, receive, send)
        if _header(scope, b"transfer-encoding") is None:  # no body
            return await self.app(scope, receive, send)
        read, size = [], 0
        while True:  # chunked: read it here, at most limit bytes and one chunk
            message = await receive()
            read.append(message)
            size += len(message.get("body", b""))
            if size > self.limit:
                return await self._too_large(send)
            if message["type"] != "http.request" or not message.get("more_body", False):
                break

        async def replay():
            return read.pop(0) if read else await receive()

        await self.app(scope, replay, send)


def document_bearer(app) -> None:
    """Declare the bearer token in ``app``'s OpenAPI schema (``BearerAuth`` enforces it)."""
    build = app.openapi

    def openapi() -> dict:
        if app.openapi_schema is None:
            schema = build()
            schema.setdefault("components", {})["securitySchemes"] = {"bearer": {"type": "http", "scheme": "bearer"}}
            schema["security"] = [{"bearer": []}]
        return app.openapi_schema

    app.openapi = openapi


def cut_stalled_writers(protocol: type) -> type:
    """A subclass of uvicorn's WebSocket ``protocol`` that aborts a connection whose write buffer
    stays full (asyncio's ``pause_writing``) for ``STALL_S``: uvicorn's own keepalive would only
    *close* it, which waits for that buffer to drain, for ever if the client never reads."""

    class StallCutting(protocol):
        stall = None

        def pause_writing(self) -> None:
            super().pause_writing()
            self.stall = self.loop.call_later(STALL_S, self.transport.abort)

        def resume_writing(self) -> None:
            self.stall.cancel()
            super().resume_writing()

        def connection_lost(self, exc) -> None:
            if self.stall is not None:
                self.stall.cancel()
            super().connection_lost(exc)

    return StallCutting
