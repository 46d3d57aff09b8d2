"""The asyncio runner of a simulated vehicle: sockets and a clock around ``sim.vehicle``.

Links are pymavlink-style connection strings, opened by the project's one transport
layer, ``copilot.links`` (``udpin:``, ``udpout:``, ``tcpin:``, ``tcp:``): ``udpin`` answers
every peer heard recently, ``udpout`` sends to a listener (how PX4 SITL reaches QGC on
14550 and MAVSDK on 14540), and each TCP client is a parser link of its own.

Every frame the vehicle emits goes out on every link; on UDP a tick's frames share datagrams
(up to 1472 bytes), as PX4's do. The clock is the vehicle's simulated time: real time times
``speed`` by default (50 Hz ticks, so ``speed=10`` flies ten seconds a second). With ``lockstep`` the pilot drives it instead: each
SET_ATTITUDE_TARGET (or, in a manual mode, each MANUAL_CONTROL) advances exactly one 20 ms tick (docs/architecture.md: one tick = one
pilot command), which makes scripted flights fast and deterministic; when no setpoint
has come for ``LOCKSTEP_IDLE`` wall seconds the clock runs free again, so heartbeats,
commands and the offboard failsafe carry on while the pilot is away.

``VehicleThread`` runs an endpoint in a thread of its own, with its own event loop and clock, as
``copilot demo`` does: a stall of the co-pilot's loop then looks to the vehicle as it would to a
real PX4. The vehicle keeps ticking, and its failsafe sees only the silence of setpoints.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import Hashable, Sequence

from copilot.links import (  # the one transport layer
    PX4_SITL_PEERS, Endpoint, Link, open_link, parse_connection_string, until_signalled,
)
from copilot.loop_thread import LoopThread
from sim.dynamics import DT, MultirotorParams
from sim.vehicle import ArmingChanged, CommandRejected, Home, InputDropped, ModeChanged, PeerSeen, Vehicle

__all__ = ["DEFAULT_LINKS", "VehicleEndpoint", "VehicleThread", "make_vehicle", "run_vehicle", "serve"]

log = logging.getLogger("sim.endpoint")

DEFAULT_LINKS = PX4_SITL_PEERS  # the vehicle talks to QGC and MAVSDK as PX4 SITL does
LOCKSTEP_IDLE = 0.5  # s of wall time without a setpoint before a lockstep clock runs free
DROP_REPORT_INTERVAL = 10.0  # s of wall time between summaries of refused input
MAX_DATAGRAM = 1472  # bytes, an Ethernet MTU less the IP and UDP headers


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


def _outbound(endpoint: Endpoint) -> bool:
    return endpoint.kind in ("udpout", "tcp")


def _bound(link: Link) -> Endpoint:
    """The link's endpoint, with the port actually bound where it listens (port 0 picks one)."""
    return link.endpoint if _outbound(link.endpoint) else Endpoint(link.endpoint.kind, *link.address)


class VehicleEndpoint:
    """A ``Vehicle`` on real links with a real (or lockstep) clock; ``run()`` until cancelled."""

    def __init__(self, vehicle: Vehicle, links: Sequence[str], *, speed: float = 1.0, lockstep: bool = False):
        if not speed > 0:
            raise ValueError(f"speed must be > 0, got {speed}")
        if not links:
            raise ValueError("a vehicle needs at least one link")
        self.vehicle, self.speed, self.lockstep = vehicle, speed, lockstep
        self.urls = list(links)
        self._links: list[Link] = []
        self._sim_time = 0.0
        self._wall = time.monotonic()
        self._last_setpoint_wall = -float("inf")
        self._reported_drops = 0

    async def open(self) -> list[Endpoint]:
        """Bind and connect every link; returns their endpoints with the ports actually bound."""
        endpoints = [parse_connection_string(url) for url in self.urls]  # all checked before any opens
        for endpoint in endpoints:
            try:
                link = await open_link(str(endpoint), self._on_data)
            except OSError as error:
                raise OSError(error.errno, f"cannot open {endpoint}: {error.strerror}") from None
            link.on_peer_gone = lambda link, peer: self.vehicle.close_link((link, peer))
            self._links.append(link)
            verb = "sending to" if _outbound(endpoint) else "listening on"
            log.info("vehicle %d/%d %s %s", self.vehicle.system_id, self.vehicle.component_id, verb, _bound(link))
        return [_bound(link) for link in self._links]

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

    def _on_data(self, link: Link, data: bytes, peer: Hashable) -> None:
        self._advance_wall_clock()
        before = self.vehicle.setpoints_accepted
        self.vehicle.receive(data, self._sim_time, (link, peer))  # one parser per peer
        if self.lockstep and (setpoints := self.vehicle.setpoints_accepted - before):
            self._last_setpoint_wall = self._wall
            self._sim_time += setpoints * DT
            self.vehicle.advance(self._sim_time)
        self._flush()

    def _flush(self) -> None:
        frames = self.vehicle.frames_to_send()
        if frames:
            for datagram in _packed(frames):
                for link in self._links:
                    link.send(datagram)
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


class VehicleThread:
    """A ``VehicleEndpoint`` in its own thread and event loop: ``start()`` opens its links, ``stop()`` ends it.

    A thread rather than a process: the vehicle keeps the demo's one process and its
    in-process tests, and Python hands the GIL over every 5 ms (``sys.getswitchinterval``),
    so a co-pilot busy in Python code delays a 20 ms vehicle tick by at most that.
    """

    def __init__(self, vehicle: Vehicle, links: Sequence[str], *, speed: float = 1.0, lockstep: bool = False):
        self.endpoint = VehicleEndpoint(vehicle, links, speed=speed, lockstep=lockstep)
        self._thread = LoopThread(self.endpoint.open, self.endpoint.run, name="copilot-vehicle")
        self.endpoints: list[Endpoint] = []

    def start(self) -> list[Endpoint]:
        """Start the thread, wait for the links; returns their endpoints (raises why they did not open)."""
        self.endpoints = self._thread.start()
        return self.endpoints

    def stop(self) -> None:
        """Cancel the vehicle's loop and wait for its links to close; safe to call again."""
        self._thread.stop()


async def run_vehicle(
    links: Sequence[str],
    *,
    speed: float = 1.0,
    system_id: int = 1,
    params: MultirotorParams = MultirotorParams(),
    home: Home = Home(),
    lockstep: bool = False,
    autopilot: str = "px4",
    guid_options: int = 0,
) -> None:
    """Run one simulated vehicle (``make_vehicle``'s flavour) on ``links`` until cancelled."""
    vehicle = make_vehicle(autopilot, params, system_id=system_id, home=home, guid_options=guid_options)
    await VehicleEndpoint(vehicle, links, speed=speed, lockstep=lockstep).run()


def make_vehicle(autopilot: str = "px4", params: MultirotorParams = MultirotorParams(), *, guid_options: int = 0,
                 **options) -> Vehicle:
    """The built-in vehicle as ``autopilot`` ("px4" or "ardupilot": ``sim.ardupilot``) flies it."""
    if autopilot == "px4":
        return Vehicle(params, **options)
    if autopilot == "ardupilot":
        from sim.ardupilot import ArduCopter

        return ArduCopter(params, guid_options=guid_options, **options)
    raise ValueError(f"autopilot must be px4 or ardupilot, got {autopilot!r}")


def serve(links: Sequence[str], **options) -> None:
    """Blocking ``run_vehicle`` that stops cleanly on SIGINT or SIGTERM (the ``copilot sim`` process)."""

    try:
        asyncio.run(until_signalled(run_vehicle(links, **options)))
    except OSError as error:  # a port in use, an address not ours
        log.error("%s", error.strerror)
        raise SystemExit(1) from None
