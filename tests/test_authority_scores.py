"""The decision core's pure parts: authority mappings, smoothed scores, the window, sessions, the blend."""

import math

import numpy as np
import pytest

from copilot.conventions import DT, SUBSKILLS
from copilot.skills.authority import PaperAuthority, SmoothAuthority
from copilot.skills.blend import VehicleSpec, blend
from copilot.skills.scores import ScoreConfig, SmoothedScore, SubskillScores
from copilot.skills.session import Sessions
from copilot.skills.window import Window

OFFBOARD = 6 << 16


@pytest.mark.parametrize("score, alpha", [(None, 1.0), (0.0, 0.1), (0.3, 0.1), (0.31, 0.5), (0.7, 0.5), (0.71, 1.0)])
def test_paper_mapping(score, alpha):
    assert PaperAuthority().update(score, 0.0) == alpha


def test_smooth_authority_hysteresis_dwell_and_slew():
    a = SmoothAuthority(hysteresis=0.05, min_dwell_s=1.0, slew_per_s=1.0)
    t = 0.0
    assert a.update(0.2, t) == 1.0  # the level drops at once, alpha only slews
    alphas = []
    for _ in range(100):  # 2 s
        t += DT
        alphas.append(a.update(0.2, t))
    assert max(abs(b - c) for b, c in zip(alphas, alphas[1:])) <= 1.0 * DT + 1e-12
    assert alphas[-1] == pytest.approx(0.1) and a.level == 0
    # Within the band round 0.3 the level holds; past it, and after the dwell, it rises.
    for score in (0.32, 0.34, 0.28, 0.34):
        t += DT
        a.update(score, t)
        assert a.level == 0
    t += DT
    a.update(0.36, t)
    assert a.level == 1
    t += 0.5
    a.update(0.9, t)  # a second change within the dwell waits
    assert a.level == 1
    t += 0.6
    a.update(0.9, t)
    assert a.level == 2


def test_smooth_authority_without_a_score_returns_to_full_authority():
    a = SmoothAuthority(min_dwell_s=0.0, slew_per_s=2.0)
    for i in range(50):
        a.update(0.0, i * DT)
    assert a.alpha == pytest.approx(0.1)
    for i in range(50, 100):
        alpha = a.update(None, i * DT)
    assert alpha == 1.0


def test_smoothing_is_an_ema_with_the_stated_time_constant():
    s = SmoothedScore(tau_s=1.0)
    assert s.update(0.8, DT) == 0.8  # the first tick seeds it
    for _ in range(50):  # 1 s of zeros: e^-1 of the way left
        s.update(0.0, DT)
    assert s.value == pytest.approx(0.8 * math.exp(-1.0))


def one_hot(z, p=0.95):
    probs = np.full(len(SUBSKILLS), (1 - p) / (len(SUBSKILLS) - 1))
    probs[z] = p
    return probs


def test_a_sub_skill_returned_to_resumes_its_own_score():
    scores = SubskillScores(ScoreConfig(confidence="argmax"))
    d = np.array([0.9, 0.1, 0.5, 0.5, 0.5])
    t = 0.0
    for _ in range(100):
        t += DT
        scores.update(one_hot(0), d, DT, t)
    hover = scores.scores[0].value
    for _ in range(100):
        t += DT
        scores.update(one_hot(1), d, DT, t)
    assert scores.scores[0].value == hover and scores.scores[1].value == pytest.approx(0.1)
    t += DT
    z, _ = scores.update(one_hot(0), d, DT, t)
    assert z == 0 and scores.scores[0].value == pytest.approx(0.9)


def test_gate_holds_the_scores_when_the_classifier_is_unsure_or_just_switched():
    gate = SubskillScores(ScoreConfig(confidence="gate", min_confidence=0.6, min_stable_s=0.2))
    plain = SubskillScores(ScoreConfig(confidence="argmax"))
    d = np.full(5, 0.05)  # a mismatched condition: D low everywhere
    for scores in (gate, plain):
        assert scores.update(one_hot(2, p=0.4), d, DT, 0.0) == (2, scores is plain)
    assert gate.values() == [None] * 5 and plain.values()[2] == 0.05
    t = 0.0
    updated = []
    for _ in range(20):  # a confident z: updated once it has held 0.2 s
        t += DT
        updated.append(gate.update(one_hot(3), d, DT, t)[1])
    assert updated.index(True) == 10 and all(updated[10:])


def test_weight_moves_each_score_by_its_probability():
    scores = SubskillScores(ScoreConfig(confidence="weight", tau_s=1.0))
    probs = np.array([0.5, 0.3, 0.2, 0.0, 0.0])
    scores.update(probs, np.full(5, 0.5), DT, 0.0)  # seeds hover only (the argmax)
    assert scores.values() == [0.5, None, None, None, None]
    scores.update(probs, np.full(5, 1.0), DT, DT)
    b = 1 - math.exp(-DT)
    assert scores.values()[0] == pytest.approx(0.5 + 0.5 * b * 0.5)


def test_window_before_and_after_full_oldest_first():
    w = Window(4)
    assert w.view().shape == (0, 16)
    for i in range(3):
        w.push(np.full(12, i), np.full(4, -i))
    assert len(w) == 3 and w.view()[:, 0].tolist() == [0, 1, 2] and w.view()[:, 12].tolist() == [0, -1, -2]
    for i in range(3, 10):
        w.push(np.full(12, i), np.full(4, -i))
    assert len(w) == 4 and w.view()[:, 0].tolist() == [6, 7, 8, 9] and w.view().flags.c_contiguous


def path(ticks=300):
    """A task that holds 1 s at (0, 0, -3), then climbs 1 m/s."""
    p = np.tile([0.0, 0.0, -3.0], (ticks, 1))
    p[50:, 2] -= np.arange(ticks - 50) * DT
    return p


def test_a_session_guides_the_trainee_to_the_start_counts_down_and_starts_at_k_0():
    sessions = Sessions({"C": path()}, rest_ticks=3, countdown_ticks=100)
    x = np.zeros(12)
    assert sessions.tick(0.0, x, True, OFFBOARD) is None  # nothing armed
    sessions.arm("C", "ann")
    assert sessions.tick(0.0, x, False, OFFBOARD) is None and sessions.current.state == "armed"  # disarmed
    assert sessions.tick(0.0, x, True, OFFBOARD) is None and sessions.current.state == "guiding"  # flying: guided
    assert sessions.guiding and sessions.take() == ["co-pilot: task C: fly to the start and hold"]
    x[2], x[5] = -2.5, -1.0  # climbing through the start: not resting there
    assert [sessions.tick(0.0, x, True, OFFBOARD) for _ in range(5)] == [None] * 5
    assert sessions.current.state == "guiding"
    x[5] = 0.0
    assert [sessions.tick(0.0, x, True, OFFBOARD) for _ in range(3)] == [None] * 3  # held there 3 ticks
    assert sessions.current.state == "countdown" and sessions.guiding
    x[2] = -5.0  # drifting off while counting down: the count goes on (the MPC holds the start)
    assert [sessions.tick(0.0, x, True, OFFBOARD) for _ in range(98)] == [None] * 98
    assert sessions.take() == ["co-pilot: task C in 2", "co-pilot: task C in 1"]  # said each second
    assert [sessions.tick(1.0, x, True, OFFBOARD).k for _ in range(3)] == [0, 1, 2]
    assert sessions.take() == ["co-pilot: task C: go"] and sessions.current.started_at == 1.0
    for _ in range(300 - 3):
        sessions.tick(0.0, x, True, OFFBOARD)
    assert sessions.tick(0.0, x, True, OFFBOARD) is None and sessions.current.end_reason == "task complete"
    assert sessions.take()[-1] == "co-pilot: task C ended: task complete"


def test_an_ended_session_stays_ended_on_the_next_flight():
    """After a failsafe (the vehicle left OFFBOARD), the next OFFBOARD flight starts nothing by itself."""
    sessions = Sessions({"C": path()}, rest_ticks=1, countdown_ticks=1)
    sessions.arm("C")
    x = np.zeros(12)
    x[2] = -3.0
    for _ in range(3):
        sessions.tick(0.0, x, True, OFFBOARD)
    assert sessions.current.state == "active"
    assert sessions.tick(0.0, x, True, 3 << 16 | 4 << 24) is None  # HOLD: the offboard failsafe
    assert sessions.current.end_reason == "disarmed or left the piloted modes"
    for _ in range(200):  # flown again, held at the start
        assert sessions.tick(0.0, x, True, OFFBOARD) is None
    assert sessions.current.state == "ended" and not sessions.guiding
    sessions.arm("C")  # a new arm flies again
    assert [sessions.tick(0.0, x, True, OFFBOARD) for _ in range(2)][-1].k == 0


def test_a_guided_session_that_leaves_offboard_waits_again_and_go_starts_it_at_once():
    sessions = Sessions({"C": path()}, rest_ticks=1)
    with pytest.raises(ValueError, match="none armed"):
        sessions.go()
    sessions.arm("C")
    x = np.zeros(12)
    sessions.tick(0.0, x, True, OFFBOARD)
    assert sessions.current.state == "guiding"
    sessions.tick(0.0, x, True, 4 << 16 | 6 << 24)  # LAND before the start
    assert sessions.current.state == "armed" and not sessions.guiding
    sessions.go()  # the instructor's go: k = 0 on the next tick, wherever the vehicle is
    assert sessions.tick(0.0, x, True, OFFBOARD).k == 0
    with pytest.raises(ValueError, match="it is active"):
        sessions.go()
    sessions.arm("C", immediate=True)
    assert sessions.tick(0.0, x, None, None).k == 0  # offline: at once
    with pytest.raises(ValueError, match="unknown task 'Z'"):
        sessions.arm("Z")


def test_a_silent_pilot_ends_an_active_session_and_sends_a_guided_one_back_to_armed():
    sessions = Sessions({"C": path()}, rest_ticks=1)
    x = np.zeros(12)
    sessions.arm("C")
    sessions.tick(0.0, x, True, OFFBOARD)
    assert sessions.silence(5.0, 2.5) is None and sessions.current.state == "armed"
    sessions.arm("C", immediate=True)
    sessions.tick(0.0, x, True, OFFBOARD)
    assert sessions.silence(5.0, 1.9) is None and sessions.current.state == "active"  # not silent long enough
    ended = sessions.silence(5.0, 2.0)
    assert ended is sessions.current and ended.state == "ended" and ended.end_reason == "pilot silent for 2 s"
    assert sessions.silence(6.0, 3.0) is None  # ended once


def test_a_task_is_flown_from_where_the_vehicle_took_off():
    sessions = Sessions({"C": path()}, rest_ticks=1)
    sessions.arm("C")
    x = np.zeros(12)
    x[:2] = [30.0, -4.0]  # landed here after an earlier flight
    sessions.tick(0.0, x, False, None)
    sessions.tick(0.0, x, True, OFFBOARD)  # armed: home is here
    assert sessions.home.tolist() == [30.0, -4.0]
    x[2] = -3.0
    sessions.tick(0.0, x, True, OFFBOARD)
    sessions.tick(0.0, x, True, OFFBOARD)
    assert sessions.current.state == "countdown" and sessions.relative(x)[:3].tolist() == [0.0, 0.0, -3.0]


def test_blend_is_eq_12_inside_the_limits_and_reports_a_clip():
    vehicle = VehicleSpec()
    u_h, u_a = np.array([0.2, -0.1, 0.5, 10.0]), np.array([0.0, 0.1, 0.0, 14.0])
    u, clipped = blend(0.25, u_h, u_a, vehicle)
    np.testing.assert_allclose(u, 0.25 * u_h + 0.75 * u_a)
    assert not clipped
    u, clipped = blend(0.5, np.array([1.5, -1.5, 9.0, 80.0]), u_a, vehicle)
    assert clipped and u[0] == vehicle.max_tilt and u[2] == vehicle.max_yaw_rate and u[3] == vehicle.max_thrust


def test_vehicle_spec_is_the_simulators_vehicle():
    from sim.dynamics import MultirotorParams

    p, v = MultirotorParams(), VehicleSpec()
    assert (v.mass, v.gravity, v.max_thrust, v.max_tilt, v.max_yaw_rate) == pytest.approx(
        (p.mass, p.gravity, p.max_thrust, p.max_tilt, p.max_yaw_rate))


def test_announcements_say_each_change_at_most_every_interval():
    from types import SimpleNamespace

    from copilot.skills.announce import Announcer

    said = Announcer(min_interval_s=2.0)
    d = lambda t, z, alpha: SimpleNamespace(t=t, subskill=z, assistance=1 - alpha)  # noqa: E731
    assert said.update(d(0.0, None, 1.0)) is None  # nothing known yet
    assert said.update(d(0.1, "hover", 1.0)) == "co-pilot: hover, no assistance"
    assert said.update(d(0.2, "turn", 0.5)) is None  # too soon
    assert said.update(d(2.2, "turn", 0.5)) == "co-pilot: turn, assistance 50%"
    assert said.update(d(5.0, "turn", 0.5)) is None  # no change


def test_a_bundles_own_thresholds_replace_the_papers():
    calibrated = PaperAuthority(thresholds=(0.42, 0.46))
    assert [calibrated.update(s, 0.0) for s in (0.40, 0.44, 0.47)] == [0.1, 0.5, 1.0]
    smooth = SmoothAuthority(thresholds=(0.42, 0.46), hysteresis=0.01, min_dwell_s=0.0, slew_per_s=100.0)
    assert smooth.update(0.40, 0.0) == 1.0 and smooth.update(0.40, 1.0) == 0.1
