"""Synthetic pilots: the tracker, its per-sub-skill noise and delay, the profile sets, and the
pilot flying over MAVLink (in memory against the vehicle, and over real UDP against `copilot sim`)."""

import re
import subprocess
import sys

import numpy as np
import pytest
from ports import free_udp_port
from pymavlink.dialects.v20 import common as mavlink

from sim.dynamics import DT, MultirotorParams, hover_state, step
from sim.pilots import (
    EXPERT_LIKE,
    NOISE_UNIT,
    NOVICE_LIKE,
    PilotProfile,
    Pilots,
    expert_profiles,
    get_profile,
    novice_profiles,
    profile_sets,
    progressive_profiles,
    tracking_command,
    uneven_profiles,
)
from sim.pilot_session import Phase, PilotSession
from sim.tasks import SUBSKILLS, get_task
from sim.vehicle import FlightMode, Vehicle

PARAMS = MultirotorParams()


def _uniform(name, noise, delay):
    return PilotProfile(name, "test", (noise,) * len(SUBSKILLS), (delay,) * len(SUBSKILLS))


def _fly(profiles, task, seed=0):
    """Closed loop of ``Pilots`` on the simulator; per-vehicle position error at each tick (T, N)."""
    x = hover_state(len(profiles), yaw=task.yaw[0])
    x[:, :3] = task.position[0]
    pilots = Pilots(profiles, task, np.random.default_rng(seed))
    error = np.empty((len(task), len(profiles)))
    for k in range(len(task)):
        error[k] = np.linalg.norm(x[:, :3] - task.position[k], axis=1)
        x = step(x, pilots.command(x, k), DT, PARAMS)
    return error


def _rmse_by_subskill(error, task, columns):
    """Mean over ``columns`` of the per-run RMSE within each sub-skill's segments."""
    return {
        s: float(np.sqrt((error[task.subskill == i][:, columns] ** 2).mean(axis=0)).mean())
        for i, s in enumerate(SUBSKILLS) if (task.subskill == i).any()
    }


@pytest.mark.parametrize("name", ["B", "C"])  # A, the simplest, is flown over MAVLink below
def test_nominal_tracker_follows_every_task_closely(name):
    task = get_task(name)
    error = _fly([_uniform("perfect", 0.0, 0.0)], task)
    # The reference's own feed-forward makes a noise-free pilot all but exact.
    assert np.sqrt((error**2).mean()) < 0.02 and error.max() < 0.06


def test_novices_err_clearly_more_than_experts():
    task = get_task("C")
    experts, novices = expert_profiles(), novice_profiles()
    error = _fly(experts + novices, task, seed=3)
    rmse = np.sqrt((error**2).mean(axis=0))
    expert, novice = rmse[: len(experts)], rmse[len(experts):]
    print(f"\ntask C position RMSE, m: experts {np.round(expert, 3)}  novices {np.round(novice, 3)}")
    assert expert.max() < 0.2
    assert novice.min() > 2.0 * expert.max()
    assert novice.mean() > 4.0 * expert.mean()


def _error_increase(weak_profiles, task, repeats=3):
    """Per profile and sub-skill: RMSE above an expert-like baseline flown alongside, m."""
    base = _uniform("base", *EXPERT_LIKE)
    profiles = [p for p in (base, *weak_profiles) for _ in range(repeats)]
    error = _fly(profiles, task, seed=7)
    baseline = _rmse_by_subskill(error, task, slice(0, repeats))
    increase = {}
    for i, profile in enumerate(weak_profiles, start=1):
        mine = _rmse_by_subskill(error, task, slice(i * repeats, (i + 1) * repeats))
        increase[profile.name] = {s: mine[s] - baseline[s] for s in mine}
    return baseline, increase


def _print_table(title, baseline, increase):
    print(f"\n{title}\n{'':<22}" + "".join(f"{s:>15}" for s in baseline))
    print(f"{'expert-like RMSE':<22}" + "".join(f"{v:15.3f}" for v in baseline.values()))
    for name, row in increase.items():
        print(f"{name + ' +':<22}" + "".join(f"{v:15.3f}" for v in row.values()))


def test_a_weak_subskill_raises_the_error_in_its_own_segments_most():
    task = get_task("C")  # holds all five sub-skills
    (expert_noise, expert_delay), (novice_noise, novice_delay) = EXPERT_LIKE, NOVICE_LIKE
    weak = [
        PilotProfile(
            f"weak-{s}", "test",
            tuple(novice_noise if other == s else expert_noise for other in SUBSKILLS),
            tuple(novice_delay if other == s else expert_delay for other in SUBSKILLS),
        )
        for s in SUBSKILLS
    ]
    baseline, increase = _error_increase(weak, task)
    _print_table("task C: position RMSE increase over expert-like, m, per segment sub-skill", baseline, increase)
    for s in SUBSKILLS:
        row = increase[f"weak-{s}"]
        assert max(row, key=row.get) == s, f"weak-{s} raised the error most in another sub-skill: {row}"
        assert row[s] > 0.15


def test_uneven_pilots_err_more_in_their_weak_subskills():
    task = get_task("C")
    profiles = uneven_profiles()
    baseline, increase = _error_increase(profiles, task)
    _print_table("task C: uneven pilots, position RMSE increase over expert-like, m", baseline, increase)
    for profile in profiles:
        weak = [s for s, noise in zip(SUBSKILLS, profile.noise) if noise > EXPERT_LIKE[0]]
        strong = [s for s in SUBSKILLS if s not in weak]
        row = increase[profile.name]
        assert min(row[s] for s in weak) > np.mean([row[s] for s in strong]), profile.name


def test_delay_holds_back_the_decided_command():
    task = get_task("A")
    delay_ticks = 5
    pilots = Pilots([_uniform("slow", 0.0, delay_ticks * DT)] * 2, task, np.random.default_rng(0))
    rng = np.random.default_rng(1)
    states = [hover_state(2, altitude=3.0) + rng.normal(scale=0.3, size=(2, 12)) for _ in range(20)]
    for k, state in enumerate(states):
        u = pilots.command(state, k)
        if k < delay_ticks:
            # Nothing decided yet: the pilot holds level hover.
            assert np.allclose(u, [0.0, 0.0, 0.0, PARAMS.hover_thrust])
        else:
            assert np.allclose(u, tracking_command(states[k - delay_ticks], task, k - delay_ticks))


def test_noise_level_follows_the_current_subskill():
    task = get_task("C")
    strafe = next(s for s in task.segments if s.subskill == "strafe")
    hover = next(s for s in task.segments if s.subskill == "hover")
    noise = tuple(4.0 if s == "strafe" else 1.0 for s in SUBSKILLS)
    n = 4000
    pilots = Pilots([PilotProfile("p", "test", noise, (0.0,) * 5)] * n, task, np.random.default_rng(2))
    state = hover_state(n, altitude=3.0)
    for k, expected in ((hover.start, 1.0), (strafe.start + 10, 4.0)):
        deviation = pilots.command(state, k) - tracking_command(state, task, k)
        assert np.allclose(deviation.std(axis=0), expected * NOISE_UNIT, rtol=0.06)


def test_same_seed_same_pilot_other_seed_other():
    task = get_task("B")
    profiles = list(novice_profiles()[:2])
    state = hover_state(2, altitude=3.0)

    def commands(seed):
        pilots = Pilots(profiles, task, np.random.default_rng(seed))
        return np.array([pilots.command(state, k) for k in range(30)])

    assert np.array_equal(commands(5), commands(5))
    assert not np.allclose(commands(5), commands(6))


def test_commands_stay_inside_the_vehicle_limits():
    pilots = Pilots([_uniform("wild", 200.0, 0.0)] * 50, get_task("A"), np.random.default_rng(0))
    u = np.vstack([pilots.command(hover_state(50, altitude=3.0), k) for k in range(20)])
    assert np.abs(u[:, :2]).max() <= PARAMS.max_tilt and np.abs(u[:, 2]).max() <= PARAMS.max_yaw_rate
    assert u[:, 3].min() >= 0.0 and u[:, 3].max() <= PARAMS.max_thrust


def test_profile_sets_follow_the_paper():
    sets = profile_sets()
    assert {name: len(p) for name, p in sets.items()} == {"expert": 6, "novice": 6, "progressive": 10, "uneven": 3}
    names = [p.name for ps in sets.values() for p in ps]
    assert len(set(names)) == len(names)
    # Pilots differ per sub-skill, and every novice is worse than every expert everywhere.
    assert len({p.noise for p in expert_profiles()}) == 6 and len(set(expert_profiles()[0].delay)) > 1
    assert min(min(p.noise) for p in novice_profiles()) > max(max(p.noise) for p in expert_profiles())
    assert min(min(p.delay) for p in novice_profiles()) > max(max(p.delay) for p in expert_profiles())
    levels = progressive_profiles()
    assert [p.level for p in levels] == list(range(1, 11))
    assert all(a.noise[0] > b.noise[0] and a.delay[0] > b.delay[0] for a, b in zip(levels, levels[1:]))
    # Each uneven pilot is strong somewhere and weak somewhere; every sub-skill is weak for someone.
    weak = [{s for s, v in zip(SUBSKILLS, p.noise) if v > EXPERT_LIKE[0]} for p in uneven_profiles()]
    assert all(0 < len(w) < len(SUBSKILLS) for w in weak) and set().union(*weak) == set(SUBSKILLS)
    assert get_profile("novice-2") is novice_profiles()[1]


def test_bad_profiles_and_states_are_refused():
    with pytest.raises(ValueError, match="unknown pilot profile"):
        get_profile("novice-7")
    with pytest.raises(ValueError, match="5 finite values"):
        PilotProfile("bad", "test", (1.0,) * 4, (0.1,) * 5)
    with pytest.raises(ValueError, match="5 finite values"):
        PilotProfile("bad", "test", (1.0, 1.0, float("nan"), 1.0, 1.0), (0.1,) * 5)
    pilots = Pilots(expert_profiles()[:2], get_task("A"), np.random.default_rng(0))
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
        sim.terminate()
        sim_log = sim.communicate(timeout=10)[1]
    assert pilot.returncode == 0, pilot.stdout + pilot.stderr
    rmse = float(re.search(r"position RMSE ([0-9.]+) m", pilot.stdout).group(1))
    assert rmse < 0.3, pilot.stdout
    for step_seen in ("mode OFFBOARD", "armed", "mode LAND", "disarmed (landed)"):
        assert step_seen in sim_log
