"""A flight through the co-pilot on one clock: fast, and the same seed gives the same decisions.

``fly_lockstep`` runs the parts ``copilot demo`` runs (the built-in vehicle, the proxy's
sans-IO ``ProxyCore`` with the stick codec, the co-pilot's ``CopilotAssist`` and decision core,
the pilot's ``PilotSession``) with no sockets and no wall clock: they exchange their real
frames in one loop, a 50 Hz tick at a time, the proxy's timer tick between the vehicle's
telemetry and the pilot's answer. A flight takes as long as its decisions take to compute
(task A: some 12-25 s on a CI core), whatever the machine's load.

Deterministic: the MPC, which in the service stops at its wall-clock time limit, here runs
to its tolerance or iteration limit, and no step is ever late; so the same profile, task,
seed, mode and bundle give the same decision trace, bit for bit, on one machine and build
(OSQP and the classifier run single-threaded). Across machines the floating point of numpy's
and OSQP's builds may differ in the last bits; the sub-skills named and the fallbacks are what
to pin there, with alpha to a tolerance.

What it leaves out of the service: the sockets, the REST API, the announcements and the
vehicle's mission (none of which the decisions read).
"""

from __future__ import annotations

import tempfile
from pathlib import Path

__all__ = ["fly_lockstep"]


def fly_lockstep(profile: str = "novice-2", task: str = "A", seed: int = 0, input: str = "attitude",
                 mode: str = "md-sc", bundle=None, profiles=(), limit_s: float = 300.0, seconds: float | None = None,
                 autopilot: str = "px4"):
    """One flight of ``profile`` on ``task`` in lockstep; returns its ``Run`` (``clock_offset`` 0: every time
    is the simulated clock). ``bundle``: a folder, a loaded bundle, or None for the shipped one;
    ``profiles``: a TOML file of your own pilot profiles, or the ``PilotProfile``s loaded from one. ``limit_s`` bounds the
    simulated time of a whole flight; ``seconds`` stops the flight that early instead, a part of it to pin
    quickly. ``autopilot``: the built-in vehicle's flavour, "px4" or "ardupilot" (then the proxy reads the vehicle
    as the service does, from its heartbeat and parameters). Raises ``FlightFailed`` if the pilot gives the flight up, or a whole flight is not done in time."""
    from pymavlink.dialects.v20 import common as mavlink

    from copilot.conventions import DT
    from copilot.mavlink.core import ProxyCore, Tick, Transmit
    from copilot.mavlink.stick_codec import stick_codecs
    from copilot.mavlink.tlog import TlogWriter, read_tlog
    from copilot.skills.assist import CopilotAssist
    from copilot.skills.blend import VehicleSpec
    from copilot.skills.bundle import load_bundle
    from copilot.skills.decision import UNBOUNDED_S, DecisionConfig, DecisionCore
    from copilot.skills.record import DecisionRecorder, read_decisions
    from copilot.testing.flights import FlightFailed
    from copilot.testing.run import Run
    from copilot.testing.wire import commands
    from sim.dynamics import MultirotorParams
    from sim.pilot_session import Phase, PilotSession
    from sim.profile_files import get_profile, load_profiles
    from sim.tasks import get_task
    from sim.ardupilot import ArduCopter
    from sim.vehicle import Vehicle

    if isinstance(profiles, (str, Path)):
        profiles = load_profiles(profiles)
    if bundle is None or isinstance(bundle, (str, Path)):
        bundle = load_bundle(bundle)
    p = MultirotorParams()
    core = DecisionCore(bundle, DecisionConfig(mode=mode).on_simulated_clock(), VehicleSpec(p.mass, p.gravity, p.max_thrust, p.max_tilt, p.max_yaw_rate))
    core.warm_up()
    with tempfile.TemporaryDirectory(prefix="copilot-lockstep-") as folder:
        recorder, tlog = DecisionRecorder(Path(folder)), TlogWriter(Path(folder) / "flight.tlog")
        clock = 0.0  # the simulated time of what the proxy handles now: its recording's time
        assist = CopilotAssist(core, lambda d, _: recorder.write(d), budget_s=UNBOUNDED_S)
        proxy = ProxyCore(["pilot"], "vehicle", max_thrust=p.max_thrust, sticks=stick_codecs(),
                          heartbeat=True, record=lambda raw: tlog.write(raw, clock),
                          assume_defaults=False if autopilot == "ardupilot" else None)
        vehicle = {"px4": Vehicle, "ardupilot": ArduCopter}[autopilot](p)
        session = PilotSession(get_profile(profile, profiles), get_task(task), seed=seed, input=input)
        gcs, parser = mavlink.MAVLink(None, 255, mavlink.MAV_COMP_ID_MISSIONPLANNER), mavlink.MAVLink(None)

        def run(out: list, at: float) -> None:
            nonlocal clock
            clock = at
            for item in out:  # the list grows with what each answer releases
                if isinstance(item, Tick):
                    answer = assist.command(item)
                    out += proxy.finish(item, answer.u, at, answer.fallback)
                elif isinstance(item, Transmit) and item.endpoint == "vehicle":
                    vehicle.receive(item.data, at)
                else:
                    for msg in parser.parse_buffer(item.data) or ():
                        session.receive(msg, at)

        started, now = False, 0.0
        end = limit_s if seconds is None else seconds
        while session.phase not in (Phase.DONE, Phase.FAILED) and now < end:
            vehicle.advance(now)
            for raw in vehicle.frames_to_send():
                run(proxy.receive("vehicle", raw, now), now)
            run(proxy.timer(now + DT / 2), now + DT / 2)
            for msg in session.poll(now):
                run(proxy.receive("pilot", msg.pack(gcs), now), now)
                gcs.seq = (gcs.seq + 1) % 256  # pack() leaves it, as pymavlink's send() would count it on
            if not started and session.phase is Phase.TASK:
                started = True
                core.start_session(task, profile, immediate=True)
            now = round(now + DT, 9)
        recorder.close()
        tlog.close()
        decisions = read_decisions(recorder.path)
        frames = list(read_tlog(Path(folder) / "flight.tlog"))
    if session.report.error or (seconds is None and session.phase is not Phase.DONE):
        raise FlightFailed(session.report.summary() if session.report.error else
                           f"{profile} on task {task}: not done within {limit_s:g} simulated s ({session.phase.value})")
    return Run(decisions, commands(frames), 0.0, session.report)
