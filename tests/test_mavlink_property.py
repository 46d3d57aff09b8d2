"""Property: thousands of random valid frames both ways come out byte-identical and in order.

Frames of every message type of the dialect (commands the vehicle can fly), MAVLink 1 and 2, signed and unsigned, with
garbage between them, cut into datagrams or stream chunks at random, through ``ProxyCore``
(the pass-through assist answering every intercepted SET_ATTITUDE_TARGET, sometimes late
enough that later frames queue behind it).
"""

import random

from hypothesis import Phase, given, settings
from hypothesis import strategies as st
from mavlink_helpers import random_frame, sender

from copilot.mavlink.core import ProxyCore, Tick, Transmit
from copilot.vehicle_defaults import MAX_THRUST

PILOT_SYSTEMS, VEHICLE_SYSTEM = (200, 201), 1
UNANNOUNCED = 77  # a target nobody has sent from: the router floods it

one_frame = st.tuples(
    st.sampled_from(["pilot", "vehicle"]),
    st.sampled_from([(1, False), (2, False), (2, True)]),  # (version, signed)
    st.binary(max_size=24),  # garbage before the frame
    st.integers(0, 3),  # 0: answer the pending ticks now; otherwise leave them pending
    st.integers(0, 4),  # 0: a SET_ATTITUDE_TARGET (the intercepted message), else any message
)


# Deterministic (CI must not flake) and unshrunk: shrinking 200-frame examples would outlast
# the suite's timeout; a failure prints its whole example, reproducible from the fixed seed.
@settings(max_examples=40, deadline=None, derandomize=True, phases=[Phase.explicit, Phase.reuse, Phase.generate])
@given(st.lists(one_frame, min_size=50, max_size=200), st.integers(0, 2**32), st.booleans())
def test_every_frame_out_byte_identical_and_in_order(plan, seed, stream):
    rng = random.Random(seed)
    core = ProxyCore(["pilot"], "vehicle", max_thrust=MAX_THRUST)
    senders = {
        ("pilot", v, s): sender(v, rng.choice(PILOT_SYSTEMS), 190, signed=s) for v, s in [(1, False), (2, False), (2, True)]
    } | {("vehicle", v, s): sender(v, VEHICLE_SYSTEM, 1, signed=s) for v, s in [(1, False), (2, False), (2, True)]}
    targets = {"pilot": (0, VEHICLE_SYSTEM, UNANNOUNCED), "vehicle": (0, *PILOT_SYSTEMS, UNANNOUNCED)}
    expected = {"pilot": [], "vehicle": []}  # what each endpoint must receive
    received = {"pilot": [], "vehicle": []}
    pending: list[tuple[Tick, int]] = []

    def collect(out):
        for item in out:
            if isinstance(item, Transmit):
                received[item.endpoint].append(item.data)
            else:
                pending.append(item)

    for source, (version, signed), garbage, delay, kind in plan:
        message = "SET_ATTITUDE_TARGET" if kind == 0 else None
        # a pilot's command for nobody is a bad target the guard drops (test_guard.py), not a valid frame
        to = (0, VEHICLE_SYSTEM) if message and source == "pilot" else targets[source]
        raw = random_frame(rng, senders[(source, version, signed)], to, message)
        expected["vehicle" if source == "pilot" else "pilot"].append(raw)
        data = garbage + raw
        cut = rng.randrange(len(data) + 1)  # a stream chunk may end anywhere
        for chunk in [data[:cut], data[cut:]] if stream else [data]:
            collect(core.receive(source, chunk, 0.0, stream=stream))
        while pending and delay == 0:
            collect(core.finish(pending.pop(0), None, 0.0))
    while pending:
        collect(core.finish(pending.pop(0), None, 0.0))

    for endpoint in ("pilot", "vehicle"):
        assert received[endpoint] == expected[endpoint]
    assert core.counters["pilot"].drops == core.counters["vehicle"].drops == 0
    assert set(core.fallback_counts) <= {"rate_command"}  # body-rate commands pass by the assist
    assert not any(core.guard_counts.values())
