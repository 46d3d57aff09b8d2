"""A soak of the co-pilot: memory growth and missed ticks over minutes at 50 Hz.

``copilot demo`` (the service: proxy, md-sc co-pilot on the shipped bundle, REST API, the
built-in simulator in real time) runs in its own process; ``copilot pilot`` flies task C
through it as novice-2, flight after flight (each starts the session clock over the API, so
the MPC assists), for ``--minutes``. Once a second this process reads the service's RSS
(psutil) and its /metrics.

* Memory growth: RSS at the end minus RSS after ``--warm-up`` seconds (the bundle, torch and
  the first flight's allocations settled), and its peak above that.
* Missed ticks: a 50 Hz tick the co-pilot did not answer in time, out of the ticks it owed: 50
  per second of the measured window less the periods with no fresh pilot command to hold (the
  proxy's ``copilot_ticks_total{trigger="stale"}``: between flights, while one pilot lands and
  the next starts, nobody streams). Missed are the owed ticks with no decision, plus those the
  assist answered "late" or "busy" (the pilot's command went out unchanged).

Targets: growth < 10 MB, missed < 0.1% over 10 minutes. Not part of the tests.

    .venv/bin/python bench/soak.py [--minutes 10]
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import time

import httpx
import psutil

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from proxy import free_port  # noqa: E402  (bench/proxy.py)
from figures import Figures  # noqa: E402  # bench/figures.py: the printed figures, kept for the docs

TICK_HZ = 50.0
MISSED_FALLBACKS = ("late", "busy")


def metric(text: str, name: str, labels: str = "") -> float:
    """The value of one series in Prometheus text (0 when absent)."""
    found = re.search(rf"^{re.escape(name + labels)} (\S+)$", text, re.M)
    return float(found.group(1)) if found else 0.0


def sample(api: httpx.Client, service: psutil.Process) -> tuple[float, float, float, float, float]:
    """(time s, RSS bytes, decisions, late-or-busy ticks, periods with no fresh pilot command) now."""
    text = api.get("/metrics").text
    missed = sum(metric(text, "copilot_fallbacks_total", f'{{reason="{r}"}}') for r in MISSED_FALLBACKS)
    idle = metric(text, "copilot_ticks_total", '{trigger="stale"}')
    return time.monotonic(), service.memory_info().rss, metric(text, "copilot_decisions_total"), missed, idle


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--minutes", type=float, default=10.0, help="measured length of the soak (default: 10)")
    parser.add_argument("--warm-up", type=float, default=30.0, help="seconds before measuring (default: 30)")
    parser.add_argument("--profile", default="novice-2", help="the pilot flying (default: novice-2)")
    args = parser.parse_args()
    pilot_port, api_port = free_port(), free_port()
    api_url = f"http://127.0.0.1:{api_port}"
    demo = subprocess.Popen([sys.executable, "-m", "copilot.cli", "demo", "--pilot", f"udpin:127.0.0.1:{pilot_port}",
                             "--api", f"127.0.0.1:{api_port}", "--stats-every", "0", "--progress-db", "off"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    pilot, flights = None, 0
    try:
        with httpx.Client(base_url=api_url, timeout=5.0) as api:
            deadline = time.monotonic() + 60
            while True:
                try:
                    api.get("/health")
                    break
                except httpx.TransportError:
                    if demo.poll() is not None or time.monotonic() > deadline:
                        raise SystemExit("copilot demo did not come up") from None
                    time.sleep(0.2)
            service = psutil.Process(demo.pid)
            start = time.monotonic()
            first = None
            rss = []
            while time.monotonic() - start < args.warm_up + 60 * args.minutes:
                if pilot is None or pilot.poll() is not None:
                    pilot = subprocess.Popen(
                        [sys.executable, "-m", "copilot.cli", "pilot", "--profile", args.profile, "--task", "C",
                         "--seed", str(flights), "--connect", f"udpout:127.0.0.1:{pilot_port}",
                         "--copilot-api", api_url, "--timeout", "300"],
                        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
                    flights += 1
                time.sleep(1.0)
                now = sample(api, service)
                if now[0] - start >= args.warm_up:
                    first = first or now
                    rss.append(now[1])
            last = sample(api, service)
            health = api.get("/health").json()
    finally:
        for process in (pilot, demo):
            if process is not None:
                process.terminate()
                process.wait(10)
    seconds = last[0] - first[0]
    idle = last[4] - first[4]
    expected = TICK_HZ * seconds - idle
    short = max(0.0, expected - (last[2] - first[2]))
    late = last[3] - first[3]
    missed = 100 * (short + late) / expected
    growth, peak = (last[1] - first[1]) / 1e6, (max(rss) - first[1]) / 1e6
    print(f"soak: copilot demo (md-sc, shipped bundle, built-in simulator) with {args.profile} flying task C, "
          f"{flights} flight(s) begun; {seconds / 60:.1f} min measured after a {args.warm_up:.0f} s warm-up; "
          f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs")
    print(f"memory: RSS {first[1] / 1e6:.1f} MB after warm-up, {last[1] / 1e6:.1f} MB at the end: "
          f"growth {growth:+.1f} MB (peak {peak:+.1f} MB)  {'ok' if growth < 10 else 'MISSED'} (target < 10 MB)")
    print(f"ticks: {last[2] - first[2]:,.0f} decisions of {expected:,.0f} owed at 50 Hz ({idle:,.0f} periods without "
          f"a fresh pilot command, between flights, not owed; {short:,.0f} short), "
          f"{late:,.0f} answered late or busy: missed {missed:.3f}%  {'ok' if missed < 0.1 else 'MISSED'} "
          f"(target < 0.1%)")
    print(f"fallbacks by reason: {health['fallbacks']}")


if __name__ == "__main__":
    with Figures("soak"):
        main()
