"""The sans-IO autopilot, driven in memory with real pymavlink frames (no sockets, no clock)."""

import math
import struct

import pytest
from pymavlink.dialects.v20 import common as mavlink

from copilot.rotations import euler_from_quaternion, quaternion_from_euler
from sim.dynamics import DT, MultirotorParams
from sim.vehicle import (
    ArmingChanged,
    CommandRejected,
    FlightMode,
    InputDropped,
    ModeChanged,
    Vehicle,
)

PARAMS = MultirotorParams()
HOVER = PARAMS.hover_thrust / PARAMS.max_thrust  # 0.5
OFFBOARD = 6 << 16
ROLL_PITCH_RATES_IGNORED = 1 | 2


class Pilot:
    """A ground station / offboard app in memory: pymavlink encodes, the vehicle's frames are parsed."""

    def __init__(self, vehicle: Vehicle | None = None):
        self.vehicle = vehicle or Vehicle()
        self.mav = mavlink.MAVLink(None, 255, 190)
        self.parser = mavlink.MAVLink(None)
        self.now = 0.0
        self.inbox: list = []

    def send(self, msg) -> None:
        self.send_bytes(msg.pack(self.mav))

    def send_bytes(self, data: bytes) -> None:
        self.vehicle.receive(data, self.now)
        self._collect()

    def _collect(self) -> None:
        for frame in self.vehicle.frames_to_send():
            self.inbox.extend(self.parser.parse_buffer(frame) or ())

    def fly(self, seconds: float, setpoint=None) -> None:
        """Advance ``seconds``, sending ``setpoint`` (a message or a callable) before every tick."""
        for _ in range(round(seconds / DT)):
            if setpoint is not None:
                self.send(setpoint() if callable(setpoint) else setpoint)
            self.now = round(self.now + DT, 9)
            self.vehicle.advance(self.now)
            self._collect()

    def take(self, kind: str) -> list:
        """The received messages of one type, removed from the inbox."""
        taken = [m for m in self.inbox if m.get_type() == kind]
        self.inbox = [m for m in self.inbox if m.get_type() != kind]
        return taken

    def command(self, command: int, *params: float, target=(1, 1)):
        """Send a COMMAND_LONG; returns its COMMAND_ACK (or None)."""
        params = (list(params) + [0.0] * 7)[:7]
        self.send(self.mav.command_long_encode(*target, command, 0, *params))
        acks = self.take("COMMAND_ACK")
        assert len(acks) <= 1
        return acks[0] if acks else None

    def arm(self) -> None:
        assert self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == mavlink.MAV_RESULT_ACCEPTED

    def set_mode(self, main: int, sub: int = 0):
        return self.command(mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub)

    def attitude(self, roll=0.0, pitch=0.0, yaw=0.0, thrust=HOVER, yaw_rate=None, mask=None, target=(1, 1)):
        """A SET_ATTITUDE_TARGET in degrees; yaw_rate (deg/s) given -> the yaw-rate bit is used."""
        if mask is None:
            mask = ROLL_PITCH_RATES_IGNORED | (4 if yaw_rate is None else 0)
        q = quaternion_from_euler(math.radians(roll), math.radians(pitch), math.radians(yaw))
        rate = math.radians(yaw_rate or 0.0)
        return self.mav.set_attitude_target_encode(int(self.now * 1000), *target, mask, q, 0.0, 0.0, rate, thrust)

    def take_off_in_offboard(self, altitude=5.0) -> None:
        """Stream, arm, OFFBOARD, climb to about ``altitude`` m and settle in a hover."""
        self.fly(0.2, self.attitude(thrust=0.0))
        self.arm()
        assert self.set_mode(6).result == mavlink.MAV_RESULT_ACCEPTED
        while -self.vehicle.x[2] < altitude:
            self.fly(DT, self.attitude(thrust=0.65))
        self.fly(1.5, lambda: self.attitude(thrust=HOVER + 0.05 * self.vehicle.x[5]))  # damp the climb
        self.inbox.clear()

    def heartbeat(self):
        return self.take("HEARTBEAT")[-1]


def test_boot_telemetry_looks_like_a_px4_quadrotor_at_home():
    pilot = Pilot()
    pilot.fly(2.0)
    heartbeats = pilot.take("HEARTBEAT")
    assert len(heartbeats) == 3  # 1 Hz: on the first tick, at 1 s and at 2 s
    hb = heartbeats[-1]
    assert (hb.type, hb.autopilot) == (mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4)
    assert hb.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert not hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.custom_mode == (4 << 16 | 3 << 24)  # AUTO.LOITER: MAVSDK's "Hold"
    assert hb.get_srcSystem() == 1 and hb.get_srcComponent() == mavlink.MAV_COMP_ID_AUTOPILOT1
    for kind in ("ATTITUDE", "ATTITUDE_QUATERNION", "LOCAL_POSITION_NED"):
        assert len(pilot.take(kind)) == 100  # 50 Hz
    status = pilot.take("SYS_STATUS")[-1]
    for bit in (1, 2, 4, 32):  # gyro, accel, mag, GPS: what MAVSDK needs to call it armable
        assert status.onboard_control_sensors_present & bit and status.onboard_control_sensors_health & bit
    home = pilot.take("HOME_POSITION")[-1]
    position = pilot.take("GLOBAL_POSITION_INT")[-1]
    assert (position.lat, position.lon, position.relative_alt) == (home.latitude, home.longitude, 0)
    assert home.latitude == round(47.397742e7) and home.altitude == 488000
    assert pilot.take("GPS_RAW_INT")[-1].fix_type == mavlink.GPS_FIX_TYPE_3D_FIX
    assert pilot.take("EXTENDED_SYS_STATE")[-1].landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND


def test_offboard_needs_a_setpoint_stream_first():
    pilot = Pilot()
    pilot.fly(1.0)
    pilot.arm()
    ack = pilot.set_mode(6)
    assert ack.result == mavlink.MAV_RESULT_TEMPORARILY_REJECTED
    assert ack.target_system == 255 and ack.target_component == 190
    assert any(isinstance(e, CommandRejected) for e in pilot.vehicle.events_to_handle())
    pilot.fly(0.3, pilot.attitude(thrust=0.0))
    assert pilot.set_mode(6).result == mavlink.MAV_RESULT_ACCEPTED
    pilot.fly(1.0, pilot.attitude(thrust=0.0))
    hb = pilot.heartbeat()
    assert hb.custom_mode == OFFBOARD and hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED


def test_setpoints_steer_only_in_offboard():
    pilot = Pilot()
    pilot.fly(0.2)
    pilot.arm()  # armed in HOLD on the ground: motors idle
    pilot.fly(2.0, pilot.attitude(thrust=1.0))
    assert pilot.vehicle.x[2] == 0.0 and pilot.vehicle.landed


def test_offboard_flight_climbs_rolls_and_echoes_the_target():
    pilot = Pilot()
    pilot.take_off_in_offboard(altitude=3.0)
    z0 = pilot.vehicle.x[2]
    pilot.fly(1.0, pilot.attitude(thrust=0.6))  # above hover: climbs
    climbed = pilot.take("LOCAL_POSITION_NED")
    assert climbed[-1].z < z0 - 0.5 and climbed[-1].vz < -0.5
    pilot.fly(1.0, pilot.attitude(roll=10.0, thrust=HOVER / math.cos(math.radians(10))))
    assert pilot.take("LOCAL_POSITION_NED")[-1].vy > 1.0  # right wing down at yaw 0: moves east
    attitude = pilot.take("ATTITUDE")[-1]
    assert attitude.roll == pytest.approx(math.radians(10.0), abs=1e-3)
    target = pilot.take("ATTITUDE_TARGET")[-1]
    assert euler_from_quaternion(target.q)[0] == pytest.approx(math.radians(10.0), abs=1e-6)
    assert target.thrust == pytest.approx(HOVER / math.cos(math.radians(10)), abs=1e-6)


def test_yaw_comes_from_the_yaw_rate_unless_its_bit_says_ignore():
    pilot = Pilot()
    pilot.take_off_in_offboard()
    # Yaw rate used: the quaternion's yaw (90 deg) is ignored, heading integrates 30 deg/s.
    pilot.fly(2.0, pilot.attitude(yaw=90.0, yaw_rate=30.0))
    assert math.degrees(pilot.vehicle.x[8]) == pytest.approx(60.0 - 30.0 * PARAMS.tau_yaw, abs=2.0)
    # Yaw rate ignored (MAVSDK's set_attitude): the heading goes to the quaternion's yaw.
    pilot.fly(4.0, pilot.attitude(yaw=-45.0))
    assert math.degrees(pilot.vehicle.x[8]) == pytest.approx(-45.0, abs=0.5)


def test_ignored_fields_keep_their_previous_value():
    pilot = Pilot()
    pilot.take_off_in_offboard()
    pilot.fly(0.5, pilot.attitude(roll=5.0, thrust=0.55))
    thrust_ignored = pilot.attitude(thrust=math.nan, mask=ROLL_PITCH_RATES_IGNORED | 4 | 64)
    pilot.fly(0.5, thrust_ignored)  # NaN in an ignored field is fine
    assert pilot.vehicle.u[3] == pytest.approx(0.55 * PARAMS.max_thrust)
    attitude_ignored = pilot.attitude(roll=math.nan, yaw_rate=10.0, mask=ROLL_PITCH_RATES_IGNORED | 128)
    pilot.fly(0.5, attitude_ignored)
    assert pilot.vehicle.u[0] == pytest.approx(0.0)  # roll from the thrust-ignored setpoint (level)
    assert pilot.vehicle.counters.total() == 0


@pytest.mark.parametrize(
    "field, reason",
    [("thrust", "non_finite_setpoint"), ("q", "non_finite_setpoint"), ("rate", "non_finite_setpoint"),
     ("zero_q", "zero_quaternion"), ("body_rates", "rate_setpoint_unsupported")],
)
def test_bad_setpoints_are_refused_and_never_reach_the_dynamics(field, reason):
    pilot = Pilot()
    pilot.take_off_in_offboard()
    good = pilot.attitude(roll=3.0, yaw_rate=5.0, thrust=HOVER)
    pilot.fly(0.2, good)
    bad = pilot.attitude(roll=3.0, yaw_rate=5.0, thrust=HOVER)
    if field == "thrust":
        bad.thrust = math.inf
    elif field == "q":
        bad.q = [math.nan, 0.0, 0.0, 0.0]
    elif field == "rate":
        bad.body_yaw_rate = math.nan
    elif field == "zero_q":
        bad.q = [0.0, 0.0, 0.0, 0.0]
    else:  # attitude ignored, roll/pitch rates used
        bad.type_mask = 128
    before = pilot.vehicle.setpoints_accepted
    pilot.fly(0.2, bad)  # ten bad ones, under the offboard-loss timeout
    assert pilot.vehicle.setpoints_accepted == before
    assert pilot.vehicle.counters[reason] == 10
    assert InputDropped(reason) in pilot.vehicle.events_to_handle()
    assert pilot.vehicle.u == pytest.approx([math.radians(3.0), 0.0, math.radians(5.0), HOVER * PARAMS.max_thrust])
    assert all(math.isfinite(v) for v in pilot.vehicle.x)
    assert pilot.vehicle.mode is FlightMode.OFFBOARD


def test_offboard_loss_fails_over_to_hold_and_says_so():
    pilot = Pilot()
    pilot.take_off_in_offboard()
    altitude = -pilot.vehicle.x[2]
    pilot.fly(0.48)  # no setpoints, but inside COM_OF_LOSS_T = 0.5 s
    assert pilot.vehicle.mode is FlightMode.OFFBOARD
    pilot.fly(0.06)
    assert pilot.vehicle.mode is FlightMode.HOLD
    events = pilot.vehicle.events_to_handle()
    assert any(isinstance(e, ModeChanged) and e.reason.startswith("failsafe") for e in events)
    assert any("failsafe" in m.text for m in pilot.take("STATUSTEXT"))
    pilot.fly(5.0)
    assert pilot.heartbeat().custom_mode == (4 << 16 | 3 << 24)
    assert -pilot.vehicle.x[2] == pytest.approx(altitude, abs=0.5)  # holds where it was
    assert abs(pilot.vehicle.x[5]) < 0.05 and pilot.vehicle.armed


def test_offboard_loss_can_land_instead_and_then_disarms():
    pilot = Pilot()
    name = b"COM_OBL_RC_ACT"
    land = struct.unpack("<f", struct.pack("<i", 4))[0]  # PX4 integers go bytewise
    pilot.send(pilot.mav.param_set_encode(1, 1, name, land, mavlink.MAV_PARAM_TYPE_INT32))
    assert pilot.vehicle.params_table["COM_OBL_RC_ACT"].value == 4
    pilot.take_off_in_offboard(altitude=2.0)
    pilot.fly(1.0)
    assert pilot.vehicle.mode is FlightMode.LAND
    assert pilot.take("EXTENDED_SYS_STATE")[-1].landed_state == mavlink.MAV_LANDED_STATE_LANDING
    pilot.fly(12.0)  # ~5 m at MPC_LAND_SPEED 0.7 m/s, then COM_DISARM_LAND 2 s
    assert pilot.vehicle.landed and not pilot.vehicle.armed
    assert any(isinstance(e, ArmingChanged) and e.reason == "landed" for e in pilot.vehicle.events_to_handle())


def test_takeoff_and_land_commands():
    pilot = Pilot()
    pilot.fly(0.2)
    assert pilot.command(mavlink.MAV_CMD_NAV_TAKEOFF, *[math.nan] * 7).result == mavlink.MAV_RESULT_TEMPORARILY_REJECTED
    pilot.arm()
    # MAVSDK leaves the optional params NaN; param 7 NaN -> MIS_TAKEOFF_ALT (2.5 m).
    assert pilot.command(mavlink.MAV_CMD_NAV_TAKEOFF, *[math.nan] * 7).result == mavlink.MAV_RESULT_ACCEPTED
    pilot.fly(1.0)
    assert pilot.take("EXTENDED_SYS_STATE")[-1].landed_state == mavlink.MAV_LANDED_STATE_TAKEOFF
    pilot.fly(5.0)
    assert pilot.vehicle.mode is FlightMode.HOLD
    assert -pilot.vehicle.x[2] == pytest.approx(2.5, abs=0.2)
    assert pilot.command(mavlink.MAV_CMD_NAV_LAND).result == mavlink.MAV_RESULT_ACCEPTED
    pilot.fly(8.0)
    assert pilot.vehicle.landed and not pilot.vehicle.armed


def test_every_command_is_acked():
    pilot = Pilot()
    assert pilot.command(mavlink.MAV_CMD_DO_REPOSITION).result == mavlink.MAV_RESULT_UNSUPPORTED
    assert pilot.command(mavlink.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 1).result == mavlink.MAV_RESULT_UNSUPPORTED
    assert pilot.set_mode(5).result == mavlink.MAV_RESULT_DENIED  # ACRO: not flown here
    assert pilot.set_mode(1).result == mavlink.MAV_RESULT_TEMPORARILY_REJECTED  # MANUAL: no sticks yet
    assert pilot.command(mavlink.MAV_CMD_DO_SET_MODE, 0, 6).result == mavlink.MAV_RESULT_DENIED  # no custom bit
    # COMMAND_INT too.
    pilot.send(pilot.mav.command_int_encode(1, 1, 0, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 1, 0, 0, 0, 0, 0, 0))
    assert pilot.take("COMMAND_ACK")[-1].result == mavlink.MAV_RESULT_ACCEPTED and pilot.vehicle.armed
    # Addressed to another system: not ours to answer.
    assert pilot.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, target=(2, 1)) is None
    assert pilot.vehicle.counters["not_for_us"] == 1 and pilot.vehicle.armed
    assert pilot.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0).result == mavlink.MAV_RESULT_ACCEPTED


def test_non_finite_command_params_are_denied():
    pilot = Pilot()
    ack = pilot.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, math.nan)
    assert ack.result == mavlink.MAV_RESULT_DENIED and not pilot.vehicle.armed
    assert pilot.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 30, math.inf).result == mavlink.MAV_RESULT_DENIED
    assert pilot.vehicle.counters["commands_rejected"] == 2
    # NaN where the command reads nothing (MAVSDK's unset params) is fine.
    assert pilot.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, *[math.nan] * 6).result == mavlink.MAV_RESULT_ACCEPTED


def test_disarm_in_the_air_needs_force():
    pilot = Pilot()
    pilot.take_off_in_offboard(altitude=2.0)
    assert pilot.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0).result == mavlink.MAV_RESULT_DENIED
    assert pilot.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196).result == mavlink.MAV_RESULT_ACCEPTED
    pilot.fly(0.5)
    assert pilot.vehicle.x[5] > 4.0  # motors off: falling


def test_message_interval_and_request_message():
    pilot = Pilot()
    assert pilot.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 30, 100_000).result == mavlink.MAV_RESULT_ACCEPTED
    assert pilot.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 32, -1).result == mavlink.MAV_RESULT_ACCEPTED
    pilot.fly(1.0)
    pilot.inbox.clear()
    pilot.fly(1.0)
    assert len(pilot.take("ATTITUDE")) == 10 and not pilot.take("LOCAL_POSITION_NED")
    assert pilot.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 30, 0).result == mavlink.MAV_RESULT_ACCEPTED
    pilot.fly(1.0)
    assert len(pilot.take("ATTITUDE")) == 50  # back to its default
    assert pilot.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 9999, 1000).result == mavlink.MAV_RESULT_DENIED
    # REQUEST_MESSAGE: the ACK, then the message.
    pilot.inbox.clear()
    pilot.send(pilot.mav.command_long_encode(1, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0, 148, 0, 0, 0, 0, 0, 0))
    assert [m.get_type() for m in pilot.inbox] == ["COMMAND_ACK", "AUTOPILOT_VERSION"]
    version = pilot.take("AUTOPILOT_VERSION")[0]
    pilot.inbox.clear()
    assert version.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    assert version.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
    assert pilot.command(mavlink.MAV_CMD_REQUEST_MESSAGE, 242).result == mavlink.MAV_RESULT_ACCEPTED
    assert pilot.take("HOME_POSITION")
    assert pilot.command(mavlink.MAV_CMD_REQUEST_MESSAGE, 397).result == mavlink.MAV_RESULT_DENIED


def test_parameters_list_read_and_set():
    pilot = Pilot()
    pilot.send(pilot.mav.param_request_list_encode(1, 1))
    values = pilot.take("PARAM_VALUE")
    names = [v.param_id for v in values]
    for name in ("MAV_SYS_ID", "MPC_THR_HOVER", "MPC_TILTMAX_AIR", "MC_ROLLRATE_MAX", "MC_YAWRATE_MAX",
                 "SIM_MASS", "SIM_MAX_THRUST", "COM_OF_LOSS_T"):
        assert name in names
    assert [v.param_index for v in values] == list(range(len(values)))
    assert {v.param_count for v in values} == {len(values)}
    by_name = {v.param_id: v for v in values}
    assert by_name["MPC_THR_HOVER"].param_value == pytest.approx(0.5)
    assert by_name["SIM_MASS"].param_value == pytest.approx(PARAMS.mass)
    sys_id = by_name["MAV_SYS_ID"]
    assert sys_id.param_type == mavlink.MAV_PARAM_TYPE_INT32
    assert struct.unpack("<i", struct.pack("<f", sys_id.param_value))[0] == 1
    # Read by name and by index.
    pilot.send(pilot.mav.param_request_read_encode(1, 1, b"MC_YAWRATE_MAX", -1))
    assert pilot.take("PARAM_VALUE")[0].param_value == pytest.approx(200.0)
    pilot.send(pilot.mav.param_request_read_encode(1, 1, b"", 2))
    assert pilot.take("PARAM_VALUE")[0].param_id == names[2]
    # Writable params take the value; physics stays read-only; the reply says which.
    pilot.send(pilot.mav.param_set_encode(1, 1, b"MIS_TAKEOFF_ALT", 4.0, mavlink.MAV_PARAM_TYPE_REAL32))
    assert pilot.take("PARAM_VALUE")[0].param_value == pytest.approx(4.0)
    pilot.send(pilot.mav.param_set_encode(1, 1, b"SIM_MASS", 9.0, mavlink.MAV_PARAM_TYPE_REAL32))
    assert pilot.take("PARAM_VALUE")[0].param_value == pytest.approx(PARAMS.mass)
    pilot.send(pilot.mav.param_set_encode(1, 1, b"MIS_TAKEOFF_ALT", math.nan, mavlink.MAV_PARAM_TYPE_REAL32))
    assert pilot.take("PARAM_VALUE")[0].param_value == pytest.approx(4.0)
    pilot.send(pilot.mav.param_request_read_encode(1, 1, b"NO_SUCH_PARAM", -1))
    assert not pilot.take("PARAM_VALUE")
    assert pilot.vehicle.counters == {"read_only_param": 1, "non_finite_param": 1, "unknown_param": 1}


def test_timesync_and_ping_are_answered():
    pilot = Pilot()
    pilot.fly(1.0)
    pilot.send(pilot.mav.timesync_encode(0, 123456789))
    reply = pilot.take("TIMESYNC")[0]
    assert reply.ts1 == 123456789 and reply.tc1 == pytest.approx(1.0e9)
    pilot.send(pilot.mav.timesync_encode(5, 6))  # someone's reply: not answered
    assert not pilot.take("TIMESYNC")
    pilot.send(pilot.mav.ping_encode(42, 7, 0, 0))
    pong = pilot.take("PING")[0]
    assert (pong.time_usec, pong.seq, pong.target_system, pong.target_component) == (42, 7, 255, 190)


def test_malformed_and_split_frames():
    pilot = Pilot()
    frame = bytearray(pilot.mav.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(pilot.mav))
    frame[-1] ^= 0xFF  # bad CRC
    pilot.send_bytes(bytes(frame))
    pilot.send_bytes(b"\x00\x01garbage\xfd")
    assert not pilot.vehicle.armed and pilot.vehicle.counters["bad_frame"] >= 1
    pilot.fly(1.0)
    assert pilot.take("SYS_STATUS")[-1].errors_comm == pilot.vehicle.counters["bad_frame"]
    # A stream link may split a frame: the parser of that link keeps the first half.
    good = pilot.mav.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(pilot.mav)
    pilot.vehicle.receive(good[:7], pilot.now, link="tcp")
    pilot.vehicle.receive(b"\xfd\x09", pilot.now, link="udp")  # another link's junk does not interfere
    pilot.vehicle.receive(good[7:], pilot.now, link="tcp")
    assert pilot.vehicle.armed


def test_wrong_target_setpoints_do_not_steer():
    pilot = Pilot()
    pilot.take_off_in_offboard(altitude=2.0)
    pilot.fly(0.6, pilot.attitude(roll=20.0, target=(7, 1)))
    assert pilot.vehicle.counters["not_for_us"] == 30
    assert pilot.vehicle.mode is FlightMode.HOLD  # the stream it accepted stopped: failsafe after 0.5 s
    assert abs(pilot.vehicle.x[6]) < math.radians(1.0)


def test_position_reports_follow_the_flat_earth_conversion():
    pilot = Pilot()
    pilot.take_off_in_offboard(altitude=3.0)
    pilot.fly(2.0, pilot.attitude(pitch=-10.0, thrust=HOVER / math.cos(math.radians(10))))  # nose down: north
    pilot.fly(0.1, pilot.attitude(thrust=HOVER))
    position = pilot.take("GLOBAL_POSITION_INT")[-1]
    local = next(m for m in pilot.take("LOCAL_POSITION_NED") if m.time_boot_ms == position.time_boot_ms)
    home = pilot.vehicle.home
    assert local.x > 2.0
    assert position.lat * 1e-7 - home.lat == pytest.approx(math.degrees(local.x / 6378137.0), abs=2e-7)
    assert position.relative_alt == pytest.approx(-local.z * 1000, abs=20)
    assert position.alt == pytest.approx(home.alt * 1000 - local.z * 1000, abs=20)
    assert position.vx == pytest.approx(local.vx * 100, abs=2)
    assert pilot.take("GPS_RAW_INT")[-1].lat == pytest.approx(position.lat, abs=50)


def test_quaternion_round_trip():
    for angles in [(0.1, -0.2, 0.3), (-0.5, 0.4, -3.0), (0.0, 0.0, math.pi - 1e-3)]:
        assert euler_from_quaternion(quaternion_from_euler(*angles)) == pytest.approx(angles, abs=1e-9)


def test_protocol_version_by_command_and_by_request_message(monkeypatch):
    from copilot.mavlink.extra_messages import MAVLINK_MSG_ID_PROTOCOL_VERSION as PROTOCOL_VERSION
    from copilot.mavlink.extra_messages import MAVLink_protocol_version_message

    monkeypatch.setitem(mavlink.mavlink_map, PROTOCOL_VERSION, MAVLink_protocol_version_message)  # pymavlink lacks it
    pilot = Pilot()
    for command, params in ((mavlink.MAV_CMD_REQUEST_PROTOCOL_VERSION, (1,)), (mavlink.MAV_CMD_REQUEST_MESSAGE, (300,))):
        pilot.send(pilot.mav.command_long_encode(1, 1, command, 0, *(list(params) + [0] * 7)[:7]))
        assert [m.get_type() for m in pilot.inbox] == ["COMMAND_ACK", "PROTOCOL_VERSION"]
        ack, version = pilot.inbox
        pilot.inbox.clear()
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED and ack.command == command
        assert (version.version, version.min_version, version.max_version) == (200, 100, 200)
    version = (pilot.command(mavlink.MAV_CMD_REQUEST_MESSAGE, 148), pilot.take("AUTOPILOT_VERSION")[0])[1]
    for capability in ("MISSION_INT", "MISSION_FENCE", "MISSION_RALLY", "MAVLINK2", "PARAM_ENCODE_BYTEWISE"):
        assert version.capabilities & getattr(mavlink, f"MAV_PROTOCOL_CAPABILITY_{capability}"), capability
    assert not version.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_FTP  # no MAVLink FTP: QGC must not try it


def test_component_information_is_denied_at_once_without_a_warning():
    """QGroundControl probes COMPONENT_METADATA, then COMPONENT_INFORMATION (and AVAILABLE_MODES) on every connect."""
    pilot = Pilot()
    for msg_id in (397, 395, 435):
        assert pilot.command(mavlink.MAV_CMD_REQUEST_MESSAGE, msg_id, 1).result == mavlink.MAV_RESULT_DENIED
    assert not pilot.take("STATUSTEXT")
    assert [e.command for e in pilot.vehicle.events_to_handle() if isinstance(e, CommandRejected)] == [512] * 3
    assert pilot.command(mavlink.MAV_CMD_DO_REPOSITION).result == mavlink.MAV_RESULT_UNSUPPORTED
    assert pilot.take("STATUSTEXT")  # other refusals still tell the pilot
