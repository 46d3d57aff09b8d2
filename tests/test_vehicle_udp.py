"""The simulated vehicle over real UDP, flown by pymavlink, MAVSDK-Python and seen by MAVProxy."""

import asyncio
import contextlib
import math
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from copilot.testing.ports import free_udp_port
from pymavlink import mavutil

from copilot.rotations import quaternion_from_euler
from sim.dynamics import DT
from sim.endpoint import VehicleEndpoint
from sim.vehicle import FlightMode, Vehicle

REPO = Path(__file__).resolve().parents[1]
HOVER = 0.5  # normalised hover thrust of the default vehicle
HOLD_MODE = 4 << 16 | 3 << 24
OFFBOARD_MODE = 6 << 16


class Process:
    """A subprocess whose output lines are collected in a thread (the pipe never fills)."""

    def __init__(self, args: list[str], stream: str = "stderr"):
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        pipes = {"stdout": subprocess.PIPE, "stderr": subprocess.STDOUT} if stream == "stdout" else {
            "stdout": subprocess.DEVNULL, "stderr": subprocess.PIPE}
        self.proc = subprocess.Popen(args, cwd=REPO, env=env, text=True, **pipes)
        self.lines: list[str] = []
        self._pipe = self.proc.stdout if stream == "stdout" else self.proc.stderr
        self._reader = threading.Thread(target=lambda: self.lines.extend(self._pipe), daemon=True)
        self._reader.start()

    def wait_for(self, pattern: str, timeout: float = 20.0) -> re.Match:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for line in list(self.lines):
                if match := re.search(pattern, line):
                    return match
            if self.proc.poll() is not None and not self._reader.is_alive():
                break
            time.sleep(0.02)
        raise AssertionError(f"no {pattern!r} in output:\n{''.join(self.lines)}")

    def stop(self, sig=signal.SIGTERM) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
        try:
            return self.proc.wait(timeout=10)
        finally:
            if self.proc.poll() is None:  # it did not stop: never left running past its test
                self.proc.kill()
                self.proc.wait()
            self._reader.join(timeout=5)
            self._pipe.close()


@pytest.fixture
def sim_process():
    """Start ``copilot sim`` with a udpin link on a port it picks; yields (process, port)."""
    started: list[Process] = []

    def start(*options: str) -> tuple[Process, int]:
        process = Process([sys.executable, "-m", "copilot.cli", "sim", "--link", "udpin:127.0.0.1:0", *options])
        started.append(process)
        port = int(process.wait_for(r"listening on udpin:127\.0\.0\.1:(\d+)").group(1))
        return process, port

    yield start
    for process in started:
        process.stop(signal.SIGKILL)


class ScriptPilot:
    """A pymavlink offboard script: one setpoint, then the telemetry of the tick it caused."""

    def __init__(self, port: int):
        self.conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255, source_component=190)
        self.setpoints = 0

    def close(self) -> None:
        self.conn.close()

    def connect(self):
        self.conn.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        heartbeat = self.conn.wait_heartbeat(timeout=10)
        assert heartbeat is not None, "no HEARTBEAT from the sim"
        return heartbeat

    def command(self, command: int, *params: float) -> int:
        params = (list(params) + [0.0] * 7)[:7]
        self.conn.mav.command_long_send(1, 1, command, 0, *params)
        ack = self.conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=5)
        assert ack is not None and ack.command == command
        return ack.result

    def fly(self, seconds: float, roll_deg: float = 0.0, thrust: float = HOVER) -> None:
        q = quaternion_from_euler(math.radians(roll_deg), 0.0, 0.0)
        for _ in range(round(seconds / DT)):
            self.conn.mav.set_attitude_target_send(0, 1, 1, 0b111, q, 0.0, 0.0, 0.0, thrust)
            self.setpoints += 1
            assert self.conn.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=5) is not None

    def latest(self, kind: str):
        return self.conn.messages[kind]


def test_pymavlink_script_flight_over_udp(sim_process):
    """Arm, offboard, climb above hover thrust, roll sideways, land, disarm: in lockstep."""
    process, port = sim_process("--lockstep", "--speed", "4")
    pilot = ScriptPilot(port)
    try:
        heartbeat = pilot.connect()
        assert heartbeat.autopilot == mavutil.mavlink.MAV_AUTOPILOT_PX4
        assert heartbeat.type == mavutil.mavlink.MAV_TYPE_QUADROTOR
        assert heartbeat.custom_mode == HOLD_MODE and not pilot.conn.motors_armed()

        pilot.fly(0.3, thrust=0.0)  # the stream PX4 wants before OFFBOARD
        assert pilot.command(mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mavutil.mavlink.MAV_RESULT_ACCEPTED
        set_mode = mavutil.mavlink.MAV_CMD_DO_SET_MODE
        assert pilot.command(set_mode, 1, 6) == mavutil.mavlink.MAV_RESULT_ACCEPTED
        heartbeat = pilot.latest("HEARTBEAT")  # sent on the change, ahead of the ACK
        assert heartbeat.custom_mode == OFFBOARD_MODE and heartbeat.base_mode & 128
        assert pilot.conn.flightmode == "OFFBOARD" and pilot.conn.motors_armed()

        start = pilot.latest("LOCAL_POSITION_NED").time_boot_ms
        pilot.fly(2.0, thrust=0.62)
        climbed = pilot.latest("LOCAL_POSITION_NED")
        assert climbed.time_boot_ms - start == 100 * 20  # lockstep: one 20 ms tick per setpoint
        assert climbed.z < -1.5 and climbed.vz < -1.0
        assert pilot.latest("GLOBAL_POSITION_INT").relative_alt > 1500
        in_air = pilot.conn.recv_match(type="EXTENDED_SYS_STATE", blocking=True, timeout=5)
        assert in_air.landed_state == mavutil.mavlink.MAV_LANDED_STATE_IN_AIR

        pilot.fly(1.5, roll_deg=12.0, thrust=HOVER / math.cos(math.radians(12.0)))
        assert pilot.latest("ATTITUDE").roll == pytest.approx(math.radians(12.0), abs=0.01)
        pilot.fly(0.5, thrust=HOVER)
        moved = pilot.latest("LOCAL_POSITION_NED")
        assert moved.y > 1.0 and moved.vy > 1.0  # rolled right at heading north: went east
        assert abs(moved.x) < 0.05
        assert pilot.latest("GLOBAL_POSITION_INT").lon > pilot.latest("HOME_POSITION").longitude

        for _ in range(40):  # descend below hover thrust until on the ground
            pilot.fly(0.5, thrust=0.45)
            if pilot.latest("EXTENDED_SYS_STATE").landed_state == mavutil.mavlink.MAV_LANDED_STATE_ON_GROUND:
                break
        assert pilot.latest("LOCAL_POSITION_NED").z == 0.0
        assert pilot.command(mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0) == mavutil.mavlink.MAV_RESULT_ACCEPTED
        assert not pilot.latest("HEARTBEAT").base_mode & 128 and not pilot.conn.motors_armed()
    finally:
        pilot.close()
    assert process.stop(signal.SIGTERM) == 0
    log = "".join(process.lines)
    assert "armed (external command)" in log and "mode OFFBOARD (external command)" in log
    assert "stopped" in log


def test_tcpin_link_serves_each_client():
    process = Process([sys.executable, "-m", "copilot.cli", "sim", "--link", "tcpin:127.0.0.1:0", "--speed", "5"])
    try:
        port = int(process.wait_for(r"listening on tcpin:127\.0\.0\.1:(\d+)").group(1))
        for _ in range(2):  # a second client after the first left
            client = mavutil.mavlink_connection(f"tcp:127.0.0.1:{port}", source_system=255)
            try:
                assert client.wait_heartbeat(timeout=10).autopilot == mavutil.mavlink.MAV_AUTOPILOT_PX4
                client.mav.param_request_read_send(1, 1, b"MPC_THR_HOVER", -1)
                value = client.recv_match(type="PARAM_VALUE", blocking=True, timeout=5)
                assert value.param_id == "MPC_THR_HOVER" and value.param_value == pytest.approx(HOVER)
                first, wall = client.recv_match(type="ATTITUDE", blocking=True, timeout=5), time.monotonic()
                while time.monotonic() - wall < 1.0:
                    last = client.recv_match(type="ATTITUDE", blocking=True, timeout=5)
                speed = (last.time_boot_ms - first.time_boot_ms) / 1000 / (time.monotonic() - wall)
                assert 4.0 < speed < 6.0  # --speed 5
            finally:
                client.close()
            process.wait_for(r"tcpin:127\.0\.0\.1:\d+: disconnected \('127\.0\.0\.1', \d+\)")
            process.lines.clear()
    finally:
        assert process.stop() == 0


def test_sim_rejects_bad_links_and_stops_on_sigint():
    bad = subprocess.run([sys.executable, "-m", "copilot.cli", "sim", "--link", "udp:nowhere"],
                         cwd=REPO, capture_output=True, text=True, timeout=30)
    assert bad.returncode == 2 and "'udp:nowhere' is not a connection string" in bad.stderr
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        busy = f"tcpin:127.0.0.1:{taken.getsockname()[1]}"
        in_use = subprocess.run([sys.executable, "-m", "copilot.cli", "sim", "--link", busy],
                                cwd=REPO, capture_output=True, text=True, timeout=30)
    assert in_use.returncode == 1 and f"cannot open {busy}" in in_use.stderr
    process = Process([sys.executable, "-m", "copilot.cli", "sim", "--link", "udpin:127.0.0.1:0",
                       "--link", "udpout:127.0.0.1:9", "--link", "tcpin:127.0.0.1:0", "--system-id", "7"])
    process.wait_for(r"vehicle 7/1 listening on tcpin:127\.0\.0\.1:\d+")
    process.wait_for(r"vehicle 7/1 sending to udpout:127\.0\.0\.1:9")
    assert process.stop(signal.SIGINT) == 0


async def _wait_for(stream, predicate, timeout: float = 10.0):
    """The first item of an async telemetry stream that satisfies ``predicate``."""

    async def first():
        async for item in stream:
            if predicate(item):
                return item

    return await asyncio.wait_for(first(), timeout)


def test_mavsdk_offboard_attitude_flight():
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.offboard import Attitude, OffboardAsync
    from mavsdk.asyncio.plugins.telemetry import FlightMode as MavsdkMode
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

    async def flight():
        port = free_udp_port()
        vehicle = Vehicle()
        endpoint = VehicleEndpoint(vehicle, [f"udpout:127.0.0.1:{port}"])  # PX4 SITL's way to reach MAVSDK
        runner = asyncio.create_task(endpoint.run())
        config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        async with Mavsdk(config) as mavsdk:
            await mavsdk.add_any_connection(f"udpin://127.0.0.1:{port}")
            system = await mavsdk.first_autopilot(timeout_s=10.0)
            assert system is not None
            telemetry, action, offboard = TelemetryAsync(system), ActionAsync(system), OffboardAsync(system)
            await _wait_for(telemetry.subscribe_health(), lambda health: health.is_armable)
            await action.arm()
            assert await _wait_for(telemetry.subscribe_armed(), bool, timeout=3.0)

            await offboard.set_attitude(Attitude(0.0, 0.0, 0.0, 0.0))
            await offboard.start()  # DO_SET_MODE; MAVSDK keeps streaming only if OFFBOARD shows up
            await _wait_for(telemetry.subscribe_flight_mode(), lambda mode: mode == MavsdkMode.OFFBOARD, 3.0)
            await offboard.set_attitude(Attitude(0.0, 0.0, 0.0, 0.65))
            position = await _wait_for(telemetry.subscribe_position(), lambda p: p.relative_altitude_m > 2.0)
            assert position.latitude_deg == pytest.approx(47.397742, abs=1e-6)

            await offboard.set_attitude(Attitude(10.0, 0.0, 30.0, 0.52))
            attitude = await _wait_for(telemetry.subscribe_attitude_euler(),
                                       lambda a: abs(a.roll_deg - 10.0) < 0.5 and abs(a.yaw_deg - 30.0) < 1.0)
            assert abs(attitude.pitch_deg) < 0.5
            await asyncio.sleep(1.0)
            assert vehicle.mode is FlightMode.OFFBOARD  # MAVSDK's 20 Hz stream keeps it there
            assert vehicle.x[1] > 0.3 and vehicle.counters.total() == 0
            assert vehicle.setpoints_accepted > 40

            await offboard.stop()  # MAVSDK switches to Hold
            await _wait_for(telemetry.subscribe_flight_mode(), lambda mode: mode == MavsdkMode.HOLD, 3.0)
            assert await telemetry.armed() and await telemetry.in_air()
        runner.cancel()
        with pytest.raises(asyncio.CancelledError):
            await runner

    asyncio.run(flight())


@contextlib.contextmanager
def through_mavproxy(sim_port: int):
    """MAVProxy, non-interactive, between the sim listening on ``sim_port`` and a pymavlink pilot; yields
    (MAVProxy, the pilot's connection) once MAVProxy has detected the vehicle and printed its mode."""
    pilot_port = free_udp_port()
    mavproxy = Process(
        [str(Path(sys.executable).with_name("mavproxy.py")), f"--master=udpout:127.0.0.1:{sim_port}",
         f"--out=udpout:127.0.0.1:{pilot_port}", "--non-interactive", "--no-state", "--default-modules="],
        stream="stdout",
    )
    try:
        mavproxy.wait_for(r"Detected vehicle 1:1")
        mavproxy.wait_for(r"Mode LOITER")
        pilot = mavutil.mavlink_connection(f"udpin:127.0.0.1:{pilot_port}", source_system=254, source_component=190)
        try:
            yield mavproxy, pilot
        finally:
            pilot.close()
    finally:
        mavproxy.stop()


def test_mavproxy_sees_the_vehicle_and_its_modes(sim_process):
    """MAVProxy, non-interactive, routes a pymavlink pilot to the sim and reports the mode."""
    _, sim_port = sim_process()
    with through_mavproxy(sim_port) as (mavproxy, pilot):
        assert pilot.wait_heartbeat(timeout=10).autopilot == mavutil.mavlink.MAV_AUTOPILOT_PX4
        q = quaternion_from_euler(0.0, 0.0, 0.0)
        for _ in range(10):
            pilot.mav.set_attitude_target_send(0, 1, 1, 0b111, q, 0.0, 0.0, 0.0, 0.0)
            time.sleep(DT)
        pilot.mav.command_long_send(1, 1, mavutil.mavlink.MAV_CMD_DO_SET_MODE, 0, 1, 6, 0, 0, 0, 0, 0)
        ack = pilot.recv_match(type="COMMAND_ACK", blocking=True, timeout=5)
        assert ack is not None and ack.result == mavutil.mavlink.MAV_RESULT_ACCEPTED
        mavproxy.wait_for(r"^OFFBOARD> ")  # its prompt is the vehicle's mode
        # The stream stopped: the failsafe's HOLD (PX4 AUTO.LOITER) and its STATUSTEXT show up too.
        mavproxy.wait_for(r"^LOITER> AP: HOLD: failsafe", timeout=10)


class Gamepad:
    """QGroundControl with a joystick: MANUAL_CONTROL at 25 Hz from a thread, commands from the test."""

    def __init__(self, port: int):
        self.conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255, source_component=190)
        self.axes = (0, 0, 0, 0)  # x, y, z (throttle 0..1000), r
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        while not self._stop.wait(0.04):
            with self._lock:
                self.conn.mav.manual_control_send(1, *self.axes, 0)

    def start(self) -> None:
        self._thread.start()

    def release(self) -> None:
        """The gamepad unplugged: no more MANUAL_CONTROL."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join()

    def set_mode(self, custom_mode: int) -> None:
        with self._lock:
            self.conn.mav.set_mode_send(1, mavutil.mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, custom_mode)

    def command(self, command: int, *params: float) -> int:
        params = (list(params) + [0.0] * 7)[:7]
        with self._lock:
            self.conn.mav.command_long_send(1, 1, command, 0, *params)
        ack = self.conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=5)
        assert ack is not None and ack.command == command
        return ack.result

    def wait(self, kind: str, condition, timeout: float = 5.0):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            msg = self.conn.recv_match(type=kind, blocking=True, timeout=0.2)
            if msg is not None and condition(msg):
                return msg
        return None


def test_gamepad_flies_stabilized_and_altitude_and_stick_loss_returns_home(sim_process):
    """Modes as QGroundControl sets them (SET_MODE, DO_SET_MODE), seen as PX4's by pymavlink; loss -> RETURN."""
    process, port = sim_process()
    pad = Gamepad(port)
    mav = mavutil.mavlink
    try:
        pad.conn.mav.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        assert pad.conn.wait_heartbeat(timeout=10) is not None
        pad.start()
        time.sleep(0.3)
        pad.set_mode(7 << 16)  # QGroundControl's mode menu on PX4: SET_MODE with the custom mode
        hb = pad.wait("HEARTBEAT", lambda m: m.custom_mode == 7 << 16)
        assert hb is not None and hb.base_mode & mav.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
        assert pad.conn.flightmode == "STABILIZED"
        assert pad.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mav.MAV_RESULT_ACCEPTED  # throttle low
        pad.axes = (0, 0, 800, 0)
        assert pad.wait("LOCAL_POSITION_NED", lambda m: m.z < -1.5) is not None
        pad.axes = (0, 0, 500, 0)
        assert pad.command(mav.MAV_CMD_DO_SET_MODE, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 2) == mav.MAV_RESULT_ACCEPTED
        assert pad.wait("HEARTBEAT", lambda m: m.custom_mode == 2 << 16) is not None and pad.conn.flightmode == "ALTCTL"
        assert pad.wait("LOCAL_POSITION_NED", lambda m: abs(m.vz) < 0.1) is not None  # mid stick: holds
        pad.axes = (0, 400, 500, 0)  # roll right: away from home
        assert pad.wait("LOCAL_POSITION_NED", lambda m: m.y > 3.0) is not None
        pad.release()
        text = pad.wait("STATUSTEXT", lambda m: "failsafe" in m.text, timeout=3.0)
        assert text is not None and "no manual control" in text.text
        assert pad.conn.messages["HEARTBEAT"].custom_mode == 4 << 16 | 5 << 24  # sent on the change
        assert pad.conn.flightmode == "RTL"
        assert pad.wait("LOCAL_POSITION_NED", lambda m: m.vy < -1.0) is not None  # flying home
    finally:
        pad.release()
        pad.conn.close()
    assert process.stop(signal.SIGTERM) == 0


def drain(conn, kind: str, quiet: float = 0.05) -> list:
    """Every ``kind`` message that arrives until ``quiet`` seconds pass without one."""
    got = []
    while (msg := conn.recv_match(type=kind, blocking=True, timeout=quiet)) is not None:
        got.append(msg)
    return got


def test_lockstep_ticks_once_per_stick_frame_in_a_manual_mode(sim_process):
    process, port = sim_process("--lockstep")
    pad = Gamepad(port)  # driven frame by frame here, its thread not started
    mav = mavutil.mavlink
    try:
        pad.conn.mav.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        assert pad.conn.wait_heartbeat(timeout=10) is not None
        for _ in range(5):  # a live stream, on the free-running clock
            pad.conn.mav.manual_control_send(1, 0, 0, 0, 0, 0)
            time.sleep(0.04)
        assert pad.command(mav.MAV_CMD_DO_SET_MODE, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 7) == mav.MAV_RESULT_ACCEPTED
        pad.conn.mav.manual_control_send(1, 0, 0, 0, 0, 0)  # from here the sticks drive the clock
        time.sleep(0.1)
        start = drain(pad.conn, "LOCAL_POSITION_NED")[-1].time_boot_ms  # the free-running ticks before it
        assert not drain(pad.conn, "LOCAL_POSITION_NED", 0.15)  # stopped: no frame, no tick
        for _ in range(50):
            pad.conn.mav.manual_control_send(1, 0, 0, 0, 0, 0)
            last = pad.wait("LOCAL_POSITION_NED", lambda m: True)
        assert last.time_boot_ms - start == 50 * 20  # one tick per frame
        assert not drain(pad.conn, "LOCAL_POSITION_NED", 0.15)
    finally:
        pad.release()
        pad.conn.close()
    assert process.stop(signal.SIGTERM) == 0
