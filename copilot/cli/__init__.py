"""`copilot` command line: one entry point, one module per command group.

Each module's ``register(sub)`` adds its parsers and sets ``func``; defaults, choices and limits
come from the code they configure. Heavy modules (torch, the simulator, the proxy's sockets) are
imported inside the handlers.
"""

from __future__ import annotations

import argparse
import logging

from copilot.cli import bundle, data, eval, pilots, progress, proxy, sim, train

__all__ = ["build_parser", "main"]

GROUPS = (data, train, bundle, pilots, eval, sim, proxy, progress)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="copilot",
        description="skill-copilot: a MAVLink co-pilot that trains drone pilots.",
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for group in GROUPS:
        group.register(sub)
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
