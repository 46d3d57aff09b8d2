"""The vehicle's state estimate x_k, kept up to date from its telemetry frames.

    x = [p_n, p_e, p_d, v_n, v_e, v_d, roll, pitch, yaw, p, q, r]   (docs/architecture.md: SI, NED/FRD)

``LOCAL_POSITION_NED`` gives position and velocity, ``ATTITUDE`` the Euler angles and body
rates, the autopilot's ``HEARTBEAT`` whether it is armed and its mode (a co-pilot session
needs OFFBOARD). Only these frames are decoded (a handful of fields each); everything else
the vehicle sends passes by untouched. ``x`` is ``None`` until both parts have been seen once.

A position or attitude frame with NaN or inf in a field x takes is refused and counted in
``refused`` (by message name), and its part of x is forgotten: ``x`` is ``None`` until that
part arrives finite again, so the co-pilot passes the pilot's commands through ("no_telemetry")
instead of steering on a guess, and ``refusing`` names the parts it waits for. The frame itself
still goes to the pilots as the vehicle sent it.
"""

from __future__ import annotations

import math
from collections import Counter

import numpy as np

from .dialect import field_reader, msgid_of
from .framing import Frame

__all__ = ["StateEstimate", "STATE_MSGIDS", "PX4_MAIN_MODES", "main_mode_name"]

LOCAL_POSITION_NED = msgid_of("LOCAL_POSITION_NED")
ATTITUDE = msgid_of("ATTITUDE")
HEARTBEAT = msgid_of("HEARTBEAT")
STATE_MSGIDS = frozenset((LOCAL_POSITION_NED, ATTITUDE, HEARTBEAT))
_X_PARTS = 2  # LOCAL_POSITION_NED and ATTITUDE
_HEARTBEAT = field_reader(HEARTBEAT, ("custom_mode", "autopilot", "base_mode"))
MAV_AUTOPILOT_INVALID = 8  # a heartbeat from a component that is not an autopilot (camera, GCS)
MAV_MODE_FLAG_SAFETY_ARMED = 128
PX4_MAIN_MODES = {1: "manual", 2: "altctl", 3: "posctl", 4: "auto", 5: "acro", 6: "offboard", 7: "stabilized",
                  8: "rattitude"}
"""PX4's main modes (px4_custom_mode.h), as custom_mode bits 16-23 carry them."""


def main_mode_name(custom_mode: int | None) -> str | None:
    """PX4's main mode of a heartbeat's custom_mode, by name (None: unknown or no heartbeat yet)."""
    return None if custom_mode is None else PX4_MAIN_MODES.get((custom_mode >> 16) & 0xFF)

_NAMES = {LOCAL_POSITION_NED: "LOCAL_POSITION_NED", ATTITUDE: "ATTITUDE"}
_READERS = {  # msgid -> (where in x, reader of those fields)
    LOCAL_POSITION_NED: (slice(0, 6), field_reader(LOCAL_POSITION_NED, ("x", "y", "z", "vx", "vy", "vz"))),
    ATTITUDE: (slice(6, 12), field_reader(ATTITUDE, ("roll", "pitch", "yaw", "rollspeed", "pitchspeed", "yawspeed"))),
}


class StateEstimate:
    """Latest x_k of one vehicle and when (proxy clock, s) each part last changed."""

    def __init__(self, sysid: int = 1):
        self.sysid = sysid
        self._x = [0.0] * 12  # a list: slice assignment from a tuple is cheaper than numpy's
        self._seen: dict[int, float] = {}
        self.refused: Counter[str] = Counter()  # non-finite telemetry frames, by message name
        self._bad: set[int] = set()  # parts whose last frame was refused
        self.armed = False
        self.custom_mode: int | None = None  # PX4: main mode in bits 16-23, sub mode in 24-31
        self.compid = 1  # the autopilot's component id, from its heartbeat

    def update(self, frame: Frame, now: float) -> bool:
        """Fold one telemetry frame in; returns whether it was one of ours."""
        if frame.msgid not in STATE_MSGIDS or frame.sysid != self.sysid:
            return False
        if frame.msgid == HEARTBEAT:
            custom_mode, autopilot, base_mode = _HEARTBEAT(frame.payload)
            if autopilot == MAV_AUTOPILOT_INVALID:
                return False
            self.custom_mode, self.armed = custom_mode, bool(base_mode & MAV_MODE_FLAG_SAFETY_ARMED)
            self.compid = frame.compid
            return True
        where, read = _READERS[frame.msgid]
        values = read(frame.payload)
        if not all(map(math.isfinite, values)):
            self.refused[_NAMES[frame.msgid]] += 1
            self._seen.pop(frame.msgid, None)
            self._bad.add(frame.msgid)
            return True
        self._x[where] = values
        self._seen[frame.msgid] = now
        self._bad.discard(frame.msgid)
        return True

    @property
    def refusing(self) -> list[str]:
        """The messages whose last frame was refused as non-finite: x waits for them to be good again."""
        return sorted(_NAMES[msgid] for msgid in self._bad)

    @property
    def x(self) -> np.ndarray | None:
        """A copy of x_k, or ``None`` before position and attitude have both arrived."""
        return np.array(self._x) if len(self._seen) == _X_PARTS else None

    def age(self, now: float) -> float:
        """Seconds since the older of the two parts was updated (inf before both exist)."""
        return now - min(self._seen.values()) if len(self._seen) == _X_PARTS else float("inf")
