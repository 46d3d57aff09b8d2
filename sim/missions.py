"""The mission protocol of a vehicle with no mission, fence or rally points, answered as PX4 answers it.

The simulator flies OFFBOARD, HOLD, TAKEOFF and LAND, never AUTO.MISSION, so it stores no
plan. Ground stations still ask for one on connect (QGroundControl downloads the mission, the
geofence and the rally points in turn, and retries and reports a failed transfer when nothing
comes back), so every request gets PX4's answer for an empty store
(``src/modules/mavlink/mavlink_mission.cpp``):

==========================================  =========================================================
MISSION_REQUEST_LIST (type 0, 1 or 2)       MISSION_COUNT 0 of that type, opaque_id 0
MISSION_COUNT 0 (an empty upload)           MISSION_ACK ACCEPTED: the list is cleared, still empty
MISSION_COUNT n > 0                         MISSION_ACK NO_SPACE, PX4's answer to a count over its
                                            capacity (ours is 0: nothing here would fly the items),
                                            and a STATUSTEXT warning that says why (PX4 sends none)
MISSION_CLEAR_ALL (any type, 255 all)       MISSION_ACK ACCEPTED
MISSION_REQUEST(_INT) for any item          MISSION_ACK ERROR: there is no such item
MISSION_ACK (a download's end)              nothing, the transfer is over
==========================================  =========================================================

A type other than mission, fence or rally (where a list or an upload is asked) is answered
MISSION_ACK UNSUPPORTED. Every answer carries the mission type it answers and is addressed to
the sender. Sans-IO: ``answer`` takes a decoded pymavlink message and returns the messages to send.
"""

from __future__ import annotations

from collections import Counter

from pymavlink.dialects.v20 import common as mavlink

__all__ = ["MISSION_MESSAGES", "EmptyMissionStore"]

LIST_TYPES = (mavlink.MAV_MISSION_TYPE_MISSION, mavlink.MAV_MISSION_TYPE_FENCE, mavlink.MAV_MISSION_TYPE_RALLY)

#: The messages ``answer`` handles (each has target_system and target_component).
MISSION_MESSAGES = (
    "MISSION_REQUEST_LIST", "MISSION_COUNT", "MISSION_CLEAR_ALL", "MISSION_REQUEST", "MISSION_REQUEST_INT",
    "MISSION_ACK",
)


REFUSED_TEXT = b"Plan refused: the simulator flies no missions"  # fits STATUSTEXT's 50 characters


class EmptyMissionStore:
    """Answers the mission protocol for ``mav`` (the vehicle's pymavlink encoder); stores nothing.

    A refused upload is counted in ``counters["mission_upload_refused"]`` (the vehicle's).
    """

    def __init__(self, mav: mavlink.MAVLink, counters: Counter):
        self._mav, self._counters = mav, counters

    def answer(self, msg) -> list:
        kind, mission_type = msg.get_type(), msg.mission_type
        if kind == "MISSION_ACK":
            return []
        if kind in ("MISSION_REQUEST_LIST", "MISSION_COUNT") and mission_type not in LIST_TYPES:
            return [self._ack(msg, mavlink.MAV_MISSION_UNSUPPORTED)]
        if kind == "MISSION_REQUEST_LIST":
            return [self._mav.mission_count_encode(msg.get_srcSystem(), msg.get_srcComponent(), 0, mission_type)]
        if kind == "MISSION_COUNT" and msg.count > 0:
            self._counters["mission_upload_refused"] += 1
            return [self._ack(msg, mavlink.MAV_MISSION_NO_SPACE),
                    self._mav.statustext_encode(mavlink.MAV_SEVERITY_WARNING, REFUSED_TEXT)]
        if kind in ("MISSION_COUNT", "MISSION_CLEAR_ALL"):
            return [self._ack(msg, mavlink.MAV_MISSION_ACCEPTED)]
        return [self._ack(msg, mavlink.MAV_MISSION_ERROR)]  # MISSION_REQUEST(_INT): no such item

    def _ack(self, msg, result: int):
        return self._mav.mission_ack_encode(msg.get_srcSystem(), msg.get_srcComponent(), result, msg.mission_type)
