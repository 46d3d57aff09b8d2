"""The co-pilot service: proxy + decision core + REST API in one asyncio loop (``copilot proxy``, ``copilot demo``).

``build_core`` loads the bundle and makes the decision core, before any socket opens, so a
missing or invalid bundle is a clear error at start-up (``--mode nsc`` runs without one).
``serve`` composes the rest: the ``Proxy`` with the co-pilot in its assist seam, the API on
uvicorn in the same loop, the decision record, and for the demo the built-in simulator (the
one place ``copilot`` imports ``sim``).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from dataclasses import dataclass
from pathlib import Path

from copilot.proxy import DEFAULT_PILOTS, Proxy, ProxyConfig

__all__ = ["CopilotOptions", "build_core", "serve", "banner"]

log = logging.getLogger(__name__)

DEFAULT_API = "127.0.0.1:8000"


@dataclass
class CopilotOptions:
    mode: str = "md-sc"
    """nsc, sd-sc, md-sc, md-sc-ref or fixed:ALPHA."""
    bundle: Path | None = None
    """Model bundle folder (None: the default bundle shipped in the package)."""
    authority: str = "paper"
    """Authority mapping: paper or smooth."""
    confidence: str = "gate"
    """Confidence rule of the scores: gate, weight or argmax."""
    task: str | None = None
    """Arm a session on this task at start-up (None: wait for POST /session)."""
    trainee: str = ""
    """Trainee name of that session."""
    api: str = DEFAULT_API
    """HOST:PORT of the REST API."""
    api_token: str | None = None
    """Bearer token the API requires (needed for a non-loopback address)."""
    record: Path | None = None
    """Folder for the per-tick decision record (Parquet)."""


def build_core(options: CopilotOptions, vehicle):
    """The decision core for ``options``; raises ``ValueError`` (``BundleError`` included) saying what is wrong."""
    import dataclasses

    from copilot.skills.decision import DecisionConfig, DecisionCore
    from copilot.skills.scores import ScoreConfig

    import torch

    from copilot.skills.bundle import BundleError, load_bundle

    torch.set_num_threads(1)  # one tick's LSTM is latency-bound: threads only add hand-offs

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
    if options.task is not None:
        core.start_session(options.task, options.trainee)
    return core


async def serve(config: ProxyConfig, options: CopilotOptions, builtin_vehicle: bool = False, speed: float = 1.0,
                announce=print) -> None:
    """Run the co-pilot until cancelled; ``builtin_vehicle``: the simulator too, in this loop (the demo)."""
    from copilot.api import ApiServer, CopilotState, make_app, parse_api_address
    from copilot.skills.assist import CopilotAssist
    from copilot.skills.blend import VehicleSpec

    host, port = parse_api_address(options.api, options.api_token)
    vehicle = VehicleSpec(max_thrust=config.max_thrust)
    if builtin_vehicle:
        from sim.dynamics import MultirotorParams

        params = MultirotorParams()
        vehicle = VehicleSpec(params.mass, params.gravity, params.max_thrust, params.max_tilt, params.max_yaw_rate)
        config.vehicle, config.max_thrust = "udpin:127.0.0.1:0", params.max_thrust
    core = build_core(options, vehicle)
    state = CopilotState(core)
    recorder = None
    if options.record is not None:
        from copilot.skills.record import DecisionRecorder

        recorder = DecisionRecorder(options.record)

    def on_step(decision, seconds: float) -> None:
        state.latency.observe(seconds)
        if recorder is not None:
            recorder.write(decision)

    proxy = Proxy(config, CopilotAssist(core, on_step))
    state.proxy = proxy
    api = ApiServer(make_app(state, options.api_token), host, port)
    tasks = []
    try:
        await proxy.start()
        await api.start()
        if builtin_vehicle:
            from sim.endpoint import run_vehicle

            link = f"udpout:127.0.0.1:{proxy.links['vehicle'].address[1]}"
            tasks.append(asyncio.create_task(run_vehicle([link], speed=speed, params=params)))
        announce(banner(config, options, f"http://{host}:{api.port}", builtin_vehicle))
        await proxy.run()
    finally:
        for task in tasks:
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await task
        await api.stop()
        proxy.close()  # idempotent: after run() closed it, or after a failed start
        if recorder is not None:
            recorder.close()


def banner(config: ProxyConfig, options: CopilotOptions, api_url: str, builtin_vehicle: bool) -> str:
    head = ("skill-copilot demo: a simulated PX4 quadrotor (system 1) behind the MAVLink co-pilot."
            if builtin_vehicle else f"skill-copilot: the MAVLink co-pilot between the pilots and {config.vehicle}.")
    lines = [head, f"Co-pilot: mode {options.mode}, authority {options.authority}, "
             + (f"session armed on task {options.task}" if options.task else "no session (POST /session to arm one)"),
             "Pilot links:"]
    lines += [f"  {url}" for url in config.pilots]
    if list(config.pilots) == list(DEFAULT_PILOTS):
        lines += [
            "Connect with:",
            "  a synthetic pilot  copilot pilot --profile novice-2 --task C",
            "  QGroundControl     just start it (it listens on UDP 14550)",
            "  MAVProxy           mavproxy.py --master=udpin:127.0.0.1:14550",
            '  MAVSDK-Python      await Mavsdk(config).add_any_connection("udpin://0.0.0.0:14540")  (mavsdk.asyncio)',
            '  pymavlink          mavutil.mavlink_connection("udpin:0.0.0.0:14540")',
        ]
    lines += [f"Live skills: curl {api_url}/skills    API docs: {api_url}/docs"]
    if config.tlog:
        lines.append(f"Recording the session to {config.tlog}")
    if options.record:
        lines.append(f"Recording every decision to {options.record}")
    lines.append("Ctrl-C stops.")
    return "\n".join(lines)
