"""What bad API requests cost the command flow: fallbacks per flight, quiet against abused.

Each round flies the scripted 3 s flight of tests/test_copilot_e2e.py (a socket vehicle and
pilot around a real co-pilot, fixed:0.5, the shipped bundle) three times, back to back so all
three meet the same machine load:

* quiet: the baseline;
* abused: while tests/api_abuse.py sends bad requests to the flight's API from its own process
  (every malformed body, a 1 GB declared body, a talking /stream client; about 100 a second);
* abused elsewhere: the same abuse, aimed at another co-pilot's API (``copilot proxy --mode nsc``
  in a process of its own, running through every round): the same CPU taken from the machine,
  but no time, thread or GIL shared with the flight's co-pilot.

It prints each flight's fallbacks by reason, then the totals and the late ticks of all three
side by side. The API runs in its own thread and loop (``copilot.api.ApiServer``): a request is
parsed, refused and answered there, never on the co-pilot's loop. What abuse still costs the
flight is CPU, the machine's (abused elsewhere shows that share) and the GIL the API's thread
takes from the co-pilot's (abused against abused elsewhere).

    .venv/bin/python bench/api_abuse.py [--rounds 4]
"""

from __future__ import annotations

import argparse
import contextlib
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import httpx

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "tests")]  # this checkout's copilot; the flight and the abuse are the tests'

from ports import free_tcp_port  # noqa: E402
from processes import stop  # noqa: E402
from test_api_hardening import BadRequests  # noqa: E402
from test_copilot_e2e import scripted  # noqa: E402


@contextlib.contextmanager
def other_copilot():
    """``copilot proxy --mode nsc`` in its own process; yields its API's URL once it answers."""
    api = f"127.0.0.1:{free_tcp_port()}"
    process = subprocess.Popen([sys.executable, "-m", "copilot.cli", "proxy", "--mode", "nsc", "--vehicle",
                                "udpin:127.0.0.1:0", "--pilot", "udpin:127.0.0.1:0", "--api", api,
                                "--progress-db", "off", "--stats-every", "0"],
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        while True:
            with contextlib.suppress(httpx.HTTPError):
                if httpx.get(f"http://{api}/health").status_code == 200:
                    break
            if time.monotonic() > deadline or process.poll() is not None:
                raise SystemExit("the other co-pilot did not start")
            time.sleep(0.5)
        yield f"http://{api}"
    finally:
        stop(process)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=4, help="rounds of three flights (default: 4)")
    args = parser.parse_args()
    totals = {"quiet": Counter(), "abused": Counter(), "abused elsewhere": Counter()}
    with other_copilot() as elsewhere:
        meanwhile = {"quiet": contextlib.nullcontext, "abused": BadRequests,
                     "abused elsewhere": lambda api: BadRequests(elsewhere)}
        for _ in range(args.rounds):
            for name in totals:
                sent, got, counts, _ = scripted("fixed:0.5", meanwhile=meanwhile[name])
                totals[name].update(counts)
                totals[name]["ticks"] += len(sent)
                print(f"{name:16s} frames {len(got)}/{len(sent)} fallbacks {dict(sorted(counts.items()))}", flush=True)
    for name, total in totals.items():
        print(f"total {name:16s} {dict(sorted(total.items()))}")
    late = {name: total["late"] for name, total in totals.items()}
    print(f"late ticks of {totals['quiet']['ticks']} pilot commands each: "
          + ", ".join(f"{name} {count}" for name, count in late.items()))


if __name__ == "__main__":
    main()
