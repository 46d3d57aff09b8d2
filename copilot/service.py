"""The co-pilot service: proxy + decision core on one asyncio loop, the REST API beside it (``copilot proxy``, ``copilot demo``).

``build_core`` loads the bundle and makes the decision core, before any socket opens, so a
missing or invalid bundle is a clear error at start-up (``--mode nsc`` runs without one).
``Copilot`` composes the rest: the ``Proxy`` with the co-pilot in its assist seam, the decision
record, the ground-station announcements (sub-skill and assistance, and the session's own:
guidance, countdown, go, end), the task's path as the vehicle's mission for the ground stations
to draw (``TaskMission``), the pilot watch (the gamepad's go button; the silence that ends a
session no tick would end: no pilot command, no tick), the loop's stall monitor, the API on
uvicorn in its own thread (``copilot.api``), and for the demo the built-in simulator in a thread
of its own with its own clock (``sim.endpoint.VehicleThread``; the one place ``copilot`` imports
``sim``). Every first call that costs (the bundle, the MPCs, the database, the Parquet writer) is
made while composing, before the vehicle link opens, so no flight pays for one.
"""

from __future__ import annotations

import asyncio
import contextlib
import gc
import logging
import time

from copilot.options import CopilotOptions
from copilot.proxy import DEFAULT_PILOTS, Proxy, ProxyConfig

__all__ = ["Copilot", "CopilotOptions", "build_core", "serve", "banner"]

log = logging.getLogger(__name__)

WATCH_S = 0.1  # how often the pilot's silence and go button are looked at
GO_BUTTON = 1  # MANUAL_CONTROL buttons bit 0, the gamepad's button 1: starts the armed session's task



def build_core(options: CopilotOptions, vehicle):
    """The decision core for ``options``; raises ``ValueError`` (``BundleError`` included) saying what is wrong."""
    import dataclasses

    from copilot.skills.bundle import BundleError, load_bundle
    from copilot.skills.decision import DecisionConfig, DecisionCore
    from copilot.skills.scores import ScoreConfig

    config = DecisionConfig(mode=options.mode, authority=options.authority,
                            scores=dataclasses.replace(ScoreConfig(), confidence=options.confidence))
    try:
        bundle = load_bundle(options.bundle)
    except BundleError as error:
        if config.mode != "nsc":
            raise
        log.warning("no skill scores (mode nsc without a bundle): %s", error)
        bundle = None
    core = DecisionCore(bundle, config, vehicle)
    core.warm_up()
    if options.task is not None:
        core.start_session(options.task, options.trainee)
    return core


class Copilot:
    """The service's parts, composed; ``await start()``, then ``await run()`` until cancelled.

    ``builtin_vehicle``: the simulator runs beside it, in its own thread and loop, ``speed`` times
    real time (the demo); the proxy then ticks ``speed`` times faster, so the decision core still
    steps once per simulated 50 Hz tick.
    """

    def __init__(self, config: ProxyConfig, options: CopilotOptions, builtin_vehicle: bool = False,
                 speed: float = 1.0, autopilot: str = "px4"):
        from copilot.api import ApiServer, CopilotState, make_app, parse_api_address
        from copilot.loop_monitor import LoopMonitor
        from copilot.skills.announce import Announcer
        from copilot.skills.assist import CopilotAssist
        from copilot.skills.blend import VehicleSpec
        from copilot.skills.task_mission import TaskMission

        host, port = parse_api_address(options.api, options.api_token)
        self.config, self.options, self.speed, self.params, self.autopilot = config, options, speed, None, autopilot
        vehicle = VehicleSpec(max_thrust=config.max_thrust)
        if builtin_vehicle:
            import sim.endpoint  # noqa: F401 (imported now, not on the loop in start(): an import is a first call too)
            from sim.dynamics import MultirotorParams

            self.params = p = MultirotorParams()
            vehicle = VehicleSpec(p.mass, p.gravity, p.max_thrust, p.max_tilt, p.max_yaw_rate)
            config.vehicle, config.max_thrust, config.tick_hz = "udpin:127.0.0.1:0", p.max_thrust, 50.0 * speed
        self.core = build_core(options, vehicle)
        self.state = CopilotState(self.core)
        self.announcer = Announcer()
        self.progress = None
        if options.progress_db is not None:  # opened (and migrated) now: a bad database stops the start
            from copilot.progress.recorder import ProgressRecorder
            from copilot.progress.store import ProgressStore
            from copilot.progress.tracker import SessionTracker

            tracker = SessionTracker(self.core.references, self.state.bundle["id"])
            self.progress = self.state.progress = ProgressRecorder(ProgressStore(options.progress_db), tracker)
        self.recorder = None
        if options.record is not None:
            from copilot.skills.record import DecisionRecorder

            self.recorder = DecisionRecorder(options.record)
        self.proxy = Proxy(config, CopilotAssist(self.core, self._on_step, config.budget_s))
        self.proxy.on_tick = self.state.tick
        self.state.proxy = self.proxy
        self.proxy.core.companion = self.state.mission = TaskMission(self.core.sessions, config.vehicle_sysid)
        self.monitor = self.state.loop_monitor = LoopMonitor()
        self.api = ApiServer(make_app(self.state, options.api_token), host, port)
        self._host = host
        self._vehicle = None  # the built-in simulator's VehicleThread
        self._monitoring: asyncio.Task | None = None
        self._watch: asyncio.Task | None = None

    def _on_step(self, decision, seconds: float) -> None:
        self.state.latency.observe(seconds)
        if self.recorder is not None:
            self.recorder.write(decision)
        if self.progress is not None:
            self.progress.on_decision(decision, self.core.sessions.current)
        if (text := self.announcer.update(decision)) is not None:
            self.proxy.announce(text)
        self._announce_session()

    def _announce_session(self) -> None:
        for text in self.core.sessions.take():
            self.proxy.announce(text)

    async def _watch_pilot(self) -> None:
        """Every ``WATCH_S``: start the armed session on the gamepad's go button; end the session of a
        pilot who stopped sending (its summary stored)."""
        while True:
            await asyncio.sleep(WATCH_S)
            if self.proxy.core.take_pressed() & GO_BUTTON:
                with contextlib.suppress(ValueError):  # nothing waits to start: the button does nothing
                    self.core.go()
            now = time.monotonic()
            ended = self.core.pilot_silent(now, self.proxy.core.pilot_silence(now))
            if ended is not None:
                log.info("session on task %s ended: %s", ended.task, ended.end_reason)
                if self.progress is not None:
                    self.progress.on_session_end(ended)
                self._announce_session()

    @property
    def api_url(self) -> str:
        return f"http://{self._host}:{self.api.port}"

    async def start(self) -> None:
        self._monitoring = asyncio.create_task(self.monitor.run())
        await self.proxy.start()
        self.state.tick()  # the first snapshot, before the API answers
        await self.api.start()
        # The start-up heap (FastAPI, SQLAlchemy, numba, pyarrow: many thousands of objects) out of the collector's
        # sight: a full collection scanning it held every thread 0.4-0.6 s mid-flight, the
        # simulator's included, long enough for the vehicle's offboard failsafe at --speed 2.
        gc.collect()
        gc.freeze()
        self._watch = asyncio.create_task(self._watch_pilot())
        if self.params is not None:
            from sim.endpoint import VehicleThread, make_vehicle

            link = f"udpout:127.0.0.1:{self.proxy.links['vehicle'].address[1]}"
            self._vehicle = VehicleThread(make_vehicle(self.autopilot, self.params), [link], speed=self.speed)
            self._vehicle.start()

    async def run(self) -> None:
        try:
            await self.proxy.run()
        finally:
            await self.close()

    async def close(self) -> None:
        """Stop everything; safe to call again."""
        if self._vehicle is not None:
            self._vehicle.stop()
            self._vehicle = None
        for task in (self._monitoring, self._watch):
            if task is not None:
                task.cancel()
                with contextlib.suppress(asyncio.CancelledError):
                    await task
        self._monitoring = self._watch = None
        await self.api.stop()
        self.proxy.close()
        if self.recorder is not None:
            self.recorder.close()
            self.recorder = None
        if self.progress is not None:
            self.progress.close()
            self.progress = None


async def serve(config: ProxyConfig, options: CopilotOptions, builtin_vehicle: bool = False, speed: float = 1.0,
                announce=print, autopilot: str = "px4") -> None:
    """Run the co-pilot until cancelled (``copilot proxy``; ``copilot demo`` with the built-in vehicle, ``autopilot``'s)."""
    copilot = Copilot(config, options, builtin_vehicle, speed, autopilot)
    try:
        await copilot.start()
        announce(banner(config, copilot.options, copilot.api_url, builtin_vehicle, autopilot))
        await copilot.run()
    finally:
        await copilot.close()


def banner(config: ProxyConfig, options: CopilotOptions, api_url: str, builtin_vehicle: bool,
           autopilot: str = "px4") -> str:
    flavour = "ArduCopter" if autopilot == "ardupilot" else "PX4"
    head = (f"skill-copilot demo: a simulated {flavour} quadrotor (system 1) behind the MAVLink co-pilot."
            if builtin_vehicle else f"skill-copilot: the MAVLink co-pilot between the pilots and {config.vehicle}.")
    lines = [head, f"Co-pilot: mode {options.mode}, authority {options.authority}, "
             + (f"session armed on task {options.task}" if options.task else "no session (POST /session to arm one)"),
             "Pilot links:"]
    lines += [f"  {url}" for url in config.pilots]
    if list(config.pilots) == list(DEFAULT_PILOTS):
        # With a session armed, the co-pilot guides the pilot to the start and says go; without,
        # the pilot arms and starts one itself through the API.
        pilot = f"copilot pilot --profile novice-2 --task {options.task or 'C'}"
        pilot += "" if options.task else f" --copilot-api {api_url}"
        lines += [
            "Connect with:",
            f"  a synthetic pilot  {pilot}",
            "  QGroundControl     just start it (it listens on UDP 14550)",
            f"  MAVProxy           mavproxy.py --master=udpin:127.0.0.1:14550 --target-system {config.vehicle_sysid} "
            "--target-component 0  (0: it prints the co-pilot's messages too)",
            '  MAVSDK-Python      await Mavsdk(config).add_any_connection("udpin://0.0.0.0:14540")  (mavsdk.asyncio)',
            '  pymavlink          mavutil.mavlink_connection("udpin:0.0.0.0:14540")',
        ]
    if options.task:
        lines.append(f"A session is one flight: arm the next with curl -X POST {api_url}/session "
                     f"-H 'content-type: application/json' -d '{{\"task\": \"{options.task}\"}}'")
    if config.pilot_key is not None:
        lines.append("MAVLink 2 signing: pilot frames checked, badly signed or replayed ones dropped"
                     + (", unsigned ones too" if config.require_signing else "; unsigned ones pass")
                     + (f"; streams kept in {config.signing_state}" if config.signing_state else ""))
    lines += [f"Live skills: curl {api_url}/skills    API docs: {api_url}/docs"]
    token = "#token=<the --api-token>" if options.api_token else ""
    lines.append(f"Instructor dashboard: {api_url}/{token}")
    lines.append(f"Trainee's chase view: {api_url}/fly{token}")
    if config.tlog:
        lines.append(f"Recording the session to {config.tlog}")
    if options.record:
        lines.append(f"Recording every decision to {options.record}")
    if options.progress_db:
        lines.append(f"Trainee progress: each session's summary is stored; {api_url}/progress, copilot progress TRAINEE")
    lines.append("Ctrl-C stops.")
    return "\n".join(lines)
