"""md-sc-plan: z from the session's task plan, md-sc outside a session, and the disagreement rule."""

import numpy as np
import pytest

from copilot.conventions import DT, SUBSKILLS
from copilot.skills.bundle import load_bundle
from copilot.skills.decision import DecisionConfig, DecisionCore
from copilot.skills.plan import PlannedSubskill
from sim.tasks import get_task

HOVER_THRUST = np.array([0.0, 0.0, 0.0, 1.5 * 9.81])
TURN = SUBSKILLS.index("turn")


@pytest.fixture(scope="module")
def bundle():
    return load_bundle()


class SaysTurn:
    """A classifier that names ``turn`` with p 0.9 on every tick: it disagrees with a hover's plan."""

    def push(self, x, u):
        p = np.full(len(SUBSKILLS), 0.025)
        p[TURN] = 0.9
        return p


def fly(core, ticks):
    x = np.zeros(12)
    x[:3] = core.sessions.starts["C"]
    return [core.step(k * DT, x, HOVER_THRUST) for k in range(ticks)]


def test_the_plan_is_certain_until_the_classifier_has_disagreed_for_the_override_time():
    turn = SaysTurn().push(None, None)
    strict, overridable = PlannedSubskill(None), PlannedSubskill(1.0)
    hover = np.eye(len(SUBSKILLS))[0]
    assert np.array_equal(strict.probs(0, None), hover)  # before the classifier's first window: the plan
    for tick in range(1, 60):
        assert np.array_equal(strict.probs(0, turn), hover)
        chosen = overridable.probs(0, turn)
        assert np.array_equal(chosen, hover if tick < 50 else turn), tick  # 50 disagreeing ticks: 1 s
    assert np.array_equal(overridable.probs(TURN, turn), np.eye(len(SUBSKILLS))[TURN])  # agreement resets it
    assert np.array_equal(overridable.probs(0, turn), hover)


def test_the_bundle_carries_each_task_s_designed_plan(bundle):
    for task, expert in bundle.expert.items():
        np.testing.assert_array_equal(expert.subskill, get_task(task).subskill)


def test_inside_a_session_z_is_the_plan_at_tick_k_from_the_first_tick(bundle):
    core = DecisionCore(bundle, DecisionConfig(mode="md-sc-plan").on_simulated_clock())
    core.start_session("C", immediate=True)
    decisions = fly(core, 200)  # hover, then the climb from tick 150
    plan = get_task("C").subskill
    assert [d.subskill for d in decisions] == [SUBSKILLS[plan[d.k]] for d in decisions]
    assert {d.subskill for d in decisions} == {"hover", "ascend_descend"}
    assert all(d.confidence == 1.0 for d in decisions)
    assert decisions[20].score is not None  # scored before the classifier's 1 s window fills


def test_outside_a_session_it_is_md_sc(bundle):
    plan, md = (DecisionCore(bundle, DecisionConfig(mode=mode).on_simulated_clock()) for mode in ("md-sc-plan", "md-sc"))
    ours, theirs = fly(plan, 80), fly(md, 80)
    assert [(d.subskill, d.confidence, d.scores) for d in ours] == [(d.subskill, d.confidence, d.scores) for d in theirs]
    assert ours[-1].subskill is not None and ours[-1].k is None
    told = DecisionCore(bundle, DecisionConfig(mode="md-sc-plan").on_simulated_clock(), classifier=SaysTurn())
    told.start_session("C", immediate=True)
    assert fly(told, 5)[-1].subskill == "hover"
    told.stop_session()  # the session over, z is the classifier's again
    assert fly(told, 1)[-1].subskill == "turn"


def test_with_an_override_a_lasting_disagreement_hands_z_to_the_classifier(bundle):
    strict = DecisionCore(bundle, DecisionConfig(mode="md-sc-plan").on_simulated_clock(), classifier=SaysTurn())
    overridable = DecisionCore(bundle, DecisionConfig(mode="md-sc-plan", plan_override_s=1.0).on_simulated_clock(), classifier=SaysTurn())
    for core in (strict, overridable):
        core.start_session("C", immediate=True)
    assert {d.subskill for d in fly(strict, 80)} == {"hover"}
    chosen = [d.subskill for d in fly(overridable, 80)]
    assert chosen == ["hover"] * 49 + ["turn"] * 31
    assert overridable.last.confidence == pytest.approx(0.9)
