"""Evaluation campaigns (paper III.C-III.D): synthetic pilots flying in closed loop through the shipped decision core.

One job is one run of a pilot profile on a task, flown once per *variant* (NSC, SD-SC,
MD-SC, ...) side by side: one simulated vehicle per variant, each tick the pilot's command for
that vehicle going through its own :class:`copilot.skills.decision.DecisionCore` (the object
the proxy drives online) and the blended command, or the pilot's own when the core passes it
through, going to the simulator (:func:`sim.rollout.rollout`). The pilot reacts to each
assisted state. Its hand noise comes from ``(seed, profile, task, run)`` only and is the same
draw on every vehicle, so every variant of a run meets the same hand, and NSC is the shadow
"no autonomous correction" flight of paper Fig. 3. NSC passes every command through, so its
core runs without the models (a session would not change it).

Jobs of one task fly side by side in lockstep batches (``batch`` jobs, every variant of each):
the cores step as one :class:`copilot.skills.batch.DecisionBatch`, so one classifier step and
one call per discriminator serve every vehicle of the batch, and each core decides exactly
what it would alone (the MPC stays per run). Batches run in a process pool (one bundle per
worker, torch on one thread), or on a Ray cluster through Ray's drop-in
``multiprocessing.Pool``, the same code path, and come back as :class:`RunRecord` arrays in
job order, the same whatever the batch size; :mod:`trainer.eval_report` turns them into tables
and figures.
"""

from __future__ import annotations

import multiprocessing
import os
import zlib
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from copilot.conventions import DT, SUBSKILLS
from sim.pilots import PilotProfile, Pilots
from sim.rollout import rollout, start_state
from sim.tasks import TASK_NAMES, get_task

__all__ = ["BATCH", "VARIANTS", "Job", "RunRecord", "batches", "fly_job", "fly_jobs", "plan", "run_jobs"]

BATCH = 16
"""Jobs flown in one lockstep batch by default (``bench/eval.py --campaign`` measures the gain)."""

VARIANTS: dict[str, dict] = {
    "nsc": {"mode": "nsc"},
    "sd-sc": {"mode": "sd-sc"},
    "md-sc": {"mode": "md-sc"},
    "md-sc-smooth": {"mode": "md-sc", "authority": "smooth"},
    "md-sc-argmax": {"mode": "md-sc", "confidence": "argmax"},
    "md-sc-ref": {"mode": "md-sc-ref"},
    "md-sc-plan": {"mode": "md-sc-plan"},
    "md-sc-plan-1s": {"mode": "md-sc-plan", "plan_override_s": 1.0},
    "uncond-subskill": {"mode": "md-sc", "discriminator": "unconditioned", "memory": "subskill"},
    "cond-global": {"mode": "md-sc", "discriminator": "conditional", "memory": "global"},
}
"""Decision-core configurations by name: DecisionConfig fields, ``confidence`` for its ScoreConfig,
``tuning`` for fields of the authority mapping (candidates of ``bench/authority.py``).

``uncond-subskill`` and ``cond-global`` are the ablations of where MD-SC's gain comes from:
the unconditioned D with a score kept per sub-skill (z only picks the memory), and the
conditional D with one global score. ``md-sc-plan`` takes z from the task's plan inside the
session; ``md-sc-plan-1s`` the classifier's once it has disagreed with the plan for 1 s."""


@dataclass(frozen=True)
class Job:
    """One run to fly: who, which task, which repetition, through which variants."""

    scenario: str  # "progressive", "uneven", or a user's group
    profile: PilotProfile
    task: str
    run: int
    variants: tuple[str, ...]
    seed: int = 0

    def pilot_seed(self) -> list[int]:
        """The pilot's noise stream: the same for every variant of this run."""
        return [self.seed, zlib.crc32(self.profile.name.encode()), TASK_NAMES.index(self.task), self.run]


@dataclass(frozen=True)
class RunRecord:
    """What one job produced, per tick (T) of its task."""

    job: Job
    variant: str
    error: np.ndarray  # (T,) m, position error of the flown (assisted) state
    alpha: np.ndarray  # (T,) the pilot's authority
    score: np.ndarray  # (T,) the score alpha came from (NaN where none)
    subskill: np.ndarray  # (T,) int8 predicted sub-skill index, -1 before the first
    counts: dict  # the core's fallback counters


def plan(scenario: str, profiles: Sequence[PilotProfile], tasks: Iterable[str], runs: int,
         variants: Iterable[str], seed: int = 0) -> list[Job]:
    """Every (profile, task, run) of a scenario, each flown under every variant."""
    variants = tuple(variants)
    unknown = sorted(set(variants) - set(VARIANTS))
    if unknown:
        raise ValueError(f"unknown variant(s) {unknown}; choose from {', '.join(VARIANTS)}")
    return [Job(scenario, p, t, r, variants, seed) for p in profiles for t in tasks for r in range(runs)]


def _config(variant: str):
    """The variant's decision config on the simulated clock: its MPC bounded by iterations alone, never
    by the proxy's real-time limit (6 ms), which depends on how busy the machine is, so a loaded
    machine would fly other runs from the same seeds (``DecisionConfig.on_simulated_clock``)."""
    from copilot.skills.decision import DecisionConfig
    from copilot.skills.scores import ScoreConfig

    fields = dict(VARIANTS[variant])
    fields.pop("tuning", None)
    confidence = fields.pop("confidence", None)
    if confidence is not None:
        fields["scores"] = ScoreConfig(confidence=confidence)
    return DecisionConfig(**fields).on_simulated_clock()


class _Hands:
    """A random source for a batch of jobs: job j's rows all draw job j's numbers (one hand on its vehicles)."""

    def __init__(self, rngs: Sequence[np.random.Generator], rows: Sequence[int]):
        self.rngs, self.rows = rngs, rows

    def standard_normal(self, shape: tuple[int, int]) -> np.ndarray:
        return np.concatenate([np.repeat(rng.standard_normal((1, *shape[1:])), n, axis=0)
                               for rng, n in zip(self.rngs, self.rows)])


def _core(job: Job, variant: str, bundle):
    """A fresh decision core for one variant of ``job``, its session started (NSC: no models, no session)."""
    from copilot.skills.decision import DecisionCore

    passive = VARIANTS[variant]["mode"] == "nsc"
    core = DecisionCore(None if passive else bundle, _config(variant))
    if "tuning" in VARIANTS[variant]:
        core.authority = replace(core.authority, **VARIANTS[variant]["tuning"])
    if not passive:
        core.start_session(job.task, immediate=True)
    return core


def fly_jobs(jobs: Sequence[Job], bundle, x0: np.ndarray | None = None, lockstep: bool = True) -> list[RunRecord]:
    """Fly jobs of one task side by side, each under each of its variants through a fresh decision core.

    ``lockstep``: the cores step as one :class:`copilot.skills.batch.DecisionBatch` (one model call
    per tick for all of them); else each core steps alone (the per-run path, the batch's reference).
    Either way every core decides the same. ``x0`` (12,): where the runs start (default: at rest
    at the task's start). Records in job order, each job's in variant order.
    """
    from threadpoolctl import threadpool_limits

    from copilot.skills.batch import DecisionBatch

    tasks = {job.task for job in jobs}
    if len(tasks) != 1:
        raise ValueError(f"jobs flown side by side fly one task; got {sorted(tasks)}")
    task = get_task(tasks.pop())
    ticks = len(task)
    flights = [(job, variant) for job in jobs for variant in job.variants]
    n = len(flights)
    pilots = Pilots([job.profile for job, _ in flights], task,
                    _Hands([np.random.default_rng(job.pilot_seed()) for job in jobs], [len(j.variants) for j in jobs]))
    cores = [_core(job, variant, bundle) for job, variant in flights]
    batch = DecisionBatch(cores) if lockstep else None
    alpha, score = np.ones((n, ticks)), np.full((n, ticks), np.nan)
    subskill = np.full((n, ticks), -1, dtype=np.int8)

    def controller(k: int, x: np.ndarray) -> np.ndarray:
        u = pilots.command(x, k)
        decisions = batch.step(k * DT, x, u) if lockstep else [core.step(k * DT, x[i], u[i])
                                                               for i, core in enumerate(cores)]
        for i, d in enumerate(decisions):
            alpha[i, k] = d.alpha
            if d.score is not None:
                score[i, k] = d.score
            if d.subskill is not None:
                subskill[i, k] = SUBSKILLS.index(d.subskill)
            if d.u is not None:
                u[i] = d.u
        return u

    start = start_state(task, n) if x0 is None else np.tile(x0, (n, 1))
    with threadpool_limits(1, user_api="blas"):  # OpenBLAS threads on these small products: 4x slower on 2 cores
        trace = rollout(start, controller, ticks)
    error = np.linalg.norm(trace.states[:, :, :3] - task.position, axis=2)
    return [RunRecord(job, v, error[i], alpha[i], score[i], subskill[i], dict(cores[i].counts))
            for i, (job, v) in enumerate(flights)]


def fly_job(job: Job, bundle, x0: np.ndarray | None = None) -> list[RunRecord]:
    """Fly one job under each of its variants (:func:`fly_jobs` of one)."""
    return fly_jobs([job], bundle, x0)


def batches(jobs: Sequence[Job], size: int) -> list[list[int]]:
    """Indices of ``jobs`` in lockstep batches: up to ``size`` jobs of one task each, in job order."""
    by_task: dict[str, list[int]] = {}
    for i, job in enumerate(jobs):
        by_task.setdefault(job.task, []).append(i)
    return [indices[start:start + size] for indices in by_task.values() for start in range(0, len(indices), size)]


_worker_bundle = None


def _init_worker(bundle_path: str | None) -> None:
    global _worker_bundle
    import torch

    from copilot.skills.bundle import load_bundle

    torch.set_num_threads(1)
    _worker_bundle = load_bundle(bundle_path)


def _fly_in_worker(flight: tuple[Sequence[Job], bool]) -> list[RunRecord]:
    jobs, lockstep = flight
    return fly_jobs(jobs, _worker_bundle, lockstep=lockstep)


def _pool(workers: int, path: str | None, ray_address: str | None):
    """A pool whose ``imap`` flies jobs in order: local processes, or Ray actors through the same API."""
    if ray_address is None:
        return multiprocessing.get_context("spawn").Pool(workers, initializer=_init_worker, initargs=(path,))
    try:
        import ray
        from ray.util.multiprocessing import Pool
    except ImportError:
        raise ValueError("--ray needs the optional extra: pip install 'skill-copilot[ray]'") from None
    if not ray.is_initialized():
        if ray_address == "local":  # a fresh local instance of ``workers`` CPUs (tests)
            ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False)
        else:
            ray.init(address=ray_address, log_to_driver=False)
    return Pool(processes=workers, initializer=_init_worker, initargs=(path,))


def run_jobs(jobs: Sequence[Job], bundle_path: str | Path | None = None, workers: int | None = None,
             progress: bool = True, ray_address: str | None = None, batch: int = BATCH) -> list[RunRecord]:
    """Fly every job in lockstep batches of up to ``batch`` jobs (:func:`batches`), ``workers`` batches at
    once (default: every core); results in job order, the same whatever the batch size.

    ``batch`` 0 flies one job at a time with each core stepped alone: the per-run path, the
    batches' reference. ``ray_address`` (``auto``, ``ray://HOST:PORT``, or ``local`` for a fresh
    local instance) runs the same batches on a Ray cluster through the same pool interface.
    """
    from tqdm import tqdm

    if batch < 0:
        raise ValueError(f"batch must be 0 (each core alone) or a number of jobs; got {batch}")
    workers = workers or os.cpu_count() or 1
    path = None if bundle_path is None else str(bundle_path)
    groups = batches(jobs, max(batch, 1))
    flights = [([jobs[i] for i in group], batch > 0) for group in groups]
    total = sum(len(get_task(j.task)) * len(j.variants) for j in jobs)
    flown: list[list[RunRecord]] = []
    with tqdm(total=total, unit="vehicle-tick", unit_scale=True, desc="evaluating", disable=not progress,
              smoothing=0.05) as bar:
        if workers == 1 and ray_address is None:
            _init_worker(path)
            for records in map(_fly_in_worker, flights):
                flown.append(records)
                bar.update(sum(len(r.error) for r in records))
        else:
            with _pool(min(workers, len(flights)), path, ray_address) as pool:
                for records in pool.imap(_fly_in_worker, flights, chunksize=1):
                    flown.append(records)
                    bar.update(sum(len(r.error) for r in records))
    by_job: dict[int, list[RunRecord]] = {}
    for group, records in zip(groups, flown):
        for i in group:
            by_job[i], records = records[:len(jobs[i].variants)], records[len(jobs[i].variants):]
    return [r for i in range(len(jobs)) for r in by_job[i]]
