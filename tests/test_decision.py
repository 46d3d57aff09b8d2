"""The decision core on the shipped bundle, driven directly: modes, warm-up, fallbacks, limits, the seam."""

import dataclasses

import numpy as np
import pytest
from bundles import trained_on_the_tasks
from mavlink_helpers import drain, sender

from copilot.conventions import DT, SUBSKILLS
from copilot.mavlink.core import ProxyCore
from copilot.rotations import quaternion_from_euler
from copilot.skills.assist import CopilotAssist
from copilot.skills.blend import VehicleSpec
from copilot.skills.bundle import BundleError, load_bundle
from copilot.skills.decision import UNBOUNDED_S, DecisionConfig, DecisionCore, parse_mode
from copilot.service import CopilotOptions, build_core

VEHICLE = VehicleSpec()
ARGMAX = dataclasses.replace(DecisionConfig().scores, confidence="argmax")  # scores whatever the confidence
HOVER = np.array([0.0, 0.0, 0.0, VEHICLE.mass * VEHICLE.gravity])


@pytest.fixture(scope="module")
def bundle():
    return load_bundle()


def start_state(core, task="C"):
    x = np.zeros(12)
    x[:3] = core.sessions.starts[task]
    return x


def run(core, ticks, x=None, u_h=HOVER, **step):
    x = start_state(core) if x is None else x
    return [core.step(i * DT, x, u_h, **step) for i in range(ticks)]


class Injected:
    """A real MPC whose results are rewritten: a solver failure or a NaN command."""

    def __init__(self, mpc, **change):
        self.mpc, self.change = mpc, change

    def solve(self, x, k):
        return dataclasses.replace(self.mpc.solve(x, k), **self.change)

    def reset(self):
        self.mpc.reset()


def test_modes_parse_and_bad_ones_say_what_is_allowed():
    assert parse_mode("fixed:0.50") == "fixed:0.5" and parse_mode("md-sc-ref") == "md-sc-ref"
    for bad in ("fixed:1.5", "fixed:x", "mdsc"):
        with pytest.raises(ValueError, match="choose one of nsc, sd-sc, md-sc"):
            parse_mode(bad)


def test_before_the_window_fills_there_is_no_sub_skill_and_no_assistance(bundle):
    core = DecisionCore(bundle, DecisionConfig(mode="md-sc", scores=ARGMAX).on_simulated_clock())
    core.start_session("C", immediate=True)
    decisions = run(core, 60)
    assert all(d.subskill is None and d.alpha == 1.0 and d.u is None for d in decisions[:49])
    assert decisions[49].subskill in SUBSKILLS and decisions[49].score is not None
    assert all(0.0 <= s <= 1.0 for s in decisions[-1].scores if s is not None)


def test_without_a_session_it_scores_but_never_assists(bundle):
    core = DecisionCore(bundle, DecisionConfig(mode="fixed:0.1", scores=ARGMAX).on_simulated_clock())
    decisions = run(core, 80)
    assert all(d.alpha == 1.0 and d.u is None and d.k is None for d in decisions)
    assert decisions[-1].subskill is not None and decisions[-1].score is not None


@pytest.mark.parametrize("mode, discriminator, memory, scored_from", [
    ("sd-sc", None, None, 0),  # unconditioned + global: no window needed
    ("md-sc", None, None, 49),
    ("md-sc", "unconditioned", "subskill", 49),  # ablation: SD's score, kept per sub-skill
    ("md-sc", "conditional", "global", 49),  # ablation: MD's score under z, one memory
])
def test_the_score_path_is_a_discriminator_and_a_memory(bundle, mode, discriminator, memory, scored_from):
    config = DecisionConfig(mode=mode, discriminator=discriminator, memory=memory, scores=ARGMAX).on_simulated_clock()
    core = DecisionCore(bundle, config)
    decisions = run(core, 60)
    first = next(i for i, d in enumerate(decisions) if d.score is not None)
    assert first == scored_from
    is_global = core.score_path()[1] == "global"
    assert all(s is None for s in decisions[-1].scores) == is_global
    if discriminator == "unconditioned":  # one D value, stored under whichever sub-skill z was
        assert sum(s is not None for s in decisions[-1].scores) >= 1


def test_the_reference_aware_path_needs_a_session_and_has_its_own_memory(bundle):
    core = DecisionCore(bundle, DecisionConfig(mode="md-sc-ref", scores=ARGMAX).on_simulated_clock())
    assert core.score_path() == ("conditional", "subskill")  # outside a session: the paper's D
    run(core, 60)
    outside = core.last.scores
    core.start_session("C", immediate=True)
    decisions = run(core, 60)
    assert core.score_path(core.sessions.current) == ("reference", "subskill")
    assert decisions[-1].k == 59 and decisions[-1].score is not None and decisions[-1].scores != outside
    with pytest.raises(ValueError, match="discriminator must be one of"):
        DecisionConfig(discriminator="lstm")


def test_fixed_alpha_blends_eq_12_with_the_mpc(bundle):
    core = DecisionCore(bundle, DecisionConfig(mode="fixed:0.25").on_simulated_clock())
    core.start_session("C", immediate=True)
    u_h = np.array([0.1, -0.05, 0.2, 16.0])
    d = run(core, 3, u_h=u_h)[-1]
    assert d.k == 2 and d.mpc_status == "solved" and d.fallback is None
    np.testing.assert_allclose(d.u, 0.25 * u_h + 0.75 * d.u_a)


@pytest.mark.parametrize("change, reason", [({"ok": False, "status": "time limit reached"}, "mpc_failed"),
                                             ({"command": np.array([0.0, np.nan, 0.0, 14.7])}, "non_finite_assist")])
def test_a_failed_or_non_finite_assist_leaves_the_pilot_command_and_is_counted(bundle, change, reason):
    core = DecisionCore(bundle, DecisionConfig(mode="fixed:0.1").on_simulated_clock())
    core.mpcs = {task: Injected(mpc, **change) for task, mpc in core.mpcs.items()}
    core.start_session("C", immediate=True)
    decisions = run(core, 5)
    assert all(d.u is None and d.fallback.startswith(reason) for d in decisions)
    assert core.counts[reason] == 5
    assert core.blend_latest(HOVER, 0.0) == (None, None)  # the pilot's frames pass too


def test_stale_or_missing_telemetry_means_pass_through_and_is_counted(bundle):
    core = DecisionCore(bundle, DecisionConfig(mode="fixed:0.1").on_simulated_clock())
    core.start_session("C", immediate=True)
    assert core.step(0.0, None, HOVER).fallback == "no_telemetry"
    stale = run(core, 3, x_age=0.3)
    assert all(d.u is None and d.fallback == "stale_telemetry" for d in stale)
    assert run(core, 1, x_age=0.05)[0].u is not None
    assert core.blend_latest(HOVER, 0.3) == (None, "stale_telemetry")
    assert core.counts["stale_telemetry"] == 4 and core.counts["no_telemetry"] == 1


def test_the_blend_stays_inside_the_vehicle_limits(bundle):
    core = DecisionCore(bundle, DecisionConfig(mode="fixed:0.9").on_simulated_clock())
    core.start_session("C", immediate=True)
    wild = np.array([1.2, -1.2, 8.0, 60.0])  # beyond tilt, yaw-rate and thrust limits
    d = run(core, 2, u_h=wild)[-1]
    lim = np.array([VEHICLE.max_tilt, VEHICLE.max_tilt, VEHICLE.max_yaw_rate])
    assert d.clipped and np.all(np.abs(d.u[:3]) <= lim) and 0.0 <= d.u[3] <= VEHICLE.max_thrust
    u, _ = core.blend_latest(wild, 0.0)
    assert np.all(np.abs(u[:3]) <= lim) and u[3] <= VEHICLE.max_thrust and core.counts["clipped"] == 3


def test_modes_switch_at_run_time_and_nsc_needs_no_bundle(bundle):
    core = DecisionCore(bundle)
    assert core.set_mode("fixed:0.3") == "fixed:0.3"
    with pytest.raises(ValueError):
        core.set_mode("autopilot")
    bare = DecisionCore(None, DecisionConfig(mode="nsc"))
    assert bare.step(0.0, np.zeros(12), HOVER).u is None
    with pytest.raises(ValueError, match="no model bundle"):
        bare.set_mode("md-sc")
    with pytest.raises(ValueError, match="needs a model bundle"):
        DecisionCore(None, DecisionConfig(mode="md-sc"))


def test_a_missing_bundle_is_a_clear_error_at_start_up_except_in_nsc(tmp_path):
    with pytest.raises(BundleError, match="manifest"):
        build_core(CopilotOptions(bundle=tmp_path / "nowhere"), VEHICLE)
    core = build_core(CopilotOptions(mode="nsc", bundle=tmp_path / "nowhere"), VEHICLE)
    assert core.bundle is None and core.mode == "nsc"


def attitude_frame(mav, thrust=0.55):
    return mav.set_attitude_target_encode(0, 1, 1, 0, quaternion_from_euler(0.05, 0, 0), 0, 0, 0.1, thrust).pack(mav)


def test_through_the_proxy_core_alpha_one_sends_the_pilot_bytes_and_a_blend_re_encodes(bundle):
    """The seam: the timer tick steps the core, each pilot frame gets the last alpha and u_a."""
    core = DecisionCore(bundle, DecisionConfig(mode="nsc").on_simulated_clock())
    assist = CopilotAssist(core, budget_s=UNBOUNDED_S)  # a simulated clock: no step is late
    proxy = ProxyCore(["pilot"], "vehicle", max_thrust=VEHICLE.max_thrust)
    vehicle, pilot = sender(2, 1, 1), sender()
    x = start_state(core)
    telemetry = vehicle.local_position_ned_encode(0, *x[:3], 0, 0, 0).pack(vehicle) + \
        vehicle.attitude_encode(0, 0, 0, 0, 0, 0, 0).pack(vehicle) + \
        vehicle.heartbeat_encode(2, 12, 129, 6 << 16, 4).pack(vehicle)  # armed, OFFBOARD
    sent = []

    def exchange(now, frame):
        sent.extend(drain(proxy.receive("vehicle", telemetry, now) + proxy.receive("pilot", frame, now), now, assist,
                          proxy))
        sent.extend(drain(proxy.timer(now), now, assist, proxy))

    commands = []
    for i in range(60):
        commands.append(attitude_frame(pilot))
        exchange(i * DT, commands[-1])
    assert sent == commands and core.counts["ticks"] == 60  # alpha 1: the very bytes, one step a tick
    core.set_mode("fixed:0.5")
    core.start_session("C", immediate=True)
    sent.clear()
    commands.clear()
    for i in range(60, 70):
        commands.append(attitude_frame(pilot))
        exchange(i * DT, commands[-1])
    assert core.last.alpha == 0.5 and core.last.k == 9
    # The first frame met the last nsc step; each later one is re-encoded; none was inserted.
    assert len(sent) == 10 and sent[0] == commands[0] and all(a != b for a, b in zip(sent[1:], commands[1:]))
    assert not proxy.fallback_counts


def fly(bundle, mode: str, profile: str, ticks: int = 1000, seed: int = 3):
    """A synthetic pilot on task C in closed loop with the real simulator, through the decision core."""
    from sim.pilots import Pilots
    from sim.profile_files import get_profile
    from sim.rollout import rollout, start_state
    from sim.tasks import get_task

    task = get_task("C")
    core = DecisionCore(bundle, DecisionConfig(mode=mode).on_simulated_clock())  # a simulated clock
    core.start_session("C", immediate=True)
    pilots = Pilots([get_profile(profile)], task, np.random.default_rng(seed))

    def copilot(k, x):
        u_h = pilots.command(x, k)
        d = core.step(k * DT, x[0], u_h[0])
        return u_h if d.u is None else d.u[None]

    trace = rollout(start_state(task), copilot, ticks)
    return float(np.sqrt(np.mean(np.sum((trace.states[0, :, :3] - task.position[:ticks]) ** 2, axis=1)))), core


@trained_on_the_tasks
def test_assistance_lowers_a_novices_tracking_error_in_closed_loop(bundle):
    alone, _ = fly(bundle, "nsc", "novice-2")
    assisted, core = fly(bundle, "fixed:0.1", "novice-2")
    assert assisted < 0.5 * alone, (assisted, alone)
    assert core.counts["mpc_failed"] == 0  # on the simulated clock no solve runs out of time


def test_the_shipped_bundle_matches_the_tasks(bundle):
    """The co-pilot's sessions and MPC use the bundle's expert paths: they must be the tasks' (same start, length)."""
    from sim.tasks import get_task

    for name, expert in bundle.expert.items():
        task = get_task(name)
        assert len(expert.mean) == len(task), name
        np.testing.assert_allclose(expert.mean[0], task.position[0], atol=0.5, err_msg=f"task {name}'s start")


def test_the_authority_mapping_takes_the_bundles_thresholds(bundle):
    calibrated = dataclasses.replace(bundle, manifest={**bundle.manifest, "score_thresholds": [0.2, 0.25]})
    core = DecisionCore(calibrated, DecisionConfig(mode="md-sc").on_simulated_clock())
    assert core.authority.thresholds == (0.2, 0.25) and core.authority.update(0.3, 0.0) == 1.0
