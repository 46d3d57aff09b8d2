"""ProxyCore with a pilot's MANUAL_CONTROL: guarded, read with the vehicle's own parameters, blended, re-encoded."""

import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mavlink_helpers import drain, sender
from pymavlink.dialects.v20 import common as mavlink2

from copilot.mavlink.core import ProxyCore, Tick, Transmit
from copilot.mavlink.framing import parse_frame
from copilot.mavlink.manual_control import read_axes
from copilot.mavlink.stick_codec import Px4Sticks, stick_codecs
from copilot.mavlink.sticks import PARAM_NAMES, StickParams, decode_stabilized, sticks_from_axes

from copilot.vehicle_defaults import GRAVITY, MASS, MAX_THRUST
STABILIZED, ALTCTL, OFFBOARD = 7 << 16, 2 << 16, 6 << 16
PARAMS = StickParams(thr_hover=0.45)


def make_core():
    return ProxyCore(["pilot"], "vehicle", max_thrust=MAX_THRUST, sticks=stick_codecs())


def sent(out, endpoint="vehicle"):
    return [item.data for item in out if isinstance(item, Transmit) and item.endpoint == endpoint]


def ticks(out):
    return [item for item in out if isinstance(item, Tick)]


def manual(mav, x=100, y=-200, z=550, r=50, buttons=0b1010, target=1, **extensions):
    raw = mav.manual_control_encode(target, x, y, z, r, buttons, **extensions).pack(mav)
    mav.seq = (mav.seq + 1) % 256
    return raw


def tell_params(core, vehicle, values=None, names=PARAM_NAMES):
    values = PARAMS.to_params() if values is None else values
    for name in names:
        value, kind = values[name], 9
        if name == "MPC_THR_CURVE":  # INT32, bytewise
            value, kind = struct.unpack("<f", struct.pack("<i", int(value)))[0], 6
        core.receive("vehicle", vehicle.param_value_encode(name.encode(), value, kind, len(names), 0).pack(vehicle), 0.0)


def heartbeat(core, vehicle, custom_mode, now=0.0):
    hb = vehicle.heartbeat_encode(2, 12, mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | 128, custom_mode, 4)
    core.receive("vehicle", hb.pack(vehicle), now)


def flying(custom_mode=STABILIZED):
    core, pilot, vehicle = make_core(), sender(), sender(2, 1, 1)
    tell_params(core, vehicle)
    heartbeat(core, vehicle, custom_mode)
    return core, pilot, vehicle


def test_sticks_pass_unchanged_until_the_vehicle_has_told_its_parameters():
    core, pilot, vehicle = make_core(), sender(), sender(2, 1, 1)
    heartbeat(core, vehicle, STABILIZED)
    tell_params(core, vehicle, names=PARAM_NAMES[:-1])
    frame = manual(pilot)
    out = core.receive("pilot", frame, 0.01)
    (passed, asked) = sent(out)  # the sticks as they came, and the co-pilot's own question for what it lacks
    assert passed == frame and not ticks(out) and core.fallback_counts == {"no_stick_params": 1}
    request = mavlink2.MAVLink(None).decode(bytearray(asked))
    assert request.get_type() == "PARAM_REQUEST_READ" and request.param_id == PARAM_NAMES[-1]
    assert (request.get_srcSystem(), request.get_srcComponent(), request.param_index) == (1, 191, -1)
    assert sent(core.receive("pilot", frame, 0.5)) == [frame]  # asked again only a second later
    tell_params(core, vehicle, names=PARAM_NAMES[-1:])
    (tick,) = ticks(core.receive("pilot", manual(pilot), 0.02))
    assert tick.input == "sticks" and tick.stick_mode == "stabilized"


def test_a_stick_tick_decodes_with_the_vehicles_parameters_and_alpha_one_is_byte_for_byte():
    core, pilot, _ = flying()
    frame = manual(pilot)
    (tick,) = ticks(core.receive("pilot", frame, 0.01))
    expected = decode_stabilized(sticks_from_axes(100, -200, 550, 50), PARAMS)
    full = core.model.limits.max_thrust  # the vehicle model's: its weight over its hover thrust, not --max-thrust
    assert full == pytest.approx(MASS * GRAVITY / PARAMS.thr_hover) and full != MAX_THRUST
    np.testing.assert_allclose(tick.u_h, [*expected[:3], expected[3] * full])
    assert sent(core.finish(tick, None, 0.011)) == [frame]
    (tick,) = ticks(core.receive("pilot", frame, 0.02))
    assert sent(core.finish(tick, tick.u_h.copy(), 0.021)) == [frame]  # the same u: the pilot's bytes


def test_a_blended_u_is_encoded_into_the_pilots_frame_with_buttons_and_extensions_kept():
    core, pilot, _ = flying()
    frame = manual(pilot, buttons2=7, enabled_extensions=3, s=10, t=-20)
    (tick,) = ticks(core.receive("pilot", frame, 0.01))
    u = tick.u_h + [0.05, -0.02, 0.3, 1.0]
    (raw,) = sent(core.finish(tick, u, 0.011))
    out, before = mavlink2.MAVLink(None).decode(bytearray(raw)), mavlink2.MAVLink(None).decode(bytearray(frame))
    for field in ("target", "buttons", "buttons2", "enabled_extensions", "s", "t"):
        assert getattr(out, field) == getattr(before, field)
    again = Px4Sticks().decode(read_axes(parse_frame(raw)), PARAMS.to_params(), "stabilized", core.model.limits.max_thrust)
    assert np.all(np.abs(again - u) <= [1e-3, 1e-3, 3e-3, 0.05])  # one count of each axis


def test_altitude_mode_reads_the_throttle_as_a_climb_rate():
    core, pilot, _ = flying(ALTCTL)
    (tick,) = ticks(core.receive("pilot", manual(pilot, z=1000), 0.01))
    assert tick.stick_mode == "altitude" and tick.u_h[3] == pytest.approx(PARAMS.climb_max)
    (raw,) = sent(core.finish(tick, tick.u_h - [0, 0, 0, PARAMS.climb_max], 0.011))
    assert read_axes(parse_frame(raw))[2] == 500  # zero climb rate: the centred stick


def test_a_descent_the_co_pilot_asks_in_altitude_mode_reaches_the_vehicle():
    core, pilot, _ = flying(ALTCTL)
    (tick,) = ticks(core.receive("pilot", manual(pilot, z=500), 0.01))
    assert tick.vertical == "climb_rate"  # so the guard does not clamp it as a thrust to >= 0
    (raw,) = sent(core.finish(tick, tick.u_h - [0, 0, 0, 1.0], 0.011))  # 1 m/s down
    assert read_axes(parse_frame(raw))[2] < 450 and core.guard_counts["assist"] == {}


def test_sticks_in_another_mode_or_with_an_invalid_axis_pass_with_the_reason():
    core, pilot, vehicle = flying(OFFBOARD)
    frame = manual(pilot)
    assert sent(core.receive("pilot", frame, 0.01)) == [frame]
    heartbeat(core, vehicle, STABILIZED)
    invalid = manual(pilot, r=32767)
    assert sent(core.receive("pilot", invalid, 0.02)) == [invalid]
    assert core.fallback_counts == {"not_stick_mode": 1, "invalid_axis": 1}


def test_the_guard_drops_sticks_out_of_range_and_for_the_wrong_system():
    core, pilot, _ = flying()
    assert sent(core.receive("pilot", manual(pilot, z=-10), 0.01)) == []
    assert sent(core.receive("pilot", manual(pilot, target=9), 0.03)) == []
    assert core.guard_counts["pilot"] == {"axis_range": 1, "bad_target": 1}
    (tick,) = ticks(core.receive("pilot", manual(pilot, target=0), 0.04))  # PX4 takes target 0 as its own
    assert tick.input == "sticks"


def test_a_25_hz_stick_stream_is_held_at_50_hz_in_the_pilots_name():
    core, pilot, _ = flying()
    inserted = 0
    for i in range(10):  # a frame every 40 ms, the timer every 20 ms between them
        (tick,) = ticks(core.receive("pilot", manual(pilot, z=500 + i), 0.04 * i))
        core.finish(tick, tick.u_h + [0.02, 0, 0, 0], 0.04 * i + 0.001)
        (held,) = core.timer(0.04 * i + 0.03)
        assert held.trigger == "timer" and held.input == "sticks" and held.pilot_age == pytest.approx(0.03)
        out = sent(core.finish(held, held.u_h + [0.02, 0, 0, 0], 0.04 * i + 0.031))
        inserted += len(out)
        assert all(parse_frame(raw).msgid == 69 for raw in out)
    assert inserted == 10


@settings(max_examples=300, deadline=None)
@given(st.integers(-1000, 1000), st.integers(-1000, 1000), st.integers(0, 1000), st.integers(-1000, 1000),
       st.sampled_from(["stabilized", "altitude"]))
def test_sticks_round_trip_through_u_and_stay_in_range(x, y, z, r, mode):
    codec, values = Px4Sticks(), PARAMS.to_params()
    u = codec.decode((x, y, z, r), values, mode, MAX_THRUST)
    axes = codec.encode(u, values, mode, MAX_THRUST)
    assert all(-1000 <= a <= 1000 for a in axes) and 0 <= axes[2] <= 1000
    if np.hypot(x, y) <= 1000 and (mode == "stabilized" or abs(z - 500) > 50):  # inside the disk, outside the deadzone
        assert np.abs(np.subtract(axes, (x, y, z, r))).max() <= 1


@settings(max_examples=300, deadline=None)
@given(st.lists(st.floats(-10, 10), min_size=3, max_size=3), st.floats(-5, 40), st.sampled_from(["stabilized", "altitude"]))
def test_any_u_encodes_to_sticks_in_range(angles, last, mode):
    axes = Px4Sticks().encode([*angles, last], PARAMS.to_params(), mode, MAX_THRUST)
    assert all(-1000 <= a <= 1000 for a in axes) and 0 <= axes[2] <= 1000


@pytest.fixture(scope="module")
def bundle():
    import torch

    from copilot.skills.bundle import load_bundle

    torch.set_num_threads(1)  # as the service runs it
    return load_bundle()


@pytest.mark.parametrize("custom_mode, vehicle_mode", [(STABILIZED, "stabilized"), (ALTCTL, "altctl")])
def test_through_the_co_pilot_alpha_one_sends_the_sticks_as_they_came_and_a_blend_re_encodes_them(
        bundle, custom_mode, vehicle_mode):
    """A 25 Hz stick stream through ProxyCore and CopilotAssist, on a simulated clock."""
    from copilot.conventions import DT
    from copilot.skills.assist import CopilotAssist
    from copilot.skills.decision import UNBOUNDED_S, DecisionConfig, DecisionCore

    core = DecisionCore(bundle, DecisionConfig(mode="nsc").on_simulated_clock())
    assist = CopilotAssist(core, budget_s=UNBOUNDED_S)  # a simulated clock: no step is late
    proxy, pilot, vehicle = flying(custom_mode)
    x = np.zeros(12)
    x[:3] = core.sessions.starts["C"]
    telemetry = vehicle.local_position_ned_encode(0, *x[:3], 0, 0, 0).pack(vehicle) + \
        vehicle.attitude_encode(0, 0, 0, 0, 0, 0, 0).pack(vehicle)
    sent = []

    def fly(ticks, first=0):
        frames = []
        for i in range(first, first + ticks):
            out = proxy.receive("vehicle", telemetry, i * DT)
            if i % 2 == 0:  # 25 Hz
                frames.append(manual(pilot, x=40, y=-30, z=560, r=20))
                out += proxy.receive("pilot", frames[-1], i * DT)
            sent.extend(drain(out, i * DT, assist, proxy))
            sent.extend(drain(proxy.timer(i * DT + 0.001), i * DT + 0.001, assist, proxy))
        return frames

    frames = fly(60)
    assert sent == frames and core.counts["ticks"] == 60  # alpha 1: the very bytes, nothing inserted
    assert (core.last.input, core.last.vehicle_mode) == ("sticks", vehicle_mode)
    core.set_mode("fixed:0.5")
    core.start_session("C", immediate=True)
    sent.clear()
    frames = fly(20, first=60)
    assert core.last.alpha == 0.5 and core.last.k is not None
    out = [parse_frame(raw) for raw in sent]
    assert all(f.msgid == 69 for f in out) and len(out) > len(frames)  # the gaps between 25 Hz frames held
    assert any(read_axes(f) != (40, -30, 560, 20) for f in out)
    # no stick falls back once the vehicle is known
    assert set(proxy.fallback_counts) <= {"not_stick_mode", "no_stick_params"}, proxy.fallback_counts


def test_health_says_which_stick_parameters_the_co_pilot_still_lacks():
    from copilot.api import CopilotState
    from copilot.skills.decision import DecisionConfig, DecisionCore

    class Proxy:  # what CopilotState reads of a proxy
        core, urls = make_core(), {}

    state = CopilotState(DecisionCore(None, DecisionConfig(mode="nsc")), proxy=Proxy)
    heartbeat(Proxy.core, sender(2, 1, 1), STABILIZED)
    Proxy.core.receive("pilot", manual(sender()), 0.01)
    health = state.health()
    assert health["sticks"] == {"missing_params": list(PARAM_NAMES), "passthrough": None} and health["fallbacks"] == {"no_stick_params": 1}
    tell_params(Proxy.core, sender(2, 1, 1))
    assert state.health()["sticks"] == {"missing_params": [], "passthrough": None}


def test_sessions_run_in_the_stick_modes_and_end_when_the_vehicle_leaves_them():
    from copilot.skills.session import is_piloted

    assert all(is_piloted(m << 16) for m in (1, 2, 6, 7))  # MANUAL, ALTCTL, OFFBOARD, STABILIZED
    assert not any(is_piloted(m) for m in (None, 3 << 16, 4 << 16 | 6 << 24))  # POSCTL, AUTO.LAND
