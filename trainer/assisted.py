"""Assisted demonstrations: the expert and novice pilots flown with the co-pilot in the loop.

A discriminator scores the pilot's own command u_h against the state (paper II.D). Trained on
unassisted flights alone, it meets states it never saw once the co-pilot helps: below alpha 1
the vehicle flies the blend, not u_h, so an expert flying level while the MPC's share tilts the
vehicle looks like a novice, the score falls further and the help locks itself in
(``docs/hand-flying.md`` measures it). This set shows the discriminators such flights.

Every profile of the expert and novice sets (the training pilots, no other) flies every task
through the shipped decision core, its authority stepping at random between the bundle's levels
(1, 0.5, 0.1; each held 1-5 s), the pilot reacting to the assisted vehicle. The steps matter: a
discriminator trained on flights at one fixed authority still scored an expert low for the
second after each step, the vehicle's answer to the changed blend, and the help locked in as
before. The MPC tracks the bundle's expert distributions; the authority is set, not scored, so
the bundle's skill models do not shape the flights. Rows follow :mod:`trainer.datasets`: the
state, the **pilot's own command** (what the discriminators score online; the vehicle flew the
blend) and the reference. ``group`` is the pilot's (expert or novice): the discriminators'
label. The file's metadata adds ``authority``: per run, in run order, its change points
``[tick, alpha]``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from copilot.conventions import DT
from sim.pilots import PilotProfile, Pilots
from sim.profile_files import profile_sets
from sim.rollout import rollout, start_state
from sim.tasks import TASK_NAMES, Task, get_task
from trainer.datasets import Flight, RunError, dataset_metadata, write_dataset

__all__ = ["ASSISTED", "AssistedConfig", "authority_schedule", "fly_assisted", "generate_assisted"]

ASSISTED = "assisted"
"""The dataset's name: ``<out>/assisted.parquet``."""
PILOT_SETS = ("expert", "novice")
"""Whose flights it holds: the training sets' pilots only."""
DWELL_S = (1.0, 5.0)
"""s: how long each authority holds, uniform between the two."""
PILOTS, SCHEDULES = 0x41535354, 0x41535355  # the set's random streams ("ASST", "ASSU"), apart from the other sets'


@dataclass
class AssistedConfig:
    """What ``copilot data generate --datasets assisted`` writes."""

    out: Path = Path("data")
    """folder for ``assisted.parquet``"""
    bundle: Path | None = None
    """the model bundle whose decision core flies (default: the shipped one)"""
    seed: int = 0
    """seed of the pilots' noise"""
    tasks: tuple[str, ...] = TASK_NAMES
    """which tasks every pilot flies"""
    runs: int = 4
    """runs per pilot and task, each under its own authority schedule"""
    pilots: tuple[str, ...] = ()
    """which expert and novice profiles fly, by name (default: all of them)"""
    profiles: tuple[PilotProfile, ...] = field(default_factory=tuple)
    """a user's own profiles replacing shipped ones of the same name (``--profiles FILE``)"""
    progress: bool = True
    """show a progress bar"""


def authority_schedule(rng: np.random.Generator, ticks: int, levels: Sequence[float],
                       dwell_s: tuple[float, float] = DWELL_S) -> list[tuple[int, float]]:
    """A run's authority as change points ``(tick, alpha)``: from a random level, each held for a random
    dwell, then another level (never the same), as the co-pilot's authority steps between its levels."""
    tick, alpha, changes = 0, float(rng.choice(levels)), []
    while tick < ticks:
        changes.append((tick, alpha))
        tick += int(round(rng.uniform(*dwell_s) / DT))
        alpha = float(rng.choice([a for a in levels if a != alpha]))
    return changes


def fly_assisted(profiles: Sequence[PilotProfile], repeats: np.ndarray, schedules: Sequence[list[tuple[int, float]]],
                 task: Task, rng: np.random.Generator, bundle, progress: tqdm | None = None) -> Flight:
    """Fly ``profiles[i]`` on ``task`` through a decision core each, all at once, its authority set to
    ``schedules[i]`` (``fixed:ALPHA`` from each change point on, as an instructor's mode button sets it).

    The flight's ``controls`` are the pilots' own commands, not the blend the vehicles flew.
    """
    from threadpoolctl import threadpool_limits

    from copilot.skills.batch import DecisionBatch
    from copilot.skills.decision import DecisionConfig, DecisionCore

    changes = {}  # tick -> [(run, alpha)]
    for i, schedule in enumerate(schedules):
        for tick, alpha in schedule:
            changes.setdefault(tick, []).append((i, alpha))
    cores = [DecisionCore(bundle, DecisionConfig(mode=f"fixed:{schedule[0][1]}").on_simulated_clock())
             for schedule in schedules]
    for core in cores:
        core.start_session(task.name, immediate=True)
    batch = DecisionBatch(cores)
    pilots = Pilots(profiles, task, rng)
    own = np.empty((len(profiles), len(task), 4))

    def controller(k: int, x: np.ndarray) -> np.ndarray:
        for i, alpha in changes.get(k, ()):
            cores[i].set_mode(f"fixed:{alpha}")
        u = pilots.command(x, k)
        own[:, k] = u
        flown = u.copy()
        for i, decision in enumerate(batch.step(k * DT, x, u)):
            if decision.u is not None:
                flown[i] = decision.u
        return flown

    with threadpool_limits(1, user_api="blas"):  # small products: OpenBLAS threads only contend on 2 cores
        trace = rollout(start_state(task, len(profiles)), controller, len(task), progress=progress)
    return Flight(task, tuple(profiles), np.asarray(repeats), trace.states, own)


def generate_assisted(config: AssistedConfig) -> tuple[Path, list[RunError], list[list[tuple[int, float]]]]:
    """Write ``<out>/assisted.parquet``; returns its path, per-run tracking errors and per-run schedule."""
    from copilot.skills.bundle import DEFAULT_BUNDLE, load_bundle

    if config.runs < 1:
        raise ValueError(f"runs must be at least 1, got {config.runs}")
    bundle = load_bundle(config.bundle or DEFAULT_BUNDLE)
    missing = sorted(set(config.tasks) - set(bundle.expert))
    if missing:
        raise ValueError(f"the bundle has no expert distribution for task(s) {missing}: its MPC cannot fly them")
    sets = profile_sets(config.profiles)
    pilots = [p for name in PILOT_SETS for p in sets[name] if not config.pilots or p.name in config.pilots]
    unknown = sorted(set(config.pilots) - {p.name for p in pilots})
    if unknown:
        raise ValueError(f"no expert or novice profile named {unknown}")
    levels = tuple(bundle.manifest["authority_levels"])
    profiles = [p for p in pilots for _ in range(config.runs)]
    repeats = np.tile(np.arange(config.runs), len(pilots))
    tasks = [get_task(name) for name in config.tasks]
    schedules = {task.name: [authority_schedule(np.random.default_rng([config.seed, SCHEDULES, TASK_NAMES.index(
        task.name), i]), len(task), levels) for i in range(len(profiles))] for task in tasks}
    every = [schedule for task in tasks for schedule in schedules[task.name]]  # in run order
    metadata = dataset_metadata(ASSISTED, config.seed, tasks, pilots, authority=every,
                                bundle=bundle.manifest.get("files", {}))

    def flights(progress: tqdm):
        for task in tasks:
            progress.set_postfix_str(task.name)
            rng = np.random.default_rng([config.seed, PILOTS, TASK_NAMES.index(task.name)])
            yield fly_assisted(profiles, repeats, schedules[task.name], task, rng, bundle, progress)

    total = sum(len(task) for task in tasks)
    with tqdm(total=total, unit="tick", desc=f"flying {len(profiles)} assisted runs a task",
              disable=not config.progress) as progress:
        path, errors = write_dataset(config.out / f"{ASSISTED}.parquet", metadata, flights(progress))
    return path, errors, every
