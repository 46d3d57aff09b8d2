"""MANUAL_CONTROL on the wire, its guard, and the vehicle parameters the proxy learns: real pymavlink frames."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink2

from copilot.mavlink.errors import SigningKeyError, WrongMessageError
from copilot.mavlink.framing import parse_frame
from copilot.mavlink.guard import check_manual_control
from copilot.mavlink.manual_control import INVALID, manual_target, read_axes, with_axes
from copilot.mavlink.params import VehicleParams, request_read
from copilot.mavlink.signing import signature_ok
from tests.mavlink_helpers import KEY, sender

int16 = st.integers(-32768, 32767)
axis = st.integers(-1000, 1000)


def manual_frame(mav, x=0, y=0, z=500, r=0, buttons=0, target=1, **extensions) -> bytes:
    raw = mav.manual_control_encode(target, x, y, z, r, buttons, **extensions).pack(mav)
    mav.seq = (mav.seq + 1) % 256
    return raw


@settings(max_examples=200, deadline=None)
@given(st.tuples(int16, int16, int16, int16), st.tuples(axis, axis, st.integers(0, 1000), axis),
       st.integers(0, 65535), st.integers(0, 65535), st.integers(0, 255), st.lists(axis, min_size=8, max_size=8))
def test_axes_are_patched_and_everything_else_is_kept(sent, new, buttons, buttons2, enabled, ext):
    mav = sender()
    names = ("s", "t", "aux1", "aux2", "aux3", "aux4", "aux5", "aux6")
    raw = manual_frame(mav, *sent, buttons=buttons, buttons2=buttons2, enabled_extensions=enabled,
                       **dict(zip(names, ext)))
    frame = parse_frame(raw)
    assert read_axes(frame) == sent
    out = parse_frame(with_axes(frame, new))
    assert read_axes(out) == new and out.checked
    before, after = mavlink2.MAVLink(None).decode(bytearray(raw)), mavlink2.MAVLink(None).decode(bytearray(out.raw))
    for field in ("target", "buttons", "buttons2", "enabled_extensions", *names):
        assert getattr(after, field) == getattr(before, field)
    assert out.raw[:10][2:] == raw[:10][2:]  # flags, sequence, source, message id


def test_a_signed_frame_needs_the_key_and_is_re_signed():
    frame = parse_frame(manual_frame(sender(signed=True, link_id=2)))
    with pytest.raises(SigningKeyError):
        with_axes(frame, (0, 0, 600, 0))
    raw = with_axes(frame, (0, 0, 600, 0), key=KEY)
    assert signature_ok(raw, KEY) and raw[-13:-6] == frame.raw[-13:-6]


def test_wrong_message_is_refused():
    mav = sender()
    with pytest.raises(WrongMessageError):
        read_axes(parse_frame(mav.heartbeat_encode(6, 8, 0, 0, 0).pack(mav)))


def test_a_truncated_payload_reads_its_target_as_zero():
    frame = parse_frame(manual_frame(sender(), x=5, z=0, target=0))
    assert frame.payload_len < 11 and manual_target(frame.payload) == 0 and read_axes(frame) == (5, 0, 0, 0)


@given(st.tuples(int16, int16, int16, int16), st.integers(0, 255), st.lists(int16, min_size=8, max_size=8))
def test_the_guard_drops_exactly_the_frames_with_an_axis_out_of_range(axes, enabled, ext):
    mav = sender()
    names = ("s", "t", "aux1", "aux2", "aux3", "aux4", "aux5", "aux6")
    frame = parse_frame(manual_frame(mav, *axes, enabled_extensions=enabled, **dict(zip(names, ext))))
    ranges = [(-1000, 1000), (-1000, 1000), (0, 1000), (-1000, 1000)]
    checked = [*zip(axes, ranges)] + [(v, (-1000, 1000)) for bit, v in enumerate(ext) if enabled >> bit & 1]
    bad = any(v != INVALID and not lo <= v <= hi for v, (lo, hi) in checked)
    assert check_manual_control(frame.payload).drop == ("axis_range" if bad else None)


def test_invalid_axes_pass_the_guard():
    frame = parse_frame(manual_frame(sender(), INVALID, INVALID, INVALID, INVALID))
    assert check_manual_control(frame.payload).drop is None


def param_value(name: str, value: float, kind: int, sysid: int = 1) -> bytes:
    mav = sender(sysid=sysid, compid=1)
    return mav.param_value_encode(name.encode(), value, kind, 3, 0).pack(mav)


def test_params_are_learnt_from_our_vehicle_only_and_ints_are_bytewise():
    import struct

    params = VehicleParams(sysid=1)
    assert params.update(parse_frame(param_value("MPC_MAN_TILT_MAX", 35.0, 9)))
    as_float = struct.unpack("<f", struct.pack("<i", 4))[0]
    assert params.update(parse_frame(param_value("NAV_RCL_ACT", as_float, 6)))
    assert not params.update(parse_frame(param_value("MPC_THR_HOVER", 0.5, 9, sysid=2)))
    assert params.values == {"MPC_MAN_TILT_MAX": 35.0, "NAV_RCL_ACT": 4.0}
    assert params.missing(["MPC_THR_HOVER", "MPC_MAN_TILT_MAX"]) == ["MPC_THR_HOVER"]


def test_a_request_read_payload_is_what_pymavlink_packs():
    mav = sender()
    expected = parse_frame(mav.param_request_read_encode(1, 1, b"MPC_THR_HOVER", -1).pack(mav)).payload
    assert request_read("MPC_THR_HOVER", (1, 1)).rstrip(b"\0") == expected.rstrip(b"\0")
