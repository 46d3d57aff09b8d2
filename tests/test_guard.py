"""The command guard, every reason: the pure verdicts, then ProxyCore as a playbook, then the API's view."""

import math
import struct

import numpy as np
import pytest
from guard_helpers import command, fields, unsafe, with_thrust_body
from mavlink_helpers import KEY, sender

from copilot.api import CopilotState
from copilot.mavlink.attitude import decode_attitude_target
from copilot.mavlink.core import ProxyCore, Tick, Transmit
from copilot.mavlink.framing import parse_frame
from copilot.mavlink.guard import check_attitude_target, check_command
from copilot.mavlink.signing import signature_ok
from copilot.rotations import euler_from_quaternion
from copilot.skills.decision import DecisionConfig, DecisionCore

from copilot.vehicle_defaults import MAX_THRUST
Q = (0.987040102481842, 0.05313340947031975, -0.01721935346722603, 0.15044005215168)  # unit (float32)


def payload(raw: bytes) -> bytes:
    return parse_frame(raw).payload


def make_core(**options):
    return ProxyCore(["pilot"], "vehicle", max_thrust=MAX_THRUST, **options)


def sent(out):
    return [item.data for item in out if isinstance(item, Transmit) and item.endpoint == "vehicle"]


def ticks(out):
    return [item for item in out if isinstance(item, Tick)]


def through(core, raw, now=0.0):
    """What the vehicle gets for one pilot frame, the pass-through assist answering."""
    out = core.receive("pilot", raw, now)
    for tick in ticks(out):
        out += core.finish(tick, None, now)
    return sent(out)


# -- the pure verdicts -------------------------------------------------------------------------
@pytest.mark.parametrize("mask", [0, 4, 7, 128, 132, 32, 32 | 64])
def test_flyable_commands_pass_as_they_are(mask):
    verdict = check_attitude_target(payload(command(sender(), Q, mask=mask)))
    assert verdict.drop is None and verdict.payload is None and verdict.repairs == ()
    assert verdict.attitude == (not mask & 128)


@pytest.mark.parametrize("where", ["q0", "q3", "roll_rate", "yaw_rate", "thrust", "thrust_body"])
@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
def test_non_finite_anywhere_is_dropped(where, value):
    q, rates, thrust = list(Q), [0.0, 0.0, 0.0], 0.5
    if where.startswith("q"):
        q[int(where[1])] = value
    elif where == "thrust":
        thrust = value
    elif where != "thrust_body":
        rates[0 if where == "roll_rate" else 2] = value
    raw = command(sender(), q, rates, thrust, mask=4 if where == "yaw_rate" else 0)  # an ignored field too
    if where == "thrust_body":
        raw = with_thrust_body(raw, (0.0, 0.0, value))
    assert check_attitude_target(payload(raw)).drop == "non_finite"


@pytest.mark.parametrize("mask", [128 | 1, 128 | 2, 128 | 7, 64, 64 | 4, 128 | 64, 128 | 32 | 64])
def test_masks_the_vehicle_cannot_fly_are_dropped(mask):
    """No attitude and no roll+pitch rates (PX4 ignores it), or no thrust (PX4 would fly zero thrust)."""
    assert check_attitude_target(payload(command(sender(), Q, mask=mask))).drop == "bad_mask"


@pytest.mark.parametrize("scale", [0.0, 0.5, 0.998, 1.0012, 3.0])
def test_quaternions_far_from_unit_are_dropped(scale):
    assert check_attitude_target(payload(command(sender(), [c * scale for c in Q]))).drop == "quaternion_norm"
    # with the attitude ignored, the quaternion does not matter (MAVSDK sends zeros)
    assert check_attitude_target(payload(command(sender(), [c * scale for c in Q], mask=128))).drop is None


@pytest.mark.parametrize("scale", [1 - 9e-4, 1 + 3e-5, 1 + 9e-4])
def test_near_unit_quaternions_are_renormalised(scale):
    verdict = check_attitude_target(payload(command(sender(), [c * scale for c in Q])))
    assert verdict.drop is None and verdict.repairs == ("quaternion_renormalised",)
    q = struct.unpack_from("<4f", verdict.payload, 4)
    assert math.sqrt(sum(c * c for c in q)) == pytest.approx(1, abs=1e-6)
    np.testing.assert_allclose(euler_from_quaternion(q), euler_from_quaternion(Q), atol=1e-6)


@pytest.mark.parametrize("thrust, body, expected", [(1.7, None, (1.0, None)), (-0.2, None, (0.0, None)),
                                                    (0.5, (0.0, 0.0, -1.5), (0.5, (0.0, 0.0, -1.0))),
                                                    (0.5, (2.0, -3.0, 0.25), (0.5, (1.0, -1.0, 0.0)))])
def test_thrust_out_of_range_is_clamped(thrust, body, expected):
    raw = command(sender(), Q, thrust=thrust, mask=32 if body else 0)
    if body:
        raw = with_thrust_body(raw, body)
    verdict = check_attitude_target(payload(raw))
    assert verdict.drop is None and verdict.repairs == ("thrust_clamped",)
    got = struct.unpack_from("<f", verdict.payload, 32)[0], struct.unpack_from("<3f", verdict.payload, 39) if body else None
    assert got == expected


def test_the_co_pilots_command_is_checked_before_it_is_encoded():
    assert check_command([0.1, 0.0, 0.2, 14.0], MAX_THRUST)[1] == ()
    u, repairs = check_command([0.1, 0.0, 0.2, 40.0], MAX_THRUST)
    assert repairs == ("thrust_clamped",) and u[3] == MAX_THRUST
    assert check_command([0.1, 0.0, 0.2, -3.0], MAX_THRUST)[0][3] == 0.0
    assert check_command([np.nan, 0, 0, 1], MAX_THRUST) == (None, ("non_finite",))
    assert check_command([1, 2], MAX_THRUST) == (None, ("bad_shape",))


# -- in the core ---------------------------------------------------------------------------------
def test_dropped_commands_send_nothing_and_are_counted_by_reason():
    core, pilot = make_core(), sender()
    bad = [command(pilot, Q, thrust=math.nan), command(pilot, Q, mask=64), command(pilot, [0, 0, 0, 0]),
           command(pilot, Q, target=(1, 5)), command(pilot, Q, target=(42, 1))]
    for raw in bad:
        assert through(core, raw) == []
    assert core.guard_counts["pilot"] == {"non_finite": 1, "bad_mask": 1, "quaternion_norm": 1, "bad_target": 2}
    good = command(pilot, Q)
    assert through(core, good) == [good]  # byte for byte
    broadcast = command(pilot, Q, target=(0, 0))
    assert through(core, broadcast) == [broadcast]


def test_repaired_commands_are_re_encoded_and_counted():
    core, pilot = make_core(), sender()
    raw = command(pilot, [c * (1 + 5e-4) for c in Q], thrust=1.4)
    (out,) = through(core, raw)
    frame = parse_frame(out)  # a valid CRC
    assert (frame.seq, frame.sysid, frame.compid) == (parse_frame(raw).seq, 255, 190) and unsafe(out) is None
    assert fields(out)["thrust"] == 1.0 and decode_attitude_target(frame, MAX_THRUST)[3] == pytest.approx(MAX_THRUST)
    assert core.guard_counts["pilot"] == {"quaternion_renormalised": 1, "thrust_clamped": 1}
    v1 = command(sender(1), Q, thrust=-1.0)
    (out,) = through(core, v1)
    assert len(out) == len(v1) and fields(out)["thrust"] == 0.0 and parse_frame(out).version == 1


def test_a_signed_command_is_repaired_only_with_the_key():
    for key in (None, KEY):
        core = make_core(vehicle_key=key)
        raw = command(sender(signed=True), Q, thrust=2.0)
        out = through(core, raw)
        if key is None:
            assert out == [] and core.guard_counts["pilot"] == {"cannot_resign": 1}
        else:
            assert signature_ok(out[0], KEY) and fields(out[0])["thrust"] == 1.0
            assert out[0][-13:-6] == raw[-13:-6]  # link id and timestamp kept: the replay check sees the same stream


def test_a_rate_command_passes_the_guard_but_not_the_assist():
    core, pilot = make_core(), sender()
    rates = command(pilot, [0, 0, 0, 0], rates=(0.1, -0.1, 0.2), mask=128)
    out = core.receive("pilot", rates, 0.0)
    assert sent(out) == [rates] and not ticks(out) and core.fallback_counts == {"rate_command": 1}


def test_the_timer_does_not_hold_a_command_after_a_bad_one():
    core, pilot = make_core(), sender()
    (tick,) = ticks(core.receive("pilot", command(pilot, Q), 0.0))
    core.finish(tick, None, 0.001)
    (held,) = core.timer(0.02)  # the good command is held ...
    core.finish(held, None, 0.021)
    assert through(core, command(pilot, Q, thrust=math.inf), 0.03) == []
    assert core.timer(0.04) == [] and core.timer(0.06) == []  # ... a bad one is silence, not the last good one
    assert core.ticks["stale"] == 0


def test_a_pilot_whose_commands_are_all_bad_is_silence_to_the_vehicle():
    core, pilot = make_core(), sender()
    out = []
    for k in range(50):
        out += core.receive("pilot", command(pilot, Q, mask=128 | 1), k * 0.02)
        out += core.timer(k * 0.02 + 0.01)
    assert sent(out) == [] and not ticks(out) and core.guard_counts["pilot"] == {"bad_mask": 50}


def test_the_co_pilots_commands_pass_the_same_guard():
    core, pilot, vehicle = make_core(), sender(), sender(2, 1, 1)
    (tick,) = ticks(core.receive("pilot", command(pilot, Q), 0.0))
    (out,) = sent(core.finish(tick, tick.u_h * [1, 1, 1, 5.0], 0.001))  # 2.5x the vehicle's thrust
    assert fields(out)["thrust"] == 1.0 and core.guard_counts["assist"] == {"thrust_clamped": 1}
    (tick,) = ticks(core.receive("pilot", raw := command(pilot, Q), 0.01))
    assert sent(core.finish(tick, [np.inf, 0, 0, 10], 0.011)) == [raw]  # the pilot's command instead
    assert core.guard_counts["assist"]["non_finite"] == 1 and core.fallback_counts["bad_command"] == 1
    # a heading command the timer re-encodes: a non-finite heading estimate never reaches the encoding
    (tick,) = ticks(core.receive("pilot", command(pilot, Q, mask=4), 0.02))
    core.finish(tick, None, 0.021)
    core.receive("vehicle", vehicle.attitude_encode(0, 0.0, 0.0, math.nan, 0, 0, 0).pack(vehicle), 0.03)
    core.receive("vehicle", vehicle.local_position_ned_encode(0, 0, 0, -1, 0, 0, 0).pack(vehicle), 0.03)
    (timer_tick,) = core.timer(0.04)
    assert timer_tick.x is None and core.state.refused == {"ATTITUDE": 1}  # refused: no state to encode with
    (out,) = sent(core.finish(timer_tick, timer_tick.u_h + [0, 0, 0.1, 0], 0.041))
    assert all(map(math.isfinite, fields(out)["q"])) and core.guard_counts["assist"]["non_finite"] == 1


def test_health_and_metrics_show_the_guard():
    class Proxy:  # what CopilotState reads of a proxy
        core, urls = make_core(), {}

    through(Proxy.core, command(sender(), Q, thrust=math.nan))
    through(Proxy.core, command(sender(), Q, thrust=3.0))
    state = CopilotState(DecisionCore(None, DecisionConfig(mode="nsc")), proxy=Proxy)
    assert state.health()["guard"] == {"pilot": {"non_finite": 1, "thrust_clamped": 1}, "assist": {}}
    metrics = state.metrics()
    assert 'copilot_guard_total{source="pilot",action="dropped",reason="non_finite"} 1' in metrics
    assert 'copilot_guard_total{source="pilot",action="repaired",reason="thrust_clamped"} 1' in metrics
