"""A session that starts for a person: started by the gamepad's button, ended by silence or a failsafe;
and its task's path in the vehicle's mission, downloaded as QGroundControl downloads it. (A novice
guided to the start and counted in by ``make demo``'s session, with no API call, is the first flight
of ``tests/test_copilot_e2e.py``'s done-when test.)

Real parts: ``copilot demo``'s service (simulator, proxy, co-pilot, uvicorn API) in a thread, socket
vehicles and pilots, and a ground station listening as QGroundControl does.
"""

import socket
import time

import httpx
import numpy as np
from copilot.testing.ports import free_udp_port
from mavlink_helpers import sender
from test_copilot_e2e import OFFBOARD, CopilotThread, options
from test_qgc_connect import Qgc

from copilot.mavlink.mission import waypoints
from copilot.proxy import ProxyConfig
from sim.vehicle import Home

MISSION = 0


class SocketRig:
    """A socket vehicle (armed, OFFBOARD, at rest at task C's start, no failsafe of its own) and a socket
    pilot around a co-pilot service with a session armed on task C."""

    def __init__(self, **option):
        self.vehicle, self.pilot = (socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(2))
        for s in (self.vehicle, self.pilot):
            s.bind(("127.0.0.1", 0))
        config = ProxyConfig(vehicle=f"udpout:127.0.0.1:{self.vehicle.getsockname()[1]}",
                             pilots=["udpin:127.0.0.1:0"], stats_every_s=0,
                             assume_defaults=True)  # the socket vehicle publishes no parameters
        self.service = CopilotThread(config, options(mode="md-sc", task="C", **option))
        self.car, self.mav = sender(2, 1, 1), sender()

    def __enter__(self):
        self.service.__enter__()
        self.core = self.service.copilot.core
        return self

    def __exit__(self, *exc):
        self.service.__exit__(*exc)
        self.vehicle.close()
        self.pilot.close()

    def telemetry(self, i: int, mode: int = OFFBOARD) -> None:
        car, start = self.car, self.core.sessions.starts["C"]
        self.vehicle.sendto(car.local_position_ned_encode(i * 20, *start, 0, 0, 0).pack(car)
                            + car.attitude_encode(i * 20, 0, 0, 0, 0, 0, 0).pack(car)
                            + car.heartbeat_encode(2, 12, 129, mode, 4).pack(car),
                            ("127.0.0.1", self.service.port("vehicle")))

    def send(self, msg) -> None:
        self.pilot.sendto(msg.pack(self.mav), ("127.0.0.1", self.service.port("pilot0")))

    def hover(self, i: int) -> None:
        self.send(self.mav.set_attitude_target_encode(i * 20, 1, 1, 0, [1, 0, 0, 0], 0, 0, 0, 0.5))


def test_a_pilot_that_goes_silent_mid_task_ends_its_session_and_the_summary_is_stored(tmp_path):
    """The pilot streams 3 s into a started session, then stops. 2 s later the session has ended and is stored."""
    with SocketRig(trainee="sam", progress_db=str(tmp_path / "progress.db")) as rig:
        rig.core.sessions.current.immediate = True  # started at once (the countdown is the other test's)
        last_command = quiet = None
        for i in range(300):  # 6 s of telemetry; the pilot speaks for the first 3 s
            rig.telemetry(i)
            if i < 150:
                rig.hover(i)
                last_command = time.monotonic()
            elif quiet is None:
                quiet = rig.core.sessions.current.state
            time.sleep(0.02)
        session = rig.core.sessions.current
        stored = rig.service.copilot.progress.counts["stored"]
    assert quiet == "active" and session.state == "ended" and session.end_reason == "pilot silent for 2 s", session
    assert 2.0 <= session.ended_at - last_command < 2.3
    assert stored == 1


def test_after_a_failsafe_the_next_offboard_flight_is_not_a_session_until_one_is_armed():
    """The vehicle falls to HOLD mid-task (its offboard failsafe), then flies OFFBOARD again, held at the start."""
    hold = 3 << 16 | 3 << 24  # AUTO.LOITER, PX4's HOLD
    with SocketRig() as rig:
        rig.core.sessions.current.immediate = True
        for i in range(400):  # 1 s flying the task, 0.4 s in HOLD, then 6.6 s in OFFBOARD at the start
            rig.telemetry(i, hold if 50 <= i < 70 else OFFBOARD)
            rig.hover(i)
            time.sleep(0.02)
        session = rig.core.sessions.current
        decisions = [d for d in rig.service.decisions if d.t > rig.service.decisions[-1].t - 5.0]
        assert session.state == "ended" and session.end_reason == "disarmed or left the piloted modes", session
        assert all(d.k is None and d.u is None for d in decisions)  # the last 5 s: no session, no assistance
        refused = httpx.post(rig.service.api + "/session/start")  # the instructor's go cannot revive it
        assert refused.status_code == 409 and refused.json()["detail"] == "no session waiting to start: it is ended"
        assert httpx.post(rig.service.api + "/session", json={"task": "C"}).status_code == 201  # a new arm
        for i in range(400, 450):
            rig.telemetry(i)
            rig.hover(i)
            time.sleep(0.02)
        again = rig.core.sessions.current.state
    assert again in ("guiding", "countdown")  # flown again: guided to its start


def test_the_gamepads_button_1_starts_the_armed_session_and_other_buttons_do_not():
    """A ground station's MANUAL_CONTROL (its joystick's buttons) beside the pilot's commands."""
    states = []
    with SocketRig() as rig:
        for i in range(100):
            rig.telemetry(i)
            rig.hover(i)
            if i % 2 == 0:  # QGroundControl's 25 Hz; button 2 held from 0.4 s, button 1 pressed at 1.2 s
                buttons = (0b10 if i >= 20 else 0) | (0b1 if 60 <= i < 70 else 0)
                rig.send(rig.mav.manual_control_encode(1, 0, 0, 500, 0, buttons))
            time.sleep(0.02)
            states.append(rig.core.sessions.current.state)
    assert "active" not in states[:60] and states[-1] == "active", states  # the countdown needs 4 s
    assert rig.core.sessions.current.k > 20


def wait_for(condition, seconds: float) -> bool:
    deadline = time.monotonic() + seconds
    while not condition():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.05)
    return True


def test_while_a_session_is_armed_the_mission_download_returns_the_tasks_path():
    """``copilot demo``'s service with a session armed on task C; a ground station listening as QGC does
    downloads the mission: the task's path, a waypoint per metre, geodetic from the simulator's home."""
    port = free_udp_port()
    config = ProxyConfig(pilots=[f"udpout:127.0.0.1:{port}"], stats_every_s=0)
    with CopilotThread(config, options(mode="md-sc", task="C"), builtin_vehicle=True) as service:
        mission, qgc = service.copilot.state.mission, Qgc(port)
        try:
            assert wait_for(lambda: mission.health()["state"] == "done", 10), mission.health()
            assert qgc.wait("HEARTBEAT") is not None  # QGC answers whoever sent to it
            qgc.heartbeat()
            count, items = qgc.download(MISSION)
            assert httpx.delete(service.api + "/session").status_code == 200  # no session: the list is cleared
            assert wait_for(lambda: mission.health() == {"state": "done", "waypoints": 0, "task": None}, 5)
            cleared, _ = qgc.download(MISSION)
        finally:
            qgc.close()
        path = service.copilot.core.sessions.paths["C"]
    home = Home()
    expected = [(round(lat * 1e7), round(lon * 1e7), alt - home.alt)
                for lat, lon, alt in (home.geodetic(*p) for p in waypoints(path))]
    assert count.count == len(items) == len(expected) and 40 < len(items) < 80  # task C: 49 m of travel
    assert [(lat, lon) for lat, lon, _ in items] == [(lat, lon) for lat, lon, _ in expected]
    np.testing.assert_allclose([alt for *_, alt in items], [alt for *_, alt in expected], atol=1e-4)
    steps = np.linalg.norm(np.diff(waypoints(path), axis=0), axis=1)
    assert steps[:-1].min() >= 1.0 and steps.max() < 1.2  # one per metre of travel
    assert cleared.count == 0
