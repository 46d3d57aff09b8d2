"""The REST API: its state object without sockets, then a real uvicorn server over httpx and a WebSocket."""

import asyncio
import json
import threading
import time

import httpx
import numpy as np
import pytest
from websockets.sync.client import connect

from copilot.api import ApiError, ApiServer, CopilotState, make_app, parse_api_address
from copilot.conventions import DT, SUBSKILLS
from copilot.skills.bundle import load_bundle
from copilot.skills.decision import DecisionConfig, DecisionCore


@pytest.fixture(scope="module")
def bundle():
    import torch

    torch.set_num_threads(1)
    return load_bundle()


def stepped(bundle, ticks=60, mode="fixed:0.5"):
    core = DecisionCore(bundle, DecisionConfig(mode=mode))
    core.start_session("C", "ann", immediate=True)
    x = np.zeros(12)
    x[:3] = core.sessions.starts["C"]
    for i in range(ticks):
        core.step(i * DT, x, np.array([0.0, 0.0, 0.0, 14.7]))
    return core


def test_state_reads_and_refuses_bad_changes_with_a_reason(bundle):
    state = CopilotState(stepped(bundle))
    skills = state.skills()
    assert set(skills["scores"]) == set(SUBSKILLS) and skills["alpha"] == 0.5 and skills["assistance"] == 0.5
    assert skills["subskill"] in SUBSKILLS and skills["session"]["k"] == 59 and skills["note"] is None
    json.dumps(skills, allow_nan=False)  # plain JSON: no NaN
    with pytest.raises(ApiError) as refused:
        state.start_session({"task": "Q"})
    assert refused.value.status == 400 and "unknown task" in refused.value.reason
    with pytest.raises(ApiError) as refused:
        state.start_session({"trainee": 3})
    assert refused.value.status == 422
    with pytest.raises(ApiError) as refused:
        state.set_mode({"mode": "fixed:2"})
    assert refused.value.status == 400 and state.mode()["mode"] == "fixed:0.5"
    assert state.stop_session()["task"] == "C" and state.session() is None
    assert state.skills()["note"].startswith("no session: scoring only")
    metrics = state.metrics()
    assert "copilot_decisions_total 60" in metrics and 'copilot_decision_latency_seconds_bucket{le="+Inf"} 0' in metrics
    assert state.health()["bundle"]["id"]


def test_api_address_beyond_loopback_needs_a_token():
    assert parse_api_address("127.0.0.1:8000", None) == ("127.0.0.1", 8000)
    assert parse_api_address("localhost:0", None) == ("localhost", 0)
    with pytest.raises(ValueError, match="--api-token"):
        parse_api_address("0.0.0.0:8000", None)
    assert parse_api_address("0.0.0.0:8000", "s3cret") == ("0.0.0.0", 8000)
    with pytest.raises(ValueError, match="HOST:PORT"):
        parse_api_address("8000", None)


class ServerThread:
    """An ApiServer on 127.0.0.1:0 in a thread with its own loop, stepping the core at 50 Hz meanwhile."""

    def __init__(self, state, token=None):
        self.state, self.token = state, token
        self.ready = threading.Event()

    def __enter__(self):
        threading.Thread(target=asyncio.run, args=(self._main(),), daemon=True).start()
        assert self.ready.wait(10)
        return self

    async def _main(self):
        self.loop = asyncio.get_running_loop()
        self.server = ApiServer(make_app(self.state, self.token), "127.0.0.1", 0)
        await self.server.start()
        self.stopped = asyncio.Event()
        self.ready.set()
        core, x, i = self.state.core, self.state.core.last.x, 0
        while not self.stopped.is_set():  # the proxy's ticks, on the same loop as the handlers
            i += 1
            core.step(i * DT, x, np.array([0.0, 0.0, 0.0, 14.7]))
            await asyncio.sleep(DT)
        await self.server.stop()

    @property
    def url(self):
        return f"http://127.0.0.1:{self.server.port}"

    def __exit__(self, *exc):
        self.loop.call_soon_threadsafe(self.stopped.set)


def test_a_real_uvicorn_server_answers_every_route(bundle):
    with ServerThread(CopilotState(stepped(bundle))) as server, httpx.Client(base_url=server.url) as client:
        skills = client.get("/skills").json()
        assert skills["mode"] == "fixed:0.5" and skills["session"]["task"] == "C"
        assert client.put("/mode", json={"mode": "sd-sc"}).json()["mode"] == "sd-sc"
        bad = client.put("/mode", json={"mode": "autopilot"})
        assert bad.status_code == 400 and "unknown mode" in bad.json()["detail"]
        assert client.get("/mode").json()["mode"] == "sd-sc"
        assert client.delete("/session").json()["session"]["task"] == "C"
        assert client.get("/session").json() == {"session": None}
        made = client.post("/session", json={"task": "B", "trainee": "bo"})
        assert made.status_code == 201 and made.json()["session"]["state"] == "armed"
        assert client.post("/session", json={"task": "Z"}).status_code == 400
        assert client.post("/session", json={"task": "C", "start": "later"}).status_code == 422
        go = client.post("/session", json={"task": "C", "trainee": "cy", "start": "now"}).json()["session"]
        assert go["task"] == "C"
        time.sleep(0.1)
        assert client.get("/session").json()["session"]["state"] == "active"  # the clock runs at once
        assert client.post("/session", content=b"not json").status_code == 422
        assert client.get("/health").json()["decision_counts"]["ticks"] >= 60
        metrics = client.get("/metrics")
        assert metrics.headers["content-type"].startswith("text/plain") and "copilot_alpha" in metrics.text
        assert client.get("/docs").status_code == 200 and "/skills" in client.get("/openapi.json").text
        with connect(f"ws://127.0.0.1:{server.server.port}/stream") as ws:
            ticks = [json.loads(ws.recv(timeout=2))["t"] for _ in range(5)]
        assert ticks == sorted(ticks) and ticks[-1] > ticks[0]  # live: the core steps meanwhile


def test_with_a_token_every_route_wants_it(bundle):
    with ServerThread(CopilotState(stepped(bundle, 5)), token="s3cret") as server:
        assert httpx.get(server.url + "/skills").status_code == 401
        ok = httpx.get(server.url + "/skills", headers={"Authorization": "Bearer s3cret"})
        assert ok.status_code == 200
