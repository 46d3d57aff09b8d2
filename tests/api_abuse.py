"""Bad requests for the co-pilot's API, and a client that sends them from its own process.

``python tests/api_abuse.py URL SECONDS`` sends every bad body, a huge one and a talking /stream
client, about 100 requests a second, for SECONDS; then prints JSON: each answer's (got, expected)
status or close code, and the mode and session it finds afterwards. Its own process, so the
co-pilot under test shares no GIL with it (a thread beside the co-pilot would slow its MPC).
"""

import json
import socket
import sys
import time

import httpx
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

MAX_BODY = 16 * 1024  # copilot.api.MAX_BODY; tests/test_api_hardening.py checks they agree

BAD_BODIES = [  # (method, path, body, what FastAPI or the middleware answers)
    ("PUT", "/mode", b"not json", 422),
    ("PUT", "/mode", b'{"mode": "sd-sc"', 422),  # truncated
    ("PUT", "/mode", b"[]", 422),
    ("PUT", "/mode", b"null", 422),
    ("PUT", "/mode", b"", 422),
    ("PUT", "/mode", b'{"mode": 1}', 422),
    ("PUT", "/mode", b'{"mode": ["sd-sc"]}', 422),
    ("PUT", "/mode", b'{"mode": "fixed:NaN"}', 422),
    ("PUT", "/mode", b'{"mode": "fixed:1.5"}', 422),
    ("PUT", "/mode", b'{"mode": "sd-sc", "force": true}', 422),  # an unknown field
    ("PUT", "/mode", b'{"mode": "\xff\xfe"}', 400),  # not UTF-8: FastAPI cannot parse it
    ("POST", "/session", b'{"task": "C", "trainee": 7}', 422),
    ("POST", "/session", b'{"task": "c"}', 422),
    ("POST", "/session", b'{"task": "C", "start": true}', 422),
    ("POST", "/session", b'{"task": "C", "trainee": "' + b"x" * 65 + b'"}', 422),
    ("POST", "/session", b'{"task": "C", "trainee": "ann\\u0000"}', 422),
    ("POST", "/session", b'{"task": "C", "immediate": true}', 422),
    ("POST", "/session", b'{"task": "C", "trainee": "' + b"x" * MAX_BODY + b'"}', 413),
    ("POST", "/session", b"[" * 8000 + b"]" * 8000, 400),  # nested too deep for json.loads, under the limit
]


def http_head(method: str, length: str | None = None, token: str | None = None) -> bytes:
    """A request head for /session with a declared ``length``, or chunked."""
    framing = f"Content-Length: {length}" if length else "Transfer-Encoding: chunked"
    auth = f"Authorization: Bearer {token}\r\n" if token else ""
    return (f"{method} /session HTTP/1.1\r\nHost: 127.0.0.1\r\n{auth}"
            f"Content-Type: application/json\r\n{framing}\r\n\r\n").encode()


def reply(s: socket.socket) -> bytes:
    """All the server sends until it closes the connection."""
    data = b""
    while chunk := s.recv(65536):
        data += chunk
    return data




def abuse(api: str, seconds: float) -> dict:
    port, statuses = int(api.rsplit(":", 1)[1]), []
    end = time.monotonic() + seconds
    with httpx.Client(base_url=api) as client:
        while time.monotonic() < end:
            for method, path, body, status in BAD_BODIES:
                answer = client.request(method, path, content=body, headers={"Content-Type": "application/json"})
                statuses.append((answer.status_code, status))
                time.sleep(0.01)
            with socket.create_connection(("127.0.0.1", port), timeout=5) as s:
                s.sendall(http_head("POST", str(10**9)) + b"x" * 1024)
                statuses.append((int(reply(s).split()[1]), 413))
            with connect(api.replace("http", "ws") + "/stream") as ws:
                ws.send("junk")
                try:
                    while True:
                        ws.recv(timeout=2)
                except ConnectionClosed:
                    statuses.append((ws.protocol.close_code, 1003))
        return {"statuses": statuses, "mode": client.get("/mode").json()["mode"],
                "session": client.get("/session").json()["session"]}


if __name__ == "__main__":
    print(json.dumps(abuse(sys.argv[1], float(sys.argv[2]))))
