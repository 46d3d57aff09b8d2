"""The labelling pipeline on small real datasets (the simulator flies the synthetic pilots)."""

import dataclasses
import json

import numpy as np
import pyarrow.parquet as pq
import pytest

from copilot.cli import main as cli_main
from sim.tasks import SUBSKILLS
from trainer.datasets import FEATURE_COLUMNS, GenerateConfig, Run, generate, load_runs
from trainer.hsmm import HSMMParams
from trainer.labels import (
    BEHAVIOUR_FEATURES,
    DEFAULT_HSMM,
    LabelConfig,
    behaviour,
    label_datasets,
    learn,
    load_labels,
    name_states,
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


def synthetic_run(features: np.ndarray) -> Run:
    T = len(features)
    return Run(0, "p", "expert", 0, "A", 0, np.arange(T) * 0.02, features[:, :12], features[:, 12:],
               np.zeros((T, 7)), np.zeros(T, dtype=np.int64))


def test_behaviour_smooths_with_a_centred_moving_mean_before_picking_columns():
    X = np.zeros((9, len(FEATURE_COLUMNS)))
    X[4, FEATURE_COLUMNS.index("thrust")] = 3.0
    np.testing.assert_allclose(behaviour(synthetic_run(X), ["thrust"], 3)[:, 0], [0, 0, 0, 1, 1, 1, 0, 0, 0])
    np.testing.assert_allclose(behaviour(synthetic_run(X), ["thrust"], 1)[:, 0], X[:, FEATURE_COLUMNS.index("thrust")])


def test_derived_features_read_the_motion_in_the_heading_frame():
    """Heading east, flying east and braking at 0.5 m/s^2: forward, no sideways speed."""
    T = 100
    X = np.zeros((T, len(FEATURE_COLUMNS)))
    X[:, FEATURE_COLUMNS.index("yaw")] = np.pi / 2
    X[:, FEATURE_COLUMNS.index("ve")] = 2.0 - 0.5 * 0.02 * np.arange(T)
    X[:, FEATURE_COLUMNS.index("vd")] = -0.4
    names = ["forward_speed", "right_speed", "speed", "along_accel", "vertical_speed", "turn_rate"]
    B = behaviour(synthetic_run(X), names, 1)
    np.testing.assert_allclose(B[:, 0], X[:, FEATURE_COLUMNS.index("ve")], atol=1e-12)
    np.testing.assert_allclose(B[:, 1], 0.0, atol=1e-12)
    np.testing.assert_allclose(B[:, 2], B[:, 0])
    np.testing.assert_allclose(B[:, 3], -0.5)
    np.testing.assert_allclose(B[:, 4:], [[0.4, 0.0]] * T)


@pytest.fixture(scope="module")
def all_tasks_data(tmp_path_factory):
    """Expert and novice runs of every task, two per pilot (36 runs each): all five sub-skills."""
    folder = tmp_path_factory.mktemp("all-tasks")
    generate(GenerateConfig(out=folder, datasets=("expert", "novice"), runs=2, progress=False))
    return folder


AGREEMENT_FLOORS = {"expert": (0.905, 0.69), "novice": (0.77, 0.40)}
"""(overall, lowest sub-skill recall) of the default labelling on ``all_tasks_data`` less two
points, so a regression of the labels fails here. Measured: expert 92.6%, lowest recall 70.9%
(slow stop); novice 79.4%, 42.8% (slow stop)."""


def test_default_labels_agree_with_the_designed_segments(all_tasks_data, tmp_path):
    config = LabelConfig(data=all_tasks_data, out=tmp_path, progress=False, trace_every=0, figure=False)
    agreement = label_datasets(config)
    for name, (overall, recall) in AGREEMENT_FLOORS.items():
        assert agreement[name].overall >= overall, (name, agreement[name])
        assert set(agreement[name].by_subskill) == set(SUBSKILLS)
        assert min(agreement[name].by_subskill.values()) >= recall, (name, agreement[name])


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
    assert manifest["features"] == list(BEHAVIOUR_FEATURES)
    noise = {name: np.array(q) for name, q in manifest["pilot_noise"].items()}
    assert noise["expert"].shape == (13, 13) and np.trace(noise["novice"]) > 10 * np.trace(noise["expert"])
    assert HSMMParams.load(out / "hsmm" / "params.npz").num_states == 10
    assert (out / "hsmm" / "labels.png").stat().st_size > 10_000


def test_train_hsmm_refuses_bad_options_with_a_message(data, tmp_path, capsys):
    assert cli_main(["train", "hsmm", "--data", str(tmp_path)]) == 2
    assert "not found" in capsys.readouterr().err
    assert cli_main(["train", "hsmm", "--data", str(data), "--features", "pn", "bogus"]) == 2
    assert "bogus" in capsys.readouterr().err
    assert cli_main(["train", "hsmm", "--data", str(data), "--select", "1,2,3"]) == 2
    assert "ALPHA0,BETA0" in capsys.readouterr().err
