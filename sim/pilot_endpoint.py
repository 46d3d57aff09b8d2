"""The asyncio runner of a ``PilotSession``: one link and a 50 Hz timer around it.

``--connect`` takes the vehicle side's connection string (``copilot.links``):

* ``udpout:HOST:PORT`` send to a listener there: the co-pilot proxy's pilot port, or a
  ``copilot sim --link udpin:HOST:PORT``; replies come back to the same socket;
* ``udpin:HOST:PORT`` listen, for a vehicle that sends to us (``copilot sim``'s default
  ``udpout:127.0.0.1:14540``, as PX4 SITL does for MAVSDK);
* ``tcp:HOST:PORT`` / ``tcpin:HOST:PORT`` the same over TCP.

Setpoints leave as soon as the telemetry that prompts them arrives, so the pilot keeps pace
with a sped-up or lockstep simulator; the timer only drives heartbeats, command retries and
the telemetry watchdog.

``copilot_api`` (``--copilot-api URL``): when the task begins, the pilot tells the co-pilot's
REST API to arm a session and start its clock now (``POST /session {"task", "trainee", "start":
"now"}``), so the co-pilot's tick k is the pilot's; ``trainee`` names the session (default: the
profile's name), so one trainee's sessions flown as several profiles are one progress record.
A co-pilot whose armed session guided the pilot and said go has started it already: the pilot
then asks nothing. An API that does not answer is a warning: the flight goes on.

``key`` (``--key FILE``): every frame the pilot sends is MAVLink 2 signed with it (link id 0,
timestamps from the wall clock on), as MAVProxy and pymavlink sign, so it can fly through a
proxy that requires signing.
"""

from __future__ import annotations

import asyncio
import json
import logging
import os
import time
import urllib.request

from pymavlink.dialects.v20 import common as mavlink

from copilot.links import Link, open_link  # the one transport layer
from copilot.mavlink.signing import mavlink_timestamp
from sim.pilot_session import FlightReport, Phase, PilotSession

__all__ = ["GCS_SYSTEM_ID", "fly_session", "pilot_mav"]

log = logging.getLogger(__name__)

GCS_SYSTEM_ID = 255  # as QGroundControl and MAVProxy identify themselves
GCS_COMPONENT_ID = mavlink.MAV_COMP_ID_MISSIONPLANNER
TIMER = 0.02  # s


class _Pilot:
    """Bytes from the link -> messages into the session; the session's messages -> the link."""

    def __init__(self, session: PilotSession, mav: mavlink.MAVLink):
        self.session, self.mav = session, mav
        self.parser = mavlink.MAVLink(None)
        self.parser.robust_parsing = True
        self.link: Link | None = None

    def receive(self, link: Link, data: bytes, peer) -> None:
        now = time.monotonic()
        for msg in self.parser.parse_buffer(data) or ():
            self.session.receive(msg, now)
        self.flush()

    def flush(self) -> None:
        for msg in self.session.poll(time.monotonic()):
            self.link.send(msg.pack(self.mav))
            self.mav.seq = (self.mav.seq + 1) % 256  # pack() leaves it; pymavlink's send() counts it on


def start_copilot_session(api: str, task: str, trainee: str) -> None:
    """``POST {api}/session``: start the co-pilot's session clock on ``task`` now (with the
    ``COPILOT_API_TOKEN`` the co-pilot's API may require)."""
    body = json.dumps({"task": task, "trainee": trainee, "start": "now"}).encode()
    headers = {"content-type": "application/json"}
    if token := os.environ.get("COPILOT_API_TOKEN"):
        headers["authorization"] = f"Bearer {token}"
    request = urllib.request.Request(f"{api.rstrip('/')}/session", data=body, method="POST", headers=headers)
    try:
        urllib.request.urlopen(request, timeout=2.0).read()
        log.info("co-pilot session started on task %s at %s", task, api)
    except OSError as error:
        log.warning("could not start the co-pilot's session at %s: %s", api, error)


def pilot_mav(system_id: int = GCS_SYSTEM_ID, key: bytes | None = None) -> mavlink.MAVLink:
    """The pilot's packer: (``system_id``, MAV_COMP_ID_MISSIONPLANNER), signing each frame with ``key``."""
    mav = mavlink.MAVLink(None, system_id, GCS_COMPONENT_ID)
    if key is not None:
        mav.signing.secret_key, mav.signing.sign_outgoing = key, True
        mav.signing.timestamp = mavlink_timestamp(time.time())  # a new stream must start near the wall clock
    return mav


async def fly_session(session: PilotSession, connect: str, system_id: int = GCS_SYSTEM_ID,
                      timeout: float | None = None, copilot_api: str | None = None,
                      trainee: str | None = None, key: bytes | None = None) -> FlightReport:
    """Fly ``session`` over the link ``connect`` until it is done or failed (or ``timeout`` s pass)."""
    pilot = _Pilot(session, pilot_mav(system_id, key))
    pilot.link = await open_link(connect, pilot.receive)
    log.info("pilot on %s", pilot.link.endpoint)
    deadline = None if timeout is None else time.monotonic() + timeout
    told = copilot_api is None
    try:
        while session.phase not in (Phase.DONE, Phase.FAILED):
            if deadline is not None and time.monotonic() > deadline:
                session.fail(f"timed out after {timeout:g} s in {session.phase.value}")
                break
            if not told and session.phase is Phase.TASK:
                told = True
                if not session.guided:  # a guided flight's session started with the co-pilot's go
                    asyncio.get_running_loop().run_in_executor(
                        None, start_copilot_session, copilot_api, session.task.name, trainee or session.profile.name)
            pilot.flush()
            await asyncio.sleep(TIMER)
    finally:
        pilot.link.close()
    return session.report
