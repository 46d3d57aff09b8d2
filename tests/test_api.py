"""The REST API: its state object without sockets, then a real uvicorn server over httpx and a WebSocket."""

import asyncio
import json
import os
import subprocess
import sys
import time

import httpx
import numpy as np
import pytest
from websockets.exceptions import InvalidStatus
from websockets.sync.client import connect

from copilot.api import ApiError, ApiServer, CopilotState, make_app, parse_api_address
from copilot.conventions import DT, SUBSKILLS
from copilot.loop_thread import LoopThread
from copilot.skills.bundle import load_bundle
from copilot.skills.decision import DecisionConfig, DecisionCore


@pytest.fixture(scope="module")
def bundle():
    import torch

    torch.set_num_threads(1)
    return load_bundle()


def stepped(bundle, ticks=60, mode="fixed:0.5"):
    core = DecisionCore(bundle, DecisionConfig(mode=mode).on_simulated_clock())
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
        state.start_session("Q")
    assert refused.value.status == 400 and "unknown task" in refused.value.reason
    with pytest.raises(ApiError) as refused:
        state.set_mode("fixed:2")
    assert refused.value.status == 400 and state.mode()["mode"] == "fixed:0.5"
    assert state.stop_session()["task"] == "C" and state.session() is None
    assert state.skills()["note"].startswith("no session: scoring only")
    metrics = state.metrics()
    assert "copilot_decisions_total 60" in metrics and 'copilot_decision_latency_seconds_bucket{le="+Inf"} 0' in metrics
    assert state.health()["bundle"]["id"]


def test_health_says_why_the_co_pilot_passes_through_non_finite_telemetry(bundle):
    from pymavlink.dialects.v20 import common

    from copilot.proxy import Proxy, ProxyConfig

    proxy = Proxy(ProxyConfig(stats_every_s=0))  # not started: its core is fed by hand
    vehicle = common.MAVLink(None, 1, 1)
    proxy.core.receive("vehicle", vehicle.attitude_encode(0, 0, 0, float("nan"), 0, 0, 0).pack(vehicle), 0.0)
    health = CopilotState(stepped(bundle), proxy, clock=lambda: 0.1).health()
    proxy.close()
    assert health["status"] == "non_finite_telemetry"
    assert health["telemetry"] == {"refused": {"ATTITUDE": 1}, "refusing": ["ATTITUDE"]}


TOKEN = "kV3q-9xZ_t2LmW7pRb4N"


def test_api_address_beyond_loopback_needs_a_strong_token():
    assert parse_api_address("127.0.0.1:8000", None) == ("127.0.0.1", 8000)
    assert parse_api_address("localhost:0", None) == ("localhost", 0)
    with pytest.raises(ValueError, match="--api-token"):
        parse_api_address("0.0.0.0:8000", None)
    assert parse_api_address("0.0.0.0:8000", TOKEN) == ("0.0.0.0", 8000)
    assert parse_api_address("[::]:8000", TOKEN) == ("::", 8000)
    for weak in ("", "s3cret", "a" * 32, "abab" * 8):  # empty, short, few different characters
        with pytest.raises(ValueError, match="too weak"):
            parse_api_address("0.0.0.0:8000", weak)
    with pytest.raises(ValueError, match="too weak"):  # a given token must be strong on loopback too
        parse_api_address("127.0.0.1:8000", "s3cret")
    with pytest.raises(ValueError, match="letters, digits"):  # it could not travel in a header
        parse_api_address("0.0.0.0:8000", "kV3q 9xZ t2LmW7pRb4N\n")
    with pytest.raises(ValueError, match="HOST:PORT"):
        parse_api_address("8000", None)


def test_copilot_proxy_takes_the_token_from_the_environment_and_refuses_a_weak_one():
    result = subprocess.run([sys.executable, "-m", "copilot.cli", "proxy", "--api", "0.0.0.0:0"], capture_output=True,
                            text=True, timeout=60, env={**os.environ, "COPILOT_API_TOKEN": "s3cret"})
    assert result.returncode == 2 and "--api-token is too weak" in result.stderr and "Traceback" not in result.stderr


class ServerThread:
    """The co-pilot's side in a thread with its own loop: the state ticked at 50 Hz (the API's changes
    applied, its snapshot published), after a step of the core each tick unless ``step`` is False,
    the ApiServer beside it."""

    def __init__(self, state, token=None, step=True):
        self.state, self.token, self.step = state, token, step
        self.thread = LoopThread(self._open, self._run)

    def __enter__(self):
        self.thread.start(10)
        return self

    async def _open(self):
        if self.step:
            import torch

            torch.set_num_threads(1)  # per thread (OpenMP's): a new thread's first torch call at two costs up to a second
            self.state.core.warm_up()  # on the thread that steps, as copilot.service.build_core does
        self.server = ApiServer(make_app(self.state, self.token), "127.0.0.1", 0)
        self.state.tick()
        await self.server.start()

    async def _run(self):
        core, i = self.state.core, 0
        x = core.last.x if self.step else None
        try:
            while True:  # the proxy's ticks
                i += 1
                if self.step:
                    core.step(i * DT, x, np.array([0.0, 0.0, 0.0, 14.7]))
                self.state.tick()
                await asyncio.sleep(DT)
        finally:
            await self.server.stop()

    @property
    def url(self):
        return f"http://127.0.0.1:{self.server.port}"

    def __exit__(self, *exc):
        self.thread.stop(10)


def test_a_real_uvicorn_server_answers_every_route(bundle):
    with ServerThread(CopilotState(stepped(bundle))) as server, httpx.Client(base_url=server.url) as client:
        skills = client.get("/skills").json()
        assert skills["mode"] == "fixed:0.5" and skills["session"]["task"] == "C"
        assert client.put("/mode", json={"mode": "md-sc-plan"}).json()["mode"] == "md-sc-plan"
        assert client.put("/mode", json={"mode": "sd-sc"}).json()["mode"] == "sd-sc"
        bad = client.put("/mode", json={"mode": "autopilot"})  # outside the schema's enum: 422, naming the modes
        assert bad.status_code == 422 and "'md-sc'" in bad.json()["detail"][0]["msg"]
        assert client.get("/mode").json()["mode"] == "sd-sc"
        assert client.delete("/session").json()["session"]["task"] == "C"
        assert client.get("/session").json() == {"session": None}
        made = client.post("/session", json={"task": "B", "trainee": "bo"})
        assert made.status_code == 201 and made.json()["session"]["state"] == "armed"
        assert client.post("/session", json={"task": "Z"}).status_code == 422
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
    with ServerThread(CopilotState(stepped(bundle, 5)), token=TOKEN) as server:
        for path in ("/skills", "/health", "/metrics", "/docs", "/openapi.json", "/no-such-route"):
            refused = httpx.get(server.url + path)
            assert refused.status_code == 401 and refused.headers["www-authenticate"] == "Bearer", path
            assert httpx.get(server.url + path, headers={"Authorization": f"Bearer {TOKEN}x"}).status_code == 401
        bearer = {"Authorization": f"Bearer {TOKEN}"}
        assert httpx.get(server.url + "/skills", headers=bearer).status_code == 200
        assert httpx.get(server.url + "/skills", params={"access_token": TOKEN}).status_code == 200  # a browser's page
        assert httpx.put(server.url + "/mode", params={"access_token": TOKEN}, json={"mode": "nsc"}).status_code == 401
        assert httpx.put(server.url + "/mode", headers=bearer, json={"mode": "nsc"}).json()["mode"] == "nsc"
        schema = httpx.get(server.url + "/openapi.json", headers=bearer).json()
        assert schema["security"] == [{"bearer": []}] and "401" in schema["paths"]["/skills"]["get"]["responses"]
        stream = f"ws://127.0.0.1:{server.server.port}/stream"
        with pytest.raises(InvalidStatus) as refused:
            connect(stream).close()
        assert refused.value.response.status_code == 401
        for authorised in (connect(stream, additional_headers=bearer), connect(f"{stream}?access_token={TOKEN}")):
            with authorised as ws:
                assert json.loads(ws.recv(timeout=2))["mode"] == "nsc"


def test_copilot_pilot_sends_the_token_from_the_environment(bundle, monkeypatch):
    from sim.pilot_endpoint import start_copilot_session

    with ServerThread(CopilotState(stepped(bundle, 5)), token=TOKEN) as server:
        start_copilot_session(server.url, "B", "bo")  # no token: refused (401), a warning, the flight goes on
        assert server.state.session()["task"] == "C"
        monkeypatch.setenv("COPILOT_API_TOKEN", TOKEN)
        start_copilot_session(server.url, "B", "bo")
        assert server.state.session()["task"] == "B"


def test_a_snapshot_is_of_its_tick_its_metrics_rendered_on_read_and_its_peer_rows_at_most_a_fifth_of_a_second_old(bundle):
    from types import SimpleNamespace

    from copilot.api import PEER_ROWS_S
    from copilot.peers import PeerTable
    from copilot.proxy import Proxy, ProxyConfig

    proxy = Proxy(ProxyConfig(stats_every_s=0))  # not started: its core and its peer table are fed by hand
    table, now = PeerTable(), [10.0]
    links = SimpleNamespace(core=proxy.core, urls=proxy.urls, links={"pilot0": SimpleNamespace(peer_table=table)})
    state = CopilotState(stepped(bundle), links, clock=lambda: now[0])
    table.admit(("127.0.0.1", 5000), 21, now[0])
    state.tick()
    proxy.core.fallback_counts["late"] += 1  # after the tick: the next one shows it
    state.latency.observe(0.003)
    table.admit(("127.0.0.1", 5000), 21, now[0])
    read = state.read("metrics")
    assert read == state.latest["metrics"]() and 'reason="late"' not in read
    assert 'copilot_decision_latency_seconds_count 0' in read and state.read("health")["fallbacks"] == {}
    assert 'copilot_peer_datagrams_total{link="pilot0",peer="127.0.0.1:5000"} 1' in read
    for step, datagrams in ((0.6 * PEER_ROWS_S, 1), (0.6 * PEER_ROWS_S, 2)):  # the rows are copied again 0.2 s on
        now[0] += step
        state.tick()
        assert state.read("health")["links"]["pilot0"]["peers"]["127.0.0.1:5000"]["datagrams"] == datagrams
        assert state.read("health")["fallbacks"] == {"late": 1} and 'reason="late"} 1' in state.read("metrics")
    assert state.read("metrics") == state.metrics()  # what an eager build of now says
    proxy.close()
