"""Synthetic pilots: the tracker, its per-sub-skill handling (noise, delay, gain, lag), the profile sets,
where each weakness shows, and the pilot flying over MAVLink (in memory against the vehicle, and over
real UDP against `copilot sim`)."""

import re
import subprocess
import sys

import numpy as np
import pytest
from copilot.testing.ports import free_udp_port
from copilot.testing.processes import stop
from pymavlink.dialects.v20 import common as mavlink

from sim.dynamics import DT, MultirotorParams, hover_state
from sim.pilot_session import Phase, PilotSession
from sim.pilots import CHANNELS, NOISE_UNIT, SUBSKILL_CHANNELS, Handling, PilotProfile, Pilots, tracking_command
from sim.profile_files import get_profile, profile_sets
from sim.rollout import rollout, start_state
from sim.tasks import SUBSKILLS, get_task
from sim.vehicle import FlightMode, Vehicle
from trainer.pilot_report import measure

PARAMS = MultirotorParams()
EXPERT_LIKE, NOVICE_LIKE = get_profile("progressive-10"), get_profile("progressive-1")


def _uniform(name, noise, delay, **handling):
    return PilotProfile(name, "test", (Handling((noise,) * 4, delay=delay, **handling),) * len(SUBSKILLS))


def _weak_in(name, weak):
    """Expert-like everywhere but novice-like in the sub-skills ``weak``."""
    return PilotProfile(name, "test", tuple(
        (NOVICE_LIKE if s in weak else EXPERT_LIKE).of(s) for s in SUBSKILLS))


def _fly(profiles, task, seed=0):
    """Closed loop of ``Pilots`` on the simulator; per-vehicle position error at each tick (T, N)."""
    pilots = Pilots(profiles, task, np.random.default_rng(seed))
    trace = rollout(start_state(task, len(profiles)), lambda k, x: pilots.command(x, k), len(task))
    return np.linalg.norm(trace.states[:, :, :3] - task.position, axis=2).T


@pytest.mark.parametrize("name", ["B", "C"])  # A, the simplest, is flown over MAVLink below
def test_nominal_tracker_follows_every_task_closely(name):
    task = get_task(name)
    error = _fly([_uniform("perfect", 0.0, 0.0)], task)
    # The reference's own feed-forward makes a noise-free pilot all but exact.
    assert np.sqrt((error**2).mean()) < 0.02 and error.max() < 0.06


def test_novices_err_clearly_more_than_experts():
    task = get_task("C")
    experts, novices = profile_sets()["expert"], profile_sets()["novice"]
    error = _fly(experts + novices, task, seed=3)
    rmse = np.sqrt((error**2).mean(axis=0))
    expert, novice = rmse[: len(experts)], rmse[len(experts):]
    print(f"\ntask C position RMSE, m: experts {np.round(expert, 3)}  novices {np.round(novice, 3)}")
    assert expert.max() < 0.15
    assert novice.min() > 5.0 * expert.max()


def _print_signature(title, signature):
    print(f"\n{title}\n{'':<16}" + "".join(f"{s:>15}" for s in SUBSKILLS))
    for i, p in enumerate(signature.profiles):
        print(f"{p.name + ' RMSE':<16}" + "".join(f"{v:15.2f}" for v in signature.rmse[i]))


def test_a_weak_subskill_raises_the_error_in_its_own_segments_most():
    profiles = [EXPERT_LIKE] + [_weak_in(f"weak-{s}", {s}) for s in SUBSKILLS]
    signature = measure(profiles, tasks=("C",), repeats=3, seed=7)  # C holds all five sub-skills
    _print_signature("task C: position RMSE, m, per segment sub-skill", signature)
    increase = signature.rmse[1:] - signature.rmse[0]
    for i, s in enumerate(SUBSKILLS):
        # The error a weak segment leaves carries into the next one for a second or two (a hover's
        # drift into the turn that follows it), so the own sub-skill must be among the top two.
        assert i in np.argsort(increase[i])[-2:], f"weak-{s} raised other sub-skills' error more: {increase[i]}"
        assert increase[i, i] > 0.5


def test_uneven_pilots_are_noisiest_and_err_most_in_their_weak_subskills_channels():
    uneven = profile_sets()["uneven"]
    signature = measure((EXPERT_LIKE, *uneven), repeats=2, seed=5)
    _print_signature("uneven pilots: position RMSE, m", signature)
    relative = signature.relative_noise(0)
    for row, profile in enumerate(uneven, start=1):
        weak = profile.weak_subskills
        strong = [SUBSKILLS.index(s) for s in SUBSKILLS if s not in weak]
        for s in weak:
            own = [CHANNELS.index(c) for c in SUBSKILL_CHANNELS[s]]
            noisiest = relative[row, SUBSKILLS.index(s), own].max()
            assert noisiest > relative[row][np.ix_(strong, own)].max(), (profile.name, s)
        rmse = signature.rmse[row]
        assert min(rmse[SUBSKILLS.index(s)] for s in weak) > rmse[strong].mean(), profile.name


def test_delay_holds_back_the_decided_command():
    task = get_task("A")
    delay_ticks = 5
    pilots = Pilots([_uniform("slow", 0.0, delay_ticks * DT)] * 2, task, np.random.default_rng(0))
    rng = np.random.default_rng(1)
    states = [hover_state(2, altitude=10.0) + rng.normal(scale=0.3, size=(2, 12)) for _ in range(20)]
    for k, state in enumerate(states):
        u = pilots.command(state, k)
        if k < delay_ticks:
            # Nothing decided yet: the pilot holds level hover.
            assert np.allclose(u, [0.0, 0.0, 0.0, PARAMS.hover_thrust])
        else:
            assert np.allclose(u, tracking_command(states[k - delay_ticks], task, k - delay_ticks))


def test_gain_softens_the_correction_and_lag_delays_the_plan():
    task = get_task("C")
    k = next(s for s in task.segments if s.subskill == "slow_stop").start + 20
    state = hover_state(1, altitude=10.0)
    state[0, :3] = task.position[k] + [1.0, 0.0, 0.0]  # 1 m past the reference, at rest
    full, soft = tracking_command(state, task, k), tracking_command(state, task, k, gain=np.array([0.25]))
    assert abs(soft[0, 1]) < abs(full[0, 1])  # a softer pitch back towards the reference
    late = tracking_command(state, task, k, lag=np.array([25]))
    np.testing.assert_allclose(late, tracking_command(state, task, k, lag=25))
    assert not np.allclose(late, full)
    # Near the ground the correction is the expert's whatever the handling.
    low = hover_state(1, altitude=2.0)
    np.testing.assert_allclose(tracking_command(low, task, k, gain=np.array([0.1])), tracking_command(low, task, k))


def test_noise_level_follows_the_current_subskill_and_channel():
    task = get_task("C")
    strafe = next(s for s in task.segments if s.subskill == "strafe")
    hover = next(s for s in task.segments if s.subskill == "hover")
    loud = Handling((4.0, 3.0, 1.0, 2.0), tau=0.3, delay=0.0)
    calm = Handling((1.0, 1.0, 1.0, 1.0), tau=0.3, delay=0.0)
    n = 4000
    profile = PilotProfile("p", "test", tuple(loud if s == "strafe" else calm for s in SUBSKILLS))
    pilots = Pilots([profile] * n, task, np.random.default_rng(2))
    state = hover_state(n, altitude=10.0)
    for k, handling in ((hover.start, calm), (strafe.start + 10, loud)):
        deviation = pilots.command(state, k) - tracking_command(state, task, k)
        assert np.allclose(deviation.std(axis=0), np.array(handling.noise) * NOISE_UNIT, rtol=0.06)


def test_same_seed_same_pilot_other_seed_other():
    task = get_task("B")
    profiles = list(profile_sets()["novice"][:2])
    state = hover_state(2, altitude=10.0)

    def commands(seed):
        pilots = Pilots(profiles, task, np.random.default_rng(seed))
        return np.array([pilots.command(state, k) for k in range(30)])

    assert np.array_equal(commands(5), commands(5))
    assert not np.allclose(commands(5), commands(6))


def test_commands_stay_inside_the_vehicle_limits():
    pilots = Pilots([_uniform("wild", 200.0, 0.0)] * 50, get_task("A"), np.random.default_rng(0))
    u = np.vstack([pilots.command(hover_state(50, altitude=10.0), k) for k in range(20)])
    assert np.abs(u[:, :2]).max() <= PARAMS.max_tilt and np.abs(u[:, 2]).max() <= PARAMS.max_yaw_rate
    assert u[:, 3].min() >= 0.0 and u[:, 3].max() <= PARAMS.max_thrust


def test_profile_sets_follow_the_paper():
    sets = profile_sets()
    assert {name: len(p) for name, p in sets.items()} == {"expert": 6, "novice": 6, "progressive": 10, "uneven": 3,
                                                          "confusable": 5}
    names = [p.name for ps in sets.values() for p in ps]
    assert len(set(names)) == len(names)
    # Pilots differ per sub-skill; experts are weak nowhere, novices everywhere.
    assert len({p.handling for p in sets["expert"]}) == 6 and len({h.delay for h in sets["expert"][0].handling}) > 1
    assert all(p.weak_subskills == () for p in sets["expert"])
    assert all(p.weak_subskills == SUBSKILLS for p in sets["novice"])
    levels = sets["progressive"]
    assert [p.level for p in levels] == list(range(1, 11))
    for s in SUBSKILLS:
        noise = [max(p.of(s).noise) for p in levels]
        assert all(a > b for a, b in zip(noise, noise[1:])), s
    # Each uneven pilot is strong somewhere and weak somewhere; every sub-skill is weak for someone.
    weak = [set(p.weak_subskills) for p in sets["uneven"]]
    assert all(0 < len(w) < len(SUBSKILLS) for w in weak) and set().union(*weak) == set(SUBSKILLS)
    assert get_profile("uneven-2").weak_subskills == ("ascend_descend", "slow_stop")  # paper Fig. 4, pilot 2
    assert get_profile("novice-2") is sets["novice"][1]
    # Each confusable pilot is weak in one or two sub-skills, by a drift fault alone.
    assert all(1 <= len(p.weak_subskills) <= 2 for p in sets["confusable"])
    assert all(not h.is_weak(s) for p in sets["confusable"] for s, h in zip(SUBSKILLS, p.handling)
               if s not in p.weak_subskills)


def _segments(task, subskill):
    return [seg for seg in task.segments if seg.subskill == subskill]


def test_drift_faults_are_another_subskills_motion_flown_steadily():
    """A hover that yaws turns at the drift rate, one that slides moves sideways at the drift speed, a strafe
    that climbs rises, a slow stop without braking carries on: each tracked as steadily as an expert."""
    task = get_task("C")
    faults = {"yaw": Handling(yaw_drift=0.3), "side": Handling(side_drift=0.6),
              "climb": Handling(vertical_drift=0.5), "coast": Handling(brake=0.0)}
    where = {"yaw": "hover", "side": "hover", "climb": "strafe", "coast": "slow_stop"}
    profiles = [PilotProfile(name, "test", tuple(h if s == where[name] else Handling() for s in SUBSKILLS))
                for name, h in faults.items()]
    expert = PilotProfile("expert-like", "test", (Handling(),) * len(SUBSKILLS))
    pilots = Pilots([*profiles, expert], task, np.random.default_rng(0))
    trace = rollout(start_state(task, len(profiles) + 1), lambda k, x: pilots.command(x, k), len(task))
    x = trace.states
    hover = max(_segments(task, "hover"), key=lambda seg: seg.stop - seg.start)
    mid = slice(hover.start + 50, hover.stop - 5)  # past the first second, when the drift has built up
    yaw_rate = np.diff(np.unwrap(x[0, mid, 8])) / DT
    assert abs(np.median(yaw_rate) - 0.3) < 0.03
    heading = x[1, mid, 8]
    right = np.column_stack([-np.sin(heading), np.cos(heading)])
    assert abs(np.median(np.sum(x[1, mid, 3:5] * right, axis=1)) - 0.6) < 0.06
    strafe = _segments(task, "strafe")[0]
    climbed = -(x[2, strafe.stop - 1, 2] - x[2, strafe.start, 2]) + (task.position[strafe.stop - 1, 2]
                                                                       - task.position[strafe.start, 2])
    assert abs(climbed - 0.5 * strafe.duration) < 0.4
    stop = _segments(task, "slow_stop")[0]
    entry = np.linalg.norm(task.velocity[stop.start, :2])
    assert np.linalg.norm(x[3, stop.stop - 10, 3:5]) > 0.8 * entry > 1.0  # still at speed where it should stop
    # Steady: the faulty pilots' stick moves no more than the expert's, and they are weak where they drift.
    sticks = np.abs(np.diff(trace.controls[:, :, :3], axis=1)).mean(axis=(1, 2))
    assert (sticks[:-1] < 1.5 * sticks[-1]).all()
    assert [p.weak_subskills for p in profiles] == [("hover",), ("hover",), ("strafe",), ("slow_stop",)]
    # Without a drift the plan is the task's own, exactly.
    np.testing.assert_array_equal(pilots.course.position[-1], task.position)


def test_bad_profiles_and_states_are_refused():
    with pytest.raises(ValueError, match="unknown pilot profile"):
        get_profile("novice-7")
    with pytest.raises(ValueError, match="a handling for each of 5"):
        PilotProfile("bad", "test", (Handling(),) * 4)
    with pytest.raises(ValueError, match=r"turn\.noise\.yaw_rate: must be finite"):
        PilotProfile("bad", "test", tuple(Handling((1, 1, float("nan"), 1)) if s == "turn" else Handling()
                                          for s in SUBSKILLS))
    for handling, message in ((Handling(brake=1.5), r"hover\.brake: must be between 0 and 1"),
                              (Handling(side_drift=float("inf")), r"hover\.side_drift: must be finite")):
        with pytest.raises(ValueError, match=message):
            PilotProfile("bad", "test", (handling,) + (Handling(),) * 4)
    pilots = Pilots(profile_sets()["expert"][:2], get_task("A"), np.random.default_rng(0))
    with pytest.raises(ValueError, match="expected states"):
        pilots.command(hover_state(3), 0)


# ---------------------------------------------------------------- the pilot over MAVLink


def _transfer(session, vehicle, until: float, mute=lambda now: False):
    """Wire a PilotSession to an in-memory Vehicle, one 50 Hz tick per round, for ``until`` s.

    ``mute(now)`` true drops the pilot's messages (a dead uplink).
    """
    gcs = mavlink.MAVLink(None, 255, mavlink.MAV_COMP_ID_MISSIONPLANNER)
    parser = mavlink.MAVLink(None)
    now = 0.0
    while session.phase not in (Phase.DONE, Phase.FAILED) and now < until:
        vehicle.advance(now)
        for frame in vehicle.frames_to_send():
            for msg in parser.parse_buffer(frame) or ():
                session.receive(msg, now)
        for msg in session.poll(now):
            if not mute(now):
                vehicle.receive(msg.pack(gcs), now)
        now = round(now + DT, 9)
    return now


def test_session_flies_a_task_over_mavlink_like_the_batch_pilot():
    task = get_task("A")
    profile = get_profile("expert-1")
    vehicle = Vehicle()
    session = PilotSession(profile, task, seed=1)
    _transfer(session, vehicle, until=120.0)
    report = session.report
    print("\n" + report.summary())
    assert session.phase is Phase.DONE, report.error
    assert report.ticks == len(task) and report.skipped == 0
    assert not vehicle.armed and vehicle.landed
    # The same pilot flown straight on the dynamics errs alike: MAVLink changed nothing.
    batch = np.sqrt((_fly([profile] * 3, task, seed=1) ** 2).mean(axis=0))
    assert report.rmse < 0.2 and 0.6 * batch.min() < report.rmse < 1.6 * batch.max()
    assert set(report.rmse_by_subskill()) == {"hover", "strafe"}


def test_session_gives_up_when_the_vehicle_fails_over_out_of_offboard():
    vehicle = Vehicle()
    session = PilotSession(get_profile("novice-1"), get_task("C"))
    # The uplink dies 4 s into the flight: the vehicle's offboard failsafe puts it in HOLD.
    _transfer(session, vehicle, until=60.0, mute=lambda now: now > 4.0)
    assert session.phase is Phase.FAILED and "left OFFBOARD" in session.report.error
    assert vehicle.mode is FlightMode.HOLD


def test_session_ignores_other_systems_and_fails_cleanly_without_its_vehicle():
    session = PilotSession(get_profile("expert-2"), get_task("B"), target_system=7)
    _transfer(session, Vehicle(system_id=1), until=20.0)
    assert session.phase is Phase.FAILED and "no vehicle" in session.report.error
    assert session.target == (7, 0)  # never adopted system 1


def test_copilot_pilot_flies_the_simulator_over_real_udp():
    port = free_udp_port()
    sim = subprocess.Popen(
        [sys.executable, "-m", "copilot.cli", "sim", "--link", f"udpin:127.0.0.1:{port}", "--lockstep", "--speed", "10"],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
    )
    try:
        pilot = subprocess.run(
            [sys.executable, "-m", "copilot.cli", "pilot", "--profile", "expert-3", "--task", "A",
             "--connect", f"udpout:127.0.0.1:{port}", "--timeout", "90"],
            capture_output=True, text=True, timeout=120,
        )
    finally:
        sim_log = stop(sim)[1]
    assert pilot.returncode == 0, pilot.stdout + pilot.stderr
    rmse = float(re.search(r"position RMSE ([0-9.]+) m", pilot.stdout).group(1))
    assert rmse < 0.3, pilot.stdout
    for step_seen in ("mode OFFBOARD", "armed", "mode LAND", "disarmed (landed)"):
        assert step_seen in sim_log


def test_the_pilot_logs_what_the_co_pilot_says_and_still_follows_only_the_autopilot(caplog):
    import logging

    from pymavlink.dialects.v20 import common

    from sim.pilot_session import PilotSession
    from sim.profile_files import get_profile
    from sim.tasks import get_task

    def received(sysid, compid, msg):
        return common.MAVLink(None).parse_char(msg.pack(common.MAVLink(None, sysid, compid)))

    session = PilotSession(get_profile("expert-1"), get_task("C"))
    onboard = common.MAV_TYPE_ONBOARD_CONTROLLER, common.MAV_AUTOPILOT_INVALID
    session.receive(received(1, 191, common.MAVLink_heartbeat_message(*onboard, 0, 0, 4, 3)), 0.0)
    assert session.target is None  # the co-pilot's heartbeat is no vehicle
    session.receive(received(1, 1, common.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3)), 0.0)
    with caplog.at_level(logging.INFO, logger="sim.pilot_session"):
        session.receive(received(1, 191, common.MAVLink_statustext_message(6, b"co-pilot: turn, assistance 50%")), 0.1)
    assert session.target == (1, 1) and "component 191: co-pilot: turn, assistance 50%" in caplog.text
