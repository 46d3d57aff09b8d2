"""The vehicle's mission, geofence and rally lists: the MAVLink mission protocol, answered as PX4 answers it.

Sans-IO: ``answer(msg, now)`` takes a decoded pymavlink message and returns the messages to
send; ``handle_timer(now)`` returns the retries and the time-out of an upload in progress.
The store keeps one list per mission type (mission, fence, rally). The simulator flies no
AUTO.MISSION; the list is kept for whoever reads it (the co-pilot uploads the task's path,
QGroundControl downloads it and draws it).

Upload (``MISSION_COUNT`` n, then the vehicle asks for each item)::

    GCS -> MISSION_COUNT n               vehicle -> MISSION_REQUEST_INT 0
    GCS -> MISSION_ITEM_INT 0            vehicle -> MISSION_REQUEST_INT 1 ... n-1
    GCS -> MISSION_ITEM_INT n-1          vehicle -> MISSION_ACK ACCEPTED

* n = 0 clears the list (ACK ACCEPTED); n over the capacity is ACK NO_SPACE.
* The new list replaces the old one only when the last item has arrived: a failed or
  abandoned upload leaves the old list as it was.
* An item out of order is ignored (the vehicle asks again); the request is resent every
  ``RETRY_S`` (PX4's 250 ms) and the upload is abandoned after ``TIMEOUT_S`` without progress
  (PX4's 5 s), with MISSION_ACK OPERATION_CANCELLED and a STATUSTEXT.
* A bad item ends the upload with an error ACK: MAV_MISSION_UNSUPPORTED_FRAME for a frame
  other than global (absolute, relative or terrain altitude, int or float) or MAV_FRAME_MISSION;
  MAV_MISSION_INVALID_PARAM5_X/6_Y/7 for a latitude, longitude or altitude that is not a
  position (non-finite, or |lat| > 90, |lon| > 180 deg); MAV_MISSION_INVALID for a wrong
  mission type.
* One upload at a time: a MISSION_COUNT from another component while one is in progress is
  ACK DENIED (the same component starting again restarts it).
* MISSION_ITEM (float lat/lon, the deprecated form) is taken as well as MISSION_ITEM_INT.

Download (stateless, so several components may download at once)::

    GCS -> MISSION_REQUEST_LIST          vehicle -> MISSION_COUNT n
    GCS -> MISSION_REQUEST_INT i         vehicle -> MISSION_ITEM_INT i   (MISSION_REQUEST -> MISSION_ITEM)
    GCS -> MISSION_ACK                   nothing: the download is over

A request for an item beyond the list is ACK ERROR, as PX4 answers it. MISSION_CLEAR_ALL clears one
type or, with MAV_MISSION_TYPE_ALL, all three (ACK ACCEPTED). A type other than these is
ACK UNSUPPORTED. Every answer carries the mission type it answers and is addressed to the sender.
(The pymavlink dialect in use predates MISSION_COUNT's and MISSION_ACK's ``opaque_id``; none is sent.)
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

__all__ = ["MISSION_MESSAGES", "MissionItem", "MissionStore", "RETRY_S", "TIMEOUT_S"]

RETRY_S = 0.25  # s between repeats of an unanswered item request (PX4: MAVLINK_MISSION_RETRY_TIMEOUT_DEFAULT)
TIMEOUT_S = 5.0  # s without progress before an upload is abandoned (PX4: MAVLINK_MISSION_PROTOCOL_TIMEOUT_DEFAULT)
CAPACITY = {  # items each list can hold
    mavlink.MAV_MISSION_TYPE_MISSION: 1000,
    mavlink.MAV_MISSION_TYPE_FENCE: 64,
    mavlink.MAV_MISSION_TYPE_RALLY: 8,
}
GLOBAL_FRAMES = {
    mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT,
    mavlink.MAV_FRAME_GLOBAL_INT, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
}
INT_FRAME = {  # MISSION_ITEM's float frames as MISSION_ITEM_INT names them
    mavlink.MAV_FRAME_GLOBAL: mavlink.MAV_FRAME_GLOBAL_INT,
    mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT: mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT: mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
}

#: The messages ``answer`` handles (each has target_system and target_component).
MISSION_MESSAGES = (
    "MISSION_REQUEST_LIST", "MISSION_COUNT", "MISSION_CLEAR_ALL", "MISSION_REQUEST", "MISSION_REQUEST_INT",
    "MISSION_ITEM", "MISSION_ITEM_INT", "MISSION_ACK",
)


@dataclass(frozen=True)
class MissionItem:
    """One stored item, as MISSION_ITEM_INT carries it (lat/lon in degE7 for global frames)."""

    frame: int
    command: int
    current: int
    autocontinue: int
    params: tuple[float, float, float, float]  # param1..param4
    x: int  # degE7 latitude (global frames) or param5
    y: int  # degE7 longitude or param6
    z: float  # altitude, m, or param7


@dataclass
class _Upload:
    partner: tuple[int, int]  # (system, component) sending the list
    mission_type: int
    count: int
    items: list[MissionItem]
    last_progress: float  # s
    last_request: float  # s


class _BadItem(Exception):
    def __init__(self, result: int, reason: str):
        super().__init__(reason)
        self.result = result


class MissionStore:
    """The mission protocol for ``mav`` (the vehicle's pymavlink encoder); refusals counted in ``counters``."""

    def __init__(self, mav: mavlink.MAVLink, counters: Counter):
        self._mav, self._counters = mav, counters
        self.lists: dict[int, list[MissionItem]] = {kind: [] for kind in CAPACITY}
        self._upload: _Upload | None = None

    # ------------------------------------------------------------------ entry points

    def answer(self, msg, now: float) -> list:
        kind = msg.get_type()
        if kind == "MISSION_ACK":
            return []  # a download's end (or a GCS's answer we never asked for)
        if kind in ("MISSION_ITEM", "MISSION_ITEM_INT"):
            return self._on_item(msg, now)
        mission_type = msg.mission_type
        if mission_type not in CAPACITY and not (kind == "MISSION_CLEAR_ALL" and mission_type == mavlink.MAV_MISSION_TYPE_ALL):
            return [self._ack(msg, mavlink.MAV_MISSION_UNSUPPORTED)]
        if kind == "MISSION_REQUEST_LIST":
            return [self._mav.mission_count_encode(msg.get_srcSystem(), msg.get_srcComponent(), len(self.lists[mission_type]),
                                                 mission_type)]
        if kind == "MISSION_COUNT":
            return self._on_count(msg, now)
        if kind == "MISSION_CLEAR_ALL":
            for cleared in CAPACITY if mission_type == mavlink.MAV_MISSION_TYPE_ALL else (mission_type,):
                self.lists[cleared] = []
            return [self._ack(msg, mavlink.MAV_MISSION_ACCEPTED)]
        return self._on_request(msg)

    def handle_timer(self, now: float) -> list:
        """The resent request of an upload that waits, or its abandonment after TIMEOUT_S."""
        upload = self._upload
        if upload is None:
            return []
        if now - upload.last_progress >= TIMEOUT_S:
            self._upload = None
            self._counters["mission_upload_timeout"] += 1
            return [self._mav.mission_ack_encode(*upload.partner, mavlink.MAV_MISSION_OPERATION_CANCELLED,
                                                 upload.mission_type),
                    self._mav.statustext_encode(mavlink.MAV_SEVERITY_WARNING, b"Mission upload timed out")]
        if now - upload.last_request >= RETRY_S:
            return [self._request(upload, now)]
        return []

    # ------------------------------------------------------------------ upload

    def _on_count(self, msg, now: float) -> list:
        partner = (msg.get_srcSystem(), msg.get_srcComponent())
        if self._upload is not None and self._upload.partner != partner:
            self._counters["mission_upload_busy"] += 1
            return [self._ack(msg, mavlink.MAV_MISSION_DENIED)]
        self._upload = None
        if msg.count > CAPACITY[msg.mission_type]:
            self._counters["mission_upload_refused"] += 1
            return [self._ack(msg, mavlink.MAV_MISSION_NO_SPACE)]
        if msg.count == 0:
            self.lists[msg.mission_type] = []
            return [self._ack(msg, mavlink.MAV_MISSION_ACCEPTED)]
        self._upload = _Upload(partner, msg.mission_type, msg.count, [], now, now)
        return [self._request(self._upload, now)]

    def _on_item(self, msg, now: float) -> list:
        upload = self._upload
        if upload is None or upload.partner != (msg.get_srcSystem(), msg.get_srcComponent()):
            self._counters["mission_item_unexpected"] += 1
            return []
        if msg.seq != len(upload.items):  # a repeat or one ahead: ask for the one we need
            self._counters["mission_item_out_of_order"] += 1
            return []
        try:
            if msg.mission_type != upload.mission_type:
                raise _BadItem(mavlink.MAV_MISSION_INVALID, "mission type differs from the count's")
            item = _item(msg)
        except _BadItem as bad:
            self._upload = None
            self._counters["mission_item_refused"] += 1
            text = f"Mission item {msg.seq} refused: {bad}"[:50].encode()
            return [self._ack(msg, bad.result, upload.mission_type),
                    self._mav.statustext_encode(mavlink.MAV_SEVERITY_WARNING, text)]
        upload.items.append(item)
        upload.last_progress = now
        if len(upload.items) < upload.count:
            return [self._request(upload, now)]
        self._upload = None
        self.lists[upload.mission_type] = upload.items
        return [self._mav.mission_ack_encode(*upload.partner, mavlink.MAV_MISSION_ACCEPTED, upload.mission_type)]

    def _request(self, upload: _Upload, now: float):
        upload.last_request = now
        return self._mav.mission_request_int_encode(*upload.partner, len(upload.items), upload.mission_type)

    # ------------------------------------------------------------------ download

    def _on_request(self, msg) -> list:
        items = self.lists[msg.mission_type]
        if not 0 <= msg.seq < len(items):
            return [self._ack(msg, mavlink.MAV_MISSION_ERROR)]  # PX4's answer to an item it does not have
        item, to = items[msg.seq], (msg.get_srcSystem(), msg.get_srcComponent())
        common = (item.command, item.current, item.autocontinue, *item.params)
        if msg.get_type() == "MISSION_REQUEST_INT":
            return [self._mav.mission_item_int_encode(
                *to, msg.seq, item.frame, *common, item.x, item.y, item.z, msg.mission_type)]
        frame = next((f for f, i in INT_FRAME.items() if i == item.frame), item.frame)
        x, y = (item.x * 1e-7, item.y * 1e-7) if item.frame in GLOBAL_FRAMES else (float(item.x), float(item.y))
        return [self._mav.mission_item_encode(*to, msg.seq, frame, *common, x, y, item.z, msg.mission_type)]

    def _ack(self, msg, result: int, mission_type: int | None = None):
        kind = msg.mission_type if mission_type is None else mission_type
        return self._mav.mission_ack_encode(msg.get_srcSystem(), msg.get_srcComponent(), result, kind)


def _item(msg) -> MissionItem:
    """A received MISSION_ITEM(_INT) as stored; _BadItem if its frame or position cannot be kept."""
    frame = msg.frame
    if frame not in GLOBAL_FRAMES and frame != mavlink.MAV_FRAME_MISSION:
        raise _BadItem(mavlink.MAV_MISSION_UNSUPPORTED_FRAME, f"frame {frame} unsupported")
    x, y = msg.x, msg.y
    if msg.get_type() == "MISSION_ITEM":  # float degrees (or params 5, 6) -> MISSION_ITEM_INT's integers
        if not (math.isfinite(x) and math.isfinite(y)):
            raise _BadItem(mavlink.MAV_MISSION_INVALID_PARAM5_X, "non-finite x or y")
        frame = INT_FRAME.get(frame, frame)
        scale = 1e7 if frame in GLOBAL_FRAMES else 1.0
        x, y = round(x * scale), round(y * scale)
    if not math.isfinite(msg.z):
        raise _BadItem(mavlink.MAV_MISSION_INVALID_PARAM7, "non-finite altitude")
    if frame in GLOBAL_FRAMES:
        if abs(x) > 900_000_000:
            raise _BadItem(mavlink.MAV_MISSION_INVALID_PARAM5_X, "latitude beyond 90 deg")
        if abs(y) > 1_800_000_000:
            raise _BadItem(mavlink.MAV_MISSION_INVALID_PARAM6_Y, "longitude beyond 180 deg")
    if not -2**31 <= x < 2**31 or not -2**31 <= y < 2**31:
        raise _BadItem(mavlink.MAV_MISSION_INVALID_PARAM5_X, "x or y out of int32 range")
    params = (msg.param1, msg.param2, msg.param3, msg.param4)
    return MissionItem(frame, msg.command, msg.current, msg.autocontinue, params, int(x), int(y), float(msg.z))
