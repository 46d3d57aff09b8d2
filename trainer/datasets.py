"""Demonstration datasets: synthetic pilots fly the tasks in closed loop, written as Parquet.

``generate`` flies every (dataset, task) pair as one batch: all runs at once through
``sim.dynamics.step``, each run a ``sim.pilots`` pilot reacting to its own vehicle. The
random streams come from ``(seed, dataset, task)``, so a dataset is the same whichever
others are generated with it.

Datasets (paper III.C; runs per pilot per task in brackets):

=========== ============================================= ==========================
expert      ``expert-1..6``  (10)                          training
novice      ``novice-1..6``  (10)                          training
progressive ``progressive-1..10``, level 1..10 (10)        evaluation, paper Fig. 3
uneven      ``uneven-1..3`` (6)                            evaluation, paper Table 2
=========== ============================================= ==========================

The profiles are ``sim/profiles/<dataset>.toml``. A user's own file (``GenerateConfig.profiles``,
``copilot data generate --profiles FILE``) adds a dataset per group it names (10 runs per pilot),
flown the same way; a profile of the same name as a shipped one replaces it.

File format: one Parquet file per dataset, ``<out>/<dataset>.parquet`` (written as
``.parquet.partial`` and renamed when complete, so a file that exists is whole), one row per
run and tick (50 Hz), sorted by ``run`` then ``step``. pandas (``pd.read_parquet``), polars and
pyarrow open it as is. Columns:

======================= ========== ================================================
run                     int32      demonstration id, unique in the file
pilot                   string     profile name, e.g. ``novice-2``
group                   string     ``expert``, ``novice``, ``progressive``, ``uneven``
level                   int32      proficiency 1..10 for ``progressive``, else 0
task                    string     ``A``, ``B`` or ``C``
repeat                  int32      repetition of this pilot on this task, from 0
step                    int32      tick within the run, from 0
time                    float32    s, ``step * 0.02``
pn pe pd                float32    position, m, NED
vn ve vd                float32    velocity, m/s, NED
roll pitch yaw          float32    attitude, rad (yaw wrapped to [-pi, pi))
p q r                   float32    body rates, rad/s
roll_cmd pitch_cmd      float32    commanded attitude, rad
yaw_rate_cmd            float32    commanded yaw rate, rad/s
thrust                  float32    commanded thrust, N (divide by max thrust for MAVLink)
ref_pn ref_pe ref_pd    float32    reference position, m, NED
ref_vn ref_ve ref_vd    float32    reference velocity, m/s, NED
ref_yaw                 float32    reference heading, rad (wrapped like ``yaw``)
designed_subskill       string     the segment's designed sub-skill: GROUND TRUTH for
                                   evaluation only, never an input to learning
======================= ========== ================================================

Row ``k`` of a run holds the state at tick k, the command the pilot sent at tick k (after
seeing that state) and the reference at tick k. Strings are dictionary-encoded. Signals are
float32 (1e-5 m resolution at 100 m; the learners run in float32). The file's schema metadata
``copilot`` holds JSON: schema version, seed, tick, sub-skill names and every profile's noise
and delay (``read_metadata``).
"""

from __future__ import annotations

import json
import logging
import zlib
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from tqdm import tqdm

from copilot.rotations import wrap_angle
from sim.dynamics import DT, MultirotorParams
from sim.pilots import PilotProfile, Pilots
from sim.profile_files import profile_sets
from sim.rollout import rollout, start_state
from sim.tasks import SUBSKILLS, TASK_NAMES, Task, get_task

__all__ = [
    "SCHEMA_VERSION",
    "DATASETS",
    "RUNS_PER_PILOT",
    "ID_COLUMNS",
    "STATE_COLUMNS",
    "CONTROL_COLUMNS",
    "FEATURE_COLUMNS",
    "REFERENCE_COLUMNS",
    "TRUTH_COLUMN",
    "GenerateConfig",
    "Run",
    "RunError",
    "RunIds",
    "generate",
    "fly",
    "load_dataset",
    "load_runs",
    "read_metadata",
    "split_runs",
    "subskill_index",
    "tracking_errors",
    "format_errors",
    "format_against_paper",
    "pooled_by_subskill",
    "PAPER_NSC",
]

log = logging.getLogger(__name__)

SCHEMA_VERSION = 1
DATASETS = ("expert", "novice", "progressive", "uneven")
RUNS_PER_PILOT = {"expert": 10, "novice": 10, "progressive": 10, "uneven": 6}  # paper III.C; others 10

ID_COLUMNS = ("run", "pilot", "group", "level", "task", "repeat", "step", "time")
STATE_COLUMNS = ("pn", "pe", "pd", "vn", "ve", "vd", "roll", "pitch", "yaw", "p", "q", "r")
CONTROL_COLUMNS = ("roll_cmd", "pitch_cmd", "yaw_rate_cmd", "thrust")
FEATURE_COLUMNS = STATE_COLUMNS + CONTROL_COLUMNS  # the 16-vector [x, u] the learners see
REFERENCE_COLUMNS = ("ref_pn", "ref_pe", "ref_pd", "ref_vn", "ref_ve", "ref_vd", "ref_yaw")
TRUTH_COLUMN = "designed_subskill"
_STRING_COLUMNS = ("pilot", "group", "task", TRUTH_COLUMN)
_INT_COLUMNS = ("run", "level", "repeat", "step")
METADATA_KEY = b"copilot"


def _schema(metadata: dict) -> pa.Schema:
    def typed(name: str) -> pa.Field:
        if name in _STRING_COLUMNS:
            return pa.field(name, pa.dictionary(pa.int32(), pa.string()))
        return pa.field(name, pa.int32() if name in _INT_COLUMNS else pa.float32())

    names = ID_COLUMNS + FEATURE_COLUMNS + REFERENCE_COLUMNS + (TRUTH_COLUMN,)
    return pa.schema([typed(n) for n in names], metadata={METADATA_KEY: json.dumps(metadata)})


@dataclass
class GenerateConfig:
    """What ``copilot data generate`` writes."""

    out: Path = Path("data")
    """folder for the Parquet files (created if missing)"""
    seed: int = 0
    """seed of every run's noise; the same seed gives the same files"""
    datasets: tuple[str, ...] = DATASETS
    """which datasets to write: shipped sets or groups of ``profiles``"""
    profiles: tuple[PilotProfile, ...] = ()
    """a user's own profiles (``--profiles FILE``): each group is a dataset; same names replace shipped ones"""
    tasks: tuple[str, ...] = TASK_NAMES
    """which tasks every pilot flies"""
    runs: int | None = None
    """runs per pilot per task for every dataset (default: the paper's, 10 or 6 for uneven)"""
    progress: bool = True
    """show a progress bar"""
    params: MultirotorParams = field(default_factory=MultirotorParams)
    """the simulated vehicle"""


@dataclass(frozen=True)
class Flight:
    """One batch of closed-loop runs on one task: per run (N), per tick (T)."""

    task: Task
    profiles: tuple[PilotProfile, ...]  # (N,) who flew each run
    repeats: np.ndarray  # (N,) repetition index of that pilot
    states: np.ndarray  # (N, T, 12) state at each tick
    controls: np.ndarray  # (N, T, 4) command sent at each tick


def fly(
    profiles: Sequence[PilotProfile],
    repeats: np.ndarray,
    task: Task,
    rng: np.random.Generator,
    params: MultirotorParams = MultirotorParams(),
    progress: tqdm | None = None,
) -> Flight:
    """Fly ``profiles[i]`` on ``task`` from rest at its start, all at once, for the task's length."""
    pilots = Pilots(profiles, task, rng, params)
    trace = rollout(start_state(task, len(profiles)), lambda k, x: pilots.command(x, k), len(task), params, progress)
    return Flight(task, tuple(profiles), np.asarray(repeats), trace.states, trace.controls)


def _columns(flight: Flight, first_run: int) -> dict[str, np.ndarray | pa.Array]:
    """The flight as named columns, rows ordered by run then tick."""
    task, n = flight.task, len(flight.profiles)
    ticks = len(task)

    def per_run(values):  # one value per run -> every row
        return np.repeat(values, ticks)

    def per_tick(values):  # one value per tick -> every row
        return np.tile(values, (n,) + (1,) * (np.ndim(values) - 1))

    def strings(values: Sequence[str], expand) -> pa.DictionaryArray:
        names, codes = np.unique(np.asarray(values), return_inverse=True)
        return pa.DictionaryArray.from_arrays(expand(codes).astype(np.int32), pa.array(names.tolist()))

    wrapped_ref_yaw = wrap_angle(task.yaw)
    reference = np.column_stack([task.position, task.velocity, wrapped_ref_yaw])
    columns = {
        "run": per_run(np.arange(first_run, first_run + n)),
        "pilot": strings([p.name for p in flight.profiles], per_run),
        "group": strings([p.group for p in flight.profiles], per_run),
        "level": per_run([p.level for p in flight.profiles]),
        "task": strings([task.name] * n, per_run),
        "repeat": per_run(flight.repeats),
        "step": per_tick(np.arange(ticks)),
        "time": per_tick(task.time),
        TRUTH_COLUMN: strings([SUBSKILLS[i] for i in task.subskill], per_tick),
    }
    columns.update(zip(STATE_COLUMNS, flight.states.reshape(-1, 12).T))
    columns.update(zip(CONTROL_COLUMNS, flight.controls.reshape(-1, 4).T))
    columns.update(zip(REFERENCE_COLUMNS, per_tick(reference).T))
    return columns


def _to_table(columns: dict, schema: pa.Schema) -> pa.Table:
    def array(f: pa.Field) -> pa.Array:
        column = columns[f.name]
        if isinstance(column, pa.Array):
            return column
        return pa.array(np.asarray(column, dtype=f.type.to_pandas_dtype()))

    return pa.Table.from_arrays([array(f) for f in schema], schema=schema)


def _runs_plan(pilots: Sequence[PilotProfile], dataset: str, runs: int | None) -> tuple[list[PilotProfile], np.ndarray]:
    """Every run of a dataset on one task: the profile and repetition index of each."""
    repeats = runs if runs is not None else RUNS_PER_PILOT.get(dataset, 10)
    profiles = [p for p in pilots for _ in range(repeats)]
    return profiles, np.tile(np.arange(repeats), len(pilots))


def _stream(dataset: str) -> int:
    """A dataset's random stream: the shipped sets by position, a user's group by its name."""
    return DATASETS.index(dataset) if dataset in DATASETS else len(DATASETS) + zlib.crc32(dataset.encode())


def generate(config: GenerateConfig) -> dict[str, tuple[Path, list[RunError]]]:
    """Write every configured dataset; returns its path and per-run tracking errors."""
    sets = profile_sets(config.profiles)
    unknown = sorted(set(config.datasets) - set(sets))
    if unknown:
        raise ValueError(f"unknown dataset(s) {unknown}; choose from {', '.join(sets)}")
    if config.runs is not None and config.runs < 1:
        raise ValueError(f"runs must be at least 1, got {config.runs}")
    tasks = [get_task(name) for name in config.tasks]
    config.out.mkdir(parents=True, exist_ok=True)
    plans = {name: _runs_plan(sets[name], name, config.runs) for name in config.datasets}
    total = sum(len(task) for task in tasks) * len(plans)
    results = {}
    with tqdm(total=total, unit="tick", desc="flying", disable=not config.progress) as progress:
        for name, (profiles, repeats) in plans.items():
            metadata = {
                "schema_version": SCHEMA_VERSION, "dataset": name, "seed": config.seed, "dt": DT,
                "subskills": list(SUBSKILLS), "tasks": [t.name for t in tasks],
                "profiles": [p.as_dict() for p in sets[name]],
            }
            schema = _schema(metadata)
            path = config.out / f"{name}.parquet"
            errors: list[RunError] = []
            partial = path.with_suffix(".parquet.partial")  # renamed once complete: never a torn file
            with pq.ParquetWriter(partial, schema, compression="zstd") as writer:
                for task in tasks:
                    progress.set_postfix_str(f"{name} {task.name}")
                    rng = np.random.default_rng([config.seed, _stream(name), TASK_NAMES.index(task.name)])
                    flight = fly(profiles, repeats, task, rng, config.params, progress)
                    columns = _columns(flight, first_run=len(errors))
                    errors += tracking_errors(columns)
                    writer.write_table(_to_table(columns, schema))
            partial.replace(path)
            log.info("wrote %s: %d runs", path, len(errors))
            results[name] = (path, errors)
    return results


def read_metadata(path: str | Path) -> dict:
    """The JSON metadata a dataset file was written with (seed, profiles, ...)."""
    return json.loads(pq.read_schema(path).metadata[METADATA_KEY])


def load_dataset(path: str | Path, columns: Iterable[str] | None = None) -> dict[str, np.ndarray]:
    """A dataset file as numpy columns: strings as ``str`` arrays, signals float32, ids int32."""
    table = pq.read_table(path, columns=list(columns) if columns is not None else None)
    data = {}
    for name, column in zip(table.column_names, table.columns):
        if pa.types.is_dictionary(column.type):
            column = column.cast(pa.string())
            data[name] = np.asarray(column.to_numpy(), dtype=str)
        else:
            data[name] = column.to_numpy()
    return data


@dataclass(frozen=True)
class RunIds:
    """Which demonstration: the id columns of its rows."""

    run: int
    pilot: str
    group: str
    level: int
    task: str


@dataclass(frozen=True)
class Run(RunIds):
    """One demonstration, as arrays over its ticks."""

    repeat: int
    time: np.ndarray  # (T,) s
    state: np.ndarray  # (T, 12) STATE_COLUMNS
    control: np.ndarray  # (T, 4) CONTROL_COLUMNS
    reference: np.ndarray  # (T, 7) REFERENCE_COLUMNS
    designed_subskill: np.ndarray  # (T,) int index into SUBSKILLS: ground truth, evaluation only

    @property
    def features(self) -> np.ndarray:
        """The (T, 16) ``[x, u]`` the learners see."""
        return np.hstack([self.state, self.control])


def subskill_index(names: np.ndarray) -> np.ndarray:
    """Sub-skill names -> indices into SUBSKILLS."""
    unique, inverse = np.unique(np.asarray(names, dtype=str), return_inverse=True)
    unknown = sorted(set(unique) - set(SUBSKILLS))
    if unknown:
        raise ValueError(f"unknown sub-skill name(s) {unknown}; expected {SUBSKILLS}")
    return np.array([SUBSKILLS.index(u) for u in unique], dtype=np.int64)[inverse]


def split_runs(data: dict[str, np.ndarray]) -> list[Run]:
    """Cut ``load_dataset`` columns (all of them) into runs, in file order."""
    starts = np.flatnonzero(np.diff(data["run"], prepend=-1))
    stops = np.append(starts[1:], data["run"].size)
    state = np.column_stack([data[c] for c in STATE_COLUMNS])
    control = np.column_stack([data[c] for c in CONTROL_COLUMNS])
    reference = np.column_stack([data[c] for c in REFERENCE_COLUMNS])
    truth = subskill_index(data[TRUTH_COLUMN])
    return [
        Run(
            int(data["run"][a]), str(data["pilot"][a]), str(data["group"][a]), int(data["level"][a]),
            str(data["task"][a]), int(data["repeat"][a]), data["time"][a:b], state[a:b], control[a:b],
            reference[a:b], truth[a:b],
        )
        for a, b in zip(starts, stops)
    ]


def load_runs(path: str | Path) -> list[Run]:
    """A dataset file as a list of runs."""
    return split_runs(load_dataset(path))


@dataclass(frozen=True)
class RunError(RunIds):
    """How far one run strayed from its reference: position RMSE, m, overall and per sub-skill."""

    rmse: float
    rmse_by_subskill: dict[str, float]  # only the sub-skills the task contains
    min_altitude: float  # m, lowest point of the run (0 would be the ground)
    peak: float  # m, largest position error of the run


def tracking_errors(data: dict) -> list[RunError]:
    """Per-run position RMSE against the reference, overall and per designed sub-skill."""

    def values(name):
        column = data[name]
        if isinstance(column, pa.DictionaryArray):
            return np.asarray(column.dictionary.to_pylist(), dtype=str)[column.indices.to_numpy()]
        return np.asarray(column)

    run = values("run")
    ids, first, inverse = np.unique(run, return_index=True, return_inverse=True)
    squared = sum((values(s) - values(f"ref_{s}")) ** 2 for s in ("pn", "pe", "pd"))
    peak = np.zeros(ids.size)
    np.maximum.at(peak, inverse, np.sqrt(squared))
    subskill = subskill_index(values(TRUTH_COLUMN))
    cells = inverse * len(SUBSKILLS) + subskill
    size = ids.size * len(SUBSKILLS)
    sums = np.bincount(cells, squared, size).reshape(ids.size, -1)
    counts = np.bincount(cells, minlength=size).reshape(ids.size, -1)
    lowest = np.full(ids.size, np.inf)
    np.minimum.at(lowest, inverse, -values("pd"))
    pilot, group, level, task = (values(c)[first] for c in ("pilot", "group", "level", "task"))
    return [
        RunError(
            int(ids[i]), str(pilot[i]), str(group[i]), int(level[i]), str(task[i]),
            float(np.sqrt(sums[i].sum() / counts[i].sum())),
            {s: float(np.sqrt(sums[i, j] / counts[i, j])) for j, s in enumerate(SUBSKILLS) if counts[i, j]},
            float(lowest[i]),
            float(peak[i]),
        )
        for i in range(ids.size)
    ]


def format_errors(errors: Sequence[RunError], by: str = "group") -> str:
    """A table of mean (std) position RMSE, m, per ``by`` (``group``, ``pilot`` or ``task``) and sub-skill."""
    keys = list(dict.fromkeys(getattr(e, by) for e in errors))
    header = f"{by:<15}{'runs':>5}{'RMSE':>14}" + "".join(f"{s:>16}" for s in SUBSKILLS) + f"{'peak':>7}{'min alt':>9}"
    lines = [header]
    for key in keys:
        mine = [e for e in errors if getattr(e, by) == key]
        rmse = np.array([e.rmse for e in mine])
        cells = []
        for s in SUBSKILLS:
            per = np.array([e.rmse_by_subskill[s] for e in mine if s in e.rmse_by_subskill])
            cells.append(f"{per.mean():8.3f} ({per.std():.3f})" if per.size else f"{'-':>16}")
        lowest, peak = min(e.min_altitude for e in mine), max(e.peak for e in mine)
        lines.append(f"{key:<15}{len(mine):>5}{rmse.mean():8.3f} ({rmse.std():.3f})" + "".join(f"{c:>16}" for c in cells)
                     + f"{peak:7.2f}{lowest:9.2f}")
    return "\n".join(lines)


PAPER_NSC = {"hover": (1.72, 2.13), "turn": (1.84, 1.37), "strafe": (1.70, 1.67),
             "ascend_descend": (3.11, 3.38), "slow_stop": (2.59, 2.64)}
"""Paper Table 2, NSC rows: the uneven pilots' trajectory RMSE per sub-skill, m, mean and std."""


def pooled_by_subskill(errors: Sequence[RunError]) -> dict[str, tuple[float, float]]:
    """Mean and std over runs of the per-run RMSE in each sub-skill, all runs pooled (as Table 2 pools)."""
    pooled = {}
    for s in SUBSKILLS:
        per = np.array([e.rmse_by_subskill[s] for e in errors if s in e.rmse_by_subskill])
        if per.size:
            pooled[s] = (float(per.mean()), float(per.std()))
    return pooled


def format_against_paper(errors: Sequence[RunError]) -> str:
    """Pooled per-sub-skill RMSE next to the paper's NSC row, with the ratio."""
    lines = [f"{'sub-skill':<16}{'ours, m':>16}{'paper NSC, m':>16}{'ours/paper':>12}"]
    for s, (mean, std) in pooled_by_subskill(errors).items():
        paper = PAPER_NSC[s]
        lines.append(f"{s:<16}{mean:8.2f} +- {std:4.2f}{paper[0]:8.2f} +- {paper[1]:4.2f}{mean / paper[0]:12.2f}")
    return "\n".join(lines)
