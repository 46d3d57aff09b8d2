"""Demonstration datasets: the Parquet schema, the loader, determinism and the sanity figures."""

import subprocess
import sys

import numpy as np
import pyarrow.parquet as pq
import pytest

from sim.dynamics import DT, MultirotorParams, step
from sim.profile_files import profile_sets
from copilot.cli import shared as cli
from sim.tasks import SUBSKILLS, TASK_NAMES, get_task
from trainer.datasets import (
    CONTROL_COLUMNS,
    DATASETS,
    FEATURE_COLUMNS,
    ID_COLUMNS,
    REFERENCE_COLUMNS,
    STATE_COLUMNS,
    TRUTH_COLUMN,
    GenerateConfig,
    format_errors,
    generate,
    load_dataset,
    load_runs,
    read_metadata,
    tracking_errors,
)

def test_the_cli_offers_exactly_the_datasets_and_tasks_there_are():
    assert cli.DATASETS == DATASETS and cli.TASKS == TASK_NAMES


SCHEMA = ID_COLUMNS + STATE_COLUMNS + CONTROL_COLUMNS + REFERENCE_COLUMNS + (TRUTH_COLUMN,)


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    """All four datasets, one run per pilot, on task A (the shortest)."""
    out = tmp_path_factory.mktemp("data")
    return out, generate(GenerateConfig(out=out, seed=11, tasks=("A",), runs=1, progress=False))


def test_every_dataset_has_the_documented_columns(small):
    out, results = small
    assert set(results) == {"expert", "novice", "progressive", "uneven"}
    assert sorted(p.name for p in out.iterdir()) == sorted(f"{name}.parquet" for name in results)
    for name, (path, errors) in results.items():
        assert path == out / f"{name}.parquet"
        schema = pq.read_schema(path)
        assert tuple(schema.names) == SCHEMA
        data = load_dataset(path)
        assert data["pn"].dtype == np.float32 and data["run"].dtype == np.int32
        runs = len(profile_sets()[name])
        assert len(errors) == runs and np.unique(data["run"]).size == runs
        assert set(np.unique(data["group"])) == {name}
        assert set(np.unique(data["task"])) == {"A"}
        assert set(np.unique(data[TRUTH_COLUMN])) <= set(SUBSKILLS)
        meta = read_metadata(path)
        assert meta["seed"] == 11 and meta["dataset"] == name and meta["subskills"] == list(SUBSKILLS)
        assert [p["name"] for p in meta["profiles"]] == [p.name for p in profile_sets()[name]]


def test_runs_carry_their_ids_reference_and_ground_truth(small):
    out, _ = small
    runs = load_runs(out / "progressive.parquet")
    assert [r.level for r in runs] == list(range(1, 11))
    for run in runs:
        task = get_task(run.task)
        assert run.pilot == f"progressive-{run.level}" and run.repeat == 0
        assert run.state.shape == (len(task), 12) and run.features.shape == (len(task), len(FEATURE_COLUMNS))
        assert np.allclose(run.time, np.arange(len(task)) * DT, atol=1e-4)
        assert np.allclose(run.reference[:, :3], task.position, atol=1e-4)
        assert np.array_equal(run.designed_subskill, task.subskill)
        assert np.allclose(run.state[0, :3], task.position[0])  # every run starts at the task's start


def test_rows_are_what_the_simulator_did_with_the_commands(small):
    out, _ = small
    run = load_runs(out / "novice.parquet")[3]
    # Replaying state k with command k through the dynamics gives state k+1 (float32 storage).
    replayed = step(run.state[:-1].astype(float), run.control[:-1].astype(float), DT, MultirotorParams())
    assert np.abs(replayed - run.state[1:]).max() < 1e-3


def test_same_seed_same_files_other_seed_other(small, tmp_path):
    """``small``'s uneven set (seed 11, made beside the other three) against it made alone, and another seed."""
    config = dict(datasets=("uneven",), tasks=("A",), runs=1, progress=False)
    paths = [small[0] / "uneven.parquet"] + [
        generate(GenerateConfig(out=tmp_path / str(seed), seed=seed, **config))["uneven"][0] for seed in (11, 12)
    ]
    first, again, other = (pq.read_table(p, columns=list(FEATURE_COLUMNS)) for p in paths)
    assert first.equals(again)  # a dataset's streams are its own: the same whichever others are made with it
    assert not first.equals(other)


def test_sanity_figures_experts_small_novices_clearly_larger(small):
    out, results = small
    expert = np.array([e.rmse for e in results["expert"][1]])
    novice = np.array([e.rmse for e in results["novice"][1]])
    table = format_errors(results["expert"][1] + results["novice"][1])
    print("\n" + table)
    assert expert.mean() < 0.15 and novice.mean() > 4 * expert.mean()
    assert all(e.min_altitude > 1.0 for e in results["novice"][1])  # nobody touches the ground
    assert "expert" in table and "novice" in table and "slow_stop" in table
    # The figures from the file match those computed while generating.
    reloaded = tracking_errors(load_dataset(out / "expert.parquet"))
    assert np.allclose([e.rmse for e in reloaded], expert, rtol=1e-4)
    progressive = [e.rmse for e in results["progressive"][1]]
    assert progressive[0] > 3 * progressive[-1]  # level 1 is far worse than level 10


def test_bad_configs_are_refused(tmp_path):
    with pytest.raises(ValueError, match="unknown dataset"):
        generate(GenerateConfig(out=tmp_path, datasets=("experts",)))
    with pytest.raises(ValueError, match="at least 1"):
        generate(GenerateConfig(out=tmp_path, runs=0))
    with pytest.raises(ValueError, match="unknown task"):
        generate(GenerateConfig(out=tmp_path, tasks=("Z",)))
    assert not any(tmp_path.iterdir())  # nothing half-written


def test_cli_generates_and_prints_the_sanity_table(tmp_path):
    result = subprocess.run(
        [sys.executable, "-m", "copilot.cli", "data", "generate", "--out", str(tmp_path), "--datasets", "uneven",
         "--tasks", "A", "--runs", "1", "--seed", "3", "--no-progress"],
        capture_output=True, text=True, timeout=120, check=True,
    )
    assert (tmp_path / "uneven.parquet").exists()
    assert "uneven-2" in result.stdout and "generated 3 runs" in result.stdout


def test_the_pilots_err_at_the_papers_scale():
    """The README's scale figures on a small set (2 runs per pilot per task, seed 0), with margins."""
    import tempfile
    from pathlib import Path

    from trainer.datasets import PAPER_NSC, pooled_by_subskill

    with tempfile.TemporaryDirectory() as folder:
        results = generate(GenerateConfig(out=Path(folder), runs=2, progress=False))
    errors = {name: e for name, (_, e) in results.items()}
    expert = np.mean([e.rmse for e in errors["expert"]])
    novice = np.mean([e.rmse for e in errors["novice"]])
    assert expert <= 0.15 and 1.0 <= novice <= 3.5, (expert, novice)
    for s, (mean, _) in pooled_by_subskill(errors["uneven"]).items():
        assert 0.5 <= mean / PAPER_NSC[s][0] <= 2.0, (s, mean, PAPER_NSC[s])
    levels = [np.mean([e.rmse for e in errors["progressive"] if e.level == level]) for level in range(1, 11)]
    assert all(a > b for a, b in zip(levels, levels[1:])), levels
    assert levels[0] > 0.8 * novice and levels[-1] < 1.2 * expert
    everyone = [e for runs in errors.values() for e in runs]
    assert max(e.peak for e in everyone) < 15.0 and min(e.min_altitude for e in everyone) > 0.5
