"""The testing kit (copilot.testing): its reading of the wire, its assertions, the lockstep's
determinism, the plugin's fixtures and teardown check, and the CI example run as a user runs it:
from a fresh venv with skill-copilot installed from its wheel, under pytest-xdist."""

import asyncio
import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import numpy as np
import pandas as pd
import pandas.testing
import pytest
from mavlink_helpers import sender

from copilot.mavlink.framing import parse_frame
from copilot.mavlink.payload import with_payload
from copilot.testing import FlightFailed, Run, assert_assisted, assert_byte_identical, assert_never_unsafe, fly_profile
from copilot.testing.lockstep import fly_lockstep
from copilot.testing.wire import commands

pytest_plugins = ["pytester"]
ROOT = Path(__file__).resolve().parents[1]
LEVEL = [1.0, 0.0, 0.0, 0.0]


def setpoint(mav, thrust: float, q=LEVEL):
    raw = mav.set_attitude_target_encode(0, 1, 1, 7, q, 0, 0, 0, thrust).pack(mav)
    mav.seq = (mav.seq + 1) % 256
    return parse_frame(raw)


def blended(frame, thrust: float):
    """The co-pilot's re-encoding of ``frame``: the pilot's header, another thrust."""
    other = setpoint(sender(), thrust)
    return parse_frame(with_payload(frame, other.payload))


def decisions(*rows):
    """Decision-record rows (t, alpha, assisting?) as the record has them."""
    return pd.DataFrame({"t": [r[0] for r in rows], "alpha": [r[1] for r in rows],
                         "u_roll": [0.0 if r[2] else None for r in rows], "k": [1] * len(rows),
                         "subskill": ["hover"] * len(rows), "fallback": [None] * len(rows)})


def test_the_tlog_tells_frames_sent_on_from_blended_refused_and_the_copilots_own():
    pilot, copilot = sender(), sender(2, 1, 191)
    kept, assisted, refused = setpoint(pilot, 0.5), setpoint(pilot, 0.5), setpoint(pilot, 0.5, [float("nan")] * 4)
    own = setpoint(copilot, 0.4)
    records = [(0.00, kept), (0.01, assisted), (0.01, blended(assisted, 0.6)), (0.02, refused), (0.03, own)]
    found = [(c.origin, c.changed, c.refused) for c in commands(records)]
    assert found == [("pilot", False, None), ("pilot", True, None), ("re-encoded", False, None),
                     ("pilot", False, "non_finite"), ("copilot", False, None)]


def test_byte_identity_is_judged_where_alpha_was_1_and_a_changed_frame_is_named():
    mav = sender()
    frames = [setpoint(mav, 0.5) for _ in range(3)]
    # decision at t=0: alpha 1; at t=0.02: alpha 0.4 (assisting). Frames at 0.01 (alpha 1) and 0.03 (0.4).
    rows = decisions((0.0, 1.0, True), (0.02, 0.4, True))
    fine = Run(rows, commands([(0.01, frames[0]), (0.03, frames[1]), (0.03, blended(frames[1], 0.7))]))
    assert_byte_identical(fine)  # the blended frame was flown at alpha 0.4
    broken = Run(rows, commands([(0.01, frames[2]), (0.01, blended(frames[2], 0.7))]))
    with pytest.raises(AssertionError, match=r"1 of 1 pilot commands flown at alpha 1 reached the vehicle changed:\n"
                                             rf"  seq {frames[2].seq} \(msg 82\) at 0.010"):
        assert_byte_identical(broken)
    with pytest.raises(AssertionError, match="none of the 1 pilot commands was flown at alpha 1"):
        assert_byte_identical(Run(decisions((0.0, 0.4, True)), commands([(0.01, frames[0])])))


def test_the_assertions_say_which_sub_skill_and_which_frame():
    with pytest.raises(AssertionError, match=r"hover: mean alpha 0.90, not below 0.7: .*hover 0.90"):
        assert_assisted(Run(decisions((0.0, 0.9, True))), "hover")
    with pytest.raises(AssertionError, match="never named 'turn'"):
        assert_assisted(Run(decisions((0.0, 0.2, True))), "turn")
    unsafe = setpoint(sender(2, 1, 191), 0.5, [0.5, 0.0, 0.0, 0.0])  # the co-pilot's own, a quaternion far from unit
    with pytest.raises(AssertionError, match=r"1 of 1 command frames .*\n  copilot frame seq 0 .*quaternion_norm"):
        assert_never_unsafe(Run(decisions((0.0, 1.0, False)), commands([(0.01, unsafe)])))


@pytest.fixture(scope="module")
def bundle():
    from copilot.skills.bundle import load_bundle

    return load_bundle()


def test_the_same_seed_flies_the_same_decision_trace_in_lockstep(bundle, tmp_path):
    """The take-off and the first 3.7 s of the task (the session's clock starts at 12.3 s); then a profile
    of one's own (novice-2's, renamed, in a TOML file) at another seed."""
    from dataclasses import replace

    from sim.profile_files import dump_profiles, get_profile

    first, again = (fly_lockstep("novice-2", "A", seed=3, bundle=bundle, seconds=16) for _ in range(2))
    assert len(first.session) > 150 and first.mean_alpha["hover"] < 0.7, first.summary()
    pandas.testing.assert_frame_equal(first.decisions, again.decisions)  # every column, bit for bit
    assert [c.frame.raw for c in first.commands] == [c.frame.raw for c in again.commands]
    (tmp_path / "mine.toml").write_text(dump_profiles([replace(get_profile("novice-2"), name="my-novice")]))
    other = fly_lockstep("my-novice", "A", seed=4, bundle=bundle, profiles=tmp_path / "mine.toml", seconds=16)
    assert not np.array_equal(first.decisions["h_thrust"], other.decisions["h_thrust"])  # the seed matters


def mavsdk_system_id(url: str) -> int:
    """The system id of the first autopilot MAVSDK finds at ``url``."""
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk

    async def connect():
        config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        async with Mavsdk(config) as mavsdk:
            await mavsdk.add_any_connection(url)
            system = await mavsdk.first_autopilot(timeout_s=10.0)
            return await system.get_system_id()

    return asyncio.run(asyncio.wait_for(connect(), 30))


@pytest.mark.copilot(mode="nsc")
def test_copilot_service_answers_its_api_client_and_mavsdk_on_its_own_ports(copilot_service):
    client, port = copilot_service.client, copilot_service.pilot_port
    assert copilot_service.pymavlink_url == f"udpout:127.0.0.1:{port}" and port != 14540
    assert copilot_service.mavsdk_url == f"udpout://127.0.0.1:{port}"
    assert mavsdk_system_id(copilot_service.mavsdk_url) == 1
    assert client.health()["links"]["pilot0"]["url"] == "udpin:127.0.0.1:0"
    assert client.skills()["mode"] == "nsc"
    assert client.set_mode("md-sc")["mode"] == "md-sc"
    assert client.start_session("B", "ann", start="at_start")["session"]["state"] == "armed"
    assert client.session()["session"]["task"] == "B"


def test_fly_profile_fails_with_the_pilots_reason(copilot_service):
    with pytest.raises(FlightFailed, match=r"novice-2 on task A: FAILED after 0 ticks: timed out after 1 s in (connecting|arming|takeoff)"):
        fly_profile(copilot_service, "novice-2", task="A", timeout=1.0)


def test_the_plugin_fails_a_test_that_leaves_a_process_running(pytester):
    pytester.makepyfile("""
        import subprocess, sys

        def test_leaks(copilot_factory):
            subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])

        def test_cleans_up(copilot_factory):
            subprocess.run([sys.executable, "-c", "pass"], check=True)
    """)
    result = pytester.runpytest_subprocess("-p", "copilot.testing.plugin", "-p", "no:cacheprovider",
                                           "-o", "copilot_grace_s=0.5")
    result.assert_outcomes(passed=2, errors=1)  # test_leaks passes, then errs at teardown
    result.stdout.fnmatch_lines(["*ERROR at teardown of test_leaks*", "*left running: process *time.sleep(60)*"])


@pytest.mark.slow
def test_the_ci_example_passes_under_xdist_with_skill_copilot_installed_from_its_wheel(tmp_path):
    """The example as a user runs it: its own folder, a venv whose skill-copilot is the built wheel. The
    venv sees this interpreter's site-packages (torch and the rest are not installed again) but not
    this source tree, nor this environment's own (editable) skill-copilot."""
    source, wheels, venv, example = (tmp_path / name for name in ("source", "wheels", "venv", "example"))
    junk = shutil.ignore_patterns("__pycache__", "*.egg-info", "build")
    for part in ("copilot", "sim", "trainer"):
        shutil.copytree(ROOT / part, source / part, ignore=junk)
    for part in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / part, source / part)
    shutil.copytree(ROOT / "examples" / "ci", example, ignore=junk)
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}

    def run(*command, cwd=tmp_path, timeout=300):
        done = subprocess.run([str(c) for c in command], cwd=cwd, env=env, capture_output=True, text=True,
                              timeout=timeout)
        assert done.returncode == 0, f"{' '.join(map(str, command[:5]))}:\n{done.stdout[-3000:]}\n{done.stderr[-3000:]}"
        return done.stdout

    run(sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", wheels, source)
    run(sys.executable, "-m", "venv", "--without-pip", venv)
    python = venv / "bin" / "python"
    site = Path(run(python, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])").strip())
    (site / "shared-packages.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    run(python, "-m", "pip", "install", "--no-deps", "--no-index", "--ignore-installed", "-q", *wheels.glob("*.whl"))
    where = run(python, "-c", "import copilot; print(copilot.__file__)", cwd=example).strip()
    assert where.startswith(str(site)) and not where.startswith(str(ROOT)), where
    output = run(python, "-m", "pytest", "-n", "2", "-q", "-p", "no:cacheprovider", cwd=example)
    assert "3 passed" in output, output
