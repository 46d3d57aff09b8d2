"""The assisted demonstrations: expert and novice pilots flown through the shipped co-pilot, its authority stepping."""

import numpy as np
import pyarrow.parquet as pq
import pytest

from sim.dynamics import DT, MultirotorParams, step
from trainer.assisted import DWELL_S, AssistedConfig, authority_schedule, generate_assisted
from trainer.datasets import GenerateConfig, generate, load_runs, read_metadata

LEVELS = (0.1, 0.5, 1.0)


@pytest.fixture(scope="module")
def assisted(tmp_path_factory):
    out = tmp_path_factory.mktemp("assisted")
    return generate_assisted(AssistedConfig(out=out, tasks=("A",), runs=1, pilots=("expert-1", "novice-1"),
                                            progress=False))


@pytest.fixture(scope="module")
def unassisted(tmp_path_factory):
    out = tmp_path_factory.mktemp("unassisted")
    return generate(GenerateConfig(out=out, datasets=("expert", "novice"), tasks=("A",), runs=1, progress=False))


def alpha_per_tick(schedule, ticks: int) -> np.ndarray:
    alpha = np.empty(ticks)
    for (tick, level), (end, _) in zip(schedule, [*schedule[1:], (ticks, None)]):
        alpha[tick:end] = level
    return alpha


def test_a_schedule_steps_between_the_levels_and_holds_each_for_its_dwell():
    rng = np.random.default_rng(3)
    for _ in range(20):
        schedule = authority_schedule(rng, 2476, LEVELS)
        ticks, alphas = zip(*schedule)
        assert ticks[0] == 0 and ticks[-1] < 2476 and set(alphas) <= set(LEVELS)
        assert all(a != b for a, b in zip(alphas, alphas[1:]))
        assert all(DWELL_S[0] / DT <= b - a <= DWELL_S[1] / DT for a, b in zip(ticks, ticks[1:]))


def test_every_pilot_flies_in_the_dataset_schema_with_its_schedule_in_the_metadata(assisted, unassisted):
    path, _, schedules = assisted
    runs = load_runs(path)
    assert [(r.pilot, r.group) for r in runs] == [("expert-1", "expert"), ("novice-1", "novice")]
    assert read_metadata(path)["authority"] == [[list(c) for c in s] for s in schedules]
    assert pq.read_schema(path).names == pq.read_schema(unassisted["expert"][0]).names


def test_rows_hold_the_pilots_own_command_and_the_vehicle_flew_the_blend_where_alpha_was_below_one(assisted):
    """Replaying a row's state with its command gives the next state exactly where the schedule left the
    pilot alone, and not where the co-pilot blended: the authority was applied tick for tick."""
    path, _, schedules = assisted
    for run, schedule in zip(load_runs(path), schedules):
        alpha = alpha_per_tick(schedule, len(run.time))[:-1]
        replayed = step(run.state[:-1].astype(float), run.control[:-1].astype(float), DT, MultirotorParams())
        miss = np.abs(replayed - run.state[1:]).max(axis=1)
        assert miss[alpha == 1.0].max() < 1e-3 and np.median(miss[alpha < 1.0]) > 1e-2, run.pilot


def test_the_assisted_novice_tracks_far_closer_than_alone(assisted, unassisted):
    _, errors, _ = assisted
    alone = {e.pilot: e.rmse for _, run_errors in unassisted.values() for e in run_errors}
    helped = {e.pilot: e.rmse for e in errors}
    assert helped["novice-1"] < 0.5 * alone["novice-1"], (helped, alone)


def test_an_unknown_pilot_is_refused_by_name(tmp_path):
    with pytest.raises(ValueError, match="no expert or novice profile named \\['uneven-1'\\]"):
        generate_assisted(AssistedConfig(out=tmp_path, tasks=("A",), pilots=("uneven-1",), progress=False))
