"""Pilot profiles as TOML files: the shipped sets and a user's own, with errors that name the key.

A file holds profiles; a profile gives a :class:`sim.pilots.Handling` per sub-skill. The
``all`` table applies to every sub-skill and a sub-skill's own table overrides it, key by key
(``noise`` channel by channel)::

    group = "uneven"                 # optional: the group of every profile below

    [[profile]]
    name = "uneven-2"                # required, unique
    group = "uneven"                 # optional, overrides the file's (default "custom")
    level = 0                        # optional, proficiency 1..10 for progressive profiles

    [profile.all]                    # every sub-skill; unset keys take Handling's defaults
    noise = { roll = 0.75, pitch = 0.75, yaw_rate = 0.75, thrust = 0.75 }   # x NOISE_UNIT
    tau = 0.3                        # s, noise correlation time
    delay = 0.14                     # s, reaction time
    gain = 1.0                       # share of the expert's correction, (0, 1]
    lag = 0.0                        # s, how late the plan's motion is followed
    yaw_drift = 0.0                  # rad/s, unwanted yaw rate (a hover that turns)
    side_drift = 0.0                 # m/s, unwanted sideways speed, + right (a hover that strafes)
    vertical_drift = 0.0             # m/s, unwanted climb (+) or sink (-) (a strafe that ascends)
    brake = 1.0                      # share of the plan's change of speed followed, [0, 1]

    [profile.ascend_descend]         # hover, turn, strafe, ascend_descend, slow_stop
    noise = { thrust = 8.0 }
    tau = 2.0
    gain = 0.2
    lag = 1.2

The drift keys are faults that look like another sub-skill flown well (:mod:`sim.pilots`).
Anything else (an unknown sub-skill, channel or key, a missing name, a negative or
non-finite value, a ``brake`` outside [0, 1], a duplicate name) is a :class:`ProfileFileError` naming the file, the
profile and the key. :func:`dump_profiles` writes the same format back (``all`` holding
what the sub-skills share), so ``load -> dump -> load`` gives the same profiles.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Iterable, Sequence
from dataclasses import fields, replace
from functools import cache
from pathlib import Path

from copilot.conventions import SUBSKILLS
from sim.pilots import CHANNELS, Handling, PilotProfile

__all__ = [
    "SHIPPED_SETS",
    "ProfileFileError",
    "dump_profiles",
    "get_profile",
    "load_profiles",
    "parse_profiles",
    "profile_sets",
    "shipped_file",
]

SHIPPED_SETS = ("expert", "novice", "progressive", "uneven", "confusable")
"""The profile sets shipped in ``sim/profiles/<set>.toml``: training (expert, novice) and evaluation only
(progressive, uneven, confusable)."""

_FOLDER = Path(__file__).with_name("profiles")
_HANDLING_KEYS = tuple(f.name for f in fields(Handling))
_PROFILE_KEYS = ("name", "group", "level", "all") + SUBSKILLS


class ProfileFileError(ValueError):
    """A profile file that cannot be used; the message names the file, profile and key."""


def shipped_file(name: str) -> Path:
    """The TOML file of a shipped profile set."""
    return _FOLDER / f"{name}.toml"


def _handling(table: dict, base: Handling, where: str) -> Handling:
    if not isinstance(table, dict):
        raise ProfileFileError(f"{where}: expected a table of {', '.join(_HANDLING_KEYS)}")
    unknown = sorted(set(table) - set(_HANDLING_KEYS))
    if unknown:
        raise ProfileFileError(f"{where}: unknown key {unknown[0]!r} (expected {', '.join(_HANDLING_KEYS)})")
    values = {}
    for key, value in table.items():
        if key == "noise":
            if not isinstance(value, dict):
                raise ProfileFileError(f"{where}.noise: expected a table of channels {', '.join(CHANNELS)}")
            bad = sorted(set(value) - set(CHANNELS))
            if bad:
                raise ProfileFileError(f"{where}.noise: unknown channel {bad[0]!r} (expected {', '.join(CHANNELS)})")
            noise = list(base.noise)
            for channel, v in value.items():
                noise[CHANNELS.index(channel)] = _number(v, f"{where}.noise.{channel}")
            values["noise"] = tuple(noise)
        else:
            values[key] = _number(value, f"{where}.{key}")
    handling = replace(base, **values)
    problems = handling.problems()
    if problems:
        raise ProfileFileError(f"{where}.{problems[0]}")
    return handling


def _number(value, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ProfileFileError(f"{where}: expected a finite number, got {value!r}")
    return float(value)


def parse_profiles(document: dict, source: str) -> tuple[PilotProfile, ...]:
    """Profiles from a parsed TOML document; ``source`` names it in errors."""
    unknown = sorted(set(document) - {"group", "profile"})
    if unknown:
        raise ProfileFileError(f"{source}: unknown top-level key {unknown[0]!r} (expected group, [[profile]])")
    entries = document.get("profile")
    if not isinstance(entries, list) or not entries:
        raise ProfileFileError(f"{source}: no [[profile]] tables")
    file_group = document.get("group", "custom")
    profiles, names = [], set()
    for i, entry in enumerate(entries, start=1):
        name = entry.get("name")
        if not isinstance(name, str) or not name:
            raise ProfileFileError(f"{source}: profile #{i}: missing key 'name'")
        where = f"{source}: profile {name!r}"
        if name in names:
            raise ProfileFileError(f"{where}: duplicate name")
        names.add(name)
        unknown = sorted(set(entry) - set(_PROFILE_KEYS))
        if unknown:
            raise ProfileFileError(f"{where}: unknown key {unknown[0]!r} (sub-skills are {', '.join(SUBSKILLS)}; "
                                   f"other keys name, group, level, all)")
        group, level = entry.get("group", file_group), entry.get("level", 0)
        if not isinstance(group, str) or not group:
            raise ProfileFileError(f"{where}: group: expected a name")
        if isinstance(level, bool) or not isinstance(level, int) or level < 0:
            raise ProfileFileError(f"{where}: level: expected an integer >= 0, got {level!r}")
        common = _handling(entry.get("all", {}), Handling(), f"{where}: all")
        handling = tuple(_handling(entry.get(s, {}), common, f"{where}: {s}") for s in SUBSKILLS)
        profiles.append(PilotProfile(name, group, handling, level))
    return tuple(profiles)


def load_profiles(path: str | Path) -> tuple[PilotProfile, ...]:
    """Every profile in a TOML file."""
    path = Path(path)
    try:
        document = tomllib.loads(path.read_text())
    except OSError as error:
        raise ProfileFileError(f"{path}: cannot read: {error.strerror or error}") from None
    except tomllib.TOMLDecodeError as error:
        raise ProfileFileError(f"{path}: not valid TOML: {error}") from None
    return parse_profiles(document, str(path))


def _format(value: float) -> str:
    return repr(round(float(value), 6))


def _table(values: dict) -> list[str]:
    lines = []
    for key, value in values.items():
        if key == "noise":
            lines.append("noise = { " + ", ".join(f"{c} = {_format(v)}" for c, v in value.items()) + " }")
        else:
            lines.append(f"{key} = {_format(value)}")
    return lines


def _put(table: dict, key: str, channel: int | None, value: float) -> None:
    if channel is None:
        table[key] = value
    else:
        table.setdefault("noise", {})[CHANNELS[channel]] = value


def dump_profiles(profiles: Iterable[PilotProfile]) -> str:
    """The profiles as a TOML file (the format :func:`load_profiles` reads)."""
    out = []
    for profile in profiles:
        out += ["[[profile]]", f'name = "{profile.name}"', f'group = "{profile.group}"']
        if profile.level:
            out.append(f"level = {profile.level}")
        shared, own = {}, {s: {} for s in SUBSKILLS}
        columns = [("noise", c) for c in range(len(CHANNELS))] + [(k, None) for k in _HANDLING_KEYS if k != "noise"]
        for key, channel in columns:
            per = [getattr(h, key) if channel is None else h.noise[channel] for h in profile.handling]
            common = max(per, key=per.count)  # the most common value goes to ``all``
            _put(shared, key, channel, common)
            for s, value in zip(SUBSKILLS, per):
                if value != common:
                    _put(own[s], key, channel, value)
        for title, values in (("all", shared), *own.items()):
            if values:
                out += ["", f"[profile.{title}]", *_table(values)]
        out.append("")
    return "\n".join(out)


@cache
def _shipped() -> dict[str, tuple[PilotProfile, ...]]:
    return {name: load_profiles(shipped_file(name)) for name in SHIPPED_SETS}


def profile_sets(extra: Sequence[PilotProfile] = ()) -> dict[str, tuple[PilotProfile, ...]]:
    """Profiles by group: the shipped sets, then ``extra`` (a user's file) by its own groups.

    A profile in ``extra`` replaces a shipped one of the same name.
    """
    replaced = {p.name for p in extra}
    sets = {name: tuple(p for p in profiles if p.name not in replaced) for name, profiles in _shipped().items()}
    for profile in extra:
        sets[profile.group] = sets.get(profile.group, ()) + (profile,)
    return {name: profiles for name, profiles in sets.items() if profiles}


def get_profile(name: str, extra: Sequence[PilotProfile] = ()) -> PilotProfile:
    """The profile called ``name`` (``novice-2``, ``progressive-7``, or one of ``extra``)."""
    for profiles in profile_sets(extra).values():
        for profile in profiles:
            if profile.name == name:
                return profile
    known = ", ".join(f"{ps[0].name}..{ps[-1].name}" if len(ps) > 1 else ps[0].name
                      for ps in profile_sets(extra).values())
    raise ValueError(f"unknown pilot profile {name!r} (known: {known}; `copilot pilots list` shows them)")
