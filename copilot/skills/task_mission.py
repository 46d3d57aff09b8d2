"""The task's path as the vehicle's mission, so the trainee's ground station draws it (sans-IO).

While a session is armed (in any state until it is cleared), the vehicle's mission is the
session's task path: the expert mean path thinned to a waypoint per metre of travel
(``copilot.mavlink.mission.waypoints``), placed where the task is flown (from where the vehicle
last armed, ``Sessions.home``) and made geodetic from the vehicle's ``HOME_POSITION``. It is
uploaded again when the session or that placement changes, and the list is cleared when the
session is (only a list the co-pilot put there: a mission on the vehicle before any session is
left alone). QGroundControl, MAVProxy or any client then downloads it as it downloads any
PX4 mission, through the proxy unchanged.

``TaskMission`` is the proxy core's companion (``ProxyCore.companion``): it sees the vehicle's
HOME_POSITION and the mission frames addressed to the co-pilot's own component, and returns
the messages of its upload (``copilot.mavlink.mission.MissionUpload``), ``(msgid, payload)``
pairs that the core frames as its own and sends the vehicle.
"""

from __future__ import annotations

import logging

from copilot.mavlink.dialect import field_reader, msgid_of
from copilot.mavlink.framing import Frame
from copilot.mavlink.mission import (COPILOT_COMPONENT, MISSION_ACK, MISSION_REQUEST, MISSION_REQUEST_INT, Home,
                                     MissionUpload, mission_items, waypoints)
from copilot.mavlink.routing import frame_target
from copilot.skills.session import Sessions

__all__ = ["TaskMission"]

log = logging.getLogger(__name__)

HOME_POSITION = msgid_of("HOME_POSITION")
_HOME = field_reader(HOME_POSITION, ("latitude", "longitude", "altitude", "x", "y", "z"))
AUTOPILOT = 1  # MAV_COMP_ID_AUTOPILOT1: the component that keeps the mission


class TaskMission:
    msgids = frozenset((HOME_POSITION, MISSION_REQUEST, MISSION_REQUEST_INT, MISSION_ACK))

    def __init__(self, sessions: Sessions, vehicle_sysid: int = 1, spacing: float = 1.0):
        self.sessions, self.spacing = sessions, spacing
        self.vehicle = (vehicle_sysid, AUTOPILOT)
        self.address = (vehicle_sysid, COPILOT_COMPONENT)
        self.home: Home | None = None
        self.upload: MissionUpload | None = None
        self._shown = None  # (session, home, where the task is flown from) of the last upload; None: none

    def receive(self, frame: Frame, now: float) -> list[tuple[int, bytes]]:
        """A vehicle frame of ``msgids``: the messages to send it back."""
        if frame.msgid == HOME_POSITION:
            if frame.sysid == self.vehicle[0]:
                lat, lon, alt, *local = _HOME(frame.payload)
                self.home = Home(lat * 1e-7, lon * 1e-7, alt * 1e-3, tuple(local))
            return []
        if self.upload is None or frame_target(frame) != self.address:
            return []
        was = self.upload.state
        out = self.upload.receive(frame.msgid, frame.payload, now)
        if self.upload.state != was:
            log.info("task path upload (%d waypoints): %s", len(self.upload.items), self.upload.state)
        return out

    def timer(self, now: float) -> list[tuple[int, bytes]]:
        """The proxy's 50 Hz tick: a new upload when what the mission should show changed, or a repeat."""
        if self.upload is not None and self.upload.state == "sending":
            return self.upload.timer(now)
        want = self._wanted()
        if self._same(want, self._shown):
            return []
        self._shown = want
        items = [] if want is None else mission_items(
            self._placed(want[0].task), self.home, self.vehicle)
        self.upload = MissionUpload(items, self.vehicle)
        return self.upload.start(now)

    def health(self) -> dict:
        upload = self.upload
        return {"state": None if upload is None else upload.state, "waypoints": 0 if upload is None else len(upload.items),
                "task": None if self._shown is None else self._shown[0].task}

    def _wanted(self):
        session = self.sessions.current
        if session is None or self.home is None:
            return None
        return session, self.home, tuple(self.sessions.home)

    @staticmethod
    def _same(a, b) -> bool:
        return a is b or (a is not None and b is not None and a[0] is b[0] and a[1:] == b[1:])

    def _placed(self, task: str):
        """The task's waypoints in the vehicle's local frame: from where it last armed."""
        points = waypoints(self.sessions.paths[task], self.spacing).copy()
        points[:, :2] += self.sessions.home
        return points
