"""PX4's manual modes in the sans-IO vehicle, flown with real MANUAL_CONTROL frames at a gamepad's 25 Hz."""

import math
import struct

import pytest
from pymavlink.dialects.v20 import common as mavlink
from test_vehicle import Pilot

from copilot.mavlink.sticks import AXIS_INVALID, PARAM_NAMES, StickParams, Sticks, decode_stabilized
from sim.dynamics import DT
from sim.vehicle import FlightMode, Vehicle

STABILIZED, ALTCTL, POSCTL, MANUAL = 7, 2, 3, 1
LOW, MID, FULL = 0, 500, 1000  # throttle axis z
MANUAL_FLAGS = mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED


class Gamepad(Pilot):
    """A ground station with a gamepad: MANUAL_CONTROL every other 50 Hz tick, as QGroundControl's 25 Hz."""

    def sticks(self, seconds: float, x=0, y=0, z=LOW, r=0, buttons=0) -> None:
        for tick in range(round(seconds / DT)):
            if tick % 2 == 0:
                self.send(self.mav.manual_control_encode(1, x, y, z, r, buttons))
            self.fly(DT)

    def silent(self, seconds: float) -> None:
        self.fly(seconds)

    def param(self, name: str) -> float:
        self.send(self.mav.param_request_read_encode(1, 1, name.encode(), -1))
        (value,) = [m for m in self.take("PARAM_VALUE") if m.param_id == name]
        return value.param_value

    def statustexts(self) -> list[str]:
        return [m.text for m in self.take("STATUSTEXT")]

    def take_off_in(self, main: int, z: int = LOW, climb_z: int = FULL, height: float = 3.0) -> None:
        self.sticks(0.2, z=z)
        assert self.set_mode(main).result == mavlink.MAV_RESULT_ACCEPTED
        self.arm()
        while -self.vehicle.x[2] < height:
            self.sticks(0.1, z=climb_z)


def test_stabilized_mode_is_entered_shown_and_flown_as_px4_does():
    pad = Gamepad()
    assert pad.set_mode(STABILIZED).result == mavlink.MAV_RESULT_TEMPORARILY_REJECTED  # no sticks yet
    pad.sticks(0.5, z=MID)
    assert pad.set_mode(STABILIZED).result == mavlink.MAV_RESULT_ACCEPTED
    pad.sticks(1.0, z=MID)
    hb = pad.heartbeat()
    assert hb.custom_mode == STABILIZED << 16
    assert hb.base_mode & MANUAL_FLAGS == MANUAL_FLAGS and not hb.base_mode & mavlink.MAV_MODE_FLAG_AUTO_ENABLED
    # PX4's pre-arm check: throttle low in Stabilized.
    ack = pad.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert ack.result == mavlink.MAV_RESULT_DENIED and "high throttle" in " ".join(pad.statustexts())
    pad.sticks(0.2, z=LOW)
    pad.arm()
    pad.sticks(1.0, z=LOW)  # armed, throttle low, landed: thrust 0, stays down
    assert pad.vehicle.landed and pad.vehicle.u[3] == 0.0
    pad.sticks(1.5, z=850)
    assert pad.take("LOCAL_POSITION_NED")[-1].vz < -1.0  # climbing
    pad.sticks(2.0, x=600, z=MID)  # forward stick, hover throttle
    params = StickParams()
    expected = decode_stabilized(Sticks(pitch=0.6, throttle=0.0), params)
    assert pad.vehicle.u[:2] == pytest.approx([expected.roll, expected.pitch], abs=1e-9)
    assert pad.vehicle.u[3] == pytest.approx(0.5 * pad.vehicle.params.max_thrust)
    assert pad.take("ATTITUDE")[-1].pitch == pytest.approx(-0.6 * params.tilt_max, abs=0.01)
    assert pad.vehicle.x[3] > 2.0  # flying north (nose down at heading 0)
    pad.sticks(1.0, r=500, z=MID)
    assert pad.take("ATTITUDE")[-1].yawspeed == pytest.approx(0.5 * params.yaw_rate_max, rel=0.05)


def test_manual_main_mode_flies_like_stabilized():
    pad = Gamepad()
    pad.take_off_in(MANUAL, climb_z=850, height=1.0)
    assert pad.heartbeat().custom_mode == MANUAL << 16 and pad.vehicle.mode is FlightMode.MANUAL
    pad.sticks(0.5, y=-400, z=MID)
    assert pad.vehicle.u[0] == pytest.approx(-0.4 * StickParams().tilt_max, abs=1e-9)


def test_altitude_mode_climbs_holds_and_descends_on_the_throttle_stick():
    pad = Gamepad()
    pad.sticks(0.2, z=FULL)
    assert pad.set_mode(ALTCTL).result == mavlink.MAV_RESULT_ACCEPTED
    ack = pad.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert ack.result == mavlink.MAV_RESULT_DENIED and "throttle above center" in " ".join(pad.statustexts())
    pad.sticks(0.2, z=MID)
    pad.arm()  # mid stick arms in a climb-rate mode
    pad.sticks(1.0, z=MID)
    assert pad.vehicle.landed  # centred: no climb demanded, motors idle
    pad.sticks(3.0, z=FULL)
    assert pad.vehicle.x[5] == pytest.approx(-StickParams().climb_max, abs=0.05)  # full stick: MPC_Z_VEL_MAX_UP
    pad.sticks(1.5, z=MID)
    held = pad.vehicle.x[2]
    pad.sticks(3.0, z=540, y=300)  # inside the deadzone, and tilted: the altitude holds
    assert pad.vehicle.x[2] == pytest.approx(held, abs=0.15) and abs(pad.vehicle.x[4]) > 1.0
    pad.sticks(3.0, z=LOW)
    assert pad.vehicle.x[5] == pytest.approx(StickParams().descent_max, abs=0.05)  # MPC_Z_VEL_MAX_DN
    assert pad.heartbeat().custom_mode == ALTCTL << 16


def test_position_mode_flies_a_velocity_and_holds_where_the_sticks_centre():
    pad = Gamepad()
    pad.take_off_in(POSCTL, z=MID)
    hb = pad.heartbeat()
    assert hb.custom_mode == POSCTL << 16 and hb.base_mode & mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
    pad.sticks(4.0, x=1000, z=MID)
    assert pad.vehicle.x[3] > 5.0 and abs(pad.vehicle.x[4]) < 0.1  # forward = north at heading 0
    pad.sticks(4.0, z=MID)
    stopped = pad.vehicle.x[:2].copy()
    pad.sticks(3.0, z=MID)
    assert pad.vehicle.x[:2] == pytest.approx(stopped, abs=0.2) and abs(pad.vehicle.x[3]) < 0.1


def test_stick_loss_in_flight_triggers_nav_rcl_act_with_a_statustext():
    pad = Gamepad()
    pad.take_off_in(STABILIZED, climb_z=850, height=2.0)
    pad.sticks(1.0, y=500, z=MID)  # drift east, away from home
    pad.statustexts()
    pad.silent(0.4)
    assert pad.vehicle.mode is FlightMode.STABILIZED  # COM_RC_LOSS_T is 0.5 s
    pad.silent(0.2)
    assert pad.vehicle.mode is FlightMode.RETURN  # NAV_RCL_ACT 2, PX4's default
    assert any("failsafe: no manual control" in text for text in pad.statustexts())
    pad.silent(25.0)  # home, land, disarm
    assert not pad.vehicle.armed and pad.vehicle.landed
    assert math.hypot(*pad.vehicle.x[:2]) < 0.6


def test_nav_rcl_act_land_and_loss_on_the_ground_disarms():
    pad = Gamepad()
    pad.send(pad.mav.param_set_encode(1, 1, b"NAV_RCL_ACT", _int_bits(3), mavlink.MAV_PARAM_TYPE_INT32))
    pad.take_off_in(STABILIZED, climb_z=850, height=2.0)
    pad.silent(0.6)
    assert pad.vehicle.mode is FlightMode.LAND
    ground = Gamepad()
    ground.sticks(0.2)
    ground.set_mode(STABILIZED)
    ground.arm()
    ground.silent(0.6)
    assert not ground.vehicle.armed and ground.vehicle.mode is FlightMode.STABILIZED


def test_set_mode_message_as_qgroundcontrol_sends_it():
    pad = Gamepad()
    pad.sticks(0.2, z=MID)
    base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
    pad.send(pad.mav.set_mode_encode(1, base, POSCTL << 16))
    pad.sticks(0.1, z=MID)
    assert pad.vehicle.mode is FlightMode.POSCTL


def test_arming_in_a_manual_mode_needs_sticks_and_force_skips_the_checks():
    pad = Gamepad()
    pad.sticks(0.2, z=FULL)
    pad.set_mode(STABILIZED)
    pad.silent(1.0)  # sticks gone while disarmed: no failsafe, but no arming either
    assert pad.vehicle.mode is FlightMode.STABILIZED
    ack = pad.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert ack.result == mavlink.MAV_RESULT_DENIED and "no manual control" in " ".join(pad.statustexts())
    assert pad.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, 21196).result == mavlink.MAV_RESULT_ACCEPTED


def test_every_new_parameter_reads_and_sets_and_bad_values_are_refused():
    pad = Gamepad()
    pad.send(pad.mav.param_request_list_encode(1, 1))
    listed = {m.param_id for m in pad.take("PARAM_VALUE")}
    new = set(PARAM_NAMES) | {"MPC_THR_MIN", "MPC_VEL_MANUAL", "MPC_XY_MAN_EXPO", "COM_RC_LOSS_T", "NAV_RCL_ACT"}
    assert new <= listed
    assert pad.param("MPC_MAN_Y_MAX") == pytest.approx(150.0) and pad.param("MPC_Z_VEL_MAX_DN") == 1.5
    pad.send(pad.mav.param_set_encode(1, 1, b"MPC_MAN_Y_MAX", 90.0, mavlink.MAV_PARAM_TYPE_REAL32))
    assert pad.take("PARAM_VALUE")[-1].param_value == 90.0
    pad.sticks(0.2, r=1000)
    pad.set_mode(STABILIZED)
    pad.sticks(0.1, r=1000)
    assert pad.vehicle._stick_params.yaw_rate_max == pytest.approx(math.radians(90.0))
    pad.statustexts()
    pad.send(pad.mav.param_set_encode(1, 1, b"MPC_MANTHR_MIN", 0.9, mavlink.MAV_PARAM_TYPE_REAL32))  # above hover
    assert pad.take("PARAM_VALUE")[-1].param_value == pytest.approx(0.08)  # refused: the old value
    assert any("MPC_MANTHR_MIN" in text for text in pad.statustexts())
    pad.send(pad.mav.param_set_encode(1, 1, b"NAV_RCL_ACT", _int_bits(7), mavlink.MAV_PARAM_TYPE_INT32))
    assert pad.take("PARAM_VALUE")[-1].param_value == _int_bits(2)
    assert pad.vehicle.counters["bad_param_value"] == 2


def test_bad_sticks_are_counted_and_invalid_axes_hold_their_last_value():
    pad = Gamepad()
    pad.sticks(0.2, x=300, z=700)
    pad.send(pad.mav.manual_control_encode(1, 1500, 0, 500, 0, 0))
    assert pad.vehicle.counters["stick_out_of_range"] == 1 and pad.vehicle.sticks.pitch == 0.3
    pad.send(pad.mav.manual_control_encode(1, AXIS_INVALID, 200, AXIS_INVALID, 0, 0))
    assert pad.vehicle.sticks == Sticks(roll=0.2, pitch=0.3, yaw=0.0, throttle=pytest.approx(0.4))
    pad.send(pad.mav.manual_control_encode(9, 0, 0, 0, 0, 0))  # another system's
    assert pad.vehicle.counters["not_for_us"] == 1 and pad.vehicle.sticks.roll == 0.2


def test_disarming_keeps_the_manual_mode():
    vehicle = Vehicle()
    pad = Gamepad(vehicle)
    pad.sticks(0.2)
    pad.set_mode(ALTCTL)
    pad.arm()
    assert pad.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0).result == mavlink.MAV_RESULT_ACCEPTED
    assert vehicle.mode is FlightMode.ALTCTL


def _int_bits(value: int) -> float:
    """An INT32 parameter as PX4 carries it: its bytes in the float field."""
    return struct.unpack("<f", struct.pack("<i", value))[0]
