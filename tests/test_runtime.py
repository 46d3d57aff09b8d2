"""The service's threads and clocks: a stalled co-pilot loop during a real flight, the API beside it.

The co-pilot's loop is stalled on purpose (a callback that sleeps on it, as a slow handler
would); the simulator, in its own thread and clock, keeps flying, the flight goes on without a
failsafe, and the stall monitor counts the stall in /health and /metrics. The API, in its own
thread, answers reads during such a stall, and a change waits for the tick that applies it.
"""

import asyncio
import logging
import socket
import subprocess
import sys
import threading
import time

import httpx
import pytest
from test_copilot_e2e import CopilotThread, options

from copilot.api import ApiError, CopilotState
from copilot.loop_monitor import LoopMonitor, loop_metrics
from copilot.proxy import ProxyConfig
from copilot.skills.decision import DecisionConfig, DecisionCore

STALL_S = 0.3


def wait_for(condition, seconds: float) -> bool:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(0.05)
    return False


def stall(service, seconds: float) -> None:
    """Hold the co-pilot's loop for ``seconds``: a callback that blocks, as a slow handler does."""
    service.loop.call_soon_threadsafe(time.sleep, seconds)


def test_the_monitor_counts_lags_over_its_threshold_as_stalls_and_keeps_the_longest():
    monitor = LoopMonitor(threshold_s=0.05)
    assert [monitor.observe(lag) for lag in (0.001, 0.3, 0.02, 0.08)] == [False, True, False, True]
    assert (monitor.samples, monitor.stalls, monitor.longest_s, monitor.lag_s) == (4, 2, 0.3, 0.08)
    assert abs(monitor.stalled_s - 0.38) < 1e-9
    assert "copilot_loop_stalls_total 2" in loop_metrics(monitor.health())


def test_a_stalled_co_pilot_loop_during_a_real_flight_is_counted_and_the_flight_goes_on(caplog, tmp_path):
    """The simulator behind the co-pilot (md-sc, real time), `copilot pilot` flying task A; the co-pilot's
    loop stalls 0.3 s in the takeoff and again in the task. No failsafe; the session runs on."""
    caplog.set_level(logging.INFO, logger="sim.endpoint")
    config = ProxyConfig(pilots=["udpin:127.0.0.1:0"], stats_every_s=0)
    log = tmp_path / "pilot.log"
    with CopilotThread(config, options(mode="md-sc"), builtin_vehicle=True) as service:
        sessions = service.copilot.core.sessions
        command = [sys.executable, "-m", "copilot.cli", "pilot", "--profile", "expert-1", "--task", "A",
                   "--connect", f"udpout:127.0.0.1:{service.port('pilot0')}", "--copilot-api", service.api,
                   "--timeout", "60"]
        with log.open("w") as out, subprocess.Popen(command, stdout=out, stderr=subprocess.STDOUT) as pilot:
            took_off = wait_for(lambda: "takeoff" in log.read_text(), 30)
            time.sleep(1.0)
            stall(service, STALL_S)  # climbing: the pilot streams setpoints the proxy cannot forward
            in_task = wait_for(lambda: sessions.current is not None and (sessions.current.k or 0) >= 100, 45)
            stall(service, STALL_S)
            flown = in_task and wait_for(lambda: (sessions.current.k or 0) >= 250, 20)
            health = httpx.get(service.api + "/health").json()
            metrics = httpx.get(service.api + "/metrics").text
            mode = service.copilot._vehicle.endpoint.vehicle.mode.name  # before the pilot stops streaming
            modes = [r.getMessage() for r in caplog.records
                     if r.name == "sim.endpoint" and r.getMessage().startswith("mode")]
            pilot.terminate()
    assert took_off and in_task and flown, f"{sessions.current}\n{log.read_text()}"
    assert not [m for m in modes if "failsafe" in m], modes
    assert mode == "OFFBOARD", modes
    loop = health["loop"]
    # the monitor wakes every interval: a stall that began in its sleep shows up to one interval shorter
    assert loop["stalls"] >= 2 and loop["longest_stall_s"] >= STALL_S - service.copilot.monitor.interval_s, loop
    stalls = int(next(line.split()[1] for line in metrics.splitlines() if line.startswith("copilot_loop_stalls_total")))
    assert stalls >= 2
    assert any("event loop stalled" in r.getMessage() for r in caplog.records if r.name == "copilot.loop_monitor")


def test_the_api_reads_during_a_stall_and_a_change_waits_for_the_next_tick():
    vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    vehicle.bind(("127.0.0.1", 0))
    config = ProxyConfig(vehicle=f"udpout:127.0.0.1:{vehicle.getsockname()[1]}", pilots=["udpin:127.0.0.1:0"],
                         stats_every_s=0)
    with vehicle, CopilotThread(config, options(mode="fixed:0.5")) as service, \
            httpx.Client(base_url=service.api, timeout=5) as client:
        assert client.get("/mode").json()["mode"] == "fixed:0.5"
        stall(service, 1.0)
        time.sleep(0.1)
        start = time.monotonic()
        assert client.get("/skills").json()["mode"] == "fixed:0.5"  # the latest snapshot, not the stalled loop
        read_s = time.monotonic() - start
        changed: dict = {}
        putting = threading.Thread(target=lambda: changed.update(client.put("/mode", json={"mode": "sd-sc"}).json()))
        putting.start()
        putting.join(0.3)
        assert putting.is_alive() and service.copilot.core.mode == "fixed:0.5"  # queued: the loop is stalled
        putting.join(5)
        assert changed["mode"] == "sd-sc" and service.copilot.core.mode == "sd-sc"  # applied on the tick, reported
        assert client.get("/mode").json()["mode"] == "sd-sc"  # and the next read sees it
        armed = client.post("/session", json={"task": "B", "trainee": "bo"})
        assert armed.status_code == 201 and armed.json()["session"]["task"] == "B"
        assert service.copilot.core.sessions.current.as_dict()["task"] == "B"
    assert read_s < 0.5, read_s


def test_a_change_waits_for_the_tick_that_applies_it_and_its_refusal_comes_back():
    state = CopilotState(DecisionCore(None, DecisionConfig(mode="nsc")))

    async def main():
        changing = asyncio.ensure_future(state.change(state.set_mode, "sd-sc"))
        await asyncio.sleep(0.05)
        assert not changing.done() and state.latest is None  # queued, nothing published yet
        state.tick()
        with pytest.raises(ApiError) as refused:
            await changing
        assert refused.value.status == 400 and "no model bundle" in refused.value.reason
        assert state.read("mode")["mode"] == "nsc"

    asyncio.run(main())
