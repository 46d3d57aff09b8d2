"""Pilot profiles as TOML files: the shipped sets load and round-trip; bad files get an error naming
the file, profile and key, and the CLI prints it without a traceback."""

import subprocess
import sys
import tomllib

import pytest

from sim.profile_files import (
    SHIPPED_SETS,
    ProfileFileError,
    dump_profiles,
    get_profile,
    load_profiles,
    parse_profiles,
    profile_sets,
    shipped_file,
)

GOOD = """
group = "trainee"

[[profile]]
name = "ana"

[profile.all]
noise = { roll = 0.8, pitch = 0.8, yaw_rate = 0.8, thrust = 0.8 }
delay = 0.15

[profile.slow_stop]
noise = { pitch = 4.0 }
lag = 1.0
gain = 0.3
"""


@pytest.mark.parametrize("name", SHIPPED_SETS)
def test_shipped_sets_load_and_round_trip(name):
    profiles = load_profiles(shipped_file(name))
    assert profiles and all(p.group == name for p in profiles)
    again = parse_profiles(tomllib.loads(dump_profiles(profiles)), "dumped")
    assert again == profiles


def test_a_users_file_sets_sub_skills_over_all_key_by_key(tmp_path):
    path = tmp_path / "mine.toml"
    path.write_text(GOOD)
    (ana,) = load_profiles(path)
    assert ana.group == "trainee"
    assert ana.of("hover").noise == (0.8, 0.8, 0.8, 0.8) and ana.of("hover").delay == 0.15
    stop = ana.of("slow_stop")
    assert stop.noise == (0.8, 4.0, 0.8, 0.8) and stop.delay == 0.15 and stop.lag == 1.0 and stop.gain == 0.3
    assert ana.weak_subskills == ("slow_stop",)
    sets = profile_sets((ana,))
    assert sets["trainee"] == (ana,) and len(sets["novice"]) == 6
    assert get_profile("ana", (ana,)) is ana


@pytest.mark.parametrize("text, message", [
    ("[[profile]]\nname = 'x'\n[profile.hovr]\ntau = 1.0\n", "profile 'x': unknown key 'hovr'"),
    ("[[profile]]\nname = 'x'\n[profile.turn]\nnoise = { yaw = 2.0 }\n", "profile 'x': turn.noise: unknown channel 'yaw'"),
    ("[[profile]]\nname = 'x'\n[profile.all]\ndelay = -0.1\n", "profile 'x': all.delay: must be finite and >= 0"),
    ("[[profile]]\nname = 'x'\n[profile.strafe]\ntau = nan\n", "profile 'x': strafe.tau: expected a finite number"),
    ("[[profile]]\nname = 'x'\n[profile.all]\nnoise = { roll = inf }\n", "all.noise.roll: expected a finite number"),
    ("[[profile]]\nname = 'x'\n[profile.all]\ngain = 1.5\n", "profile 'x': all.gain: must be at most 1"),
    ("[[profile]]\nname = 'x'\n[profile.all]\nspeed = 1.0\n", "profile 'x': all: unknown key 'speed'"),
    ("[[profile]]\ngroup = 'g'\n", "profile #1: missing key 'name'"),
    ("[[profile]]\nname = 'x'\n[[profile]]\nname = 'x'\n", "profile 'x': duplicate name"),
    ("[[profile]]\nname = 'x'\nlevel = 'high'\n", "profile 'x': level: expected an integer"),
    ("name = 'x'\n", "unknown top-level key 'name'"),
    ("group = 'g'\n", "no [[profile]] tables"),
    ("[[profile]\nname = 'x'\n", "not valid TOML"),
])
def test_bad_files_name_the_file_profile_and_key(tmp_path, text, message):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ProfileFileError) as caught:
        load_profiles(path)
    assert str(caught.value).startswith(str(path)) and message in str(caught.value)


def test_a_missing_file_is_a_clear_error(tmp_path):
    with pytest.raises(ProfileFileError, match="cannot read"):
        load_profiles(tmp_path / "nowhere.toml")


def test_cli_lists_shows_and_refuses_bad_files_without_a_traceback(tmp_path):
    def copilot(*args):
        return subprocess.run([sys.executable, "-m", "copilot.cli", *args], capture_output=True, text=True, timeout=60)

    listing = copilot("pilots", "list")
    assert listing.returncode == 0 and "uneven-2        weak: ascend_descend, slow_stop" in listing.stdout
    shown = copilot("pilots", "show", "uneven-2")
    assert shown.returncode == 0
    assert parse_profiles(tomllib.loads(shown.stdout), "shown") == (get_profile("uneven-2"),)
    good = tmp_path / "mine.toml"
    good.write_text(GOOD)
    assert "trainee:\n  ana" in copilot("pilots", "list", "--profiles", str(good)).stdout
    bad = tmp_path / "bad.toml"
    bad.write_text("[[profile]]\nname = 'x'\n[profile.turn]\nnoise = { yaw = 2.0 }\n")
    for args in (("pilots", "list"), ("data", "generate", "--out", str(tmp_path)), ("pilot",)):
        result = copilot(*args, "--profiles", str(bad))
        assert result.returncode == 2 and "Traceback" not in result.stderr
        assert f"{bad}: profile 'x': turn.noise: unknown channel 'yaw'" in result.stderr
    unknown = copilot("pilot", "--profile", "nobody")
    assert unknown.returncode == 2 and "unknown pilot profile 'nobody'" in unknown.stderr


def test_pilots_list_keeps_long_names_out_of_the_next_column(tmp_path):
    mine = tmp_path / "mine.toml"
    mine.write_text(GOOD.replace('name = "ana"', 'name = "a-rather-long-trainee-name"\nlevel = 3'))
    result = subprocess.run([sys.executable, "-m", "copilot.cli", "pilots", "list", "--profiles", str(mine)],
                            capture_output=True, text=True, timeout=60)
    lines = [line for line in result.stdout.splitlines() if line.startswith("  ")]
    assert "  a-rather-long-trainee-name  level  3  weak: " in result.stdout
    columns = {line.index("weak:") - (len("level  3  ") if "level" in line else 0) for line in lines}
    assert len(columns) == 1  # every name padded to one width: the columns line up
