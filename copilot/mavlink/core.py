"""The proxy's protocol core, sans-IO: bytes in from named endpoints, bytes out, ticks for the assist.

``ProxyCore.receive(endpoint, data, now)`` parses what one endpoint sent, records and routes
every frame, and returns what to do, in order: ``Transmit(endpoint, data)`` items to send and,
when a pilot's SET_ATTITUDE_TARGET heads for the vehicle, a ``Tick`` the assist must answer.
That is the one interception point; every other frame leaves as its original bytes.
``timer(now)`` is the fixed-rate (50 Hz) tick: it asks the assist whether to send a command
from the latest pilot command (zero-order hold) and state, while that command is fresh.
``finish(tick, u, now, fallback=None)`` takes the assist's answer (``None``: no change) or the
reason it has none, and returns the transmissions. The caller owns clocks, sockets and the
assist's time budget; nothing here blocks or raises on input.

While a pilot tick is out, later frames to the vehicle wait behind it, so the vehicle sees
every pilot stream in order. Commands the timer inserts take the next sequence number of the
pilot they speak for, and that pilot's later frames to the vehicle are renumbered after them
(CRC recomputed, signatures redone with the key; without it they go out unchanged).

Signing (``copilot.mavlink.signing``). With ``pilot_key``, every frame from a pilot link is
checked before anything else sees it: a badly signed or replayed one, or with
``require_signing`` an unsigned one, is dropped and counted in ``signing_drops`` by reason
(it is not recorded either). ``vehicle_key`` (default: the pilot key) signs what the core
changes: an edited command keeps the link id and timestamp of the frame it replaces, a
command the timer adds is signed as the core's own stream. When the two keys differ, every
signed frame to the vehicle is re-signed with the vehicle key (link id and timestamp kept).

Every SET_ATTITUDE_TARGET for the vehicle, the pilots' and the co-pilot's, passes the command
guard (``copilot.mavlink.guard``) in every mode: a bad one is dropped (nothing is sent in its
place, and the timer stops holding it), a repairable one re-encoded, each counted by reason in
``guard_counts``. A command must also target the vehicle (system and autopilot component, or
broadcast) or a system the router has seen behind the vehicle link; others are ``bad_target``.

``companion`` (None, or an object with ``msgids``, ``address``, ``receive(frame, now)`` and
``timer(now)``) is a part of the co-pilot that speaks to the vehicle as its own component
(``copilot.skills.task_mission``): it sees the vehicle's frames of ``msgids``, and those
addressed to ``address`` go to it alone; the frames it returns, from ``receive`` and from
``timer`` on each fixed-rate tick, go to the vehicle as they are.

Gamepad buttons: the ``buttons`` of every pilot MANUAL_CONTROL for our vehicle are read (the
frame goes on as it came), and a button going down is kept in ``pressed`` until
``take_pressed()`` (the co-pilot's "go" button, ``copilot.service``).

``announce(text)`` makes a STATUSTEXT for every pilot link in the autopilot's name (its system
and component id: MAVProxy shows only its target component's text), numbered into the
autopilot's stream the same way, so a ground station counts no lost frames.
"""

from __future__ import annotations

import math
from collections import Counter, deque
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .attitude import SET_ATTITUDE_TARGET, decode_attitude_target, encode_attitude_target, with_payload
from .dialect import CRC_EXTRA, field_reader, msgid_of, spec
from .framing import Frame, FrameDropped, FrameParser, parse_frame, with_crc
from .guard import check_attitude_target, check_command
from .routing import Router, frame_target
from .signing import SignatureCheck, Signer, check_key, resign
from .state import STATE_MSGIDS, StateEstimate

__all__ = ["ProxyCore", "Transmit", "Tick", "Fallback", "EndpointCounters"]

_STATUSTEXT = spec(msgid_of("STATUSTEXT"))
MANUAL_CONTROL = msgid_of("MANUAL_CONTROL")
_BUTTONS = field_reader(MANUAL_CONTROL, ("buttons", "target"))
MAV_SEVERITY_INFO = 6


class Transmit(NamedTuple):  # a tuple: made for every frame forwarded, so it must be cheap
    endpoint: str
    data: bytes


@dataclass(frozen=True, slots=True)
class Tick:
    """One question to the assist: what to send the vehicle now."""

    now: float  # s, the proxy's monotonic clock
    u_h: np.ndarray  # (4,) latest pilot command [roll, pitch, yaw_rate, thrust_N]
    x: np.ndarray | None  # (12,) latest state estimate, None before telemetry arrived
    pilot_age: float  # s since u_h arrived (0 for a pilot tick)
    trigger: str  # "pilot": a pilot frame to transform; "timer": the fixed-rate tick
    x_age: float = float("inf")  # s since the older part of x was updated
    armed: bool = False  # the vehicle's last heartbeat said armed
    custom_mode: int | None = None  # and this mode (PX4: main mode in bits 16-23)

    # Both triggers come: a 50 Hz pilot gives a pilot tick per frame and timer ticks between
    # them, a 20 Hz one mostly timer ticks. An assist acting once per 20 ms can skip timer
    # ticks with a small pilot_age (the pilot tick just answered) and fill in the rest.


@dataclass(frozen=True, slots=True)
class Fallback:
    """The pilot's command went out unchanged (or the tick sent nothing) because of ``reason``."""

    now: float
    trigger: str
    reason: str  # "late", "busy", "raised: ...", "bad_command", "non_finite_pilot", "signed_no_key",
    # "rate_command" (a body-rate command: the co-pilot blends attitudes), "guard: ..." (its encoding failed the guard)


@dataclass(slots=True)
class EndpointCounters:
    frames_in: int = 0
    bytes_in: int = 0
    frames_out: int = 0
    bytes_out: int = 0
    parse_errors: int = 0  # bad-CRC / bad-flag candidates
    garbage_bytes: int = 0  # bytes skipped between frames
    drops: int = 0  # frames with no route, or that the transport failed to send



class ProxyCore:
    def __init__(
        self,
        pilots: list[str],
        vehicle: str,
        *,
        max_thrust: float,
        vehicle_sysid: int = 1,
        stale_after: float = 0.5,
        pilot_key: bytes | None = None,
        vehicle_key: bytes | None = None,
        require_signing: bool = False,
        unix_offset: float = 0.0,
        record=None,
    ):
        """``record(raw)`` is called once per frame received and per frame the core makes.

        ``unix_offset``: Unix time minus ``now`` (s), the signing timestamps' wall clock.
        """
        self.vehicle = vehicle
        self.pilots = frozenset(pilots)
        self.max_thrust = max_thrust
        self.stale_after = stale_after  # s; older pilot commands are not held by the timer
        if require_signing and pilot_key is None:
            raise ValueError("requiring signed pilot frames needs the pilot key")
        vehicle_key = pilot_key if vehicle_key is None else vehicle_key
        self.key = None if vehicle_key is None else check_key(vehicle_key)  # signs what the core changes
        self.signature_check = None if pilot_key is None else SignatureCheck(pilot_key, require_signing)
        self._signer = None if self.key is None else Signer(self.key)
        self._resign_all = pilot_key is not None and check_key(pilot_key) != self.key
        self.unix_offset = unix_offset
        self.signing_drops: Counter[str] = Counter()  # pilot frames refused, by reason
        self._record = record
        self.router = Router([*pilots, vehicle])
        self.state = StateEstimate(vehicle_sysid)
        self.counters = {e: EndpointCounters() for e in self.router.endpoints}
        self.fallbacks: deque[Fallback] = deque(maxlen=1000)
        self.fallback_counts: Counter[str] = Counter()
        self.ticks: Counter[str] = Counter()  # answered ticks by trigger, plus "stale" timer skips
        # what the command guard dropped or repaired, by reason: the pilots' frames, the co-pilot's commands
        self.guard_counts: dict[str, Counter[str]] = {"pilot": Counter(), "assist": Counter()}
        self._parsers: dict[tuple[str, object], FrameParser] = {}
        self._pending: Tick | None = None
        self._pending_frame: Frame | None = None
        self._held: deque[tuple[Frame, bool]] = deque()  # (frame, intercept?)
        self._pilot_frame: Frame | None = None  # latest intercepted frame: the timer's template
        self._pilot_u: np.ndarray | None = None
        self._pilot_at = -math.inf
        self._seq_offset: dict[tuple[int, int], int] = {}
        self._last_seq: dict[tuple[int, int], int] = {}
        self.companion = None
        self.pressed = 0  # buttons (bits) that went down since the last take_pressed()
        self._buttons = 0  # the latest MANUAL_CONTROL buttons

    # -- input ---------------------------------------------------------------------------
    def receive(self, endpoint: str, data: bytes, now: float, peer=None, stream: bool = False) -> list:
        """Bytes from ``endpoint`` (one datagram, or a chunk of ``peer``'s stream)."""
        key = (endpoint, peer)
        parser = self._parsers.get(key)
        if parser is None:
            parser = self._parsers[key] = FrameParser(datagram=not stream)
        counters = self.counters[endpoint]
        counters.bytes_in += len(data)
        out: list = []
        from_vehicle = endpoint == self.vehicle
        for item in parser.feed(data):
            if type(item) is FrameDropped:
                if item.reason == "bad_crc" or item.reason == "bad_flags":
                    counters.parse_errors += 1
                else:
                    counters.garbage_bytes += item.nbytes
                continue
            counters.frames_in += 1
            if self.signature_check is not None and endpoint in self.pilots:
                refused = self.signature_check.check(item, now + self.unix_offset)
                if refused is not None:
                    self.signing_drops[refused] += 1
                    continue
            if self._record is not None:
                self._record(item.raw)
            if from_vehicle and item.msgid in STATE_MSGIDS:
                self.state.update(item, now)
            elif item.msgid == MANUAL_CONTROL and endpoint in self.pilots:
                self._read_buttons(item)
            if from_vehicle and self.companion is not None and item.msgid in self.companion.msgids:
                self._send_own(self.companion.receive(item, now), out)
                if frame_target(item) == self.companion.address:
                    continue
            destinations = self.router.destinations(endpoint, item)
            if not destinations:
                counters.drops += 1
            for dest in destinations:
                if dest == self.vehicle:
                    frame = self._vehicle_signed(item) if self._resign_all and item.signed else item
                    self._to_vehicle(frame, item.msgid == SET_ATTITUDE_TARGET and self._for_our_vehicle(item, endpoint), now, out)
                else:
                    self._send(dest, self._renumbered(item, item.raw) if from_vehicle else item.raw, out)
        return out

    def _vehicle_signed(self, frame: Frame) -> Frame:
        """A pilot's signed frame with the vehicle key's signature instead (the two keys differ)."""
        raw = bytes(resign(bytearray(frame.raw), self.key))
        return Frame(raw, frame.version, frame.msgid, frame.sysid, frame.compid, frame.seq, frame.header_len,
                     frame.payload_len, True, frame.checked)

    def _for_our_vehicle(self, frame: Frame, endpoint: str) -> bool:
        """A pilot's command to the vehicle whose state we track (not another system on its link)."""
        return endpoint in self.pilots and frame_target(frame)[0] in (0, self.state.sysid)

    def forget(self, endpoint: str, peer) -> None:
        """A stream peer went away (or a UDP peer expired): drop its half-read bytes."""
        self._parsers.pop((endpoint, peer), None)

    def take_pressed(self) -> int:
        """The buttons pressed since the last call (bit i: button i + 1), then none."""
        pressed, self.pressed = self.pressed, 0
        return pressed

    def pilot_silence(self, now: float) -> float:
        """Seconds since a pilot's last command for the vehicle arrived (inf before the first)."""
        return now - self._pilot_at

    def send_failed(self, endpoint: str) -> None:
        self.counters[endpoint].drops += 1

    def announce(self, text: str, severity: int = MAV_SEVERITY_INFO) -> list:
        """A MAVLink 2 STATUSTEXT (text cut to 50 bytes) to every pilot link."""
        payload = bytes([severity]) + text.encode("ascii", "replace")[:50].ljust(50, b"\0")
        source = (self.state.sysid, self.state.compid)
        header = bytes([0xFD, len(payload), 0, 0, self._next_seq(source, 255), *source, _STATUSTEXT.msgid, 0, 0])
        raw = bytes(with_crc(bytearray(header + payload + bytes(2)), len(header), len(payload), _STATUSTEXT.crc_extra))
        if self._record is not None:
            self._record(raw)
        out: list = []
        for pilot in sorted(self.pilots):
            self._send(pilot, raw, out)
        return out

    def timer(self, now: float) -> list:
        """The fixed-rate tick: a ``Tick`` for the assist, or nothing (and the companion's frames)."""
        out: list = []
        if self.companion is not None:
            self._send_own(self.companion.timer(now), out)
        if self._pilot_u is None or self._pending is not None:
            return out
        age = now - self._pilot_at
        if age > self.stale_after:
            self.ticks["stale"] += 1
            return out
        self._pending = self._tick(now, self._pilot_u, self.state.x, age, "timer")
        self._pending_frame = self._pilot_frame
        out.append(self._pending)
        return out

    def finish(self, tick: Tick, u, now: float, fallback: str | None = None) -> list:
        """The assist's answer to ``tick``: a command ``u`` (4,), ``None`` for none, or why not."""
        if tick is not self._pending:
            return []
        frame, self._pending, self._pending_frame = self._pending_frame, None, None
        self.ticks[tick.trigger] += 1
        if fallback is None and u is not None:
            u, reasons = check_command(u, self.max_thrust)
            self.guard_counts["assist"].update(reasons)
            if u is None:
                fallback = "bad_command"
            elif frame.signed and self.key is None:
                fallback = "signed_no_key"
        if fallback is not None:
            self._fall_back(now, tick.trigger, fallback)
        out: list = []
        changed = fallback is None and u is not None and not np.array_equal(u, tick.u_h)
        raw = self._encode(frame, u, tick, now) if changed else None
        if tick.trigger == "pilot":
            self._emit_to_vehicle(frame, out, raw)
        elif raw is not None:
            self._insert(frame, raw, now, out)
        while self._held and not self._blocks(self._held[0][1]):
            self._forward(*self._held.popleft(), now, out)
        return out

    # -- inside --------------------------------------------------------------------------
    def _fall_back(self, now: float, trigger: str, reason: str) -> None:
        self.fallbacks.append(Fallback(now, trigger, reason))
        self.fallback_counts[reason.split(":")[0]] += 1

    def _blocks(self, intercept: bool) -> bool:
        """Whether a frame to the vehicle must wait for the pending tick."""
        return self._pending is not None and (intercept or self._pending.trigger == "pilot")

    def _to_vehicle(self, frame: Frame, intercept: bool, now: float, out: list) -> None:
        if self._held or self._blocks(intercept):
            self._held.append((frame, intercept))
        else:
            self._forward(frame, intercept, now, out)

    def _forward(self, frame: Frame, intercept: bool, now: float, out: list) -> None:
        attitude = True
        if frame.msgid == SET_ATTITUDE_TARGET:  # every command for the vehicle passes the guard
            frame, attitude = self._guard(frame)
            if frame is None:
                if intercept:
                    self._release_hold()
                return
        if not intercept:
            self._emit_to_vehicle(frame, out)
            return
        yaw = None if (x := self.state.x) is None else x[8]
        u_h = decode_attitude_target(frame, self.max_thrust, yaw) if attitude else None
        if u_h is None or not all(map(math.isfinite, u_h)):
            self._release_hold()
            self._fall_back(now, "pilot", "non_finite_pilot" if attitude else "rate_command")
            self._emit_to_vehicle(frame, out)
            return
        self._pilot_frame, self._pilot_u, self._pilot_at = frame, u_h, now
        self._pending = self._tick(now, u_h, x, 0.0, "pilot")
        self._pending_frame = frame
        out.append(self._pending)

    def _guard(self, frame: Frame) -> tuple[Frame | None, bool]:
        """A pilot's command as the vehicle may get it (maybe repaired), or ``None``: dropped and counted.

        The second value says whether it is an attitude (not a body-rate) command.
        """
        counts = self.guard_counts["pilot"]
        if not self._target_ok(frame):
            counts["bad_target"] += 1
            return None, False
        verdict = check_attitude_target(frame.payload)
        if verdict.drop is not None:
            counts[verdict.drop] += 1
            return None, False
        if verdict.payload is None:
            return frame, verdict.attitude
        if frame.signed and self.key is None:
            counts["cannot_resign"] += 1
            return None, False
        counts.update(verdict.repairs)
        raw = with_payload(frame, verdict.payload, self.key)
        if self._record is not None:
            self._record(raw)
        return parse_frame(raw), verdict.attitude

    def _read_buttons(self, frame: Frame) -> None:
        buttons, target = _BUTTONS(frame.payload)
        if target in (0, self.state.sysid):
            self.pressed |= buttons & ~self._buttons
            self._buttons = buttons

    def _target_ok(self, frame: Frame) -> bool:
        """PX4's rule for our vehicle (its system and autopilot, or 0); another system must live behind the vehicle link."""
        system, component = frame_target(frame)
        if system in (0, self.state.sysid):
            return component in (0, self.state.compid)
        return system in self.router.systems_behind(self.vehicle)

    def _release_hold(self) -> None:
        """The latest pilot command is not one the timer may hold: after it, the vehicle hears silence."""
        self._pilot_frame, self._pilot_u = None, None

    def _tick(self, now: float, u_h: np.ndarray, x: np.ndarray | None, age: float, trigger: str) -> Tick:
        state = self.state
        return Tick(now, u_h, x, age, trigger, state.age(now), state.armed, state.custom_mode)

    def _encode(self, frame: Frame, u: np.ndarray, tick: Tick, now: float) -> bytes | None:
        """``u`` encoded into ``frame``; ``None`` (a recorded fallback) if the guard would not send that as it is."""
        yaw = None if tick.x is None else tick.x[8]
        raw = encode_attitude_target(frame, u, self.max_thrust, yaw, self.key)
        verdict = check_attitude_target(raw[frame.header_len : frame.header_len + raw[1]])
        if verdict.drop is None and not verdict.repairs:
            return raw
        reason = verdict.drop or verdict.repairs[0]
        self.guard_counts["assist"][reason] += 1
        self._fall_back(now, tick.trigger, f"guard: {reason}")
        return None

    def _send_own(self, frames: list[bytes], out: list) -> None:
        """The companion's frames, in its own name and numbering, to the vehicle."""
        for raw in frames:
            if self._record is not None:
                self._record(raw)
            self._send(self.vehicle, raw, out)

    def _send(self, endpoint: str, raw: bytes, out: list) -> None:
        counters = self.counters[endpoint]
        counters.frames_out += 1
        counters.bytes_out += len(raw)
        out.append(Transmit(endpoint, raw))

    def _renumbered(self, frame: Frame, data: bytes) -> bytes:
        """``data`` (``frame``'s bytes or its re-encoding) numbered after what the core inserted in its source's name."""
        source = (frame.sysid, frame.compid)
        offset = self._seq_offset.get(source, 0)
        seq = (frame.seq + offset) & 0xFF
        self._last_seq[source] = seq
        return self._with_seq(data, frame, seq) if offset else data

    def _next_seq(self, source: tuple[int, int], last: int) -> int:
        """The sequence number of a frame the core inserts in ``source``'s name; later ones shift by one."""
        seq = (self._last_seq.get(source, last) + 1) & 0xFF
        self._seq_offset[source] = self._seq_offset.get(source, 0) + 1
        self._last_seq[source] = seq
        return seq

    def _emit_to_vehicle(self, frame: Frame, out: list, raw: bytes | None = None) -> None:
        """Send a pilot-side frame (or its re-encoding ``raw``) on, renumbered if needed."""
        self._send_new(self._renumbered(frame, frame.raw if raw is None else raw), frame, out)

    def _insert(self, template: Frame, raw: bytes, now: float, out: list) -> None:
        """A new command from the timer, in the name of the pilot whose frame it is based on.

        Signed, it cannot reuse the template's timestamp (the vehicle would take it for a
        replay): it goes out as the core's own signing stream.
        """
        seq = self._next_seq((template.sysid, template.compid), template.seq)
        data = self._with_seq(raw, template, seq)
        if template.signed:
            data = self._signer.sign(data, now + self.unix_offset)
        self._send_new(data, template, out)

    def _send_new(self, data: bytes, original: Frame, out: list) -> None:
        """To the vehicle; bytes that differ from what the pilot sent are recorded (the tlog)."""
        if data is not original.raw and self._record is not None:
            self._record(data)
        self._send(self.vehicle, data, out)

    def _with_seq(self, data: bytes, frame: Frame, seq: int) -> bytes:
        """``data`` with sequence number ``seq`` and a valid CRC/signature; else ``data`` itself."""
        extra = CRC_EXTRA.get(frame.msgid)
        if extra is None or (frame.signed and self.key is None):
            return data  # cannot be re-checksummed or re-signed: keep the pilot's numbering
        raw = bytearray(data)
        raw[4 if frame.version == 2 else 2] = seq
        with_crc(raw, frame.header_len, raw[1], extra)
        if frame.signed:
            resign(raw, self.key)
        return bytes(raw)
