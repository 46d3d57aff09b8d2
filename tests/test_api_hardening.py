"""The API under bad requests, over a real uvicorn server on a real decision core (the shipped bundle).

Malformed bodies, huge bodies (declared and chunked), WebSocket clients that talk or never read,
then an OpenAPI-driven property test (schemathesis) over every operation, and a flight through
the real proxy while bad requests arrive.
"""

import json
import socket
import subprocess
import sys
import time
from pathlib import Path

import api_abuse
import httpx
import pytest
import schemathesis
from api_abuse import BAD_BODIES, http_head, reply
from hypothesis import HealthCheck, given, settings
from schemathesis import GenerationMode
from test_api import TOKEN, ServerThread, bundle, stepped  # noqa: F401 (bundle: the fixture)
from test_copilot_e2e import scripted
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

import copilot.api
import copilot.api_security
from copilot.api import CopilotState
from copilot.api_models import MAX_BODY, MAX_MESSAGE
from copilot.skills.decision import parse_mode


@pytest.fixture(scope="module")
def server(bundle):  # noqa: F811 (the fixture imported above)
    with ServerThread(CopilotState(stepped(bundle)), token=TOKEN) as server:
        yield server


@pytest.fixture
def client(server):
    with httpx.Client(base_url=server.url, headers={"Authorization": f"Bearer {TOKEN}"}) as client:
        yield client


def sane(server, client) -> dict:
    """The co-pilot after the abuse: a valid mode, a live core, a session that still reports."""
    ticks = server.state.core.counts["ticks"]
    mode = client.get("/mode").json()["mode"]
    assert parse_mode(mode) == mode
    session = client.get("/session").json()["session"]
    assert session is None or session["state"] in ("armed", "ready", "active", "ended")
    assert client.get("/skills").json()["mode"] == mode
    time.sleep(0.1)
    assert server.state.core.counts["ticks"] > ticks  # the loop kept ticking
    return {"mode": mode, "session": session}


def test_malformed_bodies_get_a_4xx_with_a_reason_and_change_nothing(server, client):
    before = sane(server, client)
    for method, path, body, status in BAD_BODIES:
        answer = client.request(method, path, content=body, headers={"Content-Type": "application/json"})
        assert answer.status_code == status, (body[:40], answer.text[:200])
        assert answer.json()["detail"], body[:40]
    assert "extra_forbidden" in client.put("/mode", json={"mode": "nsc", "x": 1}).text
    assert sane(server, client)["mode"] == before["mode"]


def test_a_huge_body_is_refused_unread_and_the_connection_closed(server, client):
    port = server.server.port
    with socket.create_connection(("127.0.0.1", port), timeout=5) as s:  # 1 GB declared, 1 KB sent
        s.sendall(http_head("POST", str(10**9), TOKEN) + b"x" * 1024)
        answer = reply(s)
    assert answer.startswith(b"HTTP/1.1 413") and b"over 16384 bytes" in answer
    with socket.create_connection(("127.0.0.1", port), timeout=5) as s:  # chunked: no length to refuse on
        s.sendall(http_head("PUT", token=TOKEN))
        with pytest.raises(OSError):  # BrokenPipe or ConnectionReset once the server has answered and closed
            for _ in range(1000):  # 4 MB offered in 4 KiB chunks
                s.sendall(b"1000\r\n" + b" " * 4096 + b"\r\n")
        answer = reply(s)
    assert answer.startswith(b"HTTP/1.1 413")
    chunked = client.put("/mode", content=iter([b'{"mode": ', b'"md-sc"}']),  # a small chunked body passes
                         headers={"Content-Type": "application/json"})
    assert chunked.status_code == 200 and chunked.json()["mode"] == "md-sc"
    sane(server, client)


def test_a_stream_client_that_talks_is_closed(server):
    url = f"ws://127.0.0.1:{server.server.port}/stream?access_token={TOKEN}"
    with connect(url) as ws:
        json.loads(ws.recv(timeout=2))
        ws.send("junk")
        with pytest.raises(ConnectionClosed):
            while True:
                ws.recv(timeout=2)
    assert ws.protocol.close_code == 1003 and ws.protocol.close_reason == "this stream takes no messages"
    with connect(url, max_size=None) as ws:
        ws.send("x" * (MAX_MESSAGE + 1))
        with pytest.raises(ConnectionClosed):
            while True:
                ws.recv(timeout=2)
    assert ws.protocol.close_code == 1009  # too big: refused by the protocol before it is buffered


def test_a_stream_client_that_never_reads_is_cut_off_with_bounded_buffers(server, client, monkeypatch):
    big = {"pad": "x" * 32768}  # fill the kernel's buffers in a second, not minutes
    read = server.state.read  # what /stream sends: the snapshot's skills
    monkeypatch.setattr(server.state, "read", lambda name: big if name == "skills" else read(name))
    monkeypatch.setattr(copilot.api, "STREAM_HZ", 1000.0)
    monkeypatch.setattr(copilot.api_security, "STALL_S", 0.5)
    connections = server.server.server.server_state.connections
    before = set(connections)
    with socket.socket() as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        s.connect(("127.0.0.1", server.server.port))
        s.sendall(f"GET /stream?access_token={TOKEN} HTTP/1.1\r\nHost: 127.0.0.1\r\nUpgrade: websocket\r\n"
                  "Connection: Upgrade\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n"
                  "Sec-WebSocket-Version: 13\r\n\r\n".encode())
        deadline, buffered, cut = time.monotonic() + 30, 0, False
        while time.monotonic() < deadline and not cut:  # never read; watch the server's side
            streams = [c for c in set(connections) - before if hasattr(c, "conn")]
            buffered = max([buffered, *(c.transport.get_write_buffer_size() for c in streams)])
            cut = buffered > 0 and not streams
            time.sleep(0.01)
    assert cut, "the server still holds a client that never reads"
    assert buffered <= 64 * 1024 + len(json.dumps(big)) + 16  # asyncio's high-water mark, one message over at most
    monkeypatch.undo()
    sane(server, client)


def test_every_operation_under_generated_requests_keeps_to_its_schema_and_the_co_pilot_sane(server, client):
    """Positive and negative cases for every operation: no 5xx, answers as documented, auth enforced."""
    loaded = schemathesis.openapi.from_url(server.url + "/openapi.json", headers={"Authorization": f"Bearer {TOKEN}"})
    operations = [result.ok() for result in loaded.get_all_operations()]
    assert {op.label for op in operations} >= {"GET /skills", "PUT /mode", "POST /session", "DELETE /session",
                                               "GET /health", "GET /metrics"}
    for operation in operations:
        for mode in GenerationMode:
            @settings(max_examples=15, deadline=None, database=None,
                      suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
            @given(case=operation.as_strategy(generation_mode=mode))
            def check(case):
                case.call_and_validate(base_url=server.url, headers={"Authorization": f"Bearer {TOKEN}"})

            check()
    sane(server, client)
    armed = client.post("/session", json={"task": "C", "trainee": "after", "start": "now"})
    assert armed.status_code == 201 and client.put("/mode", json={"mode": "fixed:0.5"}).status_code == 200
    time.sleep(0.1)
    assert client.get("/skills").json()["session"]["state"] == "active"  # a session still runs after all that


class BadRequests:
    """``tests/api_abuse.py`` in its own process against ``api`` for ``seconds``; ``result`` once left."""

    def __init__(self, api: str, seconds: float = 3.0):
        self.args = [sys.executable, str(Path(api_abuse.__file__)), api, str(seconds)]

    def __enter__(self):
        self.process = subprocess.Popen(self.args, stdout=subprocess.PIPE, text=True)
        return self

    def __exit__(self, *exc):
        try:
            out, _ = self.process.communicate(timeout=60)  # it ends by itself after ``seconds``
        finally:
            if self.process.poll() is None:  # never left running past its test
                self.process.kill()
                self.process.communicate()
        assert self.process.returncode == 0
        self.result = json.loads(out)


def test_bad_requests_during_a_flight_change_nothing_in_the_command_flow():
    """As the working-MPC control of test_copilot_e2e: every pilot frame answered and re-encoded, no fallback
    but a busy machine's, the session run; and the mode and session untouched by the bad requests."""
    assert api_abuse.MAX_BODY == MAX_BODY
    watches = []

    def meanwhile(api):
        watches.append(BadRequests(api))
        return watches[-1]

    sent, got, counts, session = scripted("fixed:0.5", meanwhile=meanwhile)
    bad = watches[0].result
    assert len(bad["statuses"]) > len(BAD_BODIES), bad
    assert all(status == want for status, want in bad["statuses"]), bad["statuses"]
    assert session.state == "active" and session.k > 50
    assert len(got) >= len(sent) and len(set(sent) - set(got)) > 50
    assert set(counts) <= {"late", "mpc_failed", "stale_telemetry"}, counts  # a busy machine's, as without them
    assert bad["mode"] == "fixed:0.5" and bad["session"]["task"] == "C" and bad["session"]["state"] == "active"
