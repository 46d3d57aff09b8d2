"""The proxy over real sockets on 127.0.0.1: UDP and TCP links, the assist seam, the CLI."""

import random
import socket
import subprocess
import sys
import time

import pytest
from mavlink_helpers import ProxyThread, random_frame, sender
from copilot.testing.ports import free_tcp_port, free_udp_port
from copilot.testing.processes import stop

from copilot.links import parse_connection_string
from copilot.mavlink.attitude import decode_attitude_target
from copilot.mavlink.errors import ConnectionStringError
from copilot.mavlink.framing import Frame, FrameParser, parse_frame
from copilot.mavlink.tlog import read_tlog
from copilot.proxy import ProxyConfig
from copilot.rotations import quaternion_from_euler

from copilot.vehicle_defaults import MAX_THRUST


@pytest.fixture
def udp_socket():
    """Factory of bound UDP sockets on 127.0.0.1, all closed after the test."""
    made = []

    def make(timeout=2.0) -> socket.socket:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        made.append(sock)
        sock.bind(("127.0.0.1", 0))
        sock.settimeout(timeout)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        return sock

    yield make
    for sock in made:
        sock.close()


def recv_frames(sock, count) -> list[bytes]:
    out = []
    parser = FrameParser(datagram=True)
    while len(out) < count:
        out += [f.raw for f in parser.feed(sock.recv(65536)) if isinstance(f, Frame)]
    return out


def udp_proxy(vehicle: socket.socket, **options) -> ProxyConfig:
    return ProxyConfig(vehicle=f"udpout:127.0.0.1:{vehicle.getsockname()[1]}", pilots=["udpin:127.0.0.1:0"], assume_defaults=True,
                       stats_every_s=0, **options)


def attitude_command(mav, thrust=0.5) -> bytes:
    return mav.set_attitude_target_encode(0, 1, 1, 0, quaternion_from_euler(0.1, 0, 0), 0, 0, 0, thrust).pack(mav)


def test_udp_both_ways_byte_identical_in_order_with_garbage(tmp_path, udp_socket):
    rng = random.Random(42)
    vehicle, pilot = udp_socket(), udp_socket()
    with ProxyThread(udp_proxy(vehicle, tlog=tmp_path / "s.tlog")) as proxy:
        to_pilot, to_vehicle = ("127.0.0.1", proxy.port("pilot0")), ("127.0.0.1", proxy.port("vehicle"))
        pilots = [sender(2, 255, 190), sender(1, 254, 1), sender(2, 253, 1, signed=True)]
        vehicles = [sender(2, 1, 1), sender(1, 1, 1), sender(2, 1, 1, signed=True)]
        sent = {"pilot": [], "vehicle": []}
        got = {"pilot": [], "vehicle": []}
        for burst in range(40):
            for sock, addr, senders, targets, key in [(pilot, to_pilot, pilots, (0, 1), "pilot"),
                                                      (vehicle, to_vehicle, vehicles, (0, 255, 254), "vehicle")]:
                frames = [random_frame(rng, rng.choice(senders), targets) for _ in range(25)]
                sent[key] += frames
                for k in range(0, 25, 5):  # five frames a datagram, garbage between some of them
                    sock.sendto(b"".join(rng.choice([b"", b"\x00\xfe\x07junk"]) + f for f in frames[k : k + 5]), addr)
            got["vehicle"] += recv_frames(vehicle, len(sent["pilot"]) - len(got["vehicle"]))
            got["pilot"] += recv_frames(pilot, len(sent["vehicle"]) - len(got["pilot"]))
        counters = proxy.proxy.core.counters
    assert got["vehicle"] == sent["pilot"] and got["pilot"] == sent["vehicle"]
    assert len(sent["pilot"]) == 1000 and counters["pilot0"].garbage_bytes > 0
    assert counters["pilot0"].drops == counters["vehicle"].drops == 0
    logged = [f for _, f in read_tlog(tmp_path / "s.tlog")]  # both directions, each in its order
    assert [f.raw for f in logged if f.sysid != 1] == sent["pilot"]
    assert [f.raw for f in logged if f.sysid == 1] == sent["vehicle"]


class Raising:
    def command(self, tick):
        raise RuntimeError("assist exploded")


class RaisingInline(Raising):
    inline = True


class Slow:
    def __init__(self, seconds):
        self.seconds = seconds

    def command(self, tick):
        time.sleep(self.seconds)
        return tick.u_h * [1, 1, 1, 0.5]


class HalfThrust:
    def command(self, tick):
        return tick.u_h * [1, 1, 1, 0.5]


def test_assist_command_goes_out_re_encoded(udp_socket):
    vehicle, pilot = udp_socket(), udp_socket()
    with ProxyThread(udp_proxy(vehicle), HalfThrust()) as proxy:
        mav = sender()
        command = attitude_command(mav, 0.6)
        pilot.sendto(command, ("127.0.0.1", proxy.port("pilot0")))
        (raw,) = recv_frames(vehicle, 1)
    assert raw != command
    assert decode_attitude_target(parse_frame(raw), MAX_THRUST)[3] == pytest.approx(0.3 * MAX_THRUST, rel=1e-5)


@pytest.mark.parametrize("assist, reason", [(Raising(), "raised"), (RaisingInline(), "raised"), (Slow(0.2), "late")])
def test_failing_or_late_assist_falls_back_to_the_pilot_frame_within_the_budget(assist, reason, udp_socket):
    vehicle, pilot = udp_socket(), udp_socket()
    with ProxyThread(udp_proxy(vehicle, budget_s=0.01), assist) as proxy:
        mav = sender()
        for k in range(2):  # the second finds a slow assist still busy
            command = attitude_command(mav)
            start = time.perf_counter()
            pilot.sendto(command, ("127.0.0.1", proxy.port("pilot0")))
            assert recv_frames(vehicle, 1) == [command]
            assert time.perf_counter() - start < 0.1
        reasons = [f.reason for f in proxy.proxy.core.fallbacks]
    assert reasons[0].startswith(reason)
    if reason == "late":
        assert reasons[1] == "busy"


class FillIn:
    """Leaves pilot frames alone and fills the 50 Hz ticks between them (zero-order hold)."""

    inline = True

    def command(self, tick):
        return tick.u_h * [1, 1, 1, 0.9] if tick.trigger == "timer" and tick.pilot_age > 0.015 else None


def test_timer_fills_a_20_hz_pilot_up_to_50_hz_as_its_own_stream(udp_socket):
    vehicle, pilot = udp_socket(0.5), udp_socket()
    with ProxyThread(udp_proxy(vehicle), FillIn()) as proxy:
        mav, commands = sender(), []
        start = time.monotonic()
        while time.monotonic() - start < 1.0:  # MAVSDK's rate
            commands.append(attitude_command(mav, 0.6))
            pilot.sendto(commands[-1], ("127.0.0.1", proxy.port("pilot0")))
            mav.seq = (mav.seq + 1) % 256
            time.sleep(0.05)
        frames = [parse_frame(raw) for raw in recv_frames(vehicle, 20)]
        try:
            while True:
                frames += [parse_frame(raw) for raw in recv_frames(vehicle, 1)]
        except TimeoutError:
            pass
    pilot_frames = [f for f in frames if (f.sysid, f.compid) == (255, 190)]
    filled = [f for f in frames if (f.sysid, f.compid) == (1, 191)]  # the co-pilot's component
    assert [f.raw for f in pilot_frames] == commands  # the pilot's frames as it sent them
    assert len(filled) + len(pilot_frames) == len(frames) and 35 <= len(filled) <= 75  # ~50 Hz, then stale: none
    assert all(decode_attitude_target(f, MAX_THRUST)[3] < 0.55 * MAX_THRUST for f in filled)
    seqs = [f.seq for f in filled]
    assert all((b - a) % 256 == 1 for a, b in zip(seqs, seqs[1:]))  # its own stream: no gap, no repeat


def test_tcp_links_both_ways():
    rng = random.Random(7)
    with socket.create_server(("127.0.0.1", 0)) as server:
        config = ProxyConfig(vehicle=f"tcp:127.0.0.1:{server.getsockname()[1]}", pilots=["tcpin:127.0.0.1:0"],
                             stats_every_s=0)
        with ProxyThread(config) as proxy:
            server.settimeout(5)
            vehicle, _ = server.accept()
            pilot = socket.create_connection(("127.0.0.1", proxy.port("pilot0")), timeout=5)
            with vehicle, pilot:
                time.sleep(0.1)
                ups = [random_frame(rng, sender(2, 255, 190), (0, 1)) for _ in range(300)]
                downs = [random_frame(rng, sender(2, 1, 1), (0, 255)) for _ in range(300)]
                pilot.sendall(b"".join(ups))
                vehicle.sendall(b"".join(downs))
                for sock, want in ((vehicle, ups), (pilot, downs)):
                    parser, got = FrameParser(), []
                    while len(got) < len(want):
                        got += [f.raw for f in parser.feed(sock.recv(65536)) if isinstance(f, Frame)]
                    assert got == want


def test_tcp_client_link_connects_when_the_server_comes_up():
    port = free_tcp_port()
    config = ProxyConfig(vehicle=f"tcp:127.0.0.1:{port}", pilots=["udpin:127.0.0.1:0"], stats_every_s=0)
    with ProxyThread(config) as proxy:
        proxy.proxy.links["vehicle"].retry_s = 0.1
        time.sleep(0.3)  # a few refused connection attempts
        with socket.create_server(("127.0.0.1", port)) as server:
            server.settimeout(5)
            vehicle, _ = server.accept()
            with vehicle:
                mav = sender(2, 1, 1)
                heartbeat = mav.heartbeat_encode(2, 12, 0, 0, 0).pack(mav)
                vehicle.sendall(heartbeat)
                time.sleep(0.2)
                assert proxy.proxy.core.counters["vehicle"].frames_in == 1


def test_udp_server_peers_are_remembered_and_expire(udp_socket):
    import asyncio

    from copilot.links import UdpInLink

    async def scenario():
        link = UdpInLink(parse_connection_string("udpin:127.0.0.1:0"), lambda *a: None, peer_timeout=10.0)
        await link.open()
        a, b = udp_socket(), udp_socket()
        for s in (a, b):
            s.sendto(b"hi", ("127.0.0.1", link.address[1]))
        await asyncio.sleep(0.05)
        assert link.send(b"x") == 2 and a.recv(10) == b"x" and b.recv(10) == b"x"
        gone = link.expire(time.monotonic() + 11.0)
        link.close()
        return gone, link.send(b"y")

    gone, reached = asyncio.run(scenario())
    assert len(gone) == 2 and reached == 0


@pytest.mark.parametrize("bad", ["udp", "serial:/dev/ttyUSB0:57600", "udpin:host", "tcp:localhost:99999"])
def test_bad_connection_strings_are_clear_errors(bad):
    with pytest.raises(ConnectionStringError, match="connection string"):
        parse_connection_string(bad)
    assert parse_connection_string("udpin::14550").host == "0.0.0.0"
    assert str(parse_connection_string("udpin://127.0.0.1:14540")) == "udpin:127.0.0.1:14540"


def test_cli_proxy_forwards_and_closes_its_tlog_on_sigterm(tmp_path, udp_socket):
    pilot_port, vehicle_port = free_udp_port(), free_udp_port()
    tlog = tmp_path / "cli.tlog"
    process = subprocess.Popen(
        [sys.executable, "-m", "copilot.cli", "proxy", "--vehicle", f"udpin:127.0.0.1:{vehicle_port}",
         "--pilot", f"udpin:127.0.0.1:{pilot_port}", "--tlog", str(tlog), "--stats-every", "0.2", "--api", "127.0.0.1:0"],
        stderr=subprocess.PIPE, text=True,
    )
    try:
        vehicle, pilot, mav = udp_socket(0.2), udp_socket(0.2), sender(2, 1, 1)
        heartbeat = mav.heartbeat_encode(2, 12, 0, 0, 0).pack(mav)
        for _ in range(50):  # until the proxy is up and has learnt the pilot
            vehicle.sendto(heartbeat, ("127.0.0.1", vehicle_port))
            pilot.sendto(sender().heartbeat_encode(6, 8, 0, 0, 0).pack(sender()), ("127.0.0.1", pilot_port))
            try:
                if pilot.recv(300) == heartbeat:
                    break
            except TimeoutError:
                pass
        else:
            pytest.fail("no heartbeat through the proxy")
        time.sleep(0.5)
    finally:
        _, err = stop(process)
    assert process.returncode == 0, err
    assert "pilot0" in err and "frames" in err  # the periodic counters
    records = list(read_tlog(tlog))
    assert records and any(f.raw == heartbeat for _, f in records)
