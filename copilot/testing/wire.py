"""What reached the vehicle, read back from a flight's tlog (pure: records in, commands out).

The proxy's tlog holds every frame it received, as it came, and every frame it made, in the
order it handled them (``ProxyCore``'s ``record``). A pilot command it sends on unchanged is
there once; one it blends or repairs is there twice, the original and, right after, its
re-encoding under the pilot's own header (same source, message and sequence number, other
bytes); one the command guard refuses is there once and never left. What the co-pilot adds
comes from its own component (``COPILOT_COMPONENT``).
"""

from __future__ import annotations

from dataclasses import dataclass

from copilot.mavlink.attitude import SET_ATTITUDE_TARGET
from copilot.mavlink.guard import check_attitude_target, check_manual_control
from copilot.mavlink.manual_control import MANUAL_CONTROL

__all__ = ["COPILOT_COMPONENT", "Command", "commands", "verdict"]

COPILOT_COMPONENT = 191
"""The co-pilot's own component id (MAV_COMP_ID_ONBOARD_COMPUTER), on the vehicle's system."""
COMMANDS = (SET_ATTITUDE_TARGET, MANUAL_CONTROL)
LOOKAHEAD = 16  # records after a pilot frame in which its re-encoding is looked for


@dataclass(frozen=True)
class Command:
    """One command frame that went (or would have gone) to the vehicle."""

    time: float  # Unix time of its record, s
    frame: object  # copilot.mavlink.framing.Frame, as recorded
    origin: str  # "pilot": the pilot's frame as it came; "re-encoded": the co-pilot's blend of it; "copilot": its own
    changed: bool = False  # a pilot frame that left re-encoded (blended, or repaired by the guard)
    refused: str | None = None  # why the guard kept a pilot frame from the vehicle, or None


def verdict(frame):
    """The command guard's ``Verdict`` on a command frame, as the proxy judges it."""
    check = check_manual_control if frame.msgid == MANUAL_CONTROL else check_attitude_target
    return check(frame.payload)


def _key(frame) -> tuple:
    return frame.sysid, frame.compid, frame.msgid, frame.seq


def commands(records, copilot_component: int = COPILOT_COMPONENT) -> list[Command]:
    """The command frames of ``records`` ((Unix time, Frame) pairs, as ``read_tlog`` yields them), in order."""
    records = [(t, f) for t, f in records if f.msgid in COMMANDS]
    out: list[Command] = []
    re_encodings: set[int] = set()  # indices of records that are another record's re-encoding
    for i, (t, frame) in enumerate(records):
        if i in re_encodings:
            out.append(Command(t, frame, "re-encoded"))
            continue
        if frame.compid == copilot_component:
            out.append(Command(t, frame, "copilot"))
            continue
        later = next((j for j in range(i + 1, min(i + 1 + LOOKAHEAD, len(records)))
                      if _key(records[j][1]) == _key(frame) and records[j][1].raw != frame.raw), None)
        if later is not None:
            re_encodings.add(later)
        changed = later is not None
        out.append(Command(t, frame, "pilot", changed, None if changed else verdict(frame).drop))
    return out
