"""A novice through sticks is assisted as well as the same novice through attitude targets (trainer.eval_sticks)."""

import pytest
from bundles import trained_on_the_tasks

from trainer.eval_sticks import TARGET, fly_lockstep


@pytest.fixture(scope="module")
def bundle():
    import torch

    from copilot.skills.bundle import load_bundle

    torch.set_num_threads(1)  # as the service runs it
    return load_bundle()


@trained_on_the_tasks
def test_a_novice_through_sticks_is_assisted_within_25_percent_of_the_same_novice_through_attitude_targets(bundle):
    """Task A, novice-2, seed 0, md-sc: the vehicle, the proxy core and the co-pilot in lockstep (~30 s)."""
    attitude = fly_lockstep("novice-2", "A", 0, "attitude", bundle)
    sticks = fly_lockstep("novice-2", "A", 0, "manual", bundle)
    print(f"\nattitude {attitude}\nsticks   {sticks}")
    assert (attitude.inputs_seen, attitude.vehicle_modes) == (("attitude",), ("offboard",))
    assert (sticks.inputs_seen, sticks.vehicle_modes) == (("sticks",), ("stabilized",))
    assert sticks.session_ticks == attitude.session_ticks > 2000
    assert sticks.mean_alpha < 0.7 and attitude.mean_alpha < 0.7  # both assisted
    assert abs(sticks.rmse / attitude.rmse - 1) <= TARGET, (sticks.rmse, attitude.rmse)


@trained_on_the_tasks
def test_an_expert_on_sticks_is_left_alone_and_its_frames_go_out_byte_for_byte(bundle):
    """expert-1 on task C through sticks (seed 1, as tests/test_hand_flying.py flies it over UDP), in
    lockstep: the co-pilot's judgement of the pilot, apart from the wall clock (see that file)."""
    from copilot.testing import assert_byte_identical
    from copilot.testing import fly_lockstep as fly_run

    run = fly_run("expert-1", "C", seed=1, input="manual", bundle=bundle)
    session = run.session
    assert len(session) > 4000 and set(session["input"]) == {"sticks"}
    assert set(session["vehicle_mode"]) == {"stabilized"}
    alone = float((session["alpha"] == 1.0).mean())
    assert alone >= 0.9, run.summary()
    assert_byte_identical(run)  # where alpha was 1, the pilot's own frames reached the vehicle
    print(f"\nalpha 1 in {100 * alone:.1f}% of ticks; {run.summary()}")
