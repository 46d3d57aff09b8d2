"""ArduCopter's sticks: the ArduPilot flavour flies STABILIZE and ALT_HOLD from MANUAL_CONTROL and
RC_CHANNELS_OVERRIDE, and the co-pilot reads, blends and re-encodes them as that vehicle flies them.

Real pymavlink frames between the pilot, the proxy's core and the simulated ArduCopter, on the
vehicle's 50 Hz clock (lockstep, ``test_autopilots.Bench``); the novice flight is the lockstep
flight of ``copilot.testing.fly_lockstep``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from bundles import trained_on_the_tasks
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common
from test_autopilots import Bench
from test_vehicle_udp import sim_process  # noqa: F401 (the fixture)

from copilot.mavlink import ardupilot_sticks as ap
from copilot.mavlink.framing import parse_frame
from copilot.mavlink.stick_codec import stick_codecs
from sim.ardupilot import ArduCopter

STABILIZE, ALT_HOLD, LAND = 0, 2, 9
S = ap.CopterSticks(hover=0.5)
pwm = st.integers(1000, 2000)


# ---------------------------------------------------------------------------- the semantics, pure


@settings(max_examples=300, deadline=None)
@given(pwm, pwm, pwm, pwm, st.sampled_from(["stabilize", "althold"]), st.floats(0.2, 0.8))
def test_sticks_round_trip_through_u_to_within_a_microsecond_of_lean(roll, pitch, throttle, yaw, mode, hover):
    s = ap.CopterSticks(hover=hover)
    decode, encode = getattr(ap, f"decode_{mode}"), getattr(ap, f"encode_{mode}")
    u = decode(ap.Pwm(roll, pitch, throttle, yaw), s)
    back = encode(u, s)
    assert all(c.min <= v <= c.max for v, c in zip(back, s.channels))
    again = decode(back, s)
    # one PWM microsecond: 30 deg / 380 us of lean, 202.5 deg/s / 380 us of yaw rate, the throttle's step
    step = [math.radians(0.1), math.radians(0.1), math.radians(0.6), 0.004 if mode == "stabilize" else 0.02]
    assert np.all(np.abs(np.subtract(again, u)) <= step), (u, again)


@settings(max_examples=300, deadline=None)
@given(st.lists(st.floats(-10, 10), min_size=3, max_size=3), st.floats(-50, 50),
       st.sampled_from(["stabilize", "althold"]))
def test_any_u_encodes_to_sticks_and_axes_in_range(angles, last, mode):
    p = getattr(ap, f"encode_{mode}")(ap.Attitude(*angles, last), S)
    assert all(c.min <= v <= c.max for v, c in zip(p, S.channels))
    x, y, z, r = ap.axes_of_pwm(p, S)
    assert all(-1000 <= a <= 1000 for a in (x, y, r)) and 0 <= z <= 1000
    assert ap.pwm_of_axes((x, y, z, r), S) == p  # the axes ArduCopter turns back into these PWM


@given(st.integers(-1000, 1000), st.sampled_from(["roll", "pitch", "yaw"]))
def test_a_manual_control_axis_is_the_pwm_arducopter_sets(value, axis):
    channel = getattr(S, axis)
    sent = ap.pwm_of_axis(value, channel, axis)
    expected = int(1100 + 800 * ((-value if axis == "pitch" else value) + 1000) / 2000)  # manual_override
    assert sent == expected and ap.pwm_of_axis(ap.axis_of_pwm(sent, channel, axis), channel, axis) == sent


def test_stabilize_puts_the_hover_thrust_at_mid_stick_and_alt_hold_holds_there():
    mid = ap.Pwm(1500, 1500, 1500, 1500)
    for hover in (0.2, 0.3, 0.5, 0.65):
        s = ap.CopterSticks(hover=hover)
        assert ap.decode_stabilize(mid, s).last == pytest.approx(hover, abs=0.01)
        assert ap.decode_althold(mid, s) == (0.0, 0.0, 0.0, 0.0)
    # ArduCopter's expo stops at -0.5: a hover thrust above 0.6875 is not reached at mid stick
    assert ap.decode_stabilize(mid, ap.CopterSticks(hover=0.8)).last == pytest.approx(0.6875, abs=0.01)
    full = ap.decode_althold(ap.Pwm(1500, 1500, 1900, 1500), S).last
    low = ap.decode_althold(ap.Pwm(1500, 1500, 1100, 1500), S).last
    assert (full, low) == (pytest.approx(2.5), pytest.approx(-2.5))  # PILOT_SPEED_UP; _DN 0 is _UP


def test_stick_parameters_that_cannot_be_flown_are_refused_with_the_reason():
    values = {name: param.value for name, param in ArduCopter().params_table.items()}
    ap.CopterSticks.from_params(values)
    with pytest.raises(ValueError, match="RC3"):
        ap.CopterSticks.from_params(values | {"RC3_MIN": 1600})
    with pytest.raises(ValueError, match="four different"):
        ap.CopterSticks.from_params(values | {"RCMAP_YAW": 1})
    with pytest.raises(ValueError, match="missing"):
        ap.CopterSticks.from_params({k: v for k, v in values.items() if k != "THR_DZ"})


# ---------------------------------------------------------------------------- the vehicle and the co-pilot


def bench(**kwargs) -> Bench:
    b = Bench(ArduCopter(**kwargs))
    b.core.sticks = stick_codecs()
    b.step(5)  # heartbeats, and the parameters the core asks for
    for _ in range(2):  # what QGroundControl would have downloaded on connect: RCMAP, then the channels
        for name in b.core.missing_stick_params():
            b.send(b.pilot.param_request_read_encode(1, 1, name.encode(), -1))
        b.step(2)
    assert b.core.missing_stick_params() == []
    return b


def manual(b, x=0, y=0, z=0, r=0, target=1):
    return b.pilot.manual_control_encode(target, x, y, z, r, 0)


def override(b, roll=1500, pitch=1500, throttle=1100, yaw=1500, **more):
    channels = dict(chan1_raw=roll, chan2_raw=pitch, chan3_raw=throttle, chan4_raw=yaw) | more
    rest = {f"chan{n}_raw": 0xFFFF for n in range(5, 9)} | {f"chan{n}_raw": 0 for n in range(9, 19)}
    return b.pilot.rc_channels_override_encode(1, 1, **(rest | channels))


def command(b, cmd, *params):
    b.send(b.pilot.command_long_encode(1, 1, cmd, 0, *params, *[0.0] * (7 - len(params))))
    b.step()
    acks = [m for m in map(common.MAVLink(None).parse_char, b.at_pilot) if m.get_type() == "COMMAND_ACK"]
    return acks[-1].result


def airborne(b, mode=STABILIZE, sticks=manual):
    """Mode set with sticks flowing, armed at low throttle, lifted to ~1 m at mid stick."""
    b.send(sticks(b))
    b.step()
    assert command(b, common.MAV_CMD_DO_SET_MODE, 1, mode) == common.MAV_RESULT_ACCEPTED
    assert command(b, common.MAV_CMD_COMPONENT_ARM_DISARM, 1) == common.MAV_RESULT_ACCEPTED
    hover = manual(b, z=700) if sticks is manual else override(b, throttle=1660)
    for _ in range(100):
        b.send(hover)
        b.step()
    assert not b.vehicle.landed
    b.core.fallback_counts.clear()  # the sticks before the mode was set were not read (LOITER)


def test_manual_modes_need_rc_and_arming_needs_the_throttle_low():
    b = bench()
    assert command(b, common.MAV_CMD_DO_SET_MODE, 1, STABILIZE) == common.MAV_RESULT_TEMPORARILY_REJECTED
    b.send(manual(b, z=400))
    b.step()
    assert command(b, common.MAV_CMD_DO_SET_MODE, 1, STABILIZE) == common.MAV_RESULT_ACCEPTED
    b.send(manual(b, z=400))
    assert command(b, common.MAV_CMD_COMPONENT_ARM_DISARM, 1) == common.MAV_RESULT_DENIED
    assert "Arm: Throttle too high" in b.texts(1)
    b.send(b.pilot.set_mode_encode(1, 1, ALT_HOLD))  # SET_MODE, as MAVProxy sends it
    b.step()
    assert b.vehicle.mode_number == ALT_HOLD  # z 400 is within THR_DZ of mid stick: no climb asked
    assert command(b, common.MAV_CMD_COMPONENT_ARM_DISARM, 1) == common.MAV_RESULT_ACCEPTED


def test_only_the_ground_station_and_a_frame_for_this_system_are_heard():
    b = bench()
    stranger = common.MAVLink(None, 7, 190)
    b._run(b.core.receive("pilot", stranger.manual_control_encode(1, 0, 0, 500, 0, 0).pack(stranger), b.now))
    b.send(manual(b, z=-1))  # Copter doesn't do negative thrust: the core's guard drops it already
    b.step()
    raw = manual(b, z=500, target=0).pack(b.pilot)  # PX4 takes target 0; ArduCopter ignores it
    out = b.core.receive("pilot", raw, b.now)
    assert [t.data for t in out if getattr(t, "endpoint", None) == "vehicle"] == [raw]
    b._run(out)
    assert b.vehicle.counters["not_my_gcs"] == 1 and b.vehicle.counters["not_for_us"] == 1
    assert b.vehicle.stick_pwm() is None and b.core.guard_counts["pilot"]["axis_range"] == 1


def test_a_manual_control_for_target_zero_is_not_read_as_arducopter_ignores_it():
    b = bench()
    airborne(b, STABILIZE)
    before = b.vehicle.counters["not_for_us"]
    raw = manual(b, x=500, z=650, target=0).pack(b.pilot)
    out = b.core.receive("pilot", raw, b.now)
    assert [t.data for t in out if getattr(t, "endpoint", None) == "vehicle"] == [raw]
    b._run(out)
    assert b.core.fallback_counts == {"ignored_by_vehicle": 1} and b.vehicle.counters["not_for_us"] == before + 1


@pytest.mark.parametrize("sticks", [manual, override], ids=["manual_control", "rc_override"])
@pytest.mark.parametrize("mode", [STABILIZE, ALT_HOLD], ids=["stabilize", "alt_hold"])
def test_the_decoded_u_is_what_the_vehicle_flies_and_alpha_one_is_byte_for_byte(sticks, mode):
    b = bench()
    airborne(b, mode, sticks)
    frame = (manual(b, x=-300, y=250, z=640, r=-400) if sticks is manual
             else override(b, roll=1600, pitch=1620, throttle=1650, yaw=1340))
    raw = frame.pack(b.pilot)
    b.ticks.clear()
    b._run(b.core.receive("pilot", raw, b.now))
    (tick,) = b.ticks
    assert tick.input == "sticks" and tick.stick_mode == ("stabilized" if mode == STABILIZE else "altitude")
    b.step()
    flown = b.vehicle.u.copy() if mode == STABILIZE else [*b.vehicle.u[:3], b.vehicle.climb_demand]
    np.testing.assert_allclose(tick.u_h, flown, rtol=1e-9, atol=1e-12)
    assert b.core.fallback_counts == {}

    out = b.core.receive("pilot", raw, b.now)  # alpha 1: the pilot's own u
    (tick,) = [item for item in out if not hasattr(item, "endpoint")]
    sent = [t.data for t in b.core.finish(tick, tick.u_h.copy(), b.now) if t.endpoint == "vehicle"]
    assert sent == [raw]


@pytest.mark.parametrize("sticks", [manual, override], ids=["manual_control", "rc_override"])
def test_a_blended_u_is_encoded_back_as_the_vehicle_reads_it_other_fields_kept(sticks):
    b = bench()
    airborne(b, STABILIZE, sticks)
    frame = manual(b, x=100, y=-100, z=600, r=0) if sticks is manual else override(b, throttle=1600, chan7_raw=1900)
    out = b.core.receive("pilot", frame.pack(b.pilot), b.now)
    (tick,) = [item for item in out if not hasattr(item, "endpoint")]
    u = tick.u_h + [0.05, -0.04, 0.2, 1.5]
    (raw,) = [t.data for t in b.core.finish(tick, u, b.now) if t.endpoint == "vehicle"]
    again, reason = stick_codecs()["ardupilot"].read(parse_frame(raw), b.core.params.values, "stabilized",
                                                     b.core.model.limits)
    assert reason is None and np.all(np.abs(again - u) <= [2e-3, 2e-3, 1e-2, 0.1])  # a microsecond of each stick
    sent, before = common.MAVLink(None).decode(bytearray(raw)), frame
    kept = ("target", "buttons") if sticks is manual else ("chan5_raw", "chan7_raw", "chan9_raw", "target_system")
    assert all(getattr(sent, f) == getattr(before, f) for f in kept)
    b.vehicle.receive(raw, b.now)
    b.step()
    np.testing.assert_allclose(b.vehicle.u[:3], again[:3], atol=1e-9)


def test_invalid_and_released_sticks_pass_unread_and_the_vehicle_keeps_or_drops_them():
    b = bench()
    airborne(b, STABILIZE, override)
    before = b.vehicle.stick_pwm()
    ignored = override(b, roll=0xFFFF, throttle=1660)  # roll: "ignore this field"
    raw = ignored.pack(b.pilot)
    out = b.core.receive("pilot", raw, b.now)
    assert [t.data for t in out if getattr(t, "endpoint", None) == "vehicle"] == [raw]  # byte for byte
    assert b.core.fallback_counts == {"invalid_axis": 1}
    b.step()
    assert b.vehicle.stick_pwm().roll == before.roll  # the vehicle kept the roll it had
    b.send(manual(b, z=650, y=32767))  # INT16_MAX: release roll
    b.step()
    assert b.vehicle.stick_pwm() is None and b.core.fallback_counts == {"invalid_axis": 2}


def test_losing_the_sticks_in_flight_is_the_radio_failsafe():
    b = bench()
    airborne(b, STABILIZE)
    b.step(int(1.2 / 0.02))  # RC_FS_TIMEOUT is 1 s
    texts = b.texts(1)
    assert "RETURN: failsafe: radio" in texts and b.vehicle.armed  # FS_THR_ENABLE 1: RTL ...
    assert b.vehicle.mode_number == LAND and "LAND: home reached" in texts  # ... which lands, being home


def test_an_unknown_arducopter_mode_passes_the_sticks_through_loudly():
    b = bench()
    airborne(b, STABILIZE)
    vehicle = common.MAVLink(None, 1, 1)
    hb = vehicle.heartbeat_encode(2, 3, common.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | 128, 99, 4).pack(vehicle)
    b._run(b.core.receive("vehicle", hb, b.now))
    raw = manual(b, z=700).pack(b.pilot)
    out = b.core.receive("pilot", raw, b.now)
    assert [t.data for t in out if getattr(t, "endpoint", None) == "vehicle"] == [raw]
    reason = "ardupilot custom mode 99: unknown"
    assert b.core.fallbacks[-1].reason == f"passthrough: {reason}"
    assert b.core.model.health()["passthrough"] == reason
    assert f"co-pilot off: {reason}" in b.texts()


def test_stabilize_does_not_say_the_co_pilot_is_off_but_loiter_does():
    b = bench()
    b.step(60)
    assert "co-pilot off: LOITER: ArduCopter ignores targets" in b.texts()
    airborne(b, STABILIZE)
    b.step(60)
    assert not any("STABILIZE" in t for t in b.texts())


def test_over_udp_sticks_set_the_mode_and_arming_needs_the_throttle_low(sim_process):
    """`copilot sim --autopilot ardupilot` on a real socket, a pymavlink ground station (system 255) streaming
    MANUAL_CONTROL at 25 Hz as QGroundControl would."""
    import time

    from pymavlink import mavutil

    _, port = sim_process("--autopilot", "ardupilot")
    gcs = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255, source_component=190)
    try:
        def stream(z: int, cmd=None, *params, wait: str = "COMMAND_ACK", seconds: float = 5.0):
            deadline, sent = time.monotonic() + seconds, cmd is None
            while time.monotonic() < deadline:
                gcs.mav.manual_control_send(1, 0, 0, z, 0, 0)
                if not sent and time.monotonic() > deadline - seconds + 0.3:  # sticks live first
                    gcs.mav.command_long_send(1, 1, cmd, 0, *params, *[0.0] * (7 - len(params)))
                    sent = True
                msg = gcs.recv_match(type=wait, blocking=True, timeout=0.04)
                if msg is not None and sent and (wait != "HEARTBEAT" or msg.get_srcComponent() == 1):
                    return msg
            raise AssertionError(f"no {wait}")

        gcs.mav.heartbeat_send(6, 8, 0, 0, 0)
        assert stream(0, common.MAV_CMD_DO_SET_MODE, 1, STABILIZE).result == common.MAV_RESULT_ACCEPTED
        assert stream(600, common.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == common.MAV_RESULT_DENIED
        assert stream(0, common.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == common.MAV_RESULT_ACCEPTED
        beat = stream(0, wait="HEARTBEAT")
        assert beat.autopilot == common.MAV_AUTOPILOT_ARDUPILOTMEGA and beat.custom_mode == STABILIZE
        assert beat.base_mode & common.MAV_MODE_FLAG_SAFETY_ARMED
    finally:
        gcs.close()


# ---------------------------------------------------------------------------- a novice, assisted


@pytest.fixture(scope="module")
def bundle():
    import torch

    from copilot.skills.bundle import load_bundle

    torch.set_num_threads(1)
    return load_bundle()


@trained_on_the_tasks
def test_a_novice_over_arducopter_sticks_is_assisted_as_over_its_attitude_targets(bundle):
    """novice-2, task A, seed 0, md-sc, in lockstep against the ArduPilot flavour (~30 s)."""
    from copilot.testing import assert_byte_identical, fly_lockstep

    sticks = fly_lockstep("novice-2", "A", 0, input="manual", bundle=bundle, autopilot="ardupilot")
    targets = fly_lockstep("novice-2", "A", 0, input="attitude", bundle=bundle, autopilot="ardupilot")
    print(f"\nsticks  {sticks.summary()}\ntargets {targets.summary()}")
    session = sticks.session
    assert set(session["input"]) == {"sticks"} and set(session["vehicle_mode"]) == {"stabilized"}
    assert float(session["alpha"].mean()) < 0.7 and sticks.fallbacks == {}
    assert abs(sticks.report.rmse / targets.report.rmse - 1) <= 0.25
    assert_byte_identical(sticks)


def test_an_rc_override_to_a_px4_passes_unread_whatever_its_target_component():
    from mavlink_helpers import sender

    from copilot.mavlink.core import ProxyCore

    core = ProxyCore(["pilot"], "vehicle", max_thrust=29.43, sticks=stick_codecs())
    pilot, vehicle = sender(), sender(2, 1, 1)
    hb = vehicle.heartbeat_encode(2, 12, common.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | 128, 7 << 16, 4).pack(vehicle)
    core.receive("vehicle", hb, 0.0)
    raw = pilot.rc_channels_override_encode(1, 77, *[1500] * 8).pack(pilot)
    out = core.receive("pilot", raw, 0.01)
    assert [t.data for t in out] == [raw] and core.fallback_counts == {"unread_input": 1}
    assert core.guard_counts["pilot"] == {}
