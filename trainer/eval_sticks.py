"""Sticks against attitude targets: one pilot flown both ways through the co-pilot over MAVLink.

``compare_inputs(profile, task, seed)`` flies ``copilot pilot`` through ``copilot demo`` (md-sc,
the shipped bundle, the simulator, real UDP on 127.0.0.1) twice with the same profile, task
and seed: once with SET_ATTITUDE_TARGET in OFFBOARD at 50 Hz, once with MANUAL_CONTROL in
STABILIZED as QGroundControl's joystick sends it (25 Hz, 1/1000 steps), which the proxy
decodes with the vehicle's own stick parameters, holds at 50 Hz, blends and re-encodes. Each
flight gives the pilot's position RMSE over the task (its own report) and, from the decision
record, the mean alpha over the session's ticks and the inputs the co-pilot saw. The pilot's
weakness model and noise draw are the same; what differs is the wire: the stick quantisation,
the 25 Hz stream and the co-pilot's hold between its frames.

``fly_lockstep(profile, task, seed, pilot_input, bundle)`` flies the same pair with the same
parts but no sockets and no wall clock: the built-in vehicle, ``ProxyCore`` (with the stick
codec), the co-pilot's ``CopilotAssist`` and the pilot's ``PilotSession`` exchange their real
frames in one loop, a 50 Hz tick at a time, the proxy's timer between the vehicle's telemetry
and the pilot's answer. A busy machine changes nothing there but the MPC's own time limit, so
the test uses it; the real-time pair is the benchmark's.

Target: the sticks' assisted RMSE within ``TARGET`` (25%) of the attitude targets'.
"""

from __future__ import annotations

import re
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

from trainer.eval_mavlink import fly_through_demo

__all__ = ["TARGET", "Flight", "compare_inputs", "fly_lockstep"]

TARGET = 0.25
"""Largest share the sticks' assisted RMSE may stray from the attitude targets'."""


@dataclass(frozen=True)
class Flight:
    """One assisted flight: what the pilot sent, how it tracked, how much the co-pilot helped."""

    input: str  # "attitude" or "manual" (``copilot pilot --input``)
    rmse: float  # m, position RMSE over the task, the pilot's own report
    mean_alpha: float  # over the session's ticks
    session_ticks: int
    inputs_seen: tuple[str, ...]  # the decision record's ``input`` values in the session
    vehicle_modes: tuple[str, ...]


def _flight(pilot_input: str, record: Path, log: str) -> Flight:
    found = re.search(r"position RMSE ([0-9.]+) m", log)
    if found is None:
        raise RuntimeError(f"copilot pilot --input {pilot_input} reported no RMSE:\n{log[-2000:]}")
    table = pq.read_table(record, columns=["k", "alpha", "input", "vehicle_mode"]).to_pydict()
    session = [i for i, k in enumerate(table["k"]) if k is not None]
    alpha = np.array([table["alpha"][i] for i in session], dtype=float)
    return Flight(pilot_input, float(found.group(1)), float(alpha.mean()) if len(alpha) else 1.0, len(session),
                  tuple(sorted({table["input"][i] for i in session})),
                  tuple(sorted({table["vehicle_mode"][i] or "?" for i in session})))


def compare_inputs(profile: str = "novice-2", task: str = "C", seed: int = 0, speed: float = 1.0,
                   timeout: float = 300.0, autopilot: str = "px4") -> dict[str, Flight]:
    """The same pilot through the co-pilot over attitude targets and over sticks: input -> Flight.
    ``autopilot``: the built-in vehicle's flavour (``copilot demo --autopilot``)."""
    flights = {}
    for pilot_input in ("attitude", "manual"):
        with tempfile.TemporaryDirectory() as folder:
            record, log = fly_through_demo(
                profile, task, Path(folder), timeout,
                pilot_options=("--seed", str(seed), "--input", pilot_input),
                demo_options=("--speed", f"{speed:g}", "--progress-db", "off", "--autopilot", autopilot))
            flights[pilot_input] = _flight(pilot_input, record, log)
    return flights


def fly_lockstep(profile: str, task: str, seed: int, pilot_input: str, bundle, mode: str = "md-sc",
                 limit_s: float = 300.0, autopilot: str = "px4") -> Flight:
    """One flight of ``profile`` through the sans-IO proxy core and co-pilot, in lockstep with the vehicle
    (``copilot.testing.lockstep``: deterministic). The session's clock starts when the pilot's task does,
    as ``copilot pilot --copilot-api`` starts it."""
    from copilot.testing.lockstep import fly_lockstep as fly

    run = fly(profile, task, seed, pilot_input, mode=mode, bundle=bundle, limit_s=limit_s, autopilot=autopilot)
    flying = run.session
    return Flight(pilot_input, run.report.rmse, float(flying["alpha"].mean()) if len(flying) else 1.0, len(flying),
                  tuple(sorted(set(flying["input"]))), tuple(sorted(set(flying["vehicle_mode"].fillna("?")))))
