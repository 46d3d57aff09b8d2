"""Byte for byte through announcements: a real proxy on UDP 127.0.0.1 alters no frame it does not change.

The vehicle streams telemetry (every message of the dialect) while the co-pilot announces
several times a second and heartbeats; a slow pilot streams commands and other frames while
the co-pilot either passes them (no session) or blends every command and fills the 50 Hz
ticks between them (a session). Whatever the co-pilot adds comes from its own component
(the vehicle's system, component 191) in a sequence of its own on each side; every other frame
arrives as it was sent, in order, in both directions.
"""

import random
import socket
import time

import pytest
from mavlink_helpers import ProxyThread, random_frame, sender, valid_attitude_target

from copilot.mavlink.attitude import SET_ATTITUDE_TARGET
from copilot.mavlink.dialect import spec
from copilot.mavlink.framing import Frame, FrameParser
from copilot.proxy import ProxyConfig

COPILOT = (1, 191)
MASK = spec(SET_ATTITUDE_TARGET).fields["type_mask"].offset


class Copilot:
    """The seam as the co-pilot uses it: without a session it passes; with one it blends and fills in."""

    inline = True

    def __init__(self, session: bool):
        self.session = session

    def command(self, tick):
        if not self.session or (tick.trigger == "timer" and tick.pilot_age < 0.015):
            return None
        return tick.u_h * [1, 1, 1, 0.9]


def frames(sock: socket.socket, until: bytes) -> list[Frame]:
    parser, out = FrameParser(datagram=True), []
    while not out or out[-1].raw != until:
        out += [f for f in parser.feed(sock.recv(65536)) if isinstance(f, Frame)]
    return out


def own_stream(frames: list[Frame]) -> list[Frame]:
    mine = [f for f in frames if (f.sysid, f.compid) == COPILOT]
    seqs = [f.seq for f in mine]
    assert all((b - a) % 256 == 1 for a, b in zip(seqs, seqs[1:])), seqs  # no gap, no repeat on this side
    return mine


def telemetry_frame(rng, autopilot) -> bytes:
    """A random frame from the vehicle, never a HEARTBEAT: one naming another autopilot would (rightly)
    turn the co-pilot off (test_autopilots.py)."""
    while (raw := random_frame(rng, autopilot, (0, 255)))[7:10] == b"\0\0\0":
        pass
    return raw


@pytest.mark.parametrize("session", [False, True], ids=["no session", "session"])
def test_every_frame_the_co_pilot_does_not_change_goes_through_byte_for_byte(session):
    rng = random.Random(17)
    vehicle, pilot = (socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(2))
    for sock in (vehicle, pilot):
        sock.bind(("127.0.0.1", 0))
        sock.settimeout(3.0)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
    config = ProxyConfig(vehicle=f"udpout:127.0.0.1:{vehicle.getsockname()[1]}", pilots=["udpin:127.0.0.1:0"], assume_defaults=True,
                         stats_every_s=0)
    autopilot, gcs = sender(2, 1, 1), sender(2, 255, 190)
    telemetry, commands, others = [], [], []
    with vehicle, pilot, ProxyThread(config, Copilot(session)) as proxy:
        to_pilot, to_vehicle = ("127.0.0.1", proxy.port("pilot0")), ("127.0.0.1", proxy.port("vehicle"))
        others.append(gcs.heartbeat_encode(6, 8, 0, 0, 0).pack(gcs))
        pilot.sendto(others[-1], to_pilot)  # the udpin link learns its peer
        time.sleep(0.1)
        for tick in range(150):  # 3 s at 50 Hz
            batch = [telemetry_frame(rng, autopilot) for _ in range(4)]
            telemetry += batch
            vehicle.sendto(b"".join(batch), to_vehicle)
            if tick % 3 == 0:  # a ~17 Hz pilot: the co-pilot's timer fills the ticks between
                commands.append(valid_attitude_target(rng, gcs, 1, 1))
                pilot.sendto(commands[-1], to_pilot)
            others.append(random_frame(rng, gcs, (0, 1)))
            pilot.sendto(others[-1], to_pilot)
            if tick % 10 == 0:
                proxy.loop.call_soon_threadsafe(proxy.proxy.announce, f"co-pilot: turn, assistance {tick}%")
            time.sleep(0.02)
        ends = [mav.heartbeat_encode(6, 8, 0, rng.getrandbits(31), 0).pack(mav) for mav in (autopilot, gcs)]
        vehicle.sendto(ends[0], to_vehicle)
        pilot.sendto(ends[1], to_pilot)
        at_pilot, at_vehicle = frames(pilot, ends[0]), frames(vehicle, ends[1])

    # vehicle -> pilot: the telemetry as sent, with only the co-pilot's own frames between
    assert [f.raw for f in at_pilot if (f.sysid, f.compid) != COPILOT] == telemetry + ends[:1]
    said = own_stream(at_pilot)
    assert {f.msgid for f in said} == {0, 253} and sum(f.msgid == 253 for f in said) == 15  # heartbeats, announcements
    # pilot -> vehicle: every other frame as sent; commands as sent, or blended under the pilot's own header
    from_pilot = [f for f in at_vehicle if (f.sysid, f.compid) == (255, 190)]
    assert [f.raw for f in from_pilot if f.msgid != SET_ATTITUDE_TARGET] == others + ends[1:]
    sent_commands = [f for f in from_pilot if f.msgid == SET_ATTITUDE_TARGET]
    added = own_stream(at_vehicle)
    if session:
        assert [f.seq for f in sent_commands] == [c[4] for c in commands]
        rates = [bool(f.payload[MASK] & 128) for f in sent_commands]  # attitude ignored: the co-pilot leaves it
        assert [f.raw == c for f, c in zip(sent_commands, commands)] == rates and not all(rates)
        assert {f.msgid for f in added} == {SET_ATTITUDE_TARGET} and len(added) >= len(commands)
    else:
        assert [f.raw for f in sent_commands] == commands and added == []
