"""The asyncio runner of a ``PilotSession``: one UDP socket and a 50 Hz timer around it.

``--connect`` takes the vehicle side's connection string:

* ``udpout:HOST:PORT`` send to a listener there: the co-pilot proxy's pilot port, or a
  ``copilot sim --link udpin:HOST:PORT``; replies come back to the same socket;
* ``udpin:HOST:PORT`` listen, for a vehicle that sends to us (``copilot sim``'s default
  ``udpout:127.0.0.1:14540``, as PX4 SITL does for MAVSDK); replies go to whoever spoke last.

Setpoints leave as soon as the telemetry that prompts them arrives, so the pilot keeps pace
with a sped-up or lockstep simulator; the timer only drives heartbeats, command retries and
the telemetry watchdog.
"""

from __future__ import annotations

import asyncio
import logging
import time

from pymavlink.dialects.v20 import common as mavlink

from sim.endpoint import parse_link
from sim.pilot_session import FlightReport, Phase, PilotSession

__all__ = ["GCS_SYSTEM_ID", "fly_session"]

log = logging.getLogger(__name__)

GCS_SYSTEM_ID = 255  # as QGroundControl and MAVProxy identify themselves
GCS_COMPONENT_ID = mavlink.MAV_COMP_ID_MISSIONPLANNER
TIMER = 0.02  # s


class _Link(asyncio.DatagramProtocol):
    def __init__(self, session: PilotSession, mav: mavlink.MAVLink, listening: bool):
        self.session, self.mav, self.listening = session, mav, listening
        self.parser = mavlink.MAVLink(None)
        self.parser.robust_parsing = True
        self.transport: asyncio.DatagramTransport | None = None
        self.peer = None  # udpin: the address to answer

    def connection_made(self, transport) -> None:
        self.transport = transport

    def datagram_received(self, data: bytes, addr) -> None:
        self.peer = addr
        now = time.monotonic()
        for msg in self.parser.parse_buffer(data) or ():
            self.session.receive(msg, now)
        self.flush()

    def error_received(self, exc: Exception) -> None:
        log.debug("link: %s", exc)  # ICMP unreachable before the other side listens

    def flush(self) -> None:
        for msg in self.session.poll(time.monotonic()):
            data = msg.pack(self.mav)
            if not self.listening:
                self.transport.sendto(data)
            elif self.peer is not None:
                self.transport.sendto(data, self.peer)


async def fly_session(session: PilotSession, connect: str, system_id: int = GCS_SYSTEM_ID,
                      timeout: float | None = None) -> FlightReport:
    """Fly ``session`` over the link ``connect`` until it is done or failed (or ``timeout`` s pass)."""
    address = parse_link(connect)
    if address.kind not in ("udpin", "udpout"):
        raise ValueError(f"a pilot connects with udpin: or udpout:, not {address.kind}:")
    listening = address.kind == "udpin"
    where = {"local_addr" if listening else "remote_addr": (address.host, address.port)}
    mav = mavlink.MAVLink(None, system_id, GCS_COMPONENT_ID)
    loop = asyncio.get_running_loop()
    _, link = await loop.create_datagram_endpoint(lambda: _Link(session, mav, listening), **where)
    log.info("pilot %s %s", "listening on" if listening else "sending to", address)
    deadline = None if timeout is None else time.monotonic() + timeout
    try:
        while session.phase not in (Phase.DONE, Phase.FAILED):
            if deadline is not None and time.monotonic() > deadline:
                session.fail(f"timed out after {timeout:g} s in {session.phase.value}")
                break
            link.flush()
            await asyncio.sleep(TIMER)
    finally:
        link.transport.close()
    return session.report
