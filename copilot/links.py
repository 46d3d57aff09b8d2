"""Thin asyncio transports for pymavlink-style connection strings.

    udpin:HOST:PORT   listen for datagrams; reply to every peer heard from recently
    udpout:HOST:PORT  send datagrams to HOST:PORT (and hear its replies)
    tcpin:HOST:PORT   accept TCP clients; send to all of them
    tcp:HOST:PORT     connect to a TCP server, reconnecting when it goes away

(``udp:`` is pymavlink's alias of ``udpin:``; MAVSDK's ``udpin://HOST:PORT`` spelling is
accepted too.) A link only moves bytes: whatever arrives goes to ``on_receive(link, data,
peer)``, and ``send(data)`` is the one place bytes leave. The MAVLink logic lives in
``copilot.mavlink``; a send that fails is reported as 0 peers reached, never raised.
A link counts what each peer sends and, given a ``Budget``, holds a flooding peer back
(``copilot.peers``): a UDP link drops its datagrams before they are parsed, a TCP link reads
its connection no further until the budget refills. A UDP socket asks the kernel for a receive
buffer that holds a burst, and warns, naming the sysctl, when the kernel grants less.

A ``udpin`` link answers a sender only once it has sent something usable: ``on_receive`` may
return ``False`` (the datagram held no valid frame), and a stranger whose datagram was refused
so is not made a peer, nor is a peer's silence timer reset by it. It answers at most
``MAX_PEERS`` peers, evicting the one heard from longest ago (counted). A ``tcpin`` link
serves at most ``max_connections`` clients at once and refuses (closes, counts) the rest.
``until_signalled`` runs a service (sim, proxy, demo) until SIGINT/SIGTERM, so links close.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import signal
import socket
import sys
import time
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass

from copilot.mavlink.errors import ConnectionStringError
from copilot.peers import MAX_PEERS, Budget, PeerTable

__all__ = ["PX4_SITL_PEERS", "UDP_RECEIVE_BUFFER", "MAX_TCP_CONNECTIONS", "Endpoint", "parse_connection_string",
           "open_link", "Link", "until_signalled"]

log = logging.getLogger(__name__)

# Where PX4 SITL sends: QGroundControl listens on UDP 14550, MAVSDK apps on UDP 14540.
PX4_SITL_PEERS = ("udpout:127.0.0.1:14550", "udpout:127.0.0.1:14540")

_KINDS = {"udpin": "udpin", "udp": "udpin", "udpout": "udpout", "tcpin": "tcpin", "tcp": "tcp"}
_MAX_TCP_BUFFER = 1 << 20  # bytes queued for a slow TCP client before its frames are dropped
# Datagrams read per loop wake-up before the other links and the tick get a turn: a wake-up
# costs about one datagram's processing, so larger batches save little, while each batch
# (~1 ms of frames, ~0.1 ms of dropped junk) is what a frame on another link may wait.
_READ_BATCH = 64
# Bytes of receive buffer asked per UDP socket. Linux charges ~830 B of buffer per small
# datagram (its bookkeeping, not the 50 payload bytes) against twice the size asked, so 4 MiB
# holds ~10,000 datagrams: a burst of that many is read, not dropped, however slowly the loop
# gets to it. net.core.rmem_max caps it (208 KiB by default: ~500 datagrams).
UDP_RECEIVE_BUFFER = 1 << 22
MAX_TCP_CONNECTIONS = 16  # clients a tcpin link serves at once: ground stations and apps, with room to spare


@dataclass(frozen=True)
class Endpoint:
    kind: str  # "udpin", "udpout", "tcpin" or "tcp"
    host: str
    port: int

    def __str__(self) -> str:
        return f"{self.kind}:{self.host}:{self.port}"


def parse_connection_string(url: str) -> Endpoint:
    """``"udpin:0.0.0.0:14550"`` -> ``Endpoint``; raises ``ConnectionStringError``."""
    kind, sep, rest = url.partition(":")
    rest = rest.removeprefix("//")
    host, sep2, port = rest.rpartition(":")
    if not sep or kind not in _KINDS or not sep2 or not port.isdigit() or int(port) > 65535:
        raise ConnectionStringError(
            f"{url!r} is not a connection string: use udpin:HOST:PORT, udpout:HOST:PORT, tcpin:HOST:PORT or tcp:HOST:PORT"
        )
    kind = _KINDS[kind]
    if not host:
        host = "0.0.0.0" if kind in ("udpin", "tcpin") else "127.0.0.1"
    return Endpoint(kind, host, int(port))


OnReceive = Callable[["Link", bytes, object], "bool | None"]  # False: nothing usable in it


class Link:
    """One endpoint's transport. ``stream`` says whether ``peer`` chunks form a byte stream."""

    stream = False
    peer_table: PeerTable | None = None  # per-peer counters and budgets

    def __init__(self, endpoint: Endpoint, on_receive: OnReceive, name: str | None = None):
        self.endpoint = endpoint
        self.name = name or str(endpoint)
        self._on_receive = on_receive
        self.on_peer_gone: Callable[[Link, object], None] | None = None  # a stream peer closed

    async def open(self) -> None:
        raise NotImplementedError

    def send(self, data: bytes) -> int:
        """Send to every current peer; returns how many it reached."""
        raise NotImplementedError

    def expire(self, now: float) -> list:
        """Forget peers silent for too long; returns them."""
        return []

    @property
    def address(self) -> tuple[str, int]:
        """The local (host, port) actually bound, useful with port 0."""
        raise NotImplementedError

    def close(self) -> None:
        raise NotImplementedError


class _UdpLink(Link):
    """A non-blocking UDP socket on the event loop's reader callbacks.

    asyncio's datagram transport wakes the loop once per datagram; at tens of thousands of
    frames/s that wake-up is most of the cost, so the reader here drains every datagram
    already queued (up to ``_READ_BATCH``) per wake-up, and sends straight on the socket.
    """

    _sock: socket.socket | None = None
    receive_buffer = 0  # bytes of receive buffer the kernel granted

    def __init__(self, endpoint: Endpoint, on_receive: OnReceive, name: str | None = None, *,
                 receive_buffer: int = UDP_RECEIVE_BUFFER, peer_budget: Budget | None = None):
        super().__init__(endpoint, on_receive, name)
        self.receive_buffer_asked = receive_buffer
        self.peer_table = PeerTable(peer_budget)

    def _open_socket(self) -> socket.socket:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.setblocking(False)
        asked = self.receive_buffer_asked
        with contextlib.suppress(OSError):
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, asked)
        granted = sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
        self.receive_buffer = granted // 2 if sys.platform == "linux" else granted  # Linux reports it doubled
        if self.receive_buffer < asked:
            log.warning(
                "%s: the kernel granted a %d KiB receive buffer of the %d KiB asked, so a burst of more than "
                "~%d datagrams is lost; raise the cap: sysctl -w net.core.rmem_max=%d",
                self.name, self.receive_buffer >> 10, asked >> 10, self.receive_buffer // 415, asked,
            )
        return sock

    def _start_reading(self, sock: socket.socket) -> None:
        self._sock = sock
        self._loop = asyncio.get_running_loop()
        self._loop.add_reader(sock.fileno(), self._read_ready)

    def _read_ready(self) -> None:
        recvfrom, admit, now = self._sock.recvfrom, self.peer_table.admit, time.monotonic()
        for _ in range(_READ_BATCH):
            try:
                data, addr = recvfrom(65536)
            except (BlockingIOError, InterruptedError):
                return
            except OSError as exc:  # ICMP port unreachable before the other side listens
                log.debug("%s: %s", self.name, exc)
                return
            if admit(addr, len(data), now):
                self._received(data, addr, now)

    @property
    def address(self) -> tuple[str, int]:
        return self._sock.getsockname()[:2]

    def close(self) -> None:
        if self._sock is not None and self._sock.fileno() >= 0:
            self._loop.remove_reader(self._sock.fileno())
            self._sock.close()


class UdpInLink(_UdpLink):
    """A UDP server: every address that sent something in the last ``peer_timeout`` s is a peer."""

    def __init__(self, endpoint: Endpoint, on_receive: OnReceive, name: str | None = None, peer_timeout: float = 10.0,
                 **options):
        super().__init__(endpoint, on_receive, name, **options)
        self.peer_timeout = peer_timeout
        self.peers: OrderedDict[tuple, float] = OrderedDict()  # address -> its last usable datagram, oldest first
        self.evicted = 0  # peers pushed out by newer ones (MAX_PEERS)

    async def open(self) -> None:
        sock = self._open_socket()
        sock.bind((self.endpoint.host, self.endpoint.port))
        self._start_reading(sock)

    def _received(self, data: bytes, addr, now: float) -> None:
        peers, seen = self.peers, self.peers.get(addr)
        peers[addr] = now  # a peer while its datagram is handled, so replies to it reach it
        peers.move_to_end(addr)
        if self._on_receive(self, data, addr) is False:  # nothing usable: no reason to answer it
            if seen is None:
                del peers[addr]
            else:
                peers[addr] = seen
            return
        if seen is None:
            log.info("%s: new peer %s:%s", self.name, *addr[:2])
            if len(peers) > MAX_PEERS:
                peers.popitem(last=False)
                self.evicted += 1

    def send(self, data: bytes) -> int:
        reached = 0
        for addr in self.peers:
            try:
                self._sock.sendto(data, addr)
                reached += 1
            except OSError as exc:  # a full send buffer or an unreachable peer: a counted drop
                log.debug("%s: %s", self.name, exc)
        return reached

    def expire(self, now: float) -> list:
        gone = [addr for addr, seen in self.peers.items() if now - seen > self.peer_timeout]
        for addr in gone:  # not popped oldest-first: a refused datagram leaves a peer's order, not its time
            del self.peers[addr]
            log.info("%s: peer %s:%s silent for %.0f s, forgotten", self.name, *addr[:2], self.peer_timeout)
        self.peer_table.expire(now, self.peer_timeout)  # dropped datagrams keep a flooder's bucket empty
        return gone


class UdpOutLink(_UdpLink):
    """A UDP client connected to one remote address (it hears only that address's replies)."""

    async def open(self) -> None:
        sock = self._open_socket()
        sock.connect((self.endpoint.host, self.endpoint.port))
        self._start_reading(sock)

    def _received(self, data: bytes, addr, now: float) -> None:
        self._on_receive(self, data, addr)

    def send(self, data: bytes) -> int:
        try:
            self._sock.send(data)
        except OSError as exc:
            log.debug("%s: %s", self.name, exc)
            return 0
        return 1


class _TcpLink(Link):
    """Each connection is a peer, named by its remote (host, port), with its own budget."""

    stream = True

    def __init__(self, endpoint: Endpoint, on_receive: OnReceive, name: str | None = None, *,
                 peer_budget: Budget | None = None):
        super().__init__(endpoint, on_receive, name)
        self._writers: dict[tuple, asyncio.StreamWriter] = {}
        self._tasks: set[asyncio.Task] = set()
        self.peer_table = PeerTable(peer_budget)

    async def _pump(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        peer = tuple(writer.get_extra_info("peername")[:2])
        self._writers[peer] = writer
        log.info("%s: connected %s:%s", self.name, *peer)
        try:
            while data := await reader.read(65536):
                if (wait := self.peer_table.throttle(peer, len(data), time.monotonic())) > 0:
                    await asyncio.sleep(wait)  # over budget: the kernel holds the sender back meanwhile
                self._on_receive(self, data, peer)
        except ConnectionError:
            pass
        finally:
            del self._writers[peer]
            self.peer_table.forget(peer)
            writer.close()
            if self.on_peer_gone is not None:
                self.on_peer_gone(self, peer)
            log.info("%s: disconnected %s", self.name, writer.get_extra_info("peername"))

    def send(self, data: bytes) -> int:
        reached = 0
        for writer in self._writers.values():
            if writer.transport.get_write_buffer_size() < _MAX_TCP_BUFFER and not writer.is_closing():
                writer.write(data)
                reached += 1
        return reached

    def close(self) -> None:
        for task in self._tasks:
            task.cancel()
        for writer in self._writers.values():
            writer.close()


class TcpInLink(_TcpLink):
    """A TCP server; every connected client is a peer, up to ``max_connections`` at once."""

    _server: asyncio.Server | None = None

    def __init__(self, endpoint: Endpoint, on_receive: OnReceive, name: str | None = None, *,
                 max_connections: int = MAX_TCP_CONNECTIONS, **options):
        super().__init__(endpoint, on_receive, name, **options)
        self.max_connections = max_connections
        self.refused_connections = 0

    async def open(self) -> None:
        self._server = await asyncio.start_server(self._serve, self.endpoint.host, self.endpoint.port)

    async def _serve(self, reader, writer) -> None:
        if len(self._writers) >= self.max_connections:
            self.refused_connections += 1
            log.warning("%s: refused %s:%s, already serving %d clients", self.name,
                        *writer.get_extra_info("peername")[:2], self.max_connections)
            writer.close()
            return
        task = asyncio.current_task()
        self._tasks.add(task)
        try:
            await self._pump(reader, writer)
        finally:
            self._tasks.discard(task)

    @property
    def address(self) -> tuple[str, int]:
        return self._server.sockets[0].getsockname()[:2]

    def close(self) -> None:
        if self._server is not None:
            self._server.close()
        super().close()


class TcpLink(_TcpLink):
    """A TCP client that keeps reconnecting (every ``retry_s``) while the server is away."""

    def __init__(self, endpoint: Endpoint, on_receive: OnReceive, name: str | None = None, retry_s: float = 1.0,
                 **options):
        super().__init__(endpoint, on_receive, name, **options)
        self.retry_s = retry_s

    async def open(self) -> None:
        self._tasks.add(asyncio.create_task(self._connect_forever()))

    async def _connect_forever(self) -> None:
        while True:
            try:
                reader, writer = await asyncio.open_connection(self.endpoint.host, self.endpoint.port)
            except OSError as exc:
                log.debug("%s: %s; retrying in %.1f s", self.name, exc, self.retry_s)
            else:
                await self._pump(reader, writer)
            await asyncio.sleep(self.retry_s)

    @property
    def address(self) -> tuple[str, int]:
        writer = next(iter(self._writers.values()), None)
        return writer.get_extra_info("sockname")[:2] if writer else ("", 0)


_LINKS = {"udpin": UdpInLink, "udpout": UdpOutLink, "tcpin": TcpInLink, "tcp": TcpLink}


async def open_link(url: str, on_receive: OnReceive, name: str | None = None, *,
                    receive_buffer: int = UDP_RECEIVE_BUFFER, peer_budget: Budget | None = None,
                    max_connections: int = MAX_TCP_CONNECTIONS) -> Link:
    """Parse ``url`` and open its transport (binding, listening or connecting).

    ``peer_budget`` applies to every link; ``receive_buffer`` (bytes asked of the kernel) to UDP
    links, ``max_connections`` to a TCP server.
    """
    endpoint = parse_connection_string(url)
    options: dict = {"peer_budget": peer_budget}
    if endpoint.kind.startswith("udp"):
        options["receive_buffer"] = receive_buffer
    elif endpoint.kind == "tcpin":
        options["max_connections"] = max_connections
    link = _LINKS[endpoint.kind](endpoint, on_receive, name, **options)
    await link.open()
    return link


async def until_signalled(coro) -> None:
    """Await ``coro`` until it ends or SIGINT/SIGTERM cancels it (so services close their sockets and files cleanly)."""
    task = asyncio.ensure_future(coro)
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, task.cancel)
    with contextlib.suppress(asyncio.CancelledError):
        await task
    log.info("stopped")
