"""Where a frame goes: mavlink-router's rules over named endpoints, from the header alone.

Every frame teaches the router that its source (system, component) lives behind the
endpoint it came from. A frame whose message has a ``target_system`` field (offsets from
the dialect) goes to the endpoints behind that target; target system 0 (broadcast) and
messages without a target go to every other endpoint. Two deliberate differences from
mavlink-router, both so that nothing sent early is lost: a target component nobody has
announced yet falls back to the endpoints of its system, and a system nobody has announced
yet is sent everywhere instead of dropped. A frame never goes back where it came from.
"""

from __future__ import annotations

from .dialect import TARGET_OFFSETS
from .framing import Frame

__all__ = ["Router", "frame_target"]


def frame_target(frame: Frame) -> tuple[int, int]:
    """(target_system, target_component) of a frame; (0, 0) when it has none (broadcast)."""
    offsets = TARGET_OFFSETS.get(frame.msgid)
    if offsets is None:
        return 0, 0
    sys_off, comp_off = offsets
    hl, plen, raw = frame.header_len, frame.payload_len, frame.raw
    # MAVLink 2 truncates trailing zero bytes: a field past the payload's end is 0.
    target_sys = raw[hl + sys_off] if sys_off < plen else 0
    target_comp = raw[hl + comp_off] if comp_off is not None and comp_off < plen else 0
    return target_sys, target_comp


class Router:
    """Learned (system, component) -> endpoints table and the routing decision."""

    def __init__(self, endpoints: list[str]):
        self.endpoints = list(endpoints)
        self._others = {e: tuple(o for o in self.endpoints if o != e) for e in self.endpoints}
        self._by_system: dict[int, set[str]] = {}
        self._by_component: dict[tuple[int, int], set[str]] = {}

    def learn(self, endpoint: str, sysid: int, compid: int) -> None:
        where = self._by_component.get((sysid, compid))
        if where is None or endpoint not in where:
            self._by_component.setdefault((sysid, compid), set()).add(endpoint)
            self._by_system.setdefault(sysid, set()).add(endpoint)

    def systems_behind(self, endpoint: str) -> set[int]:
        return {sysid for sysid, where in self._by_system.items() if endpoint in where}

    def destinations(self, source: str, frame: Frame) -> tuple[str, ...]:
        """Endpoints ``frame`` (which arrived on ``source``) must be sent to."""
        self.learn(source, frame.sysid, frame.compid)
        others = self._others[source]
        target_sys, target_comp = frame_target(frame)
        if target_sys == 0:
            return others
        where = self._by_component.get((target_sys, target_comp)) if target_comp else None
        if where is None:
            where = self._by_system.get(target_sys)
            if where is None:
                return others
        return tuple(e for e in others if e in where)
