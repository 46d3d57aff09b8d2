"""The co-pilot service over real UDP on 127.0.0.1 with the shipped bundle and a real uvicorn API.

First a scripted vehicle and pilot (sockets) with injected MPC failures and slow solves; then
`copilot pilot` flies a novice and an expert on task C through the service and the simulator.
"""

import contextlib
import dataclasses
import json
import re
import subprocess
import sys
import threading
import time

import httpx
import numpy as np
import pytest
from bundles import trained_on_the_tasks
from mavlink_helpers import sender
from websockets.sync.client import connect

from copilot.mavlink.framing import Frame, FrameParser
from copilot.mavlink.params import PARAM_REQUEST_READ
from copilot.proxy import ProxyConfig
from copilot.rotations import quaternion_from_euler
from copilot.service import CopilotOptions
from copilot.testing.inprocess import CopilotThread

OFFBOARD = 6 << 16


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


def scripted(mode: str, seconds: float = 3.0, pilot_every: int = 1, mpcs=None, meanwhile=contextlib.nullcontext):
    """A socket vehicle (50 Hz telemetry, armed, OFFBOARD: at rest at task C's start) and a socket pilot (a command every ``pilot_every`` ticks) around a co-pilot whose session
    the instructor starts 0.2 s in (``POST /session/start``), ``meanwhile(api_url)`` entered while it runs;
    returns (sent, got, fallbacks, session)."""
    import socket

    vehicle, pilot = (socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(2))
    for s in (vehicle, pilot):
        s.bind(("127.0.0.1", 0))
        s.settimeout(0.5)
    config = ProxyConfig(vehicle=f"udpout:127.0.0.1:{vehicle.getsockname()[1]}", pilots=["udpin:127.0.0.1:0"],
                         stats_every_s=0, assume_defaults=True)  # the socket vehicle publishes no parameters
    with vehicle, pilot, CopilotThread(config, options(mode=mode, task="C")) as service, meanwhile(service.api):
        core = service.copilot.core
        if mpcs is not None:
            core.mpcs = {task: mpcs(mpc) for task, mpc in core.mpcs.items()}
        start = core.sessions.starts["C"]
        car, mav = sender(2, 1, 1), sender()
        to_proxy = ("127.0.0.1", service.port("vehicle"))
        sent, got, parser = [], [], FrameParser(datagram=True)
        for i in range(int(seconds * 50)):
            vehicle.sendto(car.local_position_ned_encode(i * 20, *start, 0, 0, 0).pack(car)
                           + car.attitude_encode(i * 20, 0, 0, 0, 0, 0, 0).pack(car)
                           + car.heartbeat_encode(2, 12, 129, OFFBOARD, 4).pack(car), to_proxy)
            if i == 10:
                assert httpx.post(service.api + "/session/start").status_code == 200
            if i % pilot_every == 0:
                sent.append(mav.set_attitude_target_encode(i * 20, 1, 1, 0, quaternion_from_euler(0.05, 0, 0), 0, 0,
                                                           0.1, 0.52).pack(mav))
                mav.seq = (mav.seq + 1) % 256
                pilot.sendto(sent[-1], ("127.0.0.1", service.port("pilot0")))
            time.sleep(0.02)
        with contextlib.suppress(TimeoutError):
            while True:
                got += [f.raw for f in parser.feed(vehicle.recv(65536))  # beside the co-pilot's questions for
                        if isinstance(f, Frame) and f.msgid != PARAM_REQUEST_READ]  # parameters it never answers
        return sent, got, dict(service.copilot.proxy.core.fallback_counts), core.sessions.current


@pytest.mark.parametrize("sleep, change, reason", [
    (0.0, {"ok": False, "status": "time limit reached"}, "mpc_failed"),
    (0.02, {}, "late"),
    (0.0, {}, None),  # the control: a working MPC re-encodes the pilot's frames
])
def test_injected_mpc_failures_and_slow_solves_are_fallbacks_and_the_pilot_frames_go_out_intact(sleep, change, reason):
    sent, got, counts, session = scripted("fixed:0.1", mpcs=lambda mpc: Injected(mpc, sleep, **change))
    assert session.state == "active" and session.k > 50  # the session ran: assistance was asked for
    if reason is None:  # re-encoded; a tick the pilot's jitter left empty is filled in (zero-order hold)
        assert len(got) >= len(sent) and len(set(sent) - set(got)) > 50
        assert set(counts) <= {"late", "stale_telemetry"}  # a busy machine; the held ticks after the script ends
    else:
        assert got == sent and counts.get(reason, 0) > 50, counts  # every pilot frame as it came, none inserted


def test_a_20_hz_pilot_is_held_and_blended_at_50_hz_and_alpha_1_inserts_nothing():
    sent, got, _, _ = scripted("fixed:0.5", pilot_every=2)  # MAVSDK's 20 Hz is 25 Hz here: a gap every other tick
    # The armed session guides from the first tick (the MPC holds the start), so the co-pilot fills
    # every tick period the pilot leaves empty: the 3 s of the script (150 ticks) and the 0.5 s the
    # last command stays fresh after it (25), at most one frame each beside the pilot's own.
    assert 1.4 * len(sent) <= len(got) <= len(sent) + 150 + 25 + 2
    sent, got, _, _ = scripted("nsc", pilot_every=2)
    assert got == sent


def test_a_missing_bundle_stops_copilot_proxy_with_the_reason(tmp_path):
    result = subprocess.run([sys.executable, "-m", "copilot.cli", "proxy", "--bundle", str(tmp_path / "none"),
                             "--api", "127.0.0.1:0"], capture_output=True, text=True, timeout=60)
    assert result.returncode == 2 and "not a folder" in result.stderr and "Traceback" not in result.stderr


def pilot(service, profile: str, *extra: str) -> subprocess.Popen:
    """``copilot pilot`` on task C through ``service``, its output piped."""
    return subprocess.Popen(
        [sys.executable, "-m", "copilot.cli", "pilot", "--profile", profile, "--task", "C", "--seed", "1",
         "--connect", f"udpout:127.0.0.1:{service.port('pilot0')}", "--timeout", "150", *extra],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def fly(service, profile: str) -> str:
    """``copilot pilot`` on task C through ``service``; the session's clock starts when the pilot's
    task does (``POST /session`` with ``"start": "now"``, an instructor's "go"). Returns its output."""
    lines = []
    with pilot(service, profile) as flight:
        for line in flight.stdout:  # the pilot logs each phase as it begins
            lines.append(line)
            if f"{profile}: task (" in line:
                started = httpx.post(service.api + "/session", json={"task": "C", "trainee": profile, "start": "now"})
                assert started.status_code == 201, started.text
    assert flight.returncode == 0, "".join(lines)
    return "".join(lines)


class Watch:
    """Reads ``/skills`` once a second and ``/stream`` meanwhile, in a thread, while a flight runs."""

    def __init__(self, api: str):
        self.api, self.answers, self.streamed = api, [], []
        self.done = threading.Event()
        self.thread = threading.Thread(target=self._run)

    def _run(self):
        with connect(self.api.replace("http", "ws") + "/stream") as ws, httpx.Client(base_url=self.api) as client:
            next_get = 0.0
            while not self.done.is_set():
                self.streamed.append(json.loads(ws.recv(timeout=2)))
                if time.monotonic() >= next_get:
                    self.answers.append(client.get("/skills").json())
                    next_get = time.monotonic() + 1.0

    def __enter__(self):
        self.thread.start()
        return self

    def __exit__(self, *exc):
        self.done.set()
        self.thread.join(5)


def guided(service, profile: str) -> str:
    """``copilot pilot`` on task C through ``service`` whose session is armed already: the co-pilot
    guides it to the start, counts it in and says go; no API call. Returns its output."""
    with pilot(service, profile) as flight:
        output = flight.communicate()[0]
    assert flight.returncode == 0, "\n".join(output.splitlines()[-15:])
    return output


@pytest.mark.slow
@trained_on_the_tasks
def test_copilot_pilot_flies_a_novice_and_an_expert_through_md_sc(tmp_path):
    """The done-when flight: md-sc, the shipped bundle, the simulator at 2x, the API answering meanwhile.

    The novice flies what ``make demo`` prints, as printed: the session armed on task C at start-up
    guides it to the start, counts it in and assists it, with no API call. The expert's session is
    armed and started by an instructor (``POST /session``, ``"start": "now"``) as its task begins."""
    config = ProxyConfig(pilots=["udpin:127.0.0.1:0"], stats_every_s=0)
    mean_alpha, watches = {}, []
    with CopilotThread(config, options(mode="md-sc", task="C", trainee="sam", record=tmp_path), builtin_vehicle=True,
                       speed=2.0) as service:
        with Watch(service.api) as watch:
            output = guided(service, "novice-2")
        watches.append(watch)
        novice, session = list(service.decisions), service.copilot.core.sessions.current
        with Watch(service.api) as watch:
            fly(service, "expert-1")
        watches.append(watch)
        expert = service.decisions[len(novice):]
        alphas = {d.alpha for d in service.decisions if d.k is not None}
        fallbacks = dict(service.copilot.proxy.core.fallback_counts)
        guarded = {source: dict(c) for source, c in service.copilot.proxy.core.guard_counts.items()}
    said = re.findall(r"co-pilot: task C.*", output)  # the co-pilot's messages, as the pilot logged them
    assert said[:5] == ["co-pilot: task C: fly to the start and hold", "co-pilot: task C in 3", "co-pilot: task C in 2",
                        "co-pilot: task C in 1", "co-pilot: task C: go"], said
    guided_ticks = [d for d in novice if d.k is None and d.u is not None]
    assert len(guided_ticks) > 100, "the co-pilot held the start before the task"
    flown = [d for d in novice if d.k is not None]
    # The whole task: the pilot's clock starts on hearing the go, a tick or two from the co-pilot's,
    # so its landing may end the session a tick before the co-pilot's clock does.
    assert len(flown) > 4000 and session.state == "ended" and session.trainee == "sam", session
    assert flown[-1].k >= session.length - 5, session
    for profile, decisions in (("novice-2", novice), ("expert-1", expert)):
        assisted = [d.alpha for d in decisions if d.k is not None]
        assert len(assisted) > 3500, f"{profile}: the session covered {len(assisted)} of 4051 ticks"
        mean_alpha[profile] = float(np.mean(assisted))
    assert mean_alpha["novice-2"] < 0.7 and mean_alpha["expert-1"] > mean_alpha["novice-2"], mean_alpha
    assert guarded == {"pilot": {}, "assist": {}}, guarded  # a normal flight trips no guard, nor does the co-pilot
    assert len(alphas) >= 2, alphas
    for watch in watches:  # the API answered during each flight, live
        assert any(a["session"] and a["session"]["state"] == "active" for a in watch.answers)
        assert len(watch.streamed) > 100 and len({s["t"] for s in watch.streamed}) > 50
        assert all(set(s) >= {"subskill", "scores", "alpha", "assistance", "session", "t"} for s in watch.streamed)
    assert set(fallbacks) <= {"late", "mpc_failed", "stale_telemetry"}, fallbacks  # a busy machine's, counted
    assert list(tmp_path.glob("decisions-*.parquet"))
    print(output.splitlines()[-1], f"mean alpha {mean_alpha}")


def test_mavproxy_shows_the_co_pilots_announcement(tmp_path):
    """The co-pilot speaks as component 191 of the vehicle's system; MAVProxy prints the text of
    its target component only (set to the autopilot's at its first heartbeat), so a MAVProxy
    user widens it to the whole system with `set target_component 0`."""
    from pymavlink import mavutil
    from test_proxy_e2e import Console

    from copilot.testing.ports import free_udp_port

    gcs_port = free_udp_port()
    config = ProxyConfig(pilots=["udpin:127.0.0.1:0", f"udpout:127.0.0.1:{gcs_port}"], stats_every_s=0)
    with CopilotThread(config, options(mode="md-sc"), builtin_vehicle=True) as service:
        console = Console(gcs_port, tmp_path)
        conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{service.port('pilot0')}", source_system=255,
                                          dialect="common")
        try:
            console.expect(r"Detected vehicle 1:1 on", timeout=20)
            console.expect(r"Detected vehicle 1:191 on", timeout=5)  # the co-pilot's heartbeat
            console.send("set target_component 0")
            for _ in range(150):  # 3 s of level hover commands: the window fills, a sub-skill is named
                conn.mav.set_attitude_target_send(0, 1, 1, 0, [1, 0, 0, 0], 0, 0, 0, 0.5)
                time.sleep(0.02)
            line = console.expect(r"AP: co-pilot: \w+, no assistance", timeout=10)
        finally:
            conn.close()
            console.close()
    assert "co-pilot" in line
