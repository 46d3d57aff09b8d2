"""ProxyCore as a playbook: feed bytes and assist answers, assert the bytes that come out."""

from types import SimpleNamespace

import numpy as np
import pytest
from mavlink_helpers import KEY, drain, sender

from copilot.mavlink.attitude import decode_attitude_target
from copilot.rotations import quaternion_from_euler
from copilot.mavlink.core import ProxyCore, Tick, Transmit
from copilot.mavlink.framing import parse_frame
from copilot.mavlink.signing import signature_ok

from copilot.vehicle_defaults import MAX_THRUST


def make_core(**options):
    return ProxyCore(["pilot"], "vehicle", max_thrust=MAX_THRUST, **options)


def sat(mav, thrust=0.5, roll=0.1, seq=None):
    if seq is not None:
        mav.seq = seq
    return mav.set_attitude_target_encode(0, 1, 1, 0, quaternion_from_euler(roll, 0.0, 0.0), 0, 0, 0.2, thrust).pack(mav)


def sent(out, endpoint="vehicle"):
    return [item.data for item in out if isinstance(item, Transmit) and item.endpoint == endpoint]


def ticks(out):
    return [item for item in out if isinstance(item, Tick)]


def test_other_frames_pass_as_their_bytes_and_the_seam_sees_only_attitude_targets():
    core, pilot, vehicle = make_core(), sender(), sender(2, 1, 1)
    hb = pilot.heartbeat_encode(6, 8, 0, 0, 0).pack(pilot)
    assert sent(core.receive("pilot", hb, 0.0)) == [hb]
    telemetry = vehicle.attitude_encode(0, 0.1, 0.2, 0.3, 0, 0, 0).pack(vehicle)
    out = core.receive("vehicle", telemetry, 0.0)
    assert sent(out, "pilot") == [telemetry] and not ticks(out)
    command = sat(pilot)
    out = core.receive("pilot", command, 0.01)
    (tick,) = ticks(out)
    assert sent(out) == [] and tick.trigger == "pilot" and tick.pilot_age == 0.0
    np.testing.assert_allclose(tick.u_h, [0.1, 0, 0.2, 0.5 * MAX_THRUST], rtol=1e-6)
    assert sent(core.finish(tick, None, 0.012)) == [command]  # pass-through: the very bytes
    assert core.counters["pilot"].frames_in == 2 and core.counters["vehicle"].frames_out == 2


def test_only_commands_for_the_tracked_vehicle_reach_the_seam():
    core, pilot, other_vehicle = make_core(vehicle_sysid=1), sender(), sender(2, 2, 1)
    core.receive("vehicle", other_vehicle.heartbeat_encode(2, 12, 0, 0, 0).pack(other_vehicle), 0.0)
    other = pilot.set_attitude_target_encode(0, 2, 1, 0, [1, 0, 0, 0], 0, 0, 0, 0.5).pack(pilot)
    out = core.receive("pilot", other, 0.0)  # system 2 lives behind the vehicle link: routed, untouched
    assert sent(out) == [other] and not ticks(out)
    nobody = pilot.set_attitude_target_encode(0, 3, 1, 0, [1, 0, 0, 0], 0, 0, 0, 0.5).pack(pilot)
    assert sent(core.receive("pilot", nobody, 0.0)) == [] and core.guard_counts["pilot"] == {"bad_target": 1}


def test_frames_behind_a_pending_tick_wait_and_keep_their_order():
    core, pilot = make_core(), sender()
    first, hb, second = sat(pilot, 0.5), pilot.heartbeat_encode(6, 8, 0, 0, 0).pack(pilot), sat(pilot, 0.6)
    (tick,) = ticks(core.receive("pilot", first, 0.0))
    assert sent(core.receive("pilot", hb + second, 0.001)) == []
    out = core.finish(tick, None, 0.002)
    assert sent(out) == [first, hb]
    (tick2,) = ticks(out)  # the second command got its own tick
    assert tick2.u_h[3] == pytest.approx(0.6 * MAX_THRUST)
    assert sent(core.finish(tick2, None, 0.003)) == [second]


def test_assist_command_is_patched_in_and_fallbacks_are_recorded():
    core, pilot = make_core(), sender()
    command = sat(pilot)
    (tick,) = ticks(core.receive("pilot", command, 0.0))
    u = tick.u_h + [0.0, 0.05, 0.0, 2.0]
    (raw,) = sent(core.finish(tick, u, 0.001))
    out = parse_frame(raw)
    assert (out.seq, out.sysid, out.compid) == (parse_frame(command).seq, 255, 190)
    np.testing.assert_allclose(decode_attitude_target(out, MAX_THRUST), u, rtol=1e-5, atol=1e-6)
    for answer, fallback, reason in [(None, "late", "late"), (np.array([np.nan, 0, 0, 1]), None, "bad_command"),
                                     ([1, 2], None, "bad_command"), (None, "raised: RuntimeError: boom", "raised")]:
        command = sat(pilot)
        (tick,) = ticks(core.receive("pilot", command, 1.0))
        assert sent(core.finish(tick, answer, 1.01, fallback)) == [command]
        assert core.fallbacks[-1].reason.startswith(reason)
    assert core.fallback_counts == {"late": 1, "bad_command": 2, "raised": 1}


def test_a_ground_stations_unread_sticks_beside_an_offboard_app_leave_its_held_command_held():
    """QGroundControl with its joystick on sends MANUAL_CONTROL while an app flies OFFBOARD: PX4 flies
    the setpoints, the co-pilot cannot read those sticks (no stick mode), and the app's command stays held."""
    core, app, gcs = make_core(stale_after=0.5), sender(), sender(255, 190)
    (tick,) = ticks(core.receive("pilot", sat(app), 0.0))
    core.finish(tick, None, 0.001)
    sticks = gcs.manual_control_encode(1, 0, 0, 500, 0, 0).pack(gcs)
    assert sent(core.receive("pilot", sticks, 0.01)) == [sticks]  # as it came, no tick
    (timer_tick,) = core.timer(0.02)  # the app's command, still held
    assert timer_tick.trigger == "timer" and timer_tick.input == "attitude"


def test_timer_holds_the_pilot_command_as_the_co_pilots_own_frames_and_alters_no_pilot_frame():
    core, pilot = make_core(stale_after=0.5), sender()
    assert core.timer(0.0) == []  # no pilot command yet
    (tick,) = ticks(core.receive("pilot", sat(pilot, seq=10), 0.0))
    core.finish(tick, None, 0.001)
    (timer_tick,) = core.timer(0.02)
    assert timer_tick.trigger == "timer" and timer_tick.pilot_age == pytest.approx(0.02)
    assert core.finish(timer_tick, None, 0.021) == []  # pass-through sends nothing of its own
    inserted = []
    for k in range(3):
        (timer_tick,) = core.timer(0.04 + 0.02 * k)
        (raw,) = sent(core.finish(timer_tick, timer_tick.u_h * [1, 1, 1, 1.1], 0.041 + 0.02 * k))
        inserted.append(parse_frame(raw))
    # the vehicle's system, the onboard computer's component, a sequence of its own from 0
    assert [(f.sysid, f.compid, f.seq) for f in inserted] == [(1, 191, 0), (1, 191, 1), (1, 191, 2)]
    assert decode_attitude_target(inserted[0], MAX_THRUST)[3] == pytest.approx(0.55 * MAX_THRUST, rel=1e-5)
    assert inserted[0].payload[-3:-1] == bytes([1, 1])  # still for the vehicle's autopilot, as the pilot said
    pilot.seq = 11  # the pilot's next frame goes out as it came
    hb = pilot.heartbeat_encode(6, 8, 0, 0, 0).pack(pilot)
    assert sent(core.receive("pilot", hb, 0.1)) == [hb]
    assert core.timer(0.7) == [] and core.ticks["stale"] == 1


def test_a_signed_pilot_gets_inserted_commands_signed_as_the_co_pilots_own_stream():
    from pymavlink.dialects.v20 import common

    core, pilot = make_core(vehicle_key=KEY, unix_offset=1.7e9), sender(signed=True)
    (tick,) = ticks(core.receive("pilot", sat(pilot), 0.0))
    core.finish(tick, None, 0.001)
    raws = []
    for k in range(2):
        (timer_tick,) = core.timer(0.02 * (k + 1))
        raws += sent(core.finish(timer_tick, timer_tick.u_h * [1, 1, 1, 0.9], 0.02 * (k + 1)))
    receiver = common.MAVLink(None)
    receiver.signing.secret_key, receiver.signing.allow_unsigned_callback = KEY, lambda *_: False
    messages = [receiver.parse_char(raw) for raw in raws]  # pymavlink's own signature and timestamp checks
    assert [m.get_type() for m in messages] == ["SET_ATTITUDE_TARGET"] * 2
    assert {raw[-13] for raw in raws} == {255}  # link id: the co-pilot's stream, not the pilot's link


def test_signed_commands_without_the_key_go_out_unchanged_and_with_it_re_signed():
    for key in (None, KEY):
        core, pilot = make_core(vehicle_key=key), sender(signed=True)
        command = sat(pilot)
        (tick,) = ticks(core.receive("pilot", command, 0.0))
        (raw,) = sent(core.finish(tick, tick.u_h * [1, 1, 1, 0.9], 0.001))
        if key is None:
            assert raw == command and core.fallback_counts == {"signed_no_key": 1}
        else:
            assert raw != command and signature_ok(raw, KEY) and not core.fallbacks


def test_telemetry_feeds_the_state_the_assist_sees():
    core, pilot, vehicle = make_core(), sender(), sender(2, 1, 1)
    core.receive("vehicle", vehicle.attitude_encode(0, 0.0, 0.0, 1.2, 0, 0, 0).pack(vehicle), 0.0)
    core.receive("vehicle", vehicle.local_position_ned_encode(0, 1, 2, -3, 0, 0, 0).pack(vehicle), 0.0)
    (tick,) = ticks(core.receive("pilot", sat(pilot), 0.01))
    np.testing.assert_allclose(tick.x[[0, 1, 2, 8]], [1, 2, -3, 1.2], rtol=1e-6)


def test_malformed_input_is_counted_never_raised():
    core, pilot = make_core(), sender()
    hb = pilot.heartbeat_encode(6, 8, 0, 0, 0).pack(pilot)
    bad = bytearray(hb)
    bad[-2] ^= 1
    out = core.receive("pilot", b"\xfe\xfd garbage" + bytes(bad) + hb, 0.0)
    assert sent(out) == [hb]
    counters = core.counters["pilot"]
    assert counters.parse_errors >= 1 and counters.garbage_bytes >= len(bad) and counters.frames_in == 1


def test_announce_speaks_as_the_co_pilots_component_and_the_vehicle_stream_passes_untouched():
    from pymavlink.dialects.v20 import common

    core, vehicle = ProxyCore(["gcs", "app"], "vehicle", max_thrust=MAX_THRUST), sender(2, 1, 1)
    vehicle.seq = 41
    hb = vehicle.heartbeat_encode(2, 12, 0, 0, 0).pack(vehicle)
    core.receive("vehicle", hb, 0.0)
    out = core.announce("co-pilot: turn, assistance 50%", 0.05)
    assert sorted(item.endpoint for item in out) == ["app", "gcs"] and out[0].data == out[1].data
    msg = common.MAVLink(None).parse_char(out[0].data)
    assert msg.get_type() == "STATUSTEXT" and msg.text == "co-pilot: turn, assistance 50%"
    assert (msg.get_srcSystem(), msg.get_srcComponent(), msg.get_seq(), msg.severity) == (1, 191, 0, 6)
    attitude = vehicle.attitude_encode(0, 0, 0, 0, 0, 0, 0).pack(vehicle)
    assert {item.data for item in core.receive("vehicle", attitude, 0.1)} == {attitude}  # the vehicle's seq 42, as sent
    assert len(core.announce("x" * 80, 0.2)[0].data) == 10 + 51 + 2


def test_the_co_pilot_heartbeats_once_a_second_to_the_pilot_links_only():
    from pymavlink.dialects.v20 import common

    core = ProxyCore(["gcs"], "vehicle", max_thrust=MAX_THRUST, heartbeat=True)
    out = [item for k in range(101) for item in core.timer(0.02 * k)]  # two seconds of ticks
    assert [item.endpoint for item in out] == ["gcs"] * 3  # at 0, 1 and 2 s
    msg = common.MAVLink(None).parse_char(out[0].data)
    assert msg.get_type() == "HEARTBEAT" and (msg.get_srcSystem(), msg.get_srcComponent()) == (1, 191)
    assert (msg.type, msg.autopilot) == (common.MAV_TYPE_ONBOARD_CONTROLLER, common.MAV_AUTOPILOT_INVALID)
    assert make_core().timer(0.0) == []  # a bare proxy adds nothing


def test_non_finite_telemetry_is_refused_counted_and_the_assist_gets_no_state_until_it_is_good():
    core, pilot, vehicle = make_core(), sender(), sender(2, 1, 1)
    good_position = vehicle.local_position_ned_encode(0, 1, 2, -3, 0, 0, 0).pack(vehicle)
    nan_heading = vehicle.attitude_encode(0, 0.0, 0.0, float("nan"), 0, 0, 0).pack(vehicle)
    core.receive("vehicle", good_position, 0.0)
    core.receive("vehicle", vehicle.attitude_encode(0, 0.0, 0.0, 1.2, 0, 0, 0).pack(vehicle), 0.0)
    assert sent(core.receive("vehicle", nan_heading, 0.01), "pilot") == [nan_heading]  # still forwarded as it came
    assert core.state.refused == {"ATTITUDE": 1} and core.state.refusing == ["ATTITUDE"]
    (tick,) = ticks(core.receive("pilot", sat(pilot), 0.02))
    assert tick.x is None and tick.x_age == float("inf")  # the co-pilot passes through: no state, no guess
    core.finish(tick, None, 0.021)
    core.receive("vehicle", vehicle.attitude_encode(0, 0.0, 0.0, 1.3, 0, 0, 0).pack(vehicle), 0.03)
    (tick,) = ticks(core.receive("pilot", sat(pilot), 0.04))
    assert tick.x[8] == pytest.approx(1.3) and core.state.refusing == []


def test_a_gamepad_button_going_down_is_kept_until_taken_and_the_frame_passes_as_it_came():
    core, gcs = make_core(), sender()
    frames = [gcs.manual_control_encode(target, 0, 0, 500, 0, buttons).pack(gcs)
              for target, buttons in ((1, 0b01), (1, 0b01), (1, 0b11), (7, 0b100), (0, 0b10))]
    unchanged = SimpleNamespace(command=lambda tick: SimpleNamespace(u=None, fallback=None))  # every tick as it came
    out = [drain(core.receive("pilot", raw, 0.0), 0.0, unchanged, core) for raw in frames]
    assert out == [[raw] for raw in frames[:3]] + [[], [frames[4]]]  # as they came; system 7's refused (bad_target)
    assert core.take_pressed() == 0b11 and core.take_pressed() == 0  # another system's (7) does not count
    core.receive("pilot", gcs.manual_control_encode(1, 0, 0, 500, 0, 0b11).pack(gcs), 0.0)
    assert core.take_pressed() == 0b01  # button 1 went down again; button 2 was held
