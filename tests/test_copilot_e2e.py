"""The co-pilot service over real UDP on 127.0.0.1 with the shipped bundle and a real uvicorn API.

First a scripted vehicle and pilot (sockets) with injected MPC failures and slow solves; then
`copilot pilot` flies a novice and an expert on task C through the service and the simulator.
"""

import asyncio
import dataclasses
import json
import subprocess
import sys
import threading
import time

import httpx
import numpy as np
import pytest
from mavlink_helpers import sender
from websockets.sync.client import connect

from copilot.mavlink.framing import Frame, FrameParser
from copilot.proxy import ProxyConfig
from copilot.rotations import quaternion_from_euler
from copilot.service import Copilot, CopilotOptions

OFFBOARD = 6 << 16


class CopilotThread:
    """A ``Copilot`` (optionally with the simulator) in a thread with its own loop."""

    def __init__(self, config, options, builtin_vehicle=False, speed=1.0):
        self.args = (config, options, builtin_vehicle, speed)
        self.ready = threading.Event()
        self.thread = threading.Thread(target=self._main, daemon=True)
        self.decisions = []
        self.error = None

    def __enter__(self):
        self.thread.start()
        assert self.ready.wait(30), self.error
        if self.error:
            raise self.error
        return self

    def _main(self):
        async def run():
            self.loop = asyncio.get_running_loop()
            self.copilot = Copilot(*self.args)
            on_step = self.copilot._on_step
            self.copilot.proxy.runner.assist.on_step = lambda d, s: (self.decisions.append(d), on_step(d, s))
            await self.copilot.start()
            self.task = asyncio.current_task()
            self.ready.set()
            await self.copilot.run()

        try:
            asyncio.run(run())
        except asyncio.CancelledError:
            pass
        except BaseException as exc:
            self.error = exc
            self.ready.set()

    def port(self, name):
        return self.copilot.proxy.links[name].address[1]

    @property
    def api(self):
        return self.copilot.api_url

    def __exit__(self, *exc):
        self.loop.call_soon_threadsafe(self.task.cancel)
        self.thread.join(10)  # closed: the record written, the sockets shut


class Injected:
    def __init__(self, mpc, sleep=0.0, **change):
        self.mpc, self.sleep, self.change = mpc, sleep, change

    def solve(self, x, k):
        time.sleep(self.sleep)
        return dataclasses.replace(self.mpc.solve(x, k), **self.change)

    def reset(self):
        self.mpc.reset()


def options(**kw):
    return CopilotOptions(api="127.0.0.1:0", **kw)


@pytest.mark.parametrize("sleep, change, reason", [
    (0.0, {"ok": False, "status": "time limit reached"}, "mpc_failed"),
    (0.02, {}, "late"),
    (0.0, {}, None),  # the control: a working MPC re-encodes the pilot's frames
])
def test_injected_mpc_failures_and_slow_solves_are_fallbacks_and_the_pilot_frames_go_out_intact(sleep, change, reason):
    import socket

    vehicle, pilot = (socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(2))
    for s in (vehicle, pilot):
        s.bind(("127.0.0.1", 0))
        s.settimeout(2.0)
    config = ProxyConfig(vehicle=f"udpout:127.0.0.1:{vehicle.getsockname()[1]}", pilots=["udpin:127.0.0.1:0"],
                         stats_every_s=0)
    with vehicle, pilot, CopilotThread(config, options(mode="fixed:0.1", task="C")) as service:
        core = service.copilot.core
        core.mpcs = {task: Injected(mpc, sleep, **change) for task, mpc in core.mpcs.items()}
        start = core.sessions.starts["C"]
        car, mav = sender(2, 1, 1), sender()
        to_proxy = ("127.0.0.1", service.port("vehicle"))
        sent, got, parser = [], [], FrameParser(datagram=True)
        for i in range(100):  # 2 s at 50 Hz: telemetry at the task's start, armed in OFFBOARD, and a command
            vehicle.sendto(car.local_position_ned_encode(i * 20, *start, 0, 0, 0).pack(car)
                           + car.attitude_encode(i * 20, 0, 0, 0, 0, 0, 0).pack(car)
                           + car.heartbeat_encode(2, 12, 129, OFFBOARD, 4).pack(car), to_proxy)
            sent.append(mav.set_attitude_target_encode(i * 20, 1, 1, 0, quaternion_from_euler(0.05, 0, 0), 0, 0, 0.1,
                                                       0.52).pack(mav))
            mav.seq = (mav.seq + 1) % 256
            pilot.sendto(sent[-1], ("127.0.0.1", service.port("pilot0")))
            time.sleep(0.02)
        deadline = time.monotonic() + 2
        while len(got) < len(sent) and time.monotonic() < deadline:
            got += [f.raw for f in parser.feed(vehicle.recv(65536)) if isinstance(f, Frame)]
        counts = dict(service.copilot.proxy.core.fallback_counts)
        session = core.sessions.current
    assert session.state == "active" and session.k > 50  # the session ran: assistance was asked for
    assert len(got) == len(sent)  # none inserted, none lost
    if reason is None:
        assert sum(a != b for a, b in zip(got, sent)) > 50 and set(counts) <= {"late"}  # late: a busy machine
    else:
        assert got == sent and counts.get(reason, 0) > 50, counts  # every pilot frame went out as it came


def fly(service, profile, seed=1):
    return subprocess.run(
        [sys.executable, "-m", "copilot.cli", "pilot", "--profile", profile, "--task", "C", "--seed", str(seed),
         "--connect", f"udpout:127.0.0.1:{service.port('pilot0')}", "--timeout", "120"],
        capture_output=True, text=True, timeout=150)


@pytest.mark.slow
def test_copilot_pilot_flies_a_novice_and_an_expert_through_md_sc(tmp_path):
    """The done-when flight: md-sc, the shipped bundle, the simulator at 4x, the API answering meanwhile."""
    speed = 4.0
    config = ProxyConfig(pilots=["udpin:127.0.0.1:0"], stats_every_s=0)
    mean_alpha, answers = {}, []
    with CopilotThread(config, options(mode="md-sc", task="C", record=tmp_path), builtin_vehicle=True,
                       speed=speed) as service:
        for profile in ("novice-2", "expert-1"):
            first = len(service.decisions)
            box = {}
            flight = threading.Thread(target=lambda: box.update(result=fly(service, profile)))
            flight.start()
            with httpx.Client(base_url=service.api) as client:
                while flight.is_alive():  # the API answers during the flight
                    answers.append(client.get("/skills").json())
                    time.sleep(1.0)
            with connect(service.api.replace("http", "ws") + "/stream") as ws:
                streamed = [json.loads(ws.recv(timeout=2)) for _ in range(3)]
            flight.join()
            result = box["result"]
            assert result.returncode == 0, result.stdout + result.stderr
            assisted = [d.alpha for d in service.decisions[first:] if d.k is not None]
            assert len(assisted) > 3000, "the session did not cover the task"
            mean_alpha[profile] = float(np.mean(assisted))
            service.copilot.core.start_session("C", profile)  # arm the next flight's session
        alphas = {d.alpha for d in service.decisions if d.k is not None}
    assert len(alphas) >= 2, alphas
    assert mean_alpha["expert-1"] > mean_alpha["novice-2"], mean_alpha
    assert any(a["session"] and a["session"]["state"] == "active" for a in answers)
    assert all(set(s) >= {"subskill", "scores", "alpha", "assistance", "session", "t"} for s in streamed)
    assert list(tmp_path.glob("decisions-*.parquet"))


def test_mavproxy_shows_the_co_pilots_announcement(tmp_path):
    from pymavlink import mavutil
    from test_proxy_e2e import Console

    from ports import free_udp_port

    gcs_port = free_udp_port()
    config = ProxyConfig(pilots=["udpin:127.0.0.1:0", f"udpout:127.0.0.1:{gcs_port}"], stats_every_s=0)
    with CopilotThread(config, options(mode="md-sc"), builtin_vehicle=True) as service:
        console = Console(gcs_port, tmp_path)
        conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{service.port('pilot0')}", source_system=255,
                                          dialect="common")
        try:
            console.expect(r"Detected vehicle 1:1", timeout=20)
            for _ in range(150):  # 3 s of level hover commands: the window fills, a sub-skill is named
                conn.mav.set_attitude_target_send(0, 1, 1, 0, [1, 0, 0, 0], 0, 0, 0, 0.5)
                time.sleep(0.02)
            line = console.expect(r"AP: co-pilot: \w+, no assistance", timeout=10)
        finally:
            conn.close()
            console.close()
    assert "co-pilot" in line
