"""The limits at the pilot-side edge: a capped peer table, no answer to junk, TCP budgets and a connection cap."""

import socket
import time

from mavlink_helpers import ProxyThread, sender

from copilot.mavlink.framing import Frame, FrameParser
from copilot.peers import Budget, PeerTable
from copilot.proxy import ProxyConfig


def test_the_peer_table_is_capped_and_evicts_the_peer_heard_from_longest_ago():
    table = PeerTable(max_peers=3)
    for k, peer in enumerate("abc"):
        table.admit(peer, 10, float(k))
    table.admit("a", 10, 3.0)  # "b" is now the one heard from longest ago
    table.admit("d", 10, 4.0)
    assert list(table.peers) == ["c", "a", "d"] and table.evicted == 1
    for k in range(1000):  # spoofed sources: memory stays bounded
        table.admit(("10.0.0.1", k), 10, 5.0)
    assert len(table.peers) == 3 and table.evicted == 1001


def test_a_stream_over_its_budget_waits_for_the_refill():
    table = PeerTable(Budget(rate=1000, burst=2000))
    assert table.throttle("a", 1500, 0.0) == 0.0
    assert table.throttle("a", 1500, 0.0) == 1.0  # 1000 bytes short at 1000 B/s
    assert table.throttle("b", 1500, 0.0) == 0.0  # another connection has its own bucket
    assert table.peers["a"].throttled == 1 and table.peers["b"].throttled == 0


def udp_socket() -> socket.socket:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(0.5)
    return sock


def frames(sock: socket.socket) -> list[Frame]:
    """Every frame that arrives until the socket has been quiet for its timeout."""
    parser, out = FrameParser(datagram=True), []
    try:
        while True:
            out += [f for f in parser.feed(sock.recv(65536)) if isinstance(f, Frame)]
    except TimeoutError:
        return out


def test_a_sender_of_nothing_but_junk_gets_no_telemetry_until_it_sends_a_valid_frame():
    vehicle, junk, pilot = udp_socket(), udp_socket(), udp_socket()
    config = ProxyConfig(vehicle=f"udpout:127.0.0.1:{vehicle.getsockname()[1]}", pilots=["udpin:127.0.0.1:0"],
                         stats_every_s=0)
    autopilot, gcs = sender(2, 1, 1), sender(2, 255, 190)
    with vehicle, junk, pilot, ProxyThread(config) as proxy:
        to_pilot, to_vehicle = ("127.0.0.1", proxy.port("pilot0")), ("127.0.0.1", proxy.port("vehicle"))
        link = proxy.proxy.links["pilot0"]
        pilot.sendto(gcs.heartbeat_encode(6, 8, 0, 0, 0).pack(gcs), to_pilot)
        for _ in range(20):
            junk.sendto(b"\xfd\x09junk, never a frame", to_pilot)
        time.sleep(0.2)
        telemetry = autopilot.attitude_encode(0, 0, 0, 0, 0, 0, 0).pack(autopilot)
        vehicle.sendto(telemetry, to_vehicle)
        assert [f.raw for f in frames(pilot)] == [telemetry] and frames(junk) == []
        assert set(link.peers) == {pilot.getsockname()}
        assert link.peer_table.peers[junk.getsockname()].datagrams == 20  # counted all the same
        junk.sendto(gcs.heartbeat_encode(6, 8, 0, 0, 0).pack(gcs), to_pilot)  # one valid frame: now answered
        time.sleep(0.2)
        vehicle.sendto(telemetry, to_vehicle)
        assert [f.raw for f in frames(junk)] == [telemetry]


def read_frames(sock: socket.socket, count: int) -> list[bytes]:
    parser, out = FrameParser(), []
    while len(out) < count:
        out += [f.raw for f in parser.feed(sock.recv(65536)) if isinstance(f, Frame)]
    return out


def test_tcp_pilots_have_a_budget_per_connection_and_a_cap_on_connections():
    with socket.create_server(("127.0.0.1", 0)) as server:
        config = ProxyConfig(vehicle=f"tcp:127.0.0.1:{server.getsockname()[1]}", pilots=["tcpin:127.0.0.1:0"],
                             stats_every_s=0, peer_rate=20_000, peer_burst=20_000, max_tcp_connections=2)
        with ProxyThread(config) as proxy:
            server.settimeout(5)
            vehicle, _ = server.accept()
            address = ("127.0.0.1", proxy.port("pilot0"))
            flooder, pilot = (socket.create_connection(address, timeout=5) for _ in range(2))
            with vehicle, flooder, pilot:
                time.sleep(0.2)
                third = socket.create_connection(address, timeout=5)
                with third:
                    assert third.recv(10) == b""  # refused: closed at once
                link = proxy.proxy.links["pilot0"]
                assert link.refused_connections == 1
                flooder.setblocking(False)
                try:  # ~200 KB of junk, ten times the burst: the proxy reads on at the rate only
                    for _ in range(100):
                        flooder.send(bytes(2000))
                except BlockingIOError:
                    pass
                mav = sender(2, 255, 190)
                frames_sent = [mav.heartbeat_encode(6, 8, 0, k, 0).pack(mav) for k in range(5)]
                start = time.monotonic()
                pilot.sendall(b"".join(frames_sent))
                assert read_frames(vehicle, 5) == frames_sent  # the other connection's frames flow
                assert time.monotonic() - start < 1.0
                stats = link.peer_table.peers[flooder.getsockname()]
                assert stats.throttled >= 1 and stats.bytes < 100 * 2000
