"""SET_ATTITUDE_TARGET <-> u, state estimate and routing: patched bytes, not re-encodes."""

import struct

import numpy as np
import pytest
from mavlink_helpers import KEY, sender

from copilot.mavlink.attitude import (
    YAW_P_GAIN,
    decode_attitude_target,
    encode_attitude_target,
)
from copilot.mavlink.errors import SigningKeyError, WrongMessageError
from copilot.mavlink.framing import parse_frame, with_crc
from copilot.mavlink.routing import Router, frame_target
from copilot.mavlink.signing import signature_ok
from copilot.mavlink.state import StateEstimate
from copilot.rotations import quaternion_from_euler

from copilot.vehicle_defaults import MAX_THRUST


def attitude_frame(mav=None, roll=0.1, pitch=-0.2, yaw=0.3, yaw_rate=0.4, thrust=0.5, type_mask=0):
    mav = mav or sender()
    q = quaternion_from_euler(roll, pitch, yaw)
    return parse_frame(mav.set_attitude_target_encode(1234, 1, 1, type_mask, q, 0.01, 0.02, yaw_rate, thrust).pack(mav))


def with_thrust_body(frame, thrust_body=(0.0, 0.0, -0.6)):
    """The frame with the MAVLink 2 extension thrust_body appended and type_mask bit 32 set."""
    payload = bytearray(frame.payload.ljust(39, b"\0")) + struct.pack("<3f", *thrust_body)
    payload[38] |= 32
    raw = bytearray(frame.raw[:10]) + payload + bytes(2)
    raw[1] = len(payload)
    return parse_frame(bytes(with_crc(raw, 10, len(payload), 49)))


def test_decode_reads_u_in_design_units():
    u = decode_attitude_target(attitude_frame(), MAX_THRUST)
    np.testing.assert_allclose(u, [0.1, -0.2, 0.4, 0.5 * MAX_THRUST], rtol=1e-6)


def test_encode_changes_only_the_command_and_pymavlink_agrees():
    frame = attitude_frame()
    u = np.array([-0.05, 0.15, -0.3, 0.7 * MAX_THRUST])
    raw = encode_attitude_target(frame, u, MAX_THRUST)
    out = parse_frame(raw)  # CRC valid
    assert raw[2:10] == frame.raw[2:10]  # flags, sequence, source ids, message id kept
    np.testing.assert_allclose(decode_attitude_target(out, MAX_THRUST), u, rtol=1e-6)
    msg = sender().decode(bytearray(raw))
    assert (msg.time_boot_ms, msg.target_system, msg.body_roll_rate) == (1234, 1, pytest.approx(0.01))
    assert msg.get_srcSystem() == 255 and msg.get_seq() == frame.seq


def test_unchanged_fields_survive_including_the_thrust_body_extension():
    frame = with_thrust_body(attitude_frame())
    u = decode_attitude_target(frame, MAX_THRUST)
    assert u[3] == pytest.approx(0.6 * MAX_THRUST)  # bit 32: thrust from thrust_body[2]
    out = parse_frame(encode_attitude_target(frame, u * [1, 1, 1, 0.5], MAX_THRUST))
    assert out.payload_len == 51 and out.payload[38] & 32
    assert struct.unpack_from("<3f", out.payload, 39) == pytest.approx((0.0, 0.0, -0.3))
    assert out.payload[:4] == frame.payload[:4] and out.payload[20:28] == frame.payload[20:28]


def test_truncated_payload_is_restored_before_patching():
    frame = attitude_frame(roll=0.0, pitch=0.0, yaw=0.0, yaw_rate=0.0, thrust=0.0)
    out = parse_frame(encode_attitude_target(frame, [0.1, 0.0, 0.0, MAX_THRUST / 2], MAX_THRUST))
    assert out.payload_len >= 39
    np.testing.assert_allclose(decode_attitude_target(out, MAX_THRUST), [0.1, 0, 0, MAX_THRUST / 2], atol=1e-6)


def test_heading_mode_round_trips_through_the_vehicle_yaw():
    frame = attitude_frame(yaw=1.0, type_mask=7)  # MAVSDK's set_attitude: rates ignored
    u = decode_attitude_target(frame, MAX_THRUST, yaw=0.8)
    assert u[2] == pytest.approx(YAW_P_GAIN * 0.2, rel=1e-5)
    out = parse_frame(encode_attitude_target(frame, u + [0, 0, 0.28, 0], MAX_THRUST, yaw=0.8))
    assert decode_attitude_target(out, MAX_THRUST, yaw=0.8)[2] == pytest.approx(u[2] + 0.28, rel=1e-4)


def test_thrust_is_clamped_to_the_wire_range():
    out = parse_frame(encode_attitude_target(attitude_frame(), [0, 0, 0, 2 * MAX_THRUST], MAX_THRUST))
    assert decode_attitude_target(out, MAX_THRUST)[3] == pytest.approx(MAX_THRUST)


def test_signed_frames_need_the_key_and_are_re_signed():
    frame = attitude_frame(sender(signed=True, link_id=3))
    with pytest.raises(SigningKeyError):
        encode_attitude_target(frame, [0, 0, 0, 10], MAX_THRUST)
    raw = encode_attitude_target(frame, [0, 0, 0, 10], MAX_THRUST, key=KEY)
    assert signature_ok(raw, KEY) and raw[-13:-6] == frame.raw[-13:-6]  # same link id, timestamp


def test_wrong_message_is_refused():
    mav = sender()
    with pytest.raises(WrongMessageError):
        decode_attitude_target(parse_frame(mav.heartbeat_encode(6, 8, 0, 0, 0).pack(mav)), MAX_THRUST)


def test_state_estimate_from_telemetry():
    mav, state = sender(2, 1, 1), StateEstimate(sysid=1)
    assert state.x is None
    state.update(parse_frame(mav.attitude_encode(0, 0.1, 0.2, 0.3, 0.01, 0.02, 0.03).pack(mav)), now=1.0)
    assert state.x is None  # no position yet
    state.update(parse_frame(mav.local_position_ned_encode(0, 1, 2, -3, 0.5, 0.6, 0.7).pack(mav)), now=1.5)
    np.testing.assert_allclose(state.x, [1, 2, -3, 0.5, 0.6, 0.7, 0.1, 0.2, 0.3, 0.01, 0.02, 0.03], rtol=1e-6)
    assert state.age(2.0) == pytest.approx(1.0)
    other = sender(2, 2, 1)
    assert not state.update(parse_frame(other.attitude_encode(0, 1, 1, 1, 0, 0, 0).pack(other)), now=2.0)


def test_routing_by_target_with_learning():
    router = Router(["gcs", "app", "vehicle"])
    gcs, app, veh = sender(2, 255, 190), sender(2, 254, 191), sender(2, 1, 1)
    hb = lambda m: parse_frame(m.heartbeat_encode(6, 8, 0, 0, 0).pack(m))  # noqa: E731
    cmd = lambda m, t: parse_frame(m.command_long_encode(t, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(m))  # noqa: E731
    # nobody announced system 1 yet: a targeted command still reaches everyone else
    assert router.destinations("gcs", cmd(gcs, 1)) == ("app", "vehicle")
    assert router.destinations("vehicle", hb(veh)) == ("gcs", "app")  # broadcast
    assert router.destinations("app", hb(app)) == ("gcs", "vehicle")
    assert router.destinations("gcs", cmd(gcs, 1)) == ("vehicle",)
    ack = parse_frame(veh.command_ack_encode(400, 0, 0, 0, 254, 191).pack(veh))
    assert frame_target(ack) == (254, 191) and router.destinations("vehicle", ack) == ("app",)
    assert router.destinations("gcs", cmd(gcs, 0)) == ("app", "vehicle")
    assert router.systems_behind("vehicle") == {1}
