"""The labelling pipeline on small real datasets (the simulator flies the synthetic pilots)."""

import dataclasses
import json

import numpy as np
import pyarrow.parquet as pq
import pytest

from copilot.cli import main as cli_main
from sim.tasks import SUBSKILLS
from trainer.datasets import GenerateConfig, generate, load_runs
from trainer.hsmm import HSMMParams
from trainer.labels import (
    DEFAULT_HSMM,
    LabelConfig,
    learn,
    load_labels,
    name_states,
    observe,
    pool,
    unpool,
)

TINY_HSMM = dataclasses.replace(DEFAULT_HSMM, max_states=10, min_sweeps=8, max_sweeps=8)


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    """Expert and novice runs of task A, one per pilot (12 runs, ~50 s each)."""
    folder = tmp_path_factory.mktemp("data")
    generate(GenerateConfig(out=folder, datasets=("expert", "novice"), tasks=("A",), runs=1, progress=False))
    return folder


def test_pool_and_unpool_keep_every_frame():
    X = np.arange(14, dtype=float).reshape(7, 2)
    pooled = pool(X, 3)
    np.testing.assert_allclose(pooled, [[2, 3], [8, 9], [12, 13]])
    np.testing.assert_array_equal(unpool(np.array([4, 5, 6]), 3, 7), [4, 4, 4, 5, 5, 5, 6])


def test_states_are_named_by_majority_and_unused_ones_by_the_nearest_mean():
    states = [np.array([0, 0, 0, 1, 1, 2])]
    truth = [np.array([2, 2, 4, 4, 4, 0])]
    means = np.array([[0.0], [5.0], [9.0], [4.8]])
    np.testing.assert_array_equal(name_states(states, truth, means), [2, 4, 0, 4])


def test_learning_never_reads_the_designed_subskills(data):
    runs = load_runs(data / "expert.parquet")
    config = LabelConfig(data=data, chains=1, progress=False, trace_every=0, figure=False)
    scrambled = [dataclasses.replace(r, designed_subskill=np.zeros_like(r.designed_subskill)) for r in runs]
    model = learn(runs, config, TINY_HSMM)
    blind = learn(scrambled, config, TINY_HSMM)
    np.testing.assert_array_equal(model.params.means, blind.params.means)
    np.testing.assert_array_equal(model.trace, blind.trace)


@pytest.fixture(scope="module")
def tiny_model(data):
    expert = load_runs(data / "expert.parquet")
    return learn(expert, LabelConfig(data=data, chains=1, progress=False, trace_every=0, figure=False),
                 TINY_HSMM)


def test_novice_runs_get_a_wider_emission_noise_than_experts(data, tiny_model):
    expert, novice = load_runs(data / "expert.parquet"), load_runs(data / "novice.parquet")
    assert tiny_model.fit_noise_scale(expert) <= 1.5
    assert tiny_model.fit_noise_scale(novice) >= 3.0
    expert_noise, novice_noise = tiny_model.fit_pilot_noise(expert), tiny_model.fit_pilot_noise(novice)
    assert np.all(np.linalg.eigvalsh(novice_noise) >= -1e-9)
    assert np.trace(expert_noise) < 0.1 * np.trace(novice_noise)
    assert np.trace(novice_noise) > novice_noise.shape[0]  # several times the expert spread


def test_novice_noise_and_labels_never_read_the_designed_subskills(data, tiny_model):
    novice = load_runs(data / "novice.parquet")
    scrambled = [dataclasses.replace(r, designed_subskill=np.zeros_like(r.designed_subskill)) for r in novice]
    noise = tiny_model.fit_pilot_noise(novice)
    np.testing.assert_array_equal(noise, tiny_model.fit_pilot_noise(scrambled))
    for a, b in zip(tiny_model.label(novice, noise)[0], tiny_model.label(scrambled, noise)[0]):
        np.testing.assert_array_equal(a, b)


def test_smoothing_is_a_centred_moving_mean_before_pooling():
    X = np.zeros((9, 1))
    X[4] = 3.0
    np.testing.assert_allclose(observe(X, 3, 3), [[0.0], [1.0], [0.0]])
    np.testing.assert_allclose(observe(X, 1, 3), pool(X, 3))


def test_train_hsmm_command_writes_labels_model_and_figure(data, tmp_path, capsys):
    out = tmp_path / "out"
    rc = cli_main(["train", "hsmm", "--data", str(data), "--out", str(out), "--max-states", "10",
                   "--min-sweeps", "8", "--max-sweeps", "8", "--chains", "2", "--trace-every", "4",
                   "--no-progress"])
    assert rc == 0
    printed = capsys.readouterr().out
    assert "sweep    8" in printed and "chain seed 1: NOT converged after 8 sweeps" in printed
    assert "expert" in printed and "novice" in printed and "agreement" in printed
    for name in ("expert", "novice"):
        labels = load_labels(out / f"{name}.labels.parquet")
        dataset = pq.read_table(data / f"{name}.parquet", columns=["run", "step"])
        np.testing.assert_array_equal(labels["run"], dataset["run"].to_numpy())
        np.testing.assert_array_equal(labels["step"], dataset["step"].to_numpy())
        assert set(labels["subskill"]) <= set(SUBSKILLS)
    manifest = json.loads((out / "hsmm" / "model.json").read_text())
    assert len(manifest["state_subskill"]) == 10 and manifest["seed"] in (0, 1)
    assert 0.0 <= manifest["agreement"]["expert"]["overall"] <= 1.0
    noise = {name: np.array(q) for name, q in manifest["pilot_noise"].items()}
    assert noise["expert"].shape == (12, 12) and np.trace(noise["novice"]) > 10 * np.trace(noise["expert"])
    assert HSMMParams.load(out / "hsmm" / "params.npz").num_states == 10
    assert (out / "hsmm" / "labels.png").stat().st_size > 10_000


def test_train_hsmm_refuses_bad_options_with_a_message(data, tmp_path, capsys):
    assert cli_main(["train", "hsmm", "--data", str(tmp_path)]) == 2
    assert "not found" in capsys.readouterr().err
    assert cli_main(["train", "hsmm", "--data", str(data), "--features", "pn", "bogus"]) == 2
    assert "bogus" in capsys.readouterr().err
    assert cli_main(["train", "hsmm", "--data", str(data), "--select", "1,2,3"]) == 2
    assert "ALPHA0,BETA0" in capsys.readouterr().err
