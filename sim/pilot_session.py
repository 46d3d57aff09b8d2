"""A synthetic pilot flying a task over MAVLink, sans-IO: messages and time in, messages out.

``PilotSession`` is what ``copilot pilot`` runs: the same ``Pilots`` tracker that makes the
datasets, driven by the telemetry of a real MAVLink vehicle (the simulator, or anything
behind the co-pilot proxy) instead of by ``sim.dynamics`` directly::

    session = PilotSession(get_profile("novice-2"), get_task("C"))
    session.receive(msg, now)       # pymavlink messages from the vehicle
    session.poll(now)               # messages to send now (heartbeat, commands, setpoints)
    session.phase, session.report   # where it is; how it flew

The flight, phase by phase:

1. ``CONNECTING``: heartbeats out at 1 Hz until the vehicle's heartbeat and telemetry arrive.
2. ``ARMING``: idle setpoints (level, zero thrust) stream so PX4 accepts OFFBOARD; then
   ``MAV_CMD_DO_SET_MODE`` (custom mode, main mode 6: OFFBOARD) and
   ``MAV_CMD_COMPONENT_ARM_DISARM``, each repeated every second until accepted (a temporary
   refusal is tried again; five unanswered tries or a denial fail the flight).
3. ``TAKEOFF``: the pilot flies ``sim.tasks.takeoff()`` from where the vehicle stands up to
   the task's start (the task is flown relative to that horizontal spot). A co-pilot that
   guides it there says so (STATUSTEXT ``copilot.conventions.guide_text``); the pilot then
   holds at the start, as a trainee is told to, until the co-pilot's go (``go_text``, after
   its countdown), for at most ``GO_TIMEOUT``. A go heard earlier starts the task at once.
4. ``TASK``: one SET_ATTITUDE_TARGET per telemetry tick (ATTITUDE + LOCAL_POSITION_NED of
   the same ``time_boot_ms``): roll and pitch in the quaternion, ``body_yaw_rate``, thrust
   normalised by ``max_thrust``. The task's tick follows the vehicle's clock, so a lost
   datagram skips a tick rather than slowing the reference.
5. ``LANDING``: ``MAV_CMD_NAV_LAND``; done once the vehicle reports itself disarmed (PX4
   disarms after landing; the session disarms it itself if it sits landed and armed).

``input="manual"`` flies the same pilot through a gamepad as QGroundControl sends it
(``sim.joystick``): in ``ARMING`` it asks the vehicle for its stick parameters
(PARAM_REQUEST_READ, as QGroundControl downloads them on connect) and streams MANUAL_CONTROL
with the throttle low, switches to STABILIZED (main mode 7) and arms; from then on the
pilot's command of every telemetry tick is the gamepad position that asks for it in
Stabilized, sent every 40 ms of the vehicle's clock: QGroundControl's 25 Hz, truncated to its
1/1000 steps.
The weakness model is the same; only the wire differs.

Against an ArduCopter (its HEARTBEAT says ``MAV_AUTOPILOT_ARDUPILOTMEGA``) the pilot speaks its
dialect: it asks for the parameters ``copilot.mavlink.vehicle_model`` reads, switches to GUIDED
(mode 4), and writes each command as ArduCopter reads it (all body rates given, the yaw rate as
feed-forward; thrust, or the climb rate that asks for it, per ``GUID_OPTIONS``). With
``input="manual"`` it flies STABILIZE (mode 0) with ArduCopter's sticks (its RC calibration and
pilot parameters, ``copilot.mavlink.ardupilot_sticks``).

Whatever goes wrong ends in ``FAILED`` with the reason in ``report.error``: a refused
command, no vehicle within ``CONNECT_TIMEOUT``, telemetry silent for ``TELEMETRY_TIMEOUT``,
or the vehicle leaving OFFBOARD (STABILIZED) mid-flight (its failsafe). Messages from other systems are ignored.
"""

from __future__ import annotations

import enum
import logging
import math
from dataclasses import dataclass, field

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from copilot.mavlink.framing import parse_frame
from copilot.mavlink.params import VehicleParams
from copilot.mavlink import ardupilot_sticks
from copilot.mavlink.sticks import PARAM_NAMES, StickParams
from copilot.mavlink.vehicle_model import VehicleModel
from copilot.conventions import go_text, guide_text
from copilot.rotations import quaternion_from_euler
from sim.control import VEL_GAIN
from sim.dynamics import DT, MultirotorParams
from sim.joystick import JOYSTICK_HZ, ardupilot_joystick_axes, joystick_axes
from sim.pilots import PilotProfile, Pilots
from sim.tasks import SUBSKILLS, Task, takeoff
from sim.vehicle import IGNORE_PITCH_RATE, IGNORE_ROLL_RATE, FlightMode

GUIDED, STABILIZE = 4, 0  # the ArduCopter modes an attitude-target and a stick pilot fly in

__all__ = ["FlightReport", "Phase", "PilotSession"]

log = logging.getLogger(__name__)

HEARTBEAT_INTERVAL = 1.0  # s
COMMAND_RETRY = 1.0  # s between repeats of an unacknowledged command
COMMAND_TRIES = 5
TELEMETRY_TIMEOUT = 3.0  # s without a state sample before the flight is given up
CONNECT_TIMEOUT = 10.0  # s to hear a vehicle's heartbeat and telemetry at all
GO_TIMEOUT = 30.0  # s a guided pilot holds at the start for the co-pilot's go
IDLE_SETPOINTS = 10  # setpoints streamed before asking for OFFBOARD (PX4 wants a live stream)
SETPOINT_MASK = IGNORE_ROLL_RATE | IGNORE_PITCH_RATE  # attitude + yaw rate + thrust
TICK_MS = round(DT * 1000)
_NOT_VEHICLES = (mavlink.MAV_TYPE_GCS, mavlink.MAV_TYPE_ONBOARD_CONTROLLER)
INPUTS = ("attitude", "manual")
STICK_MS = round(1000 / JOYSTICK_HZ)  # ms of the vehicle's clock between MANUAL_CONTROLs
THROTTLE_LOW = (0, 0, 0, 0)  # gamepad centred, throttle down: what arming in Stabilized needs


class Phase(enum.Enum):
    CONNECTING = "connecting"
    ARMING = "arming"
    TAKEOFF = "takeoff"
    TASK = "task"
    LANDING = "landing"
    DONE = "done"
    FAILED = "failed"


@dataclass
class FlightReport:
    """How the flight went: what was flown and how closely, m."""

    profile: str
    task: str
    ticks: int = 0  # task ticks commanded
    skipped: int = 0  # task ticks with no telemetry (lost datagrams)
    squared_error: dict[str, float] = field(default_factory=dict)  # per sub-skill sum of |p - p_ref|^2
    counts: dict[str, int] = field(default_factory=dict)
    error: str | None = None

    @property
    def rmse(self) -> float:
        """Position RMSE over the task, m."""
        total = sum(self.counts.values())
        return math.sqrt(sum(self.squared_error.values()) / total) if total else math.nan

    def rmse_by_subskill(self) -> dict[str, float]:
        return {s: math.sqrt(self.squared_error[s] / self.counts[s]) for s in SUBSKILLS if self.counts.get(s)}

    def summary(self) -> str:
        if self.error:
            return f"{self.profile} on task {self.task}: FAILED after {self.ticks} ticks: {self.error}"
        parts = ", ".join(f"{s} {v:.3f}" for s, v in self.rmse_by_subskill().items())
        return (f"{self.profile} flew task {self.task}: {self.ticks} ticks ({self.skipped} without telemetry), "
                f"position RMSE {self.rmse:.3f} m ({parts})")


@dataclass
class _Command:
    command: int
    params: tuple[float, ...]
    sent_at: float = -math.inf
    tries: int = 0


class PilotSession:
    """One pilot, one task, one vehicle; see the module docstring."""

    def __init__(
        self,
        profile: PilotProfile,
        task: Task,
        seed: int = 0,
        params: MultirotorParams = MultirotorParams(),
        target_system: int | None = None,
        input: str = "attitude",
    ):
        if input not in INPUTS:
            raise ValueError(f"input must be one of {', '.join(INPUTS)}; got {input!r}")
        self.profile, self.task, self.params = profile, task, params
        self.input = input
        self.flight_mode = FlightMode.STABILIZED if input == "manual" else FlightMode.OFFBOARD
        self.vehicle_params = VehicleParams()  # what the vehicle told of its parameters (manual input, ArduPilot)
        self.model = VehicleModel(self.vehicle_params.values)  # the autopilot the setpoints are written for
        self._stick_params: StickParams | None = None
        self._params_asked_at = -math.inf
        self._next_stick_ms = -1  # the vehicle's time_boot_ms from which the next MANUAL_CONTROL is due
        self.rng = np.random.default_rng(seed)
        self.target: tuple[int, int] | None = (target_system, 0) if target_system else None
        self.phase = Phase.CONNECTING
        self.report = FlightReport(profile.name, task.name)
        self.armed = False
        self.mode: int | None = None  # the vehicle's custom_mode
        self._mav = mavlink.MAVLink(None)  # builds messages; the runner packs them
        self._attitude: tuple[int, np.ndarray] | None = None
        self._position: tuple[int, np.ndarray] | None = None
        self._state: np.ndarray | None = None  # the latest full sample (12,), the vehicle's local NED
        self._state_ms = -1  # time_boot_ms of the last sample used
        self._fresh = False
        self._last_sample_at: float | None = None
        self._next_heartbeat = -math.inf
        self._started_at: float | None = None
        self._pending: _Command | None = None
        self._idle_sent = 0
        self._origin = np.zeros(2)  # horizontal spot the takeoff started from
        self._pilots: Pilots | None = None
        self._plan: Task | None = None
        self._tick = 0
        self._landed_since: float | None = None
        self.guided = False  # a co-pilot guides this flight to the start: its go starts the task
        self._go = False
        self._holding_since: float | None = None

    # ------------------------------------------------------------------ input

    def receive(self, msg, now: float) -> None:
        """Take one decoded message from the vehicle."""
        kind = msg.get_type()
        if kind == "STATUSTEXT" and self.target is not None and msg.get_srcSystem() == self.target[0]:
            # the vehicle's, or another of its components' (its co-pilot's guide, countdown and go)
            source = "vehicle" if msg.get_srcComponent() == self.target[1] else f"component {msg.get_srcComponent()}"
            log.info("%s: %s", source, msg.text)
            self._on_text(msg.text)
            return
        if kind == "BAD_DATA" or not self._from_vehicle(msg):
            return
        if kind == "HEARTBEAT":
            self.armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
            self.mode = msg.custom_mode
            self.model.heartbeat(parse_frame(bytes(msg.get_msgbuf())))
            self.vehicle_params.bytewise = self.model.bytewise
        elif kind == "ATTITUDE":
            self._attitude = (msg.time_boot_ms, np.array([msg.roll, msg.pitch, msg.yaw, msg.rollspeed, msg.pitchspeed, msg.yawspeed]))
        elif kind == "LOCAL_POSITION_NED":
            self._position = (msg.time_boot_ms, np.array([msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz]))
        elif kind == "COMMAND_ACK":
            self._on_ack(msg)
        elif kind == "PARAM_VALUE" and (self.input == "manual" or self.ardupilot):
            self.vehicle_params.sysid = self.target[0]
            self.vehicle_params.update(parse_frame(bytes(msg.get_msgbuf())))
        if kind in ("ATTITUDE", "LOCAL_POSITION_NED"):
            self._take_sample(now)

    def _from_vehicle(self, msg) -> bool:
        """Adopt the first vehicle that beats (of ``target_system`` if given); ignore everyone else."""
        source = (msg.get_srcSystem(), msg.get_srcComponent())
        unknown = self.target is None or (self.target[1] == 0 and source[0] == self.target[0])
        if unknown and msg.get_type() == "HEARTBEAT" and msg.type not in _NOT_VEHICLES:
            self.target = source
            log.info("vehicle %d/%d found", *source)
        return source == self.target

    def _on_text(self, text: str) -> None:
        if text == guide_text(self.task.name):
            self.guided = True
        elif text == go_text(self.task.name) and self.phase in (Phase.ARMING, Phase.TAKEOFF):
            self._go = True

    def _take_sample(self, now: float) -> None:
        if self._attitude is None or self._position is None or self._attitude[0] != self._position[0]:
            return
        ms = self._attitude[0]
        if ms <= self._state_ms:
            return
        state = np.concatenate([self._position[1], self._attitude[1]])
        if not np.isfinite(state).all():
            return
        if self._state_ms >= 0 and self.phase in (Phase.TAKEOFF, Phase.TASK):
            lost = max(0, round((ms - self._state_ms) / TICK_MS) - 1)  # ticks whose telemetry never came
            self._tick += lost
            if self.phase is Phase.TASK:
                self.report.skipped += lost
        self._state, self._state_ms, self._fresh = state, ms, True
        self._last_sample_at = now

    def _on_ack(self, msg) -> None:
        pending = self._pending
        if pending is None or msg.command != pending.command:
            return
        if msg.result == mavlink.MAV_RESULT_ACCEPTED:
            self._pending = None
            self._after_accepted(pending.command)
        elif msg.result not in (mavlink.MAV_RESULT_TEMPORARILY_REJECTED, mavlink.MAV_RESULT_IN_PROGRESS):
            self.fail(f"command {pending.command} refused (MAV_RESULT {msg.result})")

    def _after_accepted(self, command: int) -> None:
        if command == mavlink.MAV_CMD_DO_SET_MODE:
            self._pending = _Command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (1.0,))

    # ------------------------------------------------------------------ output

    def poll(self, now: float) -> list:
        """Messages to send at ``now``; call after every receive and on a steady timer."""
        out = []
        if now >= self._next_heartbeat:
            out.append(self._mav.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0))
            self._next_heartbeat = now + HEARTBEAT_INTERVAL
        if self.phase in (Phase.DONE, Phase.FAILED):
            return out
        self._started_at = now if self._started_at is None else self._started_at
        if self._last_sample_at is not None and now - self._last_sample_at > TELEMETRY_TIMEOUT:
            self.fail(f"no telemetry for {TELEMETRY_TIMEOUT:g} s")
            return out
        if self.phase is Phase.CONNECTING and now - self._started_at > CONNECT_TIMEOUT:
            self.fail(f"no vehicle heard within {CONNECT_TIMEOUT:g} s")
            return out
        self._advance_phase(now)
        if self.phase is Phase.ARMING and self.input == "manual" and self._stick_params is None:
            out += self._ask_stick_params(now)
        if self.phase is Phase.ARMING and self.ardupilot and self.model.unknown:
            out += self._ask_params(self.model.unknown, now)
        if self._fresh and self.phase in (Phase.ARMING, Phase.TAKEOFF, Phase.TASK):
            out += self._setpoint()
            self._fresh = False
        if self._pending is not None and now - self._pending.sent_at >= COMMAND_RETRY:
            if self._pending.tries >= COMMAND_TRIES:
                self.fail(f"command {self._pending.command} not accepted after {COMMAND_TRIES} tries")
                return out
            self._pending.sent_at, self._pending.tries = now, self._pending.tries + 1
            out.append(self._mav.command_long_encode(
                *self.target, self._pending.command, 0, *self._pending.params, *[0.0] * (7 - len(self._pending.params))
            ))
        return out

    @property
    def ardupilot(self) -> bool:
        """The vehicle is an ArduCopter: GUIDED (4) instead of OFFBOARD, its attitude-target semantics."""
        return self.model.flavour == "ardupilot"

    def _advance_phase(self, now: float) -> None:
        flying = self._ardupilot_mode if self.ardupilot else self.flight_mode.custom_mode
        if self.phase is Phase.CONNECTING and self.target is not None and self._state is not None:
            self.phase = Phase.ARMING
        elif self.phase is Phase.ARMING:
            ready = self._idle_sent >= IDLE_SETPOINTS and (self.input == "attitude" or self._stick_params is not None)
            ready = ready and not (self.ardupilot and self.model.unknown)
            if ready and self._pending is None and not (self.armed and self.mode == flying):
                if self.mode != flying:
                    main_mode = float(flying if self.ardupilot else self.flight_mode.value[0])
                    self._pending = _Command(mavlink.MAV_CMD_DO_SET_MODE, (mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main_mode))
                else:
                    self._pending = _Command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (1.0,))
            if self.armed and self.mode == flying and self._pending is None:
                self._origin = self._state[:2].copy()
                self._start(Phase.TAKEOFF, takeoff())
        elif self.phase in (Phase.TAKEOFF, Phase.TASK):
            if self.mode != flying or not self.armed:
                self.fail(f"the vehicle left {self.flight_mode.name} mid-flight (failsafe or another client)")
            elif self.phase is Phase.TAKEOFF and (self._go or self._tick >= len(self._plan) and not self.guided):
                self._start(Phase.TASK, self.task)
            elif self._tick >= len(self._plan):
                if self.phase is Phase.TAKEOFF:  # held at the start (the plan's last tick) for the go
                    self._holding_since = now if self._holding_since is None else self._holding_since
                    if now - self._holding_since > GO_TIMEOUT:
                        self.fail(f"no go from the co-pilot within {GO_TIMEOUT:g} s at the start")
                else:
                    self.phase = Phase.LANDING
                    self._pending = _Command(mavlink.MAV_CMD_NAV_LAND, ())
                    log.info("%s", self.report.summary())
        elif self.phase is Phase.LANDING and self._pending is None:
            if not self.armed:
                self.phase = Phase.DONE
            elif self._state is not None and -self._state[2] < 0.05 and np.abs(self._state[3:6]).max() < 0.05:
                self._landed_since = now if self._landed_since is None else self._landed_since
                if now - self._landed_since > 3.0:
                    self._pending = _Command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (0.0,))

    def _start(self, phase: Phase, plan: Task) -> None:
        log.info("%s: %s (%d ticks)", self.profile.name, phase.value, len(plan))
        self.phase, self._plan, self._tick = phase, plan, 0
        self._pilots = Pilots([self.profile], plan, self.rng, self.params)

    @property
    def _ardupilot_mode(self) -> int:
        return STABILIZE if self.input == "manual" else GUIDED

    def _ask_stick_params(self, now: float) -> list:
        """PARAM_REQUEST_READ for each stick parameter not heard yet (PX4's, or ArduCopter's), once a second."""
        values = self.vehicle_params.values
        missing = self.vehicle_params.missing(ardupilot_sticks.param_names(values) if self.ardupilot else PARAM_NAMES)
        if not missing:
            kind = ardupilot_sticks.CopterSticks if self.ardupilot else StickParams
            self._stick_params = kind.from_params(values)
            return []
        return self._ask_params(missing, now)

    def _ask_params(self, missing: list[str], now: float) -> list:
        if now - self._params_asked_at < COMMAND_RETRY:
            return []
        self._params_asked_at = now
        return [self._mav.param_request_read_encode(*self.target, name.encode(), -1) for name in missing]

    def _setpoint(self) -> list:
        """This telemetry tick's command: a SET_ATTITUDE_TARGET, or a MANUAL_CONTROL every STICK_MS of the vehicle's clock."""
        state = self._state
        if self.phase is Phase.ARMING:
            roll = pitch = yaw_rate = thrust = 0.0
        else:
            relative = state.copy()
            relative[:2] -= self._origin
            k = self._tick
            roll, pitch, yaw_rate, thrust = self._pilots.command(relative[None], k)[0]
            if self.phase is Phase.TASK:
                self._record(relative, k)
            self._tick += 1
        if self.input == "manual":
            if self._state_ms < self._next_stick_ms:
                return []
            self._next_stick_ms = max(self._next_stick_ms + STICK_MS, self._state_ms)
            if self.phase is Phase.ARMING:
                self._idle_sent += 1
                axes = THROTTLE_LOW
            else:
                encode = ardupilot_joystick_axes if self.ardupilot else joystick_axes
                axes = encode((roll, pitch, yaw_rate, thrust), self._stick_params, self.params.max_thrust)
            return [self._mav.manual_control_encode(self.target[0], *axes, 0)]
        if self.phase is Phase.ARMING:
            self._idle_sent += 1
        q = quaternion_from_euler(float(roll), float(pitch), float(state[8]))
        if self.ardupilot:
            return [self._ardupilot_setpoint(q, float(roll), float(pitch), float(yaw_rate), float(thrust))]
        return [self._mav.set_attitude_target_encode(
            self._state_ms, *self.target, SETPOINT_MASK, q, 0.0, 0.0, float(yaw_rate),
            min(max(float(thrust) / self.params.max_thrust, 0.0), 1.0),
        )]

    def _ardupilot_setpoint(self, q, roll: float, pitch: float, yaw_rate: float, thrust: float):
        """ArduCopter's GUIDED target: the heading held, the yaw rate as feed-forward (all body rates given,
        as it needs), thrust as thrust or (GUID_OPTIONS) as the climb rate its altitude loop turns into it."""
        last = thrust
        if self.model.vertical == "climb_rate":
            p, lift = self.params, max(math.cos(roll) * math.cos(pitch), 0.1)
            last = -self._state[5] + (thrust * lift / p.mass - p.gravity) / VEL_GAIN
        return self._mav.set_attitude_target_encode(
            self._state_ms, *self.target, 0, q, 0.0, 0.0, yaw_rate, self.model.thrust_field(last, roll, pitch))

    def _record(self, state: np.ndarray, k: int) -> None:
        k = self.task.at(k)
        subskill = SUBSKILLS[self.task.subskill[k]]
        squared = float(np.sum((state[:3] - self.task.position[k]) ** 2))
        self.report.squared_error[subskill] = self.report.squared_error.get(subskill, 0.0) + squared
        self.report.counts[subskill] = self.report.counts.get(subskill, 0) + 1
        self.report.ticks += 1

    def fail(self, reason: str) -> None:
        """Give the flight up (the runner's timeout uses this too)."""
        log.error("flight failed in %s: %s", self.phase.value, reason)
        self.phase, self.report.error, self._pending = Phase.FAILED, reason, None
