"""Lockstep batches: a batch of decision cores decides, tick by tick, exactly what each core decides alone."""

import dataclasses

import numpy as np
import pytest
from threadpoolctl import threadpool_limits

from copilot.conventions import DT
from copilot.skills.batch import DecisionBatch
from copilot.skills.bundle import load_bundle
from copilot.skills.decision import DecisionConfig, DecisionCore
from sim.dynamics import step
from sim.pilots import Pilots
from sim.profile_files import get_profile
from sim.rollout import start_state
from sim.tasks import get_task

TICKS = 300
# On the simulated clock, as offline: a wall-clock limit on the MPC would make the two flights differ on a busy machine.
CONFIGS = [DecisionConfig(mode=m).on_simulated_clock() for m in ("md-sc", "sd-sc", "md-sc-ref", "md-sc-plan", "fixed:0.5", "nsc")]


@pytest.fixture(scope="module")
def bundle():
    return load_bundle()


def cores(bundle, profiles):
    """One core per (profile, config), sessions on task A started; the last of each profile's is NSC without models."""
    made = []
    for _ in profiles:
        for config in CONFIGS:
            core = DecisionCore(None if config.mode == "nsc" else bundle, config)
            if config.mode != "nsc":
                core.start_session("A", immediate=True)
            made.append(core)
    return made


def assert_same(alone, batched):
    for field in dataclasses.fields(alone):
        a, b = getattr(alone, field.name), getattr(batched, field.name)
        if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
            np.testing.assert_array_equal(a, b, err_msg=field.name)
        else:
            assert a == b or (a != a and b != b), (field.name, a, b)  # NaN scores equal too


def test_a_batch_decides_what_each_core_decides_alone(bundle):
    """Closed loop (the classifier answers from tick 50 and restarts at 75, 150, 225; the MPC runs from tick 0)."""
    task, profiles = get_task("A"), [get_profile("uneven-3"), get_profile("confusable-2")]
    alone, together = cores(bundle, profiles), cores(bundle, profiles)
    batch = DecisionBatch(together)
    rows = [p for p in profiles for _ in CONFIGS]
    pilots = Pilots(rows, task, np.random.default_rng(1))
    x = start_state(task, len(rows))
    with threadpool_limits(1, user_api="blas"):  # as the evaluation runs batches
        fly(batch, alone, pilots, x)
    assert [c.counts for c in alone] == [c.counts for c in together]


def fly(batch, alone, pilots, x):
    for k in range(TICKS):
        u_h = pilots.command(x, k)
        mine = batch.step(k * DT, x, u_h)
        theirs = [core.step(k * DT, x[i], u_h[i]) for i, core in enumerate(alone)]
        for a, b in zip(theirs, mine):
            assert_same(a, b)
        assert any(d.u is not None for d in mine) or k < 50
        x = step(x, np.array([u if d.u is None else d.u for u, d in zip(u_h, mine)]), DT)
    assert {d.subskill for d in mine} - {None}


def test_a_batch_needs_one_bundle(bundle):
    other = load_bundle()
    with pytest.raises(ValueError, match="one bundle"):
        DecisionBatch([DecisionCore(bundle), DecisionCore(other)])
    assert DecisionBatch([DecisionCore(None, DecisionConfig(mode="nsc"))]).classifier is None
