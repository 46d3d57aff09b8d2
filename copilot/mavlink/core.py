"""The proxy's protocol core, sans-IO: bytes in from named endpoints, bytes out, ticks for the assist.

``ProxyCore.receive(endpoint, data, now)`` parses what one endpoint sent, records and routes
every frame, and returns what to do, in order: ``Transmit(endpoint, data)`` items to send and,
when a pilot's SET_ATTITUDE_TARGET or MANUAL_CONTROL heads for the vehicle, a ``Tick`` the
assist must answer (``Tick.input`` says which). That is the one interception point; every other
frame leaves as its original bytes.
``timer(now)`` is the fixed-rate (50 Hz) tick: it asks the assist whether to send a command
from the latest pilot command (zero-order hold) and state, while that command is fresh, and
(with ``heartbeat``) sends the co-pilot's HEARTBEAT to the pilot links once a second.
``finish(tick, u, now, fallback=None)`` takes the assist's answer (``None``: no change) or the
reason it has none, and returns the transmissions. The caller owns clocks, sockets and the
assist's time budget; nothing here blocks or raises on input.

While a pilot tick is out, later frames to the vehicle wait behind it, so the vehicle sees
every pilot stream in order. What the core adds (the commands the timer inserts, the
announcements, the heartbeat) is the co-pilot's own (``copilot.mavlink.component``): its own
source ids and sequence, so no frame it does not change is altered, and a frame it changes
(a blended or repaired pilot command) keeps the pilot's header.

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

Sticks. A pilot's MANUAL_CONTROL or RC_CHANNELS_OVERRIDE passes the guard (``check_manual_control``;
its target system must be our vehicle's or 0, as PX4 checks, or a system behind the vehicle link),
then the ``StickCodec`` of the vehicle's flavour (``sticks``: PX4's, ArduCopter's) reads it as u_h
with the vehicle's *own* parameters, which
``params`` learns from the vehicle's PARAM_VALUE frames as they pass, in the stick mode the
vehicle's heartbeat says it flies. Those it has not heard the co-pilot asks for itself, as its
own component (PARAM_REQUEST_READ, at most once every ``PARAM_RETRY`` s while sticks come).
Until all of them are known, in a mode the codec does not read, or with an axis ``INT16_MAX``
(invalid), the frame goes out unchanged and the fallback says why (``no_stick_params``,
``not_stick_mode``, ``invalid_axis``, ``unread_input``). The answer u is encoded back into the
pilot's frame (every other field kept), clamped to the stick ranges; a u that encodes to the
pilot's own sticks sends the pilot's bytes. The timer's held sticks are the co-pilot's own
MANUAL_CONTROL, like its held attitude targets; an ArduCopter hears sticks only from its ground
station, so there the timer's ticks send nothing.

``companion`` (None, or an object with ``msgids``, ``address``, ``receive(frame, now)`` and
``timer(now)``) is a part of the co-pilot that speaks to the vehicle as its own component
(``copilot.skills.task_mission``): it sees the vehicle's frames of ``msgids``, and those
addressed to ``address`` go to it alone; the messages it returns, ``(msgid, payload)`` pairs
from ``receive`` and from ``timer`` on each fixed-rate tick, go to the vehicle framed once, as
the co-pilot's own (one sequence and one signing stream for all it sends the vehicle).

Gamepad buttons: the ``buttons`` of every pilot MANUAL_CONTROL for our vehicle are read (the
frame goes on as it came), and a button going down is kept in ``pressed`` until
``take_pressed()`` (the co-pilot's "go" button, ``copilot.service``).

``announce(text, now)`` makes a STATUSTEXT from the co-pilot's component for every pilot link.

The vehicle (``copilot.mavlink.vehicle_model``). ``model`` reads the vehicle autopilot's
HEARTBEAT and the parameters that pass: attitude targets are decoded and encoded as that
autopilot flies them (PX4 or ArduPilot), with the vehicle's own hover thrust and limits, which
every ``Tick`` carries (``limits``, ``vertical``) for the assist. On the first heartbeat of an
autopilot the core asks it, as its own component, for the parameters the model reads. What the
model cannot read (another autopilot, a fixed wing, an unknown mode, unpublished parameters the
user did not confirm defaults for) passes through untouched (fallback ``passthrough: why``), and
the reason goes to the pilot links once, as a STATUSTEXT, when it first holds on a heartbeat.
With ``assume_defaults`` None the core presumes the built-in PX4 vehicle of ``max_thrust``
whatever heartbeats say, and asks for nothing: the sans-IO tests' vehicle (the proxy always
says True or False).
"""

from __future__ import annotations

import math
from collections import Counter, deque
from dataclasses import dataclass
from typing import NamedTuple, Protocol

import numpy as np

from .attitude import SET_ATTITUDE_TARGET
from .component import Component
from .dialect import field_reader
from .framing import Frame, FrameDropped, FrameParser, parse_frame
from .guard import Verdict, check_attitude_target, check_command, check_manual_control, check_rc_channels_override
from .manual_control import MANUAL_CONTROL, manual_target
from .params import PARAM_REQUEST_READ, PARAM_VALUE, VehicleParams, request_read
from .payload import with_payload
from .rc_override import RC_CHANNELS_OVERRIDE
from .routing import Router, frame_target
from .signing import SignatureCheck, check_key, resign
from .state import HEARTBEAT, STATE_MSGIDS, StateEstimate
from .vehicle_model import Limits, VehicleModel

__all__ = ["ProxyCore", "Transmit", "Tick", "Fallback", "EndpointCounters", "StickCodec"]

_BUTTONS = field_reader(MANUAL_CONTROL, ("buttons", "target"))
MAV_SEVERITY_WARNING, MAV_SEVERITY_INFO = 4, 6
HEARTBEAT_PERIOD = 1.0  # s, the co-pilot's HEARTBEAT to the pilot links
_STICKS = frozenset((MANUAL_CONTROL, RC_CHANNELS_OVERRIDE))  # a pilot's sticks
_COMMANDS = _STICKS | {SET_ATTITUDE_TARGET}  # what the assist may change
PARAM_RETRY = 1.0  # s between the co-pilot's requests for the stick parameters it lacks
PARAM_WAIT = 2.0  # s after asking for the vehicle's parameters before their absence is announced


def _target_system(frame: Frame) -> int:
    """The system a command names (MANUAL_CONTROL's ``target`` has no component)."""
    return manual_target(frame.payload) if frame.msgid == MANUAL_CONTROL else frame_target(frame)[0]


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
    custom_mode: int | None = None  # and this mode, as PX4 encodes it (main mode in bits 16-23; ``VehicleModel``)
    input: str = "attitude"  # what the pilot flies: "attitude" (SET_ATTITUDE_TARGET) or "sticks" (MANUAL_CONTROL)
    stick_mode: str | None = None  # sticks: how the vehicle reads them ("stabilized", "altitude")
    vertical: str = "thrust"  # u_h's last entry: "thrust" (N) or "climb_rate" (m/s, up: ALTCTL sticks, ArduCopter)
    limits: Limits | None = None  # the vehicle's limits as the model knows them now

    # Both triggers come: a 50 Hz pilot gives a pilot tick per frame and timer ticks between
    # them, a 20 Hz one mostly timer ticks. An assist acting once per 20 ms can skip timer
    # ticks with a small pilot_age (the pilot tick just answered) and fill in the rest.


@dataclass(frozen=True, slots=True)
class Fallback:
    """The pilot's command went out unchanged (or the tick sent nothing) because of ``reason``."""

    now: float
    trigger: str
    reason: str  # "late", "busy", "raised: ...", "bad_command", "non_finite_pilot", "signed_no_key",
    # "rate_command" (a body-rate command: the co-pilot blends attitudes), "refused_mask" (one the vehicle refuses),
    # "passthrough: ..." (a vehicle the co-pilot cannot read), "guard: ..." (its encoding failed the guard),
    # sticks: "no_stick_mapping", "no_stick_params", "bad_stick_params", "not_stick_mode", "invalid_axis",
    # "unread_input", "ignored_by_vehicle"
    # (module docstring)


class StickCodec(Protocol):
    """One autopilot's stick semantics: a stick frame <-> u = [roll, pitch, yaw_rate, thrust_N or climb rate]."""

    inputs: frozenset[int]  # the stick messages the codec reads

    def param_names(self, params: dict[str, float]) -> tuple[str, ...]:
        """The vehicle parameters the mapping needs, given those known so far."""

    def stick_mode(self, custom_mode: int | None) -> str | None:
        """How the vehicle in ``custom_mode`` reads the sticks, or None (not a mode the codec reads)."""

    def read(self, frame: Frame, params: dict[str, float], mode: str, limits: Limits) -> tuple:
        """(u_h, None) of a stick frame, or (None, why it cannot be read)."""

    def write(self, frame: Frame, u: np.ndarray, params: dict[str, float], mode: str, limits: Limits) -> bytes | None:
        """The payload of ``frame`` that asks for ``u`` (clamped to the sticks' ranges); None: the frame's own."""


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
        heartbeat: bool = False,
        record=None,
        sticks: dict[str, StickCodec] | None = None,
        assume_defaults: bool | None = None,
    ):
        """``record(raw)`` is called once per frame received and per frame the core makes.

        ``sticks``: how to read stick frames, a codec per vehicle flavour (``stick_codec.stick_codecs()``);
        None: sticks pass through (``no_stick_mapping``).

        ``unix_offset``: Unix time minus ``now`` (s), the signing timestamps' wall clock.
        ``heartbeat``: the co-pilot heartbeats (a proxy with a co-pilot; a bare one adds nothing).
        ``assume_defaults``: whether the user confirmed the documented defaults for what the vehicle
        does not publish; None: presume the built-in PX4 vehicle (module docstring).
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
        # the co-pilot's own component, one sequence (and signing stream) per side
        self._own = {"pilot": Component(vehicle_sysid, key=pilot_key), "vehicle": Component(vehicle_sysid, key=self.key)}
        self.heartbeat = heartbeat
        self._heartbeat_due = -math.inf
        self._resign_all = pilot_key is not None and check_key(pilot_key) != self.key
        self.unix_offset = unix_offset
        self.signing_drops: Counter[str] = Counter()  # pilot frames refused, by reason
        self._record = record
        self.router = Router([*pilots, vehicle])
        self.state = StateEstimate(vehicle_sysid)
        self.params = VehicleParams(vehicle_sysid)
        self.sticks = sticks
        self.model = VehicleModel(self.params.values, assume_defaults=assume_defaults is not False,
                                  presume_px4=assume_defaults is None, limits=Limits(max_thrust=max_thrust))
        self._ask_vehicle = assume_defaults is not None
        self._model_asked_at = -math.inf
        self._said: str | None = None  # the pass-through reason last announced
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
        self._stick_mode: str | None = None  # how the vehicle reads the held MANUAL_CONTROL
        self._params_asked_at = -math.inf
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
                if self.state.update(item, now) and item.msgid == HEARTBEAT:
                    self._vehicle_heartbeat(item, now, out)
            elif from_vehicle and item.msgid == PARAM_VALUE:
                self.params.update(item)
            elif item.msgid == MANUAL_CONTROL and endpoint in self.pilots:
                self._read_buttons(item)
            if from_vehicle and self.companion is not None and item.msgid in self.companion.msgids:
                self._send_own(self.companion.receive(item, now), now, out)
                if frame_target(item) == self.companion.address:
                    continue
            destinations = self.router.destinations(endpoint, item)
            if not destinations:
                counters.drops += 1
            for dest in destinations:
                if dest == self.vehicle:
                    frame = self._vehicle_signed(item) if self._resign_all and item.signed else item
                    self._to_vehicle(frame, item.msgid in _COMMANDS and self._for_our_vehicle(item, endpoint), now, out)
                else:
                    self._send(dest, item.raw, out)
        return out

    def _vehicle_signed(self, frame: Frame) -> Frame:
        """A pilot's signed frame with the vehicle key's signature instead (the two keys differ)."""
        raw = bytes(resign(bytearray(frame.raw), self.key))
        return Frame(raw, frame.version, frame.msgid, frame.sysid, frame.compid, frame.seq, frame.header_len,
                     frame.payload_len, True, frame.checked)

    def _for_our_vehicle(self, frame: Frame, endpoint: str) -> bool:
        """A pilot's command to the vehicle whose state we track (not another system on its link)."""
        if endpoint not in self.pilots:
            return False
        return _target_system(frame) in (0, self.state.sysid)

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

    def missing_stick_params(self) -> list[str]:
        """The vehicle parameters the stick codec of the vehicle's flavour needs and has not heard."""
        return self.params.missing(self._codec().param_names(self.params.values))

    def send_failed(self, endpoint: str) -> None:
        self.counters[endpoint].drops += 1

    def announce(self, text: str, now: float, severity: int = MAV_SEVERITY_INFO) -> list:
        """A MAVLink 2 STATUSTEXT (text cut to 50 bytes) from the co-pilot to every pilot link."""
        return self._to_pilots(self._own["pilot"].statustext(text, severity, now + self.unix_offset))

    def timer(self, now: float) -> list:
        """The fixed-rate tick: a ``Tick`` for the assist (or nothing), after a heartbeat when one is due."""
        out: list = []
        if self.heartbeat and now >= self._heartbeat_due:
            self._heartbeat_due = now + HEARTBEAT_PERIOD
            out = self._to_pilots(self._own["pilot"].heartbeat(now + self.unix_offset))
        if self.companion is not None:
            self._send_own(self.companion.timer(now), now, out)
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
            u, reasons = check_command(u, *self._thrust_range(tick))
            self.guard_counts["assist"].update(reasons)
            if u is None:
                fallback = "bad_command"
            elif frame.signed and self.key is None:
                fallback = "signed_no_key"
        if fallback is not None:
            self._fall_back(now, tick.trigger, fallback)
        out: list = []
        changed = fallback is None and u is not None and not np.array_equal(u, tick.u_h)
        changed = changed and not (tick.trigger == "timer" and self._unheld(frame))
        payload = self._encode(frame, u, tick, now) if changed else None
        if tick.trigger == "pilot":
            self._emit_to_vehicle(frame, out, None if payload is None else with_payload(frame, payload, self.key))
        elif payload is not None:
            self._insert(frame.msgid, payload, now, out)
        while self._held and not self._blocks(self._held[0][1]):
            self._forward(*self._held.popleft(), now, out)
        return out

    # -- inside --------------------------------------------------------------------------
    def _unheld(self, frame: Frame) -> bool:
        """ArduCopter hears sticks only from its ground station's system id (SYSID_MYGCS), so the co-pilot's
        own stick frames would be ignored: its sticks are the pilot's frames, edited; the timer's ticks
        still come (the assist decides on them) but send nothing."""
        return frame.msgid in _STICKS and self.model.flavour == "ardupilot"

    def _codec(self) -> StickCodec | None:
        """The stick codec of the vehicle's flavour (PX4's before the first heartbeat)."""
        return None if self.sticks is None else self.sticks.get(self.model.flavour or "px4")

    def _thrust_range(self, tick: Tick) -> tuple[float, float]:
        """(high, low) of the co-pilot's last command entry: thrust in newtons, or a climb rate (the encoding clamps)."""
        if tick.vertical == "climb_rate":
            return math.inf, -math.inf
        return self.max_thrust if tick.limits is None else tick.limits.max_thrust, 0.0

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
        if frame.msgid in _COMMANDS:  # every command for the vehicle passes the guard
            guarded, attitude = self._guard(frame)
            if guarded is None:
                if intercept:
                    self._release_hold(frame)
                return
            frame = guarded
        if not intercept:
            self._emit_to_vehicle(frame, out)
            return
        u_h, stick_mode, reason = self._decode(frame, attitude)
        if reason is not None:
            self._release_hold(frame)
            self._fall_back(now, "pilot", reason)
            self._emit_to_vehicle(frame, out)
            if reason == "no_stick_params":
                self._ask_params(now, out)
            return
        self._pilot_frame, self._pilot_u, self._pilot_at, self._stick_mode = frame, u_h, now, stick_mode
        self._pending = self._tick(now, u_h, self.state.x, 0.0, "pilot")
        self._pending_frame = frame
        out.append(self._pending)

    def _ask_params(self, now: float, out: list) -> None:
        """PARAM_REQUEST_READ, as the co-pilot's own component, for each stick parameter not heard yet."""
        if now - self._params_asked_at < PARAM_RETRY:
            return
        self._params_asked_at = now
        self._request(self.missing_stick_params(), now, out)

    def _request(self, names, now: float, out: list) -> None:
        target = (self.state.sysid, self.state.compid)
        for name in names:
            raw = self._own["vehicle"].frame(PARAM_REQUEST_READ, request_read(name, target), now + self.unix_offset)
            self._send(self.vehicle, self._recorded(raw), out)

    def _vehicle_heartbeat(self, frame: Frame, now: float, out: list) -> None:
        """The model learns the autopilot; a new one is asked for its parameters, a new pass-through reason said."""
        model = self.model
        if model.heartbeat(frame):
            self.params.bytewise = model.bytewise
            if self._ask_vehicle:
                self._model_asked_at = now
                self._request(self.params.missing(model.param_names), now, out)
        reason = model.announced
        if reason is None or (model.unknown and now - self._model_asked_at < PARAM_WAIT):
            self._said = None if reason is None else self._said
        elif reason != self._said:
            self._said = reason
            out += self.announce(f"co-pilot off: {reason}", now, MAV_SEVERITY_WARNING)

    def _decode(self, frame: Frame, attitude: bool) -> tuple[np.ndarray | None, str | None, str | None]:
        """(u_h, stick mode, None) of a pilot's command, or (None, None, why it cannot be read)."""
        if frame.msgid == SET_ATTITUDE_TARGET:
            if (why := self.model.passthrough) is not None:
                return None, None, f"passthrough: {why}"
            yaw = None if (x := self.state.x) is None else x[8]
            if not attitude:
                return None, None, "rate_command"
            u_h = self.model.decode(frame, yaw)
            if u_h is None:  # a mask the vehicle refuses (ArduCopter: some body rates ignored, not all)
                return None, None, "refused_mask"
            if not all(map(math.isfinite, u_h)):
                return None, None, "non_finite_pilot"
            return u_h, None, None
        if (why := self.model.stick_passthrough) is not None:
            return None, None, f"passthrough: {why}"
        codec = self._codec()
        if codec is None:
            return None, None, "no_stick_mapping"
        if frame.msgid not in codec.inputs:  # PX4 takes an RC override as a radio receiver's input
            return None, None, "unread_input"
        if self.params.missing(codec.param_names(self.params.values)):
            return None, None, "no_stick_params"
        mode = codec.stick_mode(self.state.custom_mode)
        if mode is None:
            return None, None, "not_stick_mode"
        u_h, reason = codec.read(frame, self.params.values, mode, self.model.limits)
        if reason is not None:
            return None, None, reason
        return np.asarray(u_h, dtype=float), mode, None

    def _guard(self, frame: Frame) -> tuple[Frame | None, bool]:
        """A pilot's command as the vehicle may get it (maybe repaired), or ``None``: dropped and counted.

        The second value says whether it is an attitude (not a body-rate) command.
        """
        counts = self.guard_counts["pilot"]
        if not self._target_ok(frame):
            counts["bad_target"] += 1
            return None, False
        verdict = self._verdict(frame.msgid, frame.payload)
        if verdict.drop is not None:
            counts[verdict.drop] += 1
            return None, False
        if verdict.payload is None:
            return frame, verdict.attitude
        if frame.signed and self.key is None:
            counts["cannot_resign"] += 1
            return None, False
        counts.update(verdict.repairs)
        raw = self._recorded(with_payload(frame, verdict.payload, self.key))
        return parse_frame(raw), verdict.attitude

    @staticmethod
    def _verdict(msgid: int, payload: bytes) -> Verdict:
        if msgid == MANUAL_CONTROL:
            return check_manual_control(payload)
        if msgid == RC_CHANNELS_OVERRIDE:
            return check_rc_channels_override(payload)
        return check_attitude_target(payload)

    def _read_buttons(self, frame: Frame) -> None:
        buttons, target = _BUTTONS(frame.payload)
        if target in (0, self.state.sysid):
            self.pressed |= buttons & ~self._buttons
            self._buttons = buttons

    def _target_ok(self, frame: Frame) -> bool:
        """PX4's rule for our vehicle (its system and autopilot, or 0); another system must live behind the vehicle link.

        Sticks name a system only: MANUAL_CONTROL has no component, and ArduPilot takes an RC override
        whatever its target component says.
        """
        if frame.msgid in _STICKS:
            system = _target_system(frame)
            return system in (0, self.state.sysid) or system in self.router.systems_behind(self.vehicle)
        system, component = frame_target(frame)
        if system in (0, self.state.sysid):
            return component in (0, self.state.compid)
        return system in self.router.systems_behind(self.vehicle)

    def _release_hold(self, frame: Frame) -> None:
        """``frame``, the latest pilot command of its kind, is not one the timer may hold: after it, the
        vehicle hears silence from that input. A held command of the other kind stays held: a ground
        station's joystick frames beside an offboard app (PX4 flies the one its mode reads) must not
        stop the app's hold, nor the app's setpoints a stick pilot's."""
        if self._pilot_frame is None or self._pilot_frame.msgid == frame.msgid:
            self._pilot_frame, self._pilot_u = None, None

    def _tick(self, now: float, u_h: np.ndarray, x: np.ndarray | None, age: float, trigger: str) -> Tick:
        state = self.state
        sticks = self._pilot_frame.msgid in _STICKS
        return Tick(now, u_h, x, age, trigger, state.age(now), state.armed, self.model.px4_custom_mode,
                    "sticks" if sticks else "attitude", self._stick_mode if sticks else None,
                    self._vertical(sticks), self.model.limits)

    def _vertical(self, sticks: bool) -> str:
        """What u_h's last entry is: an attitude target's per the vehicle model, ALTCTL's throttle a climb rate."""
        if sticks:
            return "climb_rate" if self._stick_mode == "altitude" else "thrust"
        return self.model.vertical

    def _encode(self, frame: Frame, u: np.ndarray, tick: Tick, now: float) -> bytes | None:
        """``frame``'s payload with ``u`` encoded in; ``None`` (a recorded fallback) if the guard would not send that as it is.

        Sticks that encode to the pilot's own axes are ``None`` too: nothing changed.
        """
        if frame.msgid in _STICKS:
            payload = self._codec().write(frame, u, self.params.values, tick.stick_mode, tick.limits)
            if payload is None:
                return None
        else:
            yaw = None if tick.x is None else tick.x[8]
            payload = self.model.encode(frame, u, yaw)
        verdict = self._verdict(frame.msgid, payload)
        if verdict.drop is None and not verdict.repairs:
            return payload
        reason = verdict.drop or verdict.repairs[0]
        self.guard_counts["assist"][reason] += 1
        self._fall_back(now, tick.trigger, f"guard: {reason}")
        return None

    def _send_own(self, messages: list[tuple[int, bytes]], now: float, out: list) -> None:
        """The companion's messages to the vehicle, framed as the co-pilot's own: one sequence and
        one signing stream for everything the co-pilot sends the vehicle."""
        for msgid, payload in messages:
            self._insert(msgid, payload, now, out)

    def _send(self, endpoint: str, raw: bytes, out: list) -> None:
        counters = self.counters[endpoint]
        counters.frames_out += 1
        counters.bytes_out += len(raw)
        out.append(Transmit(endpoint, raw))

    def _emit_to_vehicle(self, frame: Frame, out: list, raw: bytes | None = None) -> None:
        """Send a pilot-side frame on as it came, or its re-encoding ``raw`` (recorded: the tlog)."""
        self._send(self.vehicle, frame.raw if raw is None else self._recorded(raw), out)

    def _insert(self, msgid: int, payload: bytes, now: float, out: list) -> None:
        """A command from the timer, as the co-pilot's own frame (its ids, sequence and signing stream)."""
        raw = self._own["vehicle"].frame(msgid, payload, now + self.unix_offset)
        self._send(self.vehicle, self._recorded(raw), out)

    def _to_pilots(self, raw: bytes) -> list:
        """One of the co-pilot's own frames to every pilot link."""
        out: list = []
        for pilot in sorted(self.pilots):
            self._send(pilot, raw, out)
        self._recorded(raw)
        return out

    def _recorded(self, raw: bytes) -> bytes:
        if self._record is not None:
            self._record(raw)
        return raw
