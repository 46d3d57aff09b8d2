"""PX4's stick semantics (copilot.mavlink.sticks): hand-checked points, then round trips and ranges as properties."""

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from copilot.mavlink.sticks import (
    AXIS_INVALID,
    PARAM_NAMES,
    Altitude,
    Stabilized,
    StickParams,
    Sticks,
    axes_from_sticks,
    axes_in_range,
    climb_rate_from_throttle,
    decode_altitude,
    decode_stabilized,
    encode_altitude,
    encode_stabilized,
    sticks_from_axes,
    throttle_from_climb_rate,
)

PX4 = StickParams()
TOL = 1e-9

unit = st.floats(-1.0, 1.0)
int_axis = st.integers(-1000, 1000)


@st.composite
def stick_params(draw):
    lo = draw(st.floats(0.0, 0.3))
    hover = draw(st.floats(lo + 0.05, 0.8))
    return StickParams(
        tilt_max=math.radians(draw(st.floats(10.0, 80.0))),
        yaw_rate_max=math.radians(draw(st.floats(20.0, 400.0))),
        thr_hover=hover,
        thr_min=lo,
        thr_max=draw(st.floats(hover + 0.05, 1.0)),
        thr_curve=draw(st.sampled_from([0, 1])),
        climb_max=draw(st.floats(0.5, 8.0)),
        descent_max=draw(st.floats(0.5, 4.0)),
        deadzone=draw(st.floats(0.0, 0.5)),
        z_expo=draw(st.floats(0.0, 1.0)),
    )


def test_params_from_px4_names_round_trip_and_defaults():
    values = PX4.to_params()
    assert tuple(values) == PARAM_NAMES
    assert values["MPC_MAN_TILT_MAX"] == pytest.approx(35.0) and values["MPC_MAN_Y_MAX"] == pytest.approx(150.0)
    assert values["MPC_THR_HOVER"] == 0.5 and values["MPC_MANTHR_MIN"] == 0.08 and values["MPC_THR_CURVE"] == 0
    assert StickParams.from_params(values) == PX4


def test_missing_or_bad_params_are_a_clear_error():
    values = PX4.to_params()
    with pytest.raises(ValueError, match="missing stick parameter.*MPC_HOLD_DZ"):
        StickParams.from_params({k: v for k, v in values.items() if k != "MPC_HOLD_DZ"})
    with pytest.raises(ValueError, match="MPC_THR_HOVER"):
        StickParams.from_params(values | {"MPC_THR_HOVER": 1.2})
    with pytest.raises(ValueError, match="non-finite"):
        StickParams.from_params(values | {"MPC_MAN_Y_MAX": math.nan})


def test_axes_as_px4_reads_them():
    s = sticks_from_axes(x=500, y=-250, z=750, r=1000)
    assert (s.pitch, s.roll, s.throttle, s.yaw) == (0.5, -0.25, 0.5, 1.0)
    assert sticks_from_axes(0, 0, 0, 0).throttle == -1.0 and sticks_from_axes(0, 0, 1000, 0).throttle == 1.0
    assert sticks_from_axes(0, 0, 500, 0).throttle == 0.0


def test_invalid_axis_is_nan_and_filled_from_previous():
    s = sticks_from_axes(AXIS_INVALID, 100, AXIS_INVALID, 0)
    assert math.isnan(s.pitch) and math.isnan(s.throttle)
    filled = s.filled(Sticks(roll=0.9, pitch=0.4, yaw=0.9, throttle=0.3))
    assert filled == Sticks(roll=0.1, pitch=0.4, yaw=0.0, throttle=0.3)
    assert axes_from_sticks(s)[0] == AXIS_INVALID and axes_from_sticks(s)[2] == AXIS_INVALID


def test_out_of_range_axes_are_flagged_and_decoded_clamped():
    assert axes_in_range(1000, -1000, 0, AXIS_INVALID)
    assert not axes_in_range(1001, 0, 500, 0) and not axes_in_range(0, 0, -1, 0)
    assert sticks_from_axes(-3000, 0, -5, 0) == Sticks(roll=0.0, pitch=-1.0, yaw=0.0, throttle=-1.0)


def test_stabilized_hand_checked_points():
    full_forward = decode_stabilized(Sticks(pitch=1.0, throttle=0.0), PX4)
    assert full_forward.pitch == pytest.approx(-PX4.tilt_max) and full_forward.roll == pytest.approx(0.0)
    assert full_forward.thrust == pytest.approx(PX4.thr_hover)
    full_right = decode_stabilized(Sticks(roll=1.0, yaw=-0.5, throttle=1.0), PX4)
    assert full_right.roll == pytest.approx(PX4.tilt_max) and full_right.thrust == PX4.thr_max
    assert full_right.yaw_rate == pytest.approx(-0.5 * PX4.yaw_rate_max)
    corner = decode_stabilized(Sticks(roll=1.0, pitch=1.0), PX4)  # saturates in its direction
    assert math.acos(math.cos(corner.roll) * math.cos(corner.pitch)) == pytest.approx(PX4.tilt_max)
    assert decode_stabilized(Sticks(throttle=-1.0), PX4).thrust == PX4.thr_min
    assert decode_stabilized(Sticks(throttle=-1.0), PX4, landed=True).thrust == 0.0
    linear = StickParams(thr_curve=1)
    assert decode_stabilized(Sticks(throttle=0.0), linear).thrust == pytest.approx((0.08 + 1.0) / 2)


def test_altitude_hand_checked_points():
    assert climb_rate_from_throttle(1.0, PX4) == pytest.approx(PX4.climb_max)
    assert climb_rate_from_throttle(-1.0, PX4) == pytest.approx(-PX4.descent_max)
    assert climb_rate_from_throttle(PX4.deadzone, PX4) == 0.0 and climb_rate_from_throttle(-0.05, PX4) == 0.0
    # Half-way between the deadzone and full stick: expo 0.6 of 0.5 = 0.4 * 0.5 + 0.6 * 0.125 = 0.275.
    half = PX4.deadzone + (1.0 - PX4.deadzone) / 2
    assert climb_rate_from_throttle(half, PX4) == pytest.approx(0.275 * PX4.climb_max)
    assert throttle_from_climb_rate(0.0, PX4) == 0.0
    assert throttle_from_climb_rate(100.0, PX4) == pytest.approx(1.0)


# --------------------------------------------------------------------- properties


@given(int_axis, int_axis, st.integers(0, 1000), int_axis)
def test_axes_round_trip_exactly(x, y, z, r):
    assert axes_from_sticks(sticks_from_axes(x, y, z, r)) == (x, y, z, r)


@given(stick_params(), unit, unit, unit, unit, st.booleans())
def test_stabilized_decode_in_range_and_encode_inverts_it(params, roll, pitch, yaw, throttle, landed):
    sticks = Sticks(roll, pitch, yaw, throttle)
    att = decode_stabilized(sticks, params, landed=landed)
    assert math.acos(min(1.0, math.cos(att.roll) * math.cos(att.pitch))) <= params.tilt_max + TOL
    assert abs(att.yaw_rate) <= params.yaw_rate_max + TOL
    assert (0.0 if landed else params.thr_min) <= att.thrust <= params.thr_max
    back = encode_stabilized(att, params, landed=landed)
    if math.hypot(roll, pitch) <= 1.0:  # the unit disk: sticks beyond it saturate, as in PX4
        assert _close(back, sticks)
    assert _close_att(decode_stabilized(back, params, landed=landed), att)


@given(stick_params(), st.floats(-math.pi / 2, math.pi / 2), st.floats(-1.5, 1.5), st.floats(-20, 20), st.floats(-1, 2))
def test_stabilized_encode_clamps_to_range_and_round_trips_within_it(params, roll, pitch, yaw_rate, thrust):
    sticks = encode_stabilized(Stabilized(roll, pitch, yaw_rate, thrust), params)
    assert all(-1.0 <= v <= 1.0 for v in (sticks.roll, sticks.pitch, sticks.yaw, sticks.throttle))
    assert math.hypot(sticks.roll, sticks.pitch) <= 1.0 + TOL
    flown = decode_stabilized(sticks, params)
    tilt = math.acos(min(1.0, math.cos(roll) * math.cos(pitch)))
    fits = (tilt <= params.tilt_max and abs(yaw_rate) <= params.yaw_rate_max
            and params.thr_min <= thrust <= params.thr_max)
    if fits:
        assert _close_att(flown, Stabilized(roll, pitch, yaw_rate, thrust))


@settings(max_examples=300)
@given(stick_params(), unit)
def test_climb_rate_round_trips(params, throttle):
    climb = climb_rate_from_throttle(throttle, params)
    assert -params.descent_max - TOL <= climb <= params.climb_max + TOL
    back = throttle_from_climb_rate(climb, params)
    expected = 0.0 if abs(throttle) <= params.deadzone else throttle
    assert back == pytest.approx(expected, abs=1e-7)
    assert climb_rate_from_throttle(back, params) == pytest.approx(climb, abs=1e-7)


@given(stick_params(), st.floats(-10.0, 10.0))
def test_climb_rate_inverse_clamps(params, climb):
    throttle = throttle_from_climb_rate(climb, params)
    assert -1.0 <= throttle <= 1.0
    assert climb_rate_from_throttle(throttle, params) == pytest.approx(
        min(max(climb, -params.descent_max), params.climb_max), abs=1e-6)


@given(stick_params(), unit, unit, unit, unit)
def test_altitude_frame_round_trips(params, roll, pitch, yaw, throttle):
    alt = decode_altitude(Sticks(roll, pitch, yaw, throttle), params)
    assert isinstance(alt, Altitude)
    again = decode_altitude(encode_altitude(alt, params), params)
    assert again == pytest.approx(alt, abs=1e-7)


def _close(a: Sticks, b: Sticks, tol: float = 1e-7) -> bool:
    return all(abs(x - y) <= tol for x, y in zip(
        (a.roll, a.pitch, a.yaw, a.throttle), (b.roll, b.pitch, b.yaw, b.throttle)))


def _close_att(a, b, tol: float = 1e-7) -> bool:
    return all(abs(x - y) <= tol for x, y in zip(a, b))
