"""What the command modules share: argument types, the error exit, the profile-file option."""

from __future__ import annotations

import argparse
import sys

from copilot.conventions import TASKS

__all__ = ["DATASETS", "TASKS", "count", "fail", "lat_lon_alt", "link", "positive", "profiles_option", "system_id"]

# trainer.datasets.DATASETS, spelled out so `copilot --help` imports neither pyarrow nor numpy;
# tests/test_datasets.py checks that it and sim.tasks.TASK_NAMES agree with ours.
DATASETS = ("expert", "novice", "progressive", "uneven")


def fail(command: str, error) -> int:
    """Say why ``command`` cannot go on, as argparse does, and give its exit status 2."""
    print(f"{command}: error: {error}", file=sys.stderr)
    return 2


def count(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {text}")
    return value


def positive(text: str) -> float:
    value = float(text)
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
    return value


def system_id(text: str) -> int:
    value = int(text)
    if not 1 <= value <= 255:
        raise argparse.ArgumentTypeError(f"must be 1..255, got {text}")
    return value


def lat_lon_alt(text: str) -> tuple[float, float, float]:
    parts = text.split(",")
    if len(parts) != 3:
        raise argparse.ArgumentTypeError(f"expected LAT,LON,ALT, got {text!r}")
    return tuple(float(p) for p in parts)


def link(text: str) -> str:
    from copilot.links import parse_connection_string

    try:
        parse_connection_string(text)
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None
    return text


def profiles_option(parser) -> None:
    parser.add_argument("--profiles", type=_profiles_file, default=None, metavar="FILE",
                        help="a TOML file of your own pilot profiles (schema: README, `copilot pilots show NAME`)")


def _profiles_file(text: str):
    from sim.profile_files import load_profiles

    try:
        return load_profiles(text)
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None
