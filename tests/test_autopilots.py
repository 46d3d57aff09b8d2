"""Autopilot awareness: the co-pilot reads PX4 and ArduCopter as each flies its commands, and nothing else.

The proxy's core sits between a pilot and the simulated vehicle (PX4 or ArduCopter flavour) in
one thread: every frame is a real MAVLink frame, carried as the sockets would carry it, the
vehicle and the core are the product's, and the clock is the vehicle's 50 Hz tick (lockstep), so
whole flights take seconds and repeat exactly.
"""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common

from bundles import trained_on_the_tasks
from copilot.conventions import DT
from copilot.mavlink.core import ProxyCore, Transmit
from copilot.mavlink.vehicle_model import ARDUCOPTER_MODES
from copilot.rotations import quaternion_from_euler
from copilot.vehicle_defaults import MAX_THRUST
from sim.ardupilot import ArduCopter
from sim.vehicle import Vehicle
from test_vehicle_udp import sim_process  # noqa: F401 (the fixture)

MAV_SEVERITY_WARNING = 4
STATUSTEXT = 253


class Bench:
    """A pilot, the proxy's core and a simulated vehicle, wired frame by frame; ``step()`` is one 20 ms tick.

    ``assist(tick)`` answers each tick the core asks (None: the pilot's command as it is).
    """

    def __init__(self, vehicle, assist=None, announce=None):
        self.vehicle, self.assist, self.announce = vehicle, assist, announce
        self.core = ProxyCore(["pilot"], "vehicle", max_thrust=MAX_THRUST, assume_defaults=False, heartbeat=True)
        self.pilot = common.MAVLink(None, 255, 190)
        self.at_pilot: list[bytes] = []
        self.ticks = []
        self.now = 0.0

    def _run(self, out) -> None:
        for item in out:
            if isinstance(item, Transmit):
                if item.endpoint == "vehicle":
                    self.vehicle.receive(item.data, self.now)
                else:
                    self.at_pilot.append(item.data)
                continue
            self.ticks.append(item)
            answer = None if self.assist is None else self.assist(item)
            u, fallback = (answer.u, answer.fallback) if hasattr(answer, "fallback") else (answer, None)
            self._run(self.core.finish(item, u, self.now, fallback))

    def step(self, ticks: int = 1) -> None:
        for _ in range(ticks):
            self.now = round(self.now + DT, 9)
            self.vehicle.advance(self.now)
            for raw in self.vehicle.frames_to_send():
                self._run(self.core.receive("vehicle", raw, self.now))
            self._run(self.core.timer(self.now))
            for text in self.announce() if self.announce else ():
                self._run(self.core.announce(text, self.now))

    def send(self, msg) -> None:
        self._run(self.core.receive("pilot", msg.pack(self.pilot), self.now))

    def texts(self, component: int = 191) -> list[str]:
        parser = common.MAVLink(None)
        messages = [parser.parse_char(raw) for raw in self.at_pilot]
        return [m.text for m in messages if m.get_type() == "STATUSTEXT" and m.get_srcComponent() == component]


def attitude_target(bench, roll, pitch, yaw, yaw_rate, thrust, mask=0):
    return bench.pilot.set_attitude_target_encode(0, 1, 1, mask, quaternion_from_euler(roll, pitch, yaw),
                                                  0.0, 0.0, yaw_rate, thrust)


def command(bench, cmd, *params):
    bench.send(bench.pilot.command_long_encode(1, 1, cmd, 0, *params, *[0.0] * (7 - len(params))))
    bench.step()


# -------------------------------------------------------------------------------------- pass-through


@pytest.mark.parametrize("autopilot, mav_type, custom_mode, why", [
    (common.MAV_AUTOPILOT_GENERIC, common.MAV_TYPE_QUADROTOR, 0, "autopilot generic: semantics unknown"),
    (common.MAV_AUTOPILOT_PX4, common.MAV_TYPE_FIXED_WING, 6 << 16, "fixed wing: not a multirotor"),
    (common.MAV_AUTOPILOT_ARDUPILOTMEGA, common.MAV_TYPE_GROUND_ROVER, 4, "ground rover: not a multirotor"),
    (common.MAV_AUTOPILOT_PX4, common.MAV_TYPE_QUADROTOR, 42 << 16, "px4 custom mode 2752512: unknown"),
], ids=["another autopilot", "fixed wing", "rover", "unknown mode"])
def test_a_vehicle_the_co_pilot_cannot_read_is_never_assisted_and_it_says_why(autopilot, mav_type, custom_mode, why):
    core = ProxyCore(["pilot"], "vehicle", max_thrust=MAX_THRUST, assume_defaults=True, heartbeat=True)
    vehicle, pilot = common.MAVLink(None, 1, 1), common.MAVLink(None, 255, 190)
    texts = []
    for second in range(3):
        beat = vehicle.heartbeat_encode(mav_type, autopilot, common.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | 128,
                                        custom_mode, 4).pack(vehicle)
        texts += [item.data for item in core.receive("vehicle", beat, float(second))
                  if item.endpoint == "pilot" and item.data != beat]
    assert len(texts) == 1  # said once, as the co-pilot's own STATUSTEXT
    said = common.MAVLink(None).parse_char(texts[0])
    assert (said.get_srcComponent(), said.severity) == (191, MAV_SEVERITY_WARNING) and why in said.text
    for k in range(20):  # every command as the pilot sent it, byte for byte, and no tick for the assist
        raw = pilot.set_attitude_target_encode(k, 1, 1, 0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.1, 0.6).pack(pilot)
        out = core.receive("pilot", raw, 3.0 + k * DT) + core.timer(3.0 + k * DT)
        assert [item.data for item in out if isinstance(item, Transmit) and item.endpoint == "vehicle"] == [raw]
        assert not [item for item in out if not isinstance(item, Transmit)]
    assert core.fallback_counts["passthrough"] == 20 and why in core.fallbacks[-1].reason
    assert why in core.model.health()["passthrough"]


def test_health_and_skills_say_why_a_vehicle_is_not_assisted():
    from copilot.api import CopilotState
    from copilot.proxy import PassThroughAssist, Proxy, ProxyConfig
    from copilot.skills.decision import DecisionConfig, DecisionCore

    proxy = Proxy(ProxyConfig(stats_every_s=0), PassThroughAssist())  # not started: its core is fed by hand
    vehicle = common.MAVLink(None, 1, 1)
    proxy.core.receive("vehicle", vehicle.heartbeat_encode(common.MAV_TYPE_FIXED_WING, common.MAV_AUTOPILOT_PX4,
                                                           1, 6 << 16, 4).pack(vehicle), 0.0)
    state = CopilotState(DecisionCore(None, DecisionConfig(mode="nsc")), proxy, clock=lambda: 0.1)
    health, skills = state.health(), state.skills()
    proxy.close()
    assert health["vehicle"]["autopilot"] == "px4" and "not a multirotor" in health["vehicle"]["passthrough"]
    assert skills["note"] == "no assistance: fixed wing: not a multirotor" and skills["alpha"] == 1.0


def test_a_px4_that_has_not_published_its_limits_is_passed_through_unless_the_user_confirms_the_defaults():
    vehicle = common.MAVLink(None, 1, 1)
    beat = vehicle.heartbeat_encode(2, common.MAV_AUTOPILOT_PX4, 1, 6 << 16, 4).pack(vehicle)
    hover = vehicle.param_value_encode(b"MPC_THR_HOVER", 0.45, 9, 4, 0).pack(vehicle)
    for confirmed in (False, True):
        core = ProxyCore(["pilot"], "vehicle", max_thrust=MAX_THRUST, assume_defaults=confirmed, heartbeat=True)
        asked = [item.data for item in core.receive("vehicle", beat, 0.0) if item.endpoint == "vehicle"]
        names = {common.MAVLink(None).parse_char(raw).param_id for raw in asked}  # asked once, as its own component
        assert names == {"MPC_THR_HOVER", "MPC_MAN_TILT_MAX", "MC_YAWRATE_MAX", "SIM_MASS"}
        core.receive("vehicle", hover, 0.1)
        assert core.model.unknown == ["MPC_MAN_TILT_MAX", "MC_YAWRATE_MAX"]  # a mass is not needed
        assert (core.model.passthrough is None) == confirmed
    health = core.model.health()
    assert health["assumed"] == ["MPC_MAN_TILT_MAX", "MC_YAWRATE_MAX"] and health["mass"].startswith("the model's")
    assert health["limits"]["max_thrust_n"] == pytest.approx(1.5 * 9.81 / 0.45, abs=1e-3)


# ------------------------------------------------------------------------------- the vehicle's parameters


@pytest.mark.parametrize("flavour", ["px4", "ardupilot"])
def test_changing_the_hover_thrust_parameter_changes_the_decoding(flavour):
    core = ProxyCore(["pilot"], "vehicle", max_thrust=MAX_THRUST, assume_defaults=True)
    vehicle, pilot = common.MAVLink(None, 1, 1), common.MAVLink(None, 255, 190)
    autopilot, mode, hover = ((common.MAV_AUTOPILOT_PX4, 6 << 16, "MPC_THR_HOVER") if flavour == "px4" else
                              (common.MAV_AUTOPILOT_ARDUPILOTMEGA, 20, "MOT_THST_HOVER"))
    core.receive("vehicle", vehicle.heartbeat_encode(2, autopilot, 1, mode, 4).pack(vehicle), 0.0)
    if flavour == "ardupilot":  # thrust as thrust, no angle boost: the hover parameter alone scales it
        for name, value in ((b"GUID_OPTIONS", 8), (b"ATC_ANGLE_BOOST", 0)):
            core.receive("vehicle", vehicle.param_value_encode(name, value, 6, 2, 0).pack(vehicle), 0.0)
    command = pilot.set_attitude_target_encode(0, 1, 1, 0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, 0.4)
    thrusts = []
    for value in (0.5, 0.4):
        core.receive("vehicle", vehicle.param_value_encode(hover.encode(), value, 9, 1, 0).pack(vehicle), 0.0)
        (tick,) = [item for item in core.receive("pilot", command.pack(pilot), 0.0) if not isinstance(item, Transmit)]
        core.finish(tick, None, 0.0)
        thrusts.append(tick.u_h[3])
        assert tick.limits.max_thrust == pytest.approx(tick.limits.mass * tick.limits.gravity / value)
    weight = core.model.limits.mass * core.model.limits.gravity
    assert thrusts == pytest.approx([0.4 / 0.5 * weight, 0.4 / 0.4 * weight], rel=1e-6)  # 0.4 is hover at 0.4


# ------------------------------------------------------------------------------- ArduCopter's GUIDED


def guided_and_airborne(bench) -> None:
    """Parameters in, GUIDED, armed, climbed to ~2 m on attitude targets."""
    bench.step(60)  # heartbeats: the core asks for the model's parameters and hears them
    assert bench.core.model.unknown == [] and bench.core.model.passthrough is not None  # LOITER: not guided
    command(bench, common.MAV_CMD_DO_SET_MODE, 1, 4)
    command(bench, common.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert bench.vehicle.armed and bench.vehicle.mode_number == 4
    bench.step(50)
    assert bench.core.model.passthrough is None
    climb = 0.75 if bench.core.model.vertical == "climb_rate" else 0.6
    for _ in range(150):
        bench.send(attitude_target(bench, 0.0, 0.0, 0.0, 0.0, climb))
        bench.step()
    assert -bench.vehicle.x[2] > 1.0


@pytest.mark.parametrize("guid_options", [0, 8], ids=["climb rate", "thrust"])
def test_arducopter_executes_the_u_h_the_co_pilot_decodes_and_the_u_it_encodes(guid_options):
    rng = np.random.default_rng(guid_options)
    answers = {}
    bench = Bench(ArduCopter(guid_options=guid_options), assist=lambda tick: answers.get("u"))
    guided_and_airborne(bench)
    assert bench.core.model.vertical == ("thrust" if guid_options else "climb_rate")
    vehicle = bench.vehicle
    for k in range(100):
        roll, pitch = rng.uniform(-0.3, 0.3, 2)
        yaw_rate, thrust = rng.uniform(-0.5, 0.5), rng.uniform(0.4, 0.7)
        heading = vehicle.x[8] + rng.uniform(-0.2, 0.2)
        mask = 7 if k % 2 else 0  # the heading alone, or the heading with the body rates as feed-forward
        blend = k % 3 == 2  # a co-pilot's u re-encoded into the pilot's frame
        answers["u"] = None
        before = len(bench.ticks)
        bench.send(attitude_target(bench, roll, pitch, heading, yaw_rate, thrust, mask))
        (tick,) = bench.ticks[before:]
        if blend:  # ask for another u than the pilot's: the vehicle must fly that one
            answers["u"] = tick.u_h + np.array([0.05, -0.05, 0.2, 0.3 if guid_options == 0 else 1.0])
            bench.send(attitude_target(bench, roll, pitch, heading, yaw_rate, thrust, mask))
            tick = bench.ticks[-1]
        bench.step()
        wanted = answers["u"] if blend else tick.u_h
        flown = vehicle.u.copy()
        if guid_options == 0:  # climb rate: what the altitude loop is asked for
            flown[3] = vehicle.climb_demand
        assert flown == pytest.approx(wanted, abs=2e-5), (k, mask, blend)
    assert set(bench.core.fallback_counts) == set()  # every command read, none passed unread


def test_arducopter_drops_a_mask_it_refuses_and_the_co_pilot_does_not_read_it():
    bench = Bench(ArduCopter())
    guided_and_airborne(bench)
    before = len(bench.ticks)
    for mask in (64, 128, 1):  # thrust ignored, attitude ignored, only the roll rate ignored
        bench.send(attitude_target(bench, 0.1, 0.0, 0.0, 0.0, 0.5, mask))
        bench.step()
    assert len(bench.ticks) == before and bench.vehicle.counters["mask_refused"] == 2
    assert bench.core.fallback_counts["refused_mask"] == 1 and bench.core.fallback_counts["rate_command"] == 1
    assert bench.core.guard_counts["pilot"]["bad_mask"] == 1  # no thrust: the guard drops it for every vehicle


def test_arducopter_levels_and_holds_its_altitude_when_the_targets_stop():
    bench = Bench(ArduCopter())
    guided_and_airborne(bench)
    bench.send(attitude_target(bench, 0.2, 0.0, 0.0, 0.0, 0.5))
    bench.step(int(3.2 / DT))
    assert bench.vehicle.mode_number == 4 and bench.vehicle.u[0] == 0.0 and bench.vehicle.climb_demand == 0.0
    assert "GUIDED: no target for 3 s, levelling" in bench.texts(component=1)


def test_arducopter_heartbeat_and_modes_as_mavproxy_names_them():
    """MAVProxy names a vehicle's mode with pymavlink's ``mavutil.mode_string_v10`` (its prompt, "Mode X"):
    the flavour's heartbeat must read as an ArduCopter there."""
    vehicle = ArduCopter()
    parser = common.MAVLink(None)
    named = {}
    for number in (0, 2, 4, 5, 9, 20):
        vehicle._set_armed(False, "test")
        vehicle._next_number = number
        vehicle._set_mode({0: vehicle.mode.STABILIZED, 2: vehicle.mode.ALTCTL, 4: vehicle.mode.OFFBOARD,
                           5: vehicle.mode.HOLD, 9: vehicle.mode.LAND, 20: vehicle.mode.OFFBOARD}[number], "test")
        beat = parser.parse_char(vehicle._heartbeat().pack(vehicle._mav))
        named[number] = mavutil.mode_string_v10(beat)
        assert beat.autopilot == common.MAV_AUTOPILOT_ARDUPILOTMEGA and beat.type == common.MAV_TYPE_QUADROTOR
    assert named == {n: ARDUCOPTER_MODES[n] for n in named}
    assert named == {0: "STABILIZE", 2: "ALT_HOLD", 4: "GUIDED", 5: "LOITER", 9: "LAND", 20: "GUIDED_NOGPS"}
    assert mavutil.mode_mapping_bynumber(common.MAV_TYPE_QUADROTOR) == mavutil.mode_mapping_acm


def test_arducopter_parameters_travel_as_plain_floats_and_are_read_so():
    bench = Bench(ArduCopter(guid_options=8))
    bench.step(60)
    values = bench.core.params.values
    assert values["GUID_OPTIONS"] == 8 and values["ANGLE_MAX"] == 3500 and values["MOT_THST_HOVER"] == 0.5
    raw = next(r for r in bench.at_pilot if b"GUID_OPTIONS" in r)
    assert struct.unpack_from("<f", raw, 10)[0] == 8.0  # the value itself, not its int32 bytes
    limits = bench.core.model.limits
    assert limits.max_tilt == pytest.approx(math.radians(35)) and limits.max_thrust == pytest.approx(MAX_THRUST)


# ----------------------------------------------------------------------- the same pilot, both flavours


def fly(vehicle, bundle, profile="novice-2", task="A"):
    """``profile`` flies ``task`` through the core and an md-sc co-pilot (guided to the start, its go, the task,
    landing); (the pilot's RMSE, mean alpha over the task, the bench)."""
    from copilot.skills.assist import CopilotAssist
    from copilot.skills.decision import UNBOUNDED_S, DecisionConfig, DecisionCore
    from sim.pilot_session import Phase, PilotSession
    from sim.profile_files import get_profile
    from sim.tasks import get_task

    # no solve fails for a busy machine's clock (the limit is the real-time service's): the flight repeats exactly
    core = DecisionCore(bundle, DecisionConfig(mode="md-sc").on_simulated_clock())
    core.start_session(task, "ann")
    alphas = []  # the authority of every tick of the task
    assist = CopilotAssist(core, lambda d, _: alphas.append(d.alpha) if d.k is not None else None, budget_s=UNBOUNDED_S)
    bench = Bench(vehicle, assist.command, announce=core.sessions.take)
    session = PilotSession(get_profile(profile), get_task(task), seed=3)
    parser, seen = common.MAVLink(None), 0
    while session.phase not in (Phase.DONE, Phase.FAILED) and bench.now < 200.0:
        bench.step()
        for raw in bench.at_pilot[seen:]:
            msg = parser.parse_char(raw)
            if msg is not None:
                session.receive(msg, bench.now)
        seen = len(bench.at_pilot)
        for msg in session.poll(bench.now):
            bench.send(msg)
    assert session.phase is Phase.DONE, session.report.error
    assert len(alphas) > 0.9 * len(get_task(task))
    return session.report.rmse, float(np.mean(alphas)), bench


@pytest.mark.slow
@trained_on_the_tasks
def test_the_same_novice_gets_the_same_assistance_behind_px4_and_arducopter():
    from copilot.skills.bundle import load_bundle

    bundle = load_bundle()
    px4, px4_alpha, px4_bench = fly(Vehicle(), bundle)
    ardupilot, ap_alpha, ap_bench = fly(ArduCopter(), bundle)
    assert px4_bench.core.model.flavour == "px4" and ap_bench.core.model.flavour == "ardupilot"
    assert ap_bench.core.model.vertical == "climb_rate"
    print(f"assisted RMSE: PX4 {px4:.3f} m, ArduCopter {ardupilot:.3f} m; mean alpha {px4_alpha:.2f}, {ap_alpha:.2f}")
    assert px4_alpha < 0.9 and ap_alpha < 0.9  # the novice is assisted behind both
    assert abs(ardupilot - px4) <= 0.1 * px4, (px4, ardupilot)
    for bench in (px4_bench, ap_bench):  # passed through: only idle setpoints before GUIDED and the parameters
        assert set(bench.core.fallback_counts) <= {"mpc_failed", "passthrough"}, bench.core.fallback_counts
        passed = [f.now for f in bench.core.fallbacks if f.reason.startswith("passthrough")]
        assert max(passed, default=0.0) < bench.ticks[0].now


def test_mavproxy_connects_to_the_arducopter_flavour_and_names_its_modes(sim_process):
    """`copilot sim --autopilot ardupilot` under MAVProxy: it detects an ArduCopter and prompts with its modes."""
    from test_vehicle_udp import through_mavproxy

    _, sim_port = sim_process("--autopilot", "ardupilot")
    with through_mavproxy(sim_port) as (mavproxy, pilot):
        beat = pilot.wait_heartbeat(timeout=10)
        assert beat.autopilot == common.MAV_AUTOPILOT_ARDUPILOTMEGA and pilot.flightmode == "LOITER"
        pilot.mav.command_long_send(1, 1, common.MAV_CMD_DO_SET_MODE, 0, 1, 20, 0, 0, 0, 0, 0)
        ack = pilot.recv_match(type="COMMAND_ACK", blocking=True, timeout=5)
        assert ack is not None and ack.result == common.MAV_RESULT_ACCEPTED
        mavproxy.wait_for(r"^GUIDED_NOGPS> ")  # its prompt is the vehicle's mode, by ArduCopter's name


def test_mavsdk_takes_the_arducopter_flavour_for_an_arducopter():
    """MAVSDK maps the modes with ArduCopter's table: LOITER is its HOLD, GUIDED its OFFBOARD (read as PX4
    modes, both would be UNKNOWN)."""
    import asyncio

    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.telemetry import FlightMode as MavsdkMode
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

    from copilot.testing.ports import free_udp_port
    from sim.endpoint import VehicleEndpoint
    from test_vehicle_udp import _wait_for

    async def connect():
        port = free_udp_port()
        vehicle, gcs = ArduCopter(), common.MAVLink(None, 255, 190)
        runner = asyncio.create_task(VehicleEndpoint(vehicle, [f"udpout:127.0.0.1:{port}"]).run())
        async with Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION)) as mavsdk:
            await mavsdk.add_any_connection(f"udpin://127.0.0.1:{port}")
            telemetry = TelemetryAsync(await mavsdk.first_autopilot(timeout_s=10.0))
            await _wait_for(telemetry.subscribe_flight_mode(), lambda mode: mode == MavsdkMode.HOLD, 5.0)
            vehicle.receive(gcs.command_long_encode(1, 1, common.MAV_CMD_DO_SET_MODE, 0, 1, 4, 0, 0, 0, 0, 0)
                            .pack(gcs), vehicle.time)
            await _wait_for(telemetry.subscribe_flight_mode(), lambda mode: mode == MavsdkMode.OFFBOARD, 5.0)
        runner.cancel()
        with pytest.raises(asyncio.CancelledError):
            await runner

    asyncio.run(connect())
