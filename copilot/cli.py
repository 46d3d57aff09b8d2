"""`copilot` command line: one entry point, one subcommand per job.

Each subcommand is a ``_cmd_<name>(sub)`` function that adds its parser and sets
``func``; heavy modules (torch, the simulator, the proxy) are imported inside the
handler so ``copilot --help`` stays instant.
"""

from __future__ import annotations

import argparse
import logging
import sys

COMMANDS: list = []


def command(register):
    """Add a subcommand registration function to the CLI."""
    COMMANDS.append(register)
    return register


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="copilot",
        description="skill-copilot: a MAVLink co-pilot that trains drone pilots.",
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for register in COMMANDS:
        register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.INFO,
        format="%(asctime)s %(levelname)-7s %(name)s: %(message)s",
        datefmt="%H:%M:%S",
    )
    try:
        return args.func(args) or 0
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
