"""Uploading a list of waypoints with the MAVLink mission protocol, as the client (sans-IO).

The co-pilot uses it to put the task's path on the vehicle, so that any ground station's
ordinary mission download shows it (QGroundControl draws the line in its fly view). The
client returns messages, not frames: ``(msgid, payload)`` pairs that the proxy core frames as
the co-pilot's own component (``COPILOT_COMPONENT`` of the vehicle's system, its sequence and
signing stream), never in the name of the autopilot or a pilot::

    client -> MISSION_COUNT n                vehicle -> MISSION_REQUEST_INT 0
    client -> MISSION_ITEM_INT 0 ... n-1     vehicle -> MISSION_REQUEST_INT 1 ... MISSION_ACK

``MissionUpload(items, target)``: ``start(now)`` returns the first message,
``receive(msgid, payload, now)`` the answer to a vehicle frame addressed to the co-pilot
(an item for each MISSION_REQUEST_INT or MISSION_REQUEST, nothing once it is over),
``timer(now)`` a repeat of the last message when no answer came ``retry_s`` after it.
``state`` is ``sending``, then ``done`` (ACK ACCEPTED) or ``failed: <why>`` (another ACK, or
``tries`` repeats unanswered). n = 0 clears the vehicle's mission.

``waypoints(path, spacing)`` thins a 50 Hz path to one point per ``spacing`` metres of travel
(and its end), and ``mission_items`` places them geodetically from the vehicle's home.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from .component import payload
from .dialect import field_reader, msgid_of

__all__ = ["COPILOT_COMPONENT", "MISSION_ACK", "MISSION_REQUEST", "MISSION_REQUEST_INT", "Home", "MissionUpload",
           "mission_items", "waypoints"]

COPILOT_COMPONENT = mavlink.MAV_COMP_ID_ONBOARD_COMPUTER  # the co-pilot's component id in the vehicle's system
EARTH_RADIUS = 6_378_137.0  # m, WGS-84 equatorial; flat-earth offsets are fine over a training field
MISSION_REQUEST_INT = msgid_of("MISSION_REQUEST_INT")
MISSION_REQUEST = msgid_of("MISSION_REQUEST")
MISSION_ACK = msgid_of("MISSION_ACK")
_REQUEST = {msgid: field_reader(msgid, ("seq", "mission_type")) for msgid in (MISSION_REQUEST, MISSION_REQUEST_INT)}
_ACK = field_reader(MISSION_ACK, ("type", "mission_type"))


@dataclass(frozen=True)
class Home:
    """The vehicle's home: geodetic (deg, deg, m AMSL) and where it lies in the local NED frame (m)."""

    lat: float
    lon: float
    alt: float
    local: tuple[float, float, float] = (0.0, 0.0, 0.0)


def waypoints(path: np.ndarray, spacing: float = 1.0) -> np.ndarray:
    """(N, 3) points of ``path`` (T, 3): its first, then each one ``spacing`` m on from the last kept, and its last."""
    kept, last = [0], path[0]
    for i in range(1, len(path)):
        if np.linalg.norm(path[i] - last) >= spacing:
            kept.append(i)
            last = path[i]
    if kept[-1] != len(path) - 1:
        kept.append(len(path) - 1)
    return path[kept]


def mission_items(points: np.ndarray, home: Home, target: tuple[int, int]) -> list:
    """MISSION_ITEM_INT waypoints at ``points`` (N, 3) m local NED: lat/lon from home, altitude above it."""
    north0, east0, down0 = home.local
    items = []
    for seq, (north, east, down) in enumerate(points):
        lat = home.lat + math.degrees((north - north0) / EARTH_RADIUS)
        lon = home.lon + math.degrees((east - east0) / (EARTH_RADIUS * math.cos(math.radians(home.lat))))
        items.append(mavlink.MAVLink_mission_item_int_message(
            *target, seq, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mavlink.MAV_CMD_NAV_WAYPOINT, int(seq == 0), 1,
            0.0, 0.0, 0.0, math.nan, round(lat * 1e7), round(lon * 1e7), float(down0 - down),
            mavlink.MAV_MISSION_TYPE_MISSION))
    return items


class MissionUpload:
    """One upload of ``items`` (pymavlink MISSION_ITEM_INT messages) to ``target``, as ``(msgid, payload)`` pairs."""

    def __init__(self, items: list, target: tuple[int, int], retry_s: float = 1.0, tries: int = 5):
        self.items, self.target, self.retry_s, self.tries = items, target, retry_s, tries
        self.state = "sending"
        self._last: tuple[int, bytes] | None = None
        self._sent_at = -math.inf
        self._repeats = 0

    def start(self, now: float) -> list[tuple[int, bytes]]:
        count = mavlink.MAVLink_mission_count_message(*self.target, len(self.items), mavlink.MAV_MISSION_TYPE_MISSION)
        return self._send(count, now)

    def receive(self, msgid: int, body: bytes, now: float) -> list[tuple[int, bytes]]:
        if self.state != "sending":
            return []
        if msgid == MISSION_ACK:
            result, mission_type = _ACK(body)
            if mission_type == mavlink.MAV_MISSION_TYPE_MISSION:
                self.state = "done" if result == mavlink.MAV_MISSION_ACCEPTED else f"failed: {_result_name(result)}"
            return []
        seq, mission_type = _REQUEST[msgid](body)
        if mission_type != mavlink.MAV_MISSION_TYPE_MISSION or seq >= len(self.items):
            return []
        return self._send(self.items[seq], now)

    def timer(self, now: float) -> list[tuple[int, bytes]]:
        if self.state != "sending" or now - self._sent_at < self.retry_s:
            return []
        if self._repeats >= self.tries:
            self.state = f"failed: no answer after {self.tries} tries"
            return []
        self._repeats += 1
        self._sent_at = now
        return [self._last]

    def _send(self, msg, now: float) -> list[tuple[int, bytes]]:
        self._last, self._sent_at, self._repeats = (msg.id, payload(msg)), now, 0
        return [self._last]


def _result_name(result: int) -> str:
    entry = mavlink.enums["MAV_MISSION_RESULT"].get(result)
    return str(result) if entry is None else entry.name
