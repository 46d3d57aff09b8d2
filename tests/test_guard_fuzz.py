"""Fuzz: mutated and valid frames into the core and into a real proxy over UDP on 127.0.0.1.

A pilot sends, in random order, valid commands and other valid frames (MAVLink 1, 2, signed),
commands with bad semantics (non-finite, non-unit quaternion, thrust out of range, masks the
vehicle cannot fly, bad targets), bit-flipped and cut-short frames, random bytes and empty
datagrams. Whatever arrives, no unsafe SET_ATTITUDE_TARGET reaches the vehicle (judged by
``guard_helpers.unsafe``, which reads the payload itself), every valid frame is forwarded
byte for byte and in order (or, in a stream, lost to a corrupt neighbour and counted), also
while an assist inserts commands of its own, and the proxy keeps running.
"""

import random
import socket

import numpy as np
import pytest
from guard_helpers import BAD_KINDS, bad_command, unsafe
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st
from mavlink_helpers import ProxyThread, mutate, random_frame, sender, valid_attitude_target

from copilot.mavlink.attitude import SET_ATTITUDE_TARGET
from copilot.mavlink.core import ProxyCore, Tick, Transmit
from copilot.mavlink.framing import Frame, FrameParser, parse_frame
from copilot.proxy import ProxyConfig
from copilot.vehicle_defaults import MAX_THRUST

KINDS = ("valid_command", "valid_other", *BAD_KINDS, "mutated", "random_bytes", "empty")
VALID = ("valid_command", "valid_other")
# Deterministic and unshrunk, like test_mavlink_property: a failure prints its whole example.
FUZZ = dict(deadline=None, derandomize=True, phases=[Phase.explicit, Phase.reuse, Phase.generate],
            suppress_health_check=[HealthCheck.function_scoped_fixture])
plans = st.lists(st.tuples(st.sampled_from(KINDS), st.integers(0, 2**32 - 1)), min_size=20, max_size=80)


def make_items(plan) -> list[tuple[bytes, bool]]:
    """``(bytes, valid?)`` per step of the plan, from three pilot senders (v1, v2, v2 signed)."""
    senders = [sender(1, 255, 190), sender(2, 254, 190), sender(2, 253, 190, signed=True)]
    items = []
    for kind, seed in plan:
        rng = random.Random(seed)
        mav = rng.choice(senders)
        if kind == "valid_command":
            raw = valid_attitude_target(rng, mav, rng.choice((0, 1)), rng.choice((0, 1)))
        elif kind == "valid_other":
            raw = random_frame(rng, mav, (0, 1))
        elif kind in BAD_KINDS:
            raw = bad_command(rng, mav, kind)
        elif kind == "mutated":
            victim = valid_attitude_target(rng, mav) if rng.random() < 0.5 else random_frame(rng, mav, (0, 1))
            raw = mutate(rng, victim)
        elif kind == "random_bytes":
            raw = rng.randbytes(rng.randint(1, 300))
        else:
            raw = b""
        items.append((raw, kind in VALID))
    return items


def frames_in(data: list[bytes]) -> list[bytes]:
    parser = FrameParser(datagram=True)
    return [f.raw for d in data for f in parser.feed(d) if isinstance(f, Frame)]


def assert_safe(out: list[bytes]) -> None:
    commands = [raw for raw in out if parse_frame(raw).msgid == SET_ATTITUDE_TARGET]
    assert [unsafe(raw) for raw in commands] == [None] * len(commands)


def run_core(items, stream: bool, rng: random.Random, answer=lambda tick, rng: None) -> tuple[ProxyCore, list[bytes]]:
    core, out, now = ProxyCore(["pilot"], "vehicle", max_thrust=MAX_THRUST), [], 0.0
    data = [raw for raw, _ in items]
    if stream:  # one TCP stream, cut anywhere
        joined, data = b"".join(data), []
        while joined:
            cut = rng.randint(1, 400)
            data.append(joined[:cut])
            joined = joined[cut:]
    for chunk in data:
        now += 0.01
        pending = core.receive("pilot", chunk, now, stream=stream) + core.timer(now)
        while pending:
            item = pending.pop(0)
            if isinstance(item, Transmit):
                out.append(item.data)
            elif isinstance(item, Tick):
                pending += core.finish(item, answer(item, rng), now)
    return core, out


@settings(max_examples=200, **FUZZ)
@given(plans, st.integers(0, 2**32 - 1), st.booleans())
def test_core_forwards_no_unsafe_command_and_every_valid_frame(plan, seed, stream):
    items = make_items(plan)
    core, out = run_core(items, stream, random.Random(seed))
    assert_safe(out)
    valid = [raw for raw, ok in items if ok]
    forwarded = [raw for raw in out if raw in set(valid)]
    if not stream:  # one datagram each: every valid frame, as sent, in order
        assert forwarded == valid
    else:  # a corrupt frame may cost at most its one neighbour, and is then counted
        lost = len(valid) - len(forwarded)
        assert forwarded == [raw for raw in valid if raw in set(forwarded)]
        assert lost <= sum(not ok for _, ok in items)
        assert lost == 0 or core.counters["pilot"].parse_errors + core.counters["pilot"].garbage_bytes > 0


ANSWERS = [None, {}, {3: 3 * MAX_THRUST}, {3: -5.0}, {0: np.nan}, {3: np.inf}, {0: 50.0, 1: -50.0, 2: 9.0}]


def _answer(tick: Tick, rng: random.Random):
    """The pilot's command, or it with some channels replaced by rubbish (or no answer)."""
    replace = rng.choice(ANSWERS)
    if replace is None:
        return None
    u = tick.u_h.copy()
    for channel, value in replace.items():
        u[channel] = value
    return u


@settings(max_examples=100, **FUZZ)
@given(plans, st.integers(0, 2**32 - 1))
def test_the_co_pilots_answers_pass_the_same_guard(plan, seed):
    """An assist answering rubbish (thrust out of range, NaN, inf, wild angles) on pilot and timer ticks.

    What it sends on timer ticks is its own frames: every frame it does not change goes out as sent.
    """
    items = make_items(plan)
    core, out = run_core(items, False, random.Random(seed), _answer)
    assert_safe(out)
    canaries = [raw for (raw, _), (kind, _) in zip(items, plan) if kind == "valid_other"]
    assert [raw for raw in out if raw in set(canaries)] == canaries  # all of them, byte for byte, in order


@pytest.fixture(scope="module")
def udp_proxy():
    vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    pilot = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    for sock in (vehicle, pilot):
        sock.bind(("127.0.0.1", 0))
        sock.settimeout(3.0)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
    config = ProxyConfig(vehicle=f"udpout:127.0.0.1:{vehicle.getsockname()[1]}", pilots=["udpin:127.0.0.1:0"],
                         stats_every_s=0, max_thrust=MAX_THRUST)
    with ProxyThread(config) as proxy:  # mode nsc: the pass-through assist
        yield proxy, pilot, vehicle
    pilot.close()
    vehicle.close()


@settings(max_examples=40, **FUZZ)
@given(plans)
def test_a_real_proxy_on_udp_forwards_no_unsafe_command_and_survives(udp_proxy, plan):
    proxy, pilot, vehicle = udp_proxy
    items = make_items(plan)
    marker = sender(2, 250, 190)  # a heartbeat after the plan says everything before it went through
    end = marker.heartbeat_encode(6, 8, 0, random.getrandbits(31), 0).pack(marker)
    address = ("127.0.0.1", proxy.port("pilot0"))
    core = proxy.proxy.core
    counted = sum(core.guard_counts["pilot"].values()) + core.counters["pilot0"].drops
    for raw, _ in items:
        pilot.sendto(raw, address)
    pilot.sendto(end, address)
    data = []
    while end not in data:
        data += frames_in([vehicle.recv(65536)])
    assert_safe(data)
    valid = {raw for raw, ok in items if ok}
    assert [raw for raw in data if raw in valid] == [raw for raw, ok in items if ok]
    assert proxy.error is None  # and it still forwards: the marker came through
    # each bad command counted: by the guard, or as unroutable (a target the router knows is elsewhere)
    assert sum(core.guard_counts["pilot"].values()) + core.counters["pilot0"].drops - counted >= sum(
        kind in BAD_KINDS for kind, _ in plan)
