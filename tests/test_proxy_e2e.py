"""Real clients fly the real simulator through the proxy, over UDP on 127.0.0.1.

pymavlink (a scripted pilot), MAVSDK-Python (an offboard app) and MAVProxy (a ground
station) each connect to a pilot-side link; the simulator sends to the vehicle link. The
session's tlog is then read back with pymavlink.
"""

import asyncio
import queue
import re
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from mavlink_helpers import ProxyThread
from copilot.testing.ports import free_udp_port
from copilot.testing.processes import stop
from pymavlink import mavutil

from copilot.proxy import ProxyConfig
from copilot.rotations import quaternion_from_euler

OFFBOARD = 6 << 16  # PX4 custom_mode of OFFBOARD (main mode 6)
SIM_LINK = "udpout:127.0.0.1:{vehicle_port}"


@pytest.fixture
def session(tmp_path):
    """Simulator + proxy; pilot0 is a UDP server for scripts, pilot1 sends to a MAVSDK/GCS port."""
    client_port = free_udp_port()
    config = ProxyConfig(vehicle="udpin:127.0.0.1:0", pilots=["udpin:127.0.0.1:0", f"udpout:127.0.0.1:{client_port}"],
                         tlog=tmp_path / "session.tlog", stats_every_s=0)
    with ProxyThread(config, vehicle_links=[SIM_LINK]) as proxy:
        proxy.client_port = client_port
        yield proxy


def wait_for(conn, kind, condition=lambda m: True, timeout=5.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        msg = conn.recv_match(type=kind, blocking=True, timeout=0.2)
        if msg is not None and condition(msg):
            return msg
    pytest.fail(f"no {kind} within {timeout} s")


def send_attitude(conn, roll=0.0, thrust=0.5):
    conn.mav.set_attitude_target_send(0, 1, 1, 0, quaternion_from_euler(roll, 0.0, 0.0), 0, 0, 0, thrust)


def test_pymavlink_pilot_flies_the_sim_and_the_tlog_reads_back(session, tmp_path):
    conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{session.port('pilot0')}", source_system=255,
                                      source_component=190, dialect="common")
    try:
        conn.mav.heartbeat_send(6, 8, 0, 0, 0)
        heartbeat = wait_for(conn, "HEARTBEAT", lambda m: m.get_srcSystem() == 1)
        assert heartbeat.autopilot == mavutil.mavlink.MAV_AUTOPILOT_PX4
        conn.mav.command_long_send(1, 1, mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
        ack = wait_for(conn, "COMMAND_ACK", lambda m: m.command == mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM)
        assert ack.result == mavutil.mavlink.MAV_RESULT_ACCEPTED and (ack.target_system, ack.target_component) == (255, 190)
        for _ in range(10):  # PX4 enters OFFBOARD only while setpoints stream
            send_attitude(conn)
            time.sleep(0.02)
        conn.mav.command_long_send(1, 1, mavutil.mavlink.MAV_CMD_DO_SET_MODE, 0, 1, 6, 0, 0, 0, 0, 0)
        ack = wait_for(conn, "COMMAND_ACK", lambda m: m.command == mavutil.mavlink.MAV_CMD_DO_SET_MODE)
        assert ack.result == mavutil.mavlink.MAV_RESULT_ACCEPTED
        latest = {}  # what the vehicle said last, read as the setpoints stream (a queued frame is old news)
        start = time.monotonic()
        while time.monotonic() - start < 1.5 or len(latest) < 3:  # climb, rolled right
            send_attitude(conn, roll=0.2, thrust=0.7)
            time.sleep(0.02)
            while (msg := conn.recv_match(type=["HEARTBEAT", "LOCAL_POSITION_NED", "ATTITUDE"])) is not None:
                if msg.get_srcSystem() == 1 and msg.get_srcComponent() == 1:
                    latest[msg.get_type()] = msg
        heartbeat, position, attitude = latest["HEARTBEAT"], latest["LOCAL_POSITION_NED"], latest["ATTITUDE"]
        assert heartbeat.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED and heartbeat.custom_mode == OFFBOARD
        assert position.z < -1.0 and position.vz < -1.0  # NED: up is negative
        assert attitude.roll == pytest.approx(0.2, abs=0.05)
        x = session.proxy.core.state.x  # the proxy's own state estimate agrees
        assert x is not None and x[2] < -1.0 and x[6] == pytest.approx(0.2, abs=0.05)
    finally:
        conn.close()
    counters = session.proxy.core.counters
    assert counters["pilot0"].frames_in > 80 and counters["vehicle"].frames_in > 200
    assert not session.proxy.core.fallbacks
    session.__exit__(None, None, None)  # stop, so the tlog is complete (the fixture's exit is then a no-op)

    log = mavutil.mavlink_connection(str(tmp_path / "session.tlog"), dialect="common")
    types, stamps = {}, []
    while (msg := log.recv_msg()) is not None:
        types[msg.get_type()] = types.get(msg.get_type(), 0) + 1
        stamps.append(msg._timestamp)
    log.close()
    total = sum(c.frames_in for c in counters.values())
    assert sum(types.values()) == total and "BAD_DATA" not in types
    assert {"HEARTBEAT", "SET_ATTITUDE_TARGET", "COMMAND_LONG", "COMMAND_ACK", "ATTITUDE"} <= set(types)
    assert stamps == sorted(stamps) and time.time() - 60 < stamps[0] <= stamps[-1] <= time.time()


def test_mavsdk_offboard_app_flies_the_sim(session):
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.offboard import Attitude, OffboardAsync
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

    async def fly():
        config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        async with Mavsdk(config) as mavsdk:
            await mavsdk.add_any_connection(f"udpin://127.0.0.1:{session.client_port}")
            system = await mavsdk.first_autopilot(timeout_s=10.0)
            assert system is not None and await system.get_system_id() == 1
            action, offboard, telemetry = ActionAsync(system), OffboardAsync(system), TelemetryAsync(system)
            await action.arm()
            await offboard.set_attitude(Attitude(5.0, 0.0, 0.0, 0.7))  # roll 5 deg, climb
            await offboard.start()
            await asyncio.sleep(1.5)
            moved = await telemetry.position_velocity_ned()
            euler = await telemetry.attitude_euler()
            await offboard.stop()
            return moved, euler

    moved, euler = asyncio.run(asyncio.wait_for(fly(), 40))
    assert moved.position.down_m < -1.0 and moved.velocity.down_m_s < -0.5
    assert euler.roll_deg == pytest.approx(5.0, abs=1.5)
    assert session.proxy.core.ticks["pilot"] > 15  # MAVSDK's 20 Hz stream went through the seam


class Console:
    """A MAVProxy process whose output lines can be awaited."""

    def __init__(self, port: int, cwd: Path):
        mavproxy = Path(sys.executable).with_name("mavproxy.py")
        self.process = subprocess.Popen(
            [str(mavproxy), f"--master=udpin:127.0.0.1:{port}", "--no-state", "--default-modules=arm,cmdlong"],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=cwd,
        )
        self.lines: queue.Queue[str] = queue.Queue()
        self.seen: list[str] = []
        self._since = 0  # expect() looks at the output from the last command on
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        for line in self.process.stdout:
            self.lines.put(line)

    def send(self, command: str) -> None:
        self._since = len(self.seen)
        self.process.stdin.write(command + "\n")
        self.process.stdin.flush()

    def expect(self, pattern: str, timeout: float = 10.0) -> str:
        """The first line since the last command matching ``pattern``, waiting up to ``timeout``."""
        for line in self.seen[self._since :]:
            if re.search(pattern, line):
                return line
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                line = self.lines.get(timeout=0.2)
            except queue.Empty:
                continue
            self.seen.append(line)
            if re.search(pattern, line):
                return line
        pytest.fail(f"MAVProxy never printed {pattern!r}; it printed:\n{''.join(self.seen)}")

    def close(self) -> None:
        self.process.kill()
        self.process.wait(10)
        self.process.stdin.close()
        self.process.stdout.close()


def test_mavproxy_ground_station_sees_arms_and_changes_mode(session, tmp_path):
    console = Console(session.client_port, tmp_path)
    try:
        console.expect(r"Detected vehicle 1:1")
        console.expect(r"Mode LOITER")  # PX4 HOLD, from the heartbeat's custom mode
        console.send("arm throttle")
        console.expect(r"COMPONENT_ARM_DISARM: ACCEPTED")
        console.expect(r"ARMED")
        # MAVProxy 1.8.75's `mode NAME` hands PX4's mode tuple to pymavlink, which cannot send
        # it ("required argument is not a float"), so the mode goes as the command PX4 takes:
        # DO_SET_MODE(custom mode enabled, main 4 AUTO, sub 6 LAND / 3 LOITER).
        console.send("long DO_SET_MODE 1 4 6")
        console.expect(r"DO_SET_MODE: ACCEPTED")
        console.expect(r"Mode LAND")
        console.send("long DO_SET_MODE 1 4 3")
        console.expect(r"Mode LOITER")
        console.send("disarm")
        console.expect(r"DISARMED")
    finally:
        console.close()


def test_copilot_demo_serves_the_sim_and_says_how_to_connect(tmp_path):
    port = free_udp_port()
    process = subprocess.Popen(
        [sys.executable, "-m", "copilot.cli", "demo", "--pilot", f"udpin:127.0.0.1:{port}", "--stats-every", "0",
         "--tlog", str(tmp_path / "demo.tlog"), "--api", "127.0.0.1:0"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    try:
        conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255, dialect="common")
        try:
            deadline = time.monotonic() + 20
            heartbeat = None
            while heartbeat is None and time.monotonic() < deadline:  # until the demo is up
                conn.mav.heartbeat_send(6, 8, 0, 0, 0)
                heartbeat = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
            assert heartbeat is not None and heartbeat.get_srcSystem() == 1
        finally:
            conn.close()
    finally:
        out, err = stop(process)
    assert process.returncode == 0, err
    assert "simulated PX4 quadrotor" in out and f"udpin:127.0.0.1:{port}" in out and "Ctrl-C" in out
    assert "mode md-sc" in out and "task C" in out and "/skills" in out and "/docs" in out
    assert (tmp_path / "demo.tlog").stat().st_size > 0
