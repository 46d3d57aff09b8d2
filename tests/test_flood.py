"""Floods: per-peer budgets and counters (sans-IO, then real sockets), receive buffers, /health and /metrics."""

import logging
from pathlib import Path
import socket
import time

import pytest
from mavlink_helpers import ProxyThread, sender

from copilot.links import UdpInLink, parse_connection_string
from copilot.mavlink.framing import Frame, FrameParser
from copilot.peers import DATAGRAM_COST, JUNK_FACTOR, Budget, PeerTable, peer_stats
from copilot.proxy import ProxyConfig
from copilot.rotations import quaternion_from_euler


def test_budget_admits_a_burst_then_the_rate_and_counts_the_rest():
    table = PeerTable(Budget(rate=10 * (100 + DATAGRAM_COST), burst=5 * (100 + DATAGRAM_COST)))
    admitted = [table.admit("a", 100, 0.0) for _ in range(8)]
    assert admitted == [True] * 5 + [False] * 3
    assert [table.admit("a", 100, 0.5) for _ in range(6)] == [True] * 5 + [False]  # 0.5 s refilled 5
    assert table.admit("b", 100, 0.5)  # another peer has its own bucket
    assert not table.admit("b", 0, 0.5)  # an empty datagram is dropped whatever the budget
    assert table.admit("a", 100, 2.0)
    a, b = table.peers["a"], table.peers["b"]
    assert (a.datagrams, a.bytes, a.dropped, a.empty) == (15, 1500, 4, 0) and (b.empty, b.dropped) == (1, 0)
    assert a.as_dict(2.0)["rate"] == pytest.approx(14 / 2.0) and a.as_dict(10.0)["rate"] == 0.0
    table.expire(12.5, 10.0)  # "a" was heard at 2.0, "b" at 0.5; a dropped datagram counts as heard
    assert table.peers == {}
    assert not table.admit("b", 0, 20.0) and table.admit("a", 100, 20.0)
    table.expire(25.0, 10.0)
    assert set(table.peers) == {"a", "b"}


def test_junk_spends_the_budget_junk_factor_times_faster():
    cost = 100 + DATAGRAM_COST
    table = PeerTable(Budget(rate=cost, burst=2 * JUNK_FACTOR * cost))
    assert table.admit("a", 100, 0.0)
    table.penalise("a", 100)  # it held no frame: JUNK_FACTOR datagrams' worth charged in all
    assert [table.admit("a", 100, 0.0) for _ in range(JUNK_FACTOR + 1)] == [True] * JUNK_FACTOR + [False]
    table.penalise("a", 100)  # into debt: JUNK_FACTOR - 1 seconds of the rate to pay back
    assert not table.admit("a", 100, JUNK_FACTOR - 1.5) and table.admit("a", 100, JUNK_FACTOR + 0.5)


def test_without_a_budget_only_empty_datagrams_are_dropped():
    table = PeerTable()
    assert all(table.admit("a", 300, 0.0) for _ in range(10_000)) and not table.admit("a", 0, 0.0)


@pytest.fixture
def udp():
    """Factory of bound UDP sockets on 127.0.0.1, all closed after the test."""
    made = []

    def make() -> socket.socket:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        made.append(sock)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        sock.bind(("127.0.0.1", 0))
        sock.settimeout(2.0)
        return sock

    yield make
    for sock in made:
        sock.close()


def wait_for(condition, seconds=10.0) -> None:
    deadline = time.monotonic() + seconds
    while not condition():
        assert time.monotonic() < deadline, "timed out waiting"
        time.sleep(0.01)


def test_a_flooding_peer_is_dropped_and_counted_while_another_peers_frames_flow(udp):
    vehicle, flooder, pilot = udp(), udp(), udp()
    config = ProxyConfig(vehicle=f"udpout:127.0.0.1:{vehicle.getsockname()[1]}", pilots=["udpin:127.0.0.1:0"],
                         stats_every_s=0, peer_rate=2_000, peer_burst=20_000)
    flood_mav, pilot_mav = sender(2, 250, 1), sender(2, 255, 190)
    flood = [flood_mav.heartbeat_encode(6, 8, 0, 0, 0).pack(flood_mav) for _ in range(3000)]
    commands = [pilot_mav.set_attitude_target_encode(k, 1, 1, 0, quaternion_from_euler(0.1, 0, 0), 0, 0, 0, 0.5)
                .pack(pilot_mav) for k in range(50)]
    with ProxyThread(config) as proxy:
        to, table = ("127.0.0.1", proxy.port("pilot0")), proxy.proxy.links["pilot0"].peer_table
        for k, command in enumerate(commands):
            for frame in flood[60 * k : 60 * (k + 1)]:
                flooder.sendto(frame, to)
            flooder.sendto(b"", to)
            pilot.sendto(command, to)
            # each round read before the next: a kernel capped at 208 KiB (~500 datagrams) loses nothing
            wait_for(lambda k=k: sum(s.datagrams for s in table.peers.values()) == 62 * (k + 1))
        got, parser = [], FrameParser(datagram=True)
        while len([raw for raw in got if raw in commands]) < len(commands):
            got += [f.raw for f in parser.feed(vehicle.recv(65536)) if isinstance(f, Frame)]
        flooding, flying = table.peers[flooder.getsockname()], table.peers[pilot.getsockname()]
        peers = peer_stats(proxy.proxy.links, time.monotonic())["pilot0"]
    assert [raw for raw in got if raw in commands] == commands  # every command, in order
    heartbeats = sum(raw in flood for raw in got)
    assert flooding.dropped > 0 and heartbeats == 3000 - flooding.dropped and flooding.empty == 50
    assert flooding.dropped > 2000  # beyond the burst (~235 heartbeats) only the refill (~24/s) went through
    assert (flying.dropped, flying.empty, flying.datagrams) == (0, 0, 50)
    assert peers["%s:%d" % pilot.getsockname()]["datagrams"] == 50
    assert proxy.proxy.links["vehicle"].peer_table.peers == {}  # the vehicle answered nothing


def test_receive_buffer_is_what_the_kernel_granted_and_a_cap_is_a_warning_naming_the_sysctl(caplog):
    import asyncio

    rmem_max = int(Path("/proc/sys/net/core/rmem_max").read_text())

    async def opened(asked):
        link = UdpInLink(parse_connection_string("udpin:127.0.0.1:0"), lambda *a: None, receive_buffer=asked)
        await link.open()
        link.close()
        return link.receive_buffer

    with caplog.at_level(logging.WARNING, logger="copilot.links"):
        assert asyncio.run(opened(65536)) == 65536 and not caplog.records
        assert asyncio.run(opened(4 * rmem_max)) == rmem_max
    (record,) = caplog.records
    assert "net.core.rmem_max" in record.getMessage() and f"sysctl -w net.core.rmem_max={4 * rmem_max}" in record.getMessage()


def test_health_and_metrics_show_buffers_and_per_peer_counters(udp):
    from copilot.api import CopilotState
    from copilot.skills.decision import DecisionConfig, DecisionCore

    vehicle, pilot = udp(), udp()
    config = ProxyConfig(vehicle=f"udpout:127.0.0.1:{vehicle.getsockname()[1]}", pilots=["udpin:127.0.0.1:0"],
                         stats_every_s=0, peer_rate=1_000, peer_burst=1_000)
    mav = sender()
    with ProxyThread(config) as proxy:
        for _ in range(20):
            pilot.sendto(mav.heartbeat_encode(6, 8, 0, 0, 0).pack(mav), ("127.0.0.1", proxy.port("pilot0")))
        wait_for(lambda: sum(s.datagrams for s in proxy.proxy.links["pilot0"].peer_table.peers.values()) == 20)
        state = CopilotState(DecisionCore(None, DecisionConfig(mode="nsc")), proxy.proxy)
        health, metrics = state.health(), state.metrics()
    peer = "%s:%d" % pilot.getsockname()
    link = health["links"]["pilot0"]
    assert link["receive_buffer"] > 0 and link["peers"][peer]["datagrams"] == 20
    dropped = link["peers"][peer]["dropped"]
    assert 0 < dropped < 20  # 1000 B of burst: a few 21-byte heartbeats (+64 each) get through
    assert f'copilot_peer_datagrams_total{{link="pilot0",peer="{peer}"}} 20' in metrics
    assert f'copilot_peer_dropped_datagrams_total{{link="pilot0",peer="{peer}"}} {dropped}' in metrics
    assert 'copilot_receive_buffer_bytes{link="pilot0"}' in metrics and "copilot_peer_datagrams_per_second{" in metrics
