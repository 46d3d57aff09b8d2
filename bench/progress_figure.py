"""The README's progress figure: one trainee's real sessions through the co-pilot, stored, then drawn.

`copilot pilot` flies task A four times under the trainee name "sam", as progressive-1, -4, -7
and -10 (a trainee's stages from novice to expert-like), each through the co-pilot (md-sc, the
built-in simulator at --speed, one process like `copilot demo` but with no session armed at
start-up: each flight's POST /session starts its own). Each session ends with its task and its
summary is stored in --db (a fresh temporary SQLite file by default); then it prints
`copilot progress sam` and draws it to --out. A flight the vehicle's failsafe cuts short (a busy
machine starving a process for 0.5 s) is flown again, and its partial session left out of the
table and the figure.

    .venv/bin/python bench/progress_figure.py [--out docs/progress.png] [--speed 1] [--db URL]

About 70 s a flight in real time. The sessions' numbers depend on the synthetic
pilots' noise (seed 0) and on timing (the co-pilot steps in real time), so they vary a little run to run.
"""

import argparse
import asyncio
import contextlib
import logging
import sys
import tempfile
from pathlib import Path

from copilot.progress.report import format_progress, plot_progress
from copilot.progress.store import ProgressStore
from copilot.proxy import ProxyConfig
from copilot.service import Copilot, CopilotOptions
from sim.tasks import get_task

PROFILES = ("progressive-1", "progressive-4", "progressive-7", "progressive-10")
TRAINEE = "sam"
WHOLE = 0.95  # the figure shows the sessions flown (nearly) to the task's end
TRIES = 3  # a busy machine can starve a process past the vehicle's 0.5 s failsafe: fly that profile again


async def fly_all(db: str, speed: float) -> None:
    copilot = Copilot(ProxyConfig(pilots=["udpin:127.0.0.1:0"], stats_every_s=0),
                      CopilotOptions(api="127.0.0.1:0", progress_db=db), builtin_vehicle=True, speed=speed)
    await copilot.start()
    recorder = copilot.progress
    running = asyncio.create_task(copilot.run())
    try:
        for profile in PROFILES:
            for _ in range(TRIES):
                pilot = await asyncio.create_subprocess_exec(
                    sys.executable, "-m", "copilot.cli", "pilot", "--profile", profile, "--task", "A",
                    "--trainee", TRAINEE, "--connect", f"udpout:127.0.0.1:{copilot.proxy.links['pilot0'].address[1]}",
                    "--copilot-api", copilot.api_url, "--timeout", str(120 / speed + 60))
                if await pilot.wait() == 0:
                    break
            else:
                raise SystemExit(f"{profile}'s flight failed {TRIES} times (the logs above)")
    finally:
        running.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await running
    print(f"sessions stored: {recorder.counts['stored']}, failed: {recorder.counts['failed']}")


def main() -> None:
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)-7s %(name)s: %(message)s")
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="docs/progress.png", help="PNG to write (default: docs/progress.png)")
    parser.add_argument("--speed", type=float, default=1.0,
                        help="simulated seconds per wall second (default: 1; faster trips the failsafe on a busy machine)")
    parser.add_argument("--db", default=None, help="progress store URL or path (default: a fresh temporary file)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        db = args.db or str(Path(tmp) / "progress.db")
        asyncio.run(fly_all(db, args.speed))
        store = ProgressStore(db)
        try:
            progress = store.progress(store.find(TRAINEE)["id"])
        finally:
            store.close()
    flown = [s for s in progress["sessions"] if s["ticks"] >= WHOLE * len(get_task("A"))]
    print(f"{len(progress['sessions']) - len(flown)} sessions cut short by a failed flight left out")
    progress["sessions"] = flown
    print(format_progress(progress))
    print(f"wrote {plot_progress(progress, args.out)}")


if __name__ == "__main__":
    main()
