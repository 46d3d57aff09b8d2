"""The assisted demonstrations: expert and novice pilots flown through the shipped co-pilot at fixed authorities."""

import numpy as np
import pyarrow.parquet as pq
import pytest

from sim.dynamics import DT, MultirotorParams, step
from trainer.assisted import AssistedConfig, generate_assisted
from trainer.datasets import load_runs, read_metadata


@pytest.fixture(scope="module")
def assisted(tmp_path_factory):
    out = tmp_path_factory.mktemp("assisted")
    path, errors, alphas = generate_assisted(AssistedConfig(
        out=out, tasks=("A",), runs=1, pilots=("expert-1", "novice-1"), progress=False))
    return path, errors, alphas


def test_every_pilot_flies_at_each_authority_below_one_in_the_dataset_schema(assisted, tmp_path):
    from trainer.datasets import GenerateConfig, generate

    path, errors, alphas = assisted
    runs = load_runs(path)
    assert [(r.pilot, r.group) for r in runs] == [("expert-1", "expert")] * 2 + [("novice-1", "novice")] * 2
    assert alphas == [0.1, 0.5, 0.1, 0.5] and read_metadata(path)["authority"] == alphas
    unassisted = generate(GenerateConfig(out=tmp_path, datasets=("expert",), tasks=("A",), runs=1, progress=False))
    assert pq.read_schema(path).names == pq.read_schema(unassisted["expert"][0]).names


def test_rows_hold_the_pilots_own_command_while_the_vehicle_flew_the_blend(assisted):
    path, _, _ = assisted
    for run in load_runs(path):
        replayed = step(run.state[:-1].astype(float), run.control[:-1].astype(float), DT, MultirotorParams())
        assert np.abs(replayed - run.state[1:]).max() > 1e-2  # not what the vehicle flew: that was the blend


def test_more_help_tracks_the_novice_closer(assisted):
    _, errors, alphas = assisted
    novice = {alpha: e.rmse for e, alpha in zip(errors, alphas) if e.group == "novice"}
    assert novice[0.1] < novice[0.5]


def test_an_unknown_pilot_is_refused_by_name(tmp_path):
    with pytest.raises(ValueError, match="no expert or novice profile named \\['uneven-1'\\]"):
        generate_assisted(AssistedConfig(out=tmp_path, tasks=("A",), pilots=("uneven-1",), progress=False))
