"""The asyncio runner of a simulated vehicle: sockets and a clock around ``sim.vehicle``.

Links are pymavlink-style connection strings:

* ``udpin:HOST:PORT``  listen; telemetry goes to every peer heard from (port 0 picks one)
* ``udpout:HOST:PORT`` send to a listener there (how PX4 SITL reaches QGC on 14550 and
  MAVSDK on 14540); replies come back to the same socket
* ``tcpin:HOST:PORT``  listen for TCP clients; each client is a link of its own

Every frame the vehicle emits goes out on every link; on UDP a tick's frames share datagrams
(up to 1472 bytes), as PX4's do. The clock is the vehicle's simulated time: real time times
``speed`` by default (50 Hz ticks, so ``speed=10`` flies ten seconds a second). With ``lockstep`` the pilot drives it instead: each
SET_ATTITUDE_TARGET advances exactly one 20 ms tick (``design.md``: one tick = one
pilot command), which makes scripted flights fast and deterministic; when no setpoint
has come for ``LOCKSTEP_IDLE`` wall seconds the clock runs free again, so heartbeats,
commands and the offboard failsafe carry on while the pilot is away.
"""

from __future__ import annotations

import asyncio
import logging
import signal
import time
from collections.abc import Callable, Hashable, Sequence
from dataclasses import dataclass

from sim.dynamics import DT, MultirotorParams
from sim.vehicle import ArmingChanged, CommandRejected, Home, InputDropped, ModeChanged, PeerSeen, Vehicle

__all__ = ["DEFAULT_LINKS", "LinkAddress", "VehicleEndpoint", "parse_link", "run_vehicle", "serve"]

log = logging.getLogger("sim.endpoint")

DEFAULT_LINKS = ("udpout:127.0.0.1:14550", "udpout:127.0.0.1:14540")  # QGC and MAVSDK, as PX4 SITL
LOCKSTEP_IDLE = 0.5  # s of wall time without a setpoint before a lockstep clock runs free
DROP_REPORT_INTERVAL = 10.0  # s of wall time between summaries of refused input
MAX_TCP_BUFFER = 1 << 20  # bytes queued for a slow TCP client before its frames are dropped
MAX_DATAGRAM = 1472  # bytes, an Ethernet MTU less the IP and UDP headers

OnData = Callable[[Hashable, bytes], None]


@dataclass(frozen=True)
class LinkAddress:
    kind: str  # udpin, udpout or tcpin
    host: str
    port: int

    def __str__(self) -> str:
        return f"{self.kind}:{self.host}:{self.port}"


def parse_link(url: str) -> LinkAddress:
    """``udpin:127.0.0.1:14560`` -> LinkAddress; a clear ValueError for anything else."""
    kind, _, rest = url.partition(":")
    host, _, port = rest.rpartition(":")
    if kind not in ("udpin", "udpout", "tcpin") or not host or not port.isdigit() or int(port) > 65535:
        raise ValueError(f"bad link {url!r}: expected udpin:HOST:PORT, udpout:HOST:PORT or tcpin:HOST:PORT")
    return LinkAddress(kind, host, int(port))


def _packed(frames: list[bytes], limit: int = MAX_DATAGRAM):
    """Frames joined into datagrams of at most ``limit`` bytes, as PX4 sends them (a tick's
    telemetry in one datagram: MAVLink parsers read several frames from one)."""
    chunk, size = [], 0
    for frame in frames:
        if chunk and size + len(frame) > limit:
            yield b"".join(chunk)
            chunk, size = [], 0
        chunk.append(frame)
        size += len(frame)
    if chunk:
        yield b"".join(chunk)


class _Datagrams(asyncio.DatagramProtocol):
    """A UDP link: ``udpin`` answers every peer it heard, ``udpout`` its one destination."""

    def __init__(self, index: int, address: LinkAddress, on_data: OnData):
        self.index, self.address, self.on_data = index, address, on_data
        self.peers: set[tuple] = set()
        self.transport: asyncio.DatagramTransport | None = None

    def connection_made(self, transport) -> None:
        self.transport = transport

    def datagram_received(self, data: bytes, addr) -> None:
        if self.address.kind == "udpin" and addr not in self.peers:
            self.peers.add(addr)
            log.info("%s: new peer %s:%d", self.address, *addr[:2])
        self.on_data((self.index, addr), data)

    def error_received(self, exc: Exception) -> None:
        # udpout before anyone listens: ICMP port unreachable. Expected, not fatal.
        log.debug("%s: %s", self.address, exc)

    def send(self, frames: list[bytes]) -> None:
        if self.transport is None or self.transport.is_closing():
            return
        targets = self.peers if self.address.kind == "udpin" else (None,)
        for datagram in _packed(frames):
            for addr in targets:
                self.transport.sendto(datagram, addr)

    def close(self) -> None:
        if self.transport is not None:
            self.transport.close()


class _TcpServer:
    """A ``tcpin`` link: every connected client gets all frames and is its own parser link."""

    def __init__(self, index: int, address: LinkAddress, on_data: OnData, on_close: Callable[[Hashable], None]):
        self.index, self.address, self.on_data, self.on_close = index, address, on_data, on_close
        self.clients: dict[Hashable, asyncio.StreamWriter] = {}
        self.server: asyncio.Server | None = None

    async def _client(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        peer = writer.get_extra_info("peername")
        key = (self.index, peer)
        self.clients[key] = writer
        log.info("%s: client %s:%d connected", self.address, *peer[:2])
        try:
            while data := await reader.read(4096):
                self.on_data(key, data)
        except ConnectionError:
            pass
        finally:
            del self.clients[key]
            self.on_close(key)
            writer.close()
            log.info("%s: client %s:%d gone", self.address, *peer[:2])

    def send(self, frames: list[bytes]) -> None:
        data = b"".join(frames)
        for writer in self.clients.values():
            if writer.transport.get_write_buffer_size() < MAX_TCP_BUFFER:
                writer.write(data)

    def close(self) -> None:
        if self.server is not None:
            self.server.close()
        for writer in self.clients.values():
            writer.close()


class VehicleEndpoint:
    """A ``Vehicle`` on real links with a real (or lockstep) clock; ``run()`` until cancelled."""

    def __init__(self, vehicle: Vehicle, links: Sequence[str], *, speed: float = 1.0, lockstep: bool = False):
        if not speed > 0:
            raise ValueError(f"speed must be > 0, got {speed}")
        if not links:
            raise ValueError("a vehicle needs at least one link")
        self.vehicle, self.speed, self.lockstep = vehicle, speed, lockstep
        self.addresses = [parse_link(url) for url in links]  # bound ports filled in by open()
        self._links: list[_Datagrams | _TcpServer] = []
        self._sim_time = 0.0
        self._wall = time.monotonic()
        self._last_setpoint_wall = -float("inf")
        self._reported_drops = 0

    async def open(self) -> list[LinkAddress]:
        """Bind and connect every link; returns their addresses with the ports actually bound."""
        for index, address in enumerate(self.addresses):
            try:
                await self._open(index, address)
            except OSError as error:
                raise OSError(error.errno, f"cannot open {address}: {error.strerror}") from None
        return self.addresses

    async def _open(self, index: int, address: LinkAddress) -> None:
        """Open one link; the address of a listening one gets the port actually bound."""
        if address.kind == "tcpin":
            link = _TcpServer(index, address, self._on_data, self.vehicle.close_link)
            link.server = await asyncio.start_server(link._client, address.host, address.port)
            sockname = link.server.sockets[0].getsockname()
        else:
            where = {"local_addr" if address.kind == "udpin" else "remote_addr": (address.host, address.port)}
            transport, link = await asyncio.get_running_loop().create_datagram_endpoint(
                lambda: _Datagrams(index, address, self._on_data), **where
            )
            sockname = transport.get_extra_info("sockname")
        if address.kind != "udpout":
            address = self.addresses[index] = LinkAddress(address.kind, address.host, sockname[1])
        link.address = address
        self._links.append(link)
        verb = "sending to" if address.kind == "udpout" else "listening on"
        log.info("vehicle %d/%d %s %s", self.vehicle.system_id, self.vehicle.component_id, verb, address)

    async def run(self) -> None:
        """Tick the vehicle on the clock and ship its frames until cancelled; closes the links."""
        try:
            if not self._links:
                await self.open()
            mode = "lockstep (one tick per setpoint)" if self.lockstep else "real time"
            log.info("clock: %s, speed x%g, %d Hz ticks", mode, self.speed, round(1 / DT))
            self._wall = time.monotonic()
            last_report = self._wall
            while True:
                self._advance_wall_clock()
                self.vehicle.advance(self._sim_time)
                self._flush()
                if self._wall - last_report > DROP_REPORT_INTERVAL:
                    self._report_drops()
                    last_report = self._wall
                next_tick = (self.vehicle.time + DT - self._sim_time) / self.speed
                await asyncio.sleep(DT if self._pilot_driven() else max(next_tick, 0.001))
        finally:
            for link in self._links:
                link.close()
            self._report_drops()

    def _pilot_driven(self) -> bool:
        return self.lockstep and time.monotonic() - self._last_setpoint_wall < LOCKSTEP_IDLE

    def _advance_wall_clock(self) -> None:
        now = time.monotonic()
        if not self._pilot_driven():
            self._sim_time += (now - self._wall) * self.speed
        self._wall = now

    def _on_data(self, link: Hashable, data: bytes) -> None:
        self._advance_wall_clock()
        before = self.vehicle.setpoints_accepted
        self.vehicle.receive(data, self._sim_time, link)
        if self.lockstep and (setpoints := self.vehicle.setpoints_accepted - before):
            self._last_setpoint_wall = self._wall
            self._sim_time += setpoints * DT
            self.vehicle.advance(self._sim_time)
        self._flush()

    def _flush(self) -> None:
        frames = self.vehicle.frames_to_send()
        if frames:
            for link in self._links:
                link.send(frames)
        for event in self.vehicle.events_to_handle():
            if isinstance(event, InputDropped):
                log.debug("dropped input: %s", event.reason)
            elif isinstance(event, CommandRejected):
                log.warning("command %d rejected (result %d): %s", event.command, event.result, event.reason)
            elif isinstance(event, PeerSeen):
                log.info("heartbeat from %d/%d", event.system, event.component)
            elif isinstance(event, ModeChanged):
                log.log(logging.WARNING if "failsafe" in event.reason else logging.INFO,
                        "mode %s (%s)", event.mode.name, event.reason)
            elif isinstance(event, ArmingChanged):
                log.info("%s (%s)", "armed" if event.armed else "disarmed", event.reason)

    def _report_drops(self) -> None:
        refused = self.vehicle.counters
        if refused.total() > self._reported_drops:
            log.warning("refused input so far: %s", dict(refused))
            self._reported_drops = refused.total()


async def run_vehicle(
    links: Sequence[str],
    *,
    speed: float = 1.0,
    system_id: int = 1,
    params: MultirotorParams = MultirotorParams(),
    home: Home = Home(),
    lockstep: bool = False,
) -> None:
    """Run one simulated PX4 vehicle on ``links`` until cancelled (for ``copilot demo`` in-process)."""
    vehicle = Vehicle(params, system_id=system_id, home=home)
    await VehicleEndpoint(vehicle, links, speed=speed, lockstep=lockstep).run()


def serve(links: Sequence[str], **options) -> None:
    """Blocking ``run_vehicle`` that stops cleanly on SIGINT or SIGTERM (the ``copilot sim`` process)."""

    async def main() -> None:
        task = asyncio.current_task()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, task.cancel)
        try:
            await run_vehicle(links, **options)
        except asyncio.CancelledError:
            log.info("stopped")

    try:
        asyncio.run(main())
    except OSError as error:  # a port in use, an address not ours
        log.error("%s", error.strerror)
        raise SystemExit(1) from None
