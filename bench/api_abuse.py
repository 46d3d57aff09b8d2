"""What bad API requests cost the command flow: fallbacks per flight, quiet against abused.

Each round flies the scripted 3 s flight of tests/test_copilot_e2e.py (a socket vehicle and
pilot around a real co-pilot, fixed:0.5, the shipped bundle) twice, back to back so both meet the
same machine load: once quiet (the baseline), once while tests/api_abuse.py sends bad requests
from its own process (every malformed body, a 1 GB declared body, a talking /stream client;
about 100 a second). It prints each flight's fallbacks by reason and pilot frames answered, then
the totals, and the late ticks of both, quiet and abused, side by side. The API runs in its own
thread and loop (``copilot.api.ApiServer``): a request is parsed, refused and answered there,
never on the co-pilot's loop, so abuse should add no ``late`` ticks; what it still costs is the
CPU and GIL time its thread takes.

    .venv/bin/python bench/api_abuse.py [--rounds 4]
"""
from __future__ import annotations

import argparse
import sys
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "tests")]  # this checkout's copilot; the flight and the abuse are the tests'

from test_api_hardening import BadRequests  # noqa: E402
from test_copilot_e2e import scripted  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=4, help="quiet + abused flights (default: 4)")
    args = parser.parse_args()
    totals = {"quiet": Counter(), "abused": Counter()}
    for _ in range(args.rounds):
        for name in totals:
            sent, got, counts, _ = scripted("fixed:0.5", **({"meanwhile": BadRequests} if name == "abused" else {}))
            totals[name].update(counts)
            totals[name]["ticks"] += len(sent)
            print(f"{name:7s} frames {len(got)}/{len(sent)} fallbacks {dict(sorted(counts.items()))}", flush=True)
    for name, total in totals.items():
        print(f"total {name:7s} {dict(sorted(total.items()))}")
    quiet, abused = totals["quiet"]["late"], totals["abused"]["late"]
    ticks = totals["quiet"]["ticks"], totals["abused"]["ticks"]
    print(f"late ticks: quiet {quiet}, abused {abused} (of {ticks[0]} and {ticks[1]} pilot commands)"
          + (f" (abused/quiet {abused / quiet:.2f})" if quiet else ""))


if __name__ == "__main__":
    main()
