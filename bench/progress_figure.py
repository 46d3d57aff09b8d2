"""The README's progress figure: one trainee's real sessions through the co-pilot, stored, then drawn.

`copilot pilot` flies --task (C: all five sub-skills) four times under the trainee name "sam",
as progressive-1, -4, -7 and -10 (a trainee's stages from novice to expert-like), each through
the co-pilot (md-sc, the built-in simulator at --speed, in this process like `copilot demo`
but with no session armed at start-up: each flight's POST /session starts its own), a fresh
co-pilot and vehicle for each flight, all storing into one database. Each session
ends with its task and its summary is stored in --db (a fresh temporary SQLite file by
default); then it prints `copilot progress sam` and draws it to --out. A flight the vehicle's
failsafe cuts short (a busy machine starving a process for 0.5 s) is flown again, and its
partial session left out of the table and the figure.

    PYTHONPATH=. .venv/bin/python bench/progress_figure.py [--out docs/progress.png] [--task C] [--speed 1]

About 100 s a flight of task C in real time, 7 minutes in all. The numbers depend on the
synthetic pilots' noise and on timing (the co-pilot steps in real time), so they vary a little
from run to run.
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

PROFILES = ("progressive-1", "progressive-4", "progressive-7", "progressive-10")
TRAINEE = "sam"
WHOLE = 0.95  # the figure shows the sessions flown (nearly) to the task's end
TRIES = 3  # a busy machine can starve a process past the vehicle's 0.5 s failsafe: fly that profile again


async def fly(db: str, profile: str, task: str, speed: float) -> bool:
    """One flight of ``profile`` through a fresh co-pilot and simulator (the vehicle on the ground); flown?"""
    copilot = Copilot(ProxyConfig(pilots=["udpin:127.0.0.1:0"], stats_every_s=0),
                      CopilotOptions(api="127.0.0.1:0", progress_db=db), builtin_vehicle=True, speed=speed)
    await copilot.start()
    running = asyncio.create_task(copilot.run())
    try:
        pilot = await asyncio.create_subprocess_exec(
            sys.executable, "-m", "copilot.cli", "pilot", "--profile", profile, "--task", task, "--trainee", TRAINEE,
            "--connect", f"udpout:127.0.0.1:{copilot.proxy.links['pilot0'].address[1]}",
            "--copilot-api", copilot.api_url, "--timeout", str(150 / speed + 60))
        return await pilot.wait() == 0
    finally:
        running.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await running  # closing the co-pilot stores a session still open


async def fly_all(db: str, task: str, speed: float) -> None:
    for profile in PROFILES:
        for _ in range(TRIES):
            if await fly(db, profile, task, speed):
                break
        else:
            raise SystemExit(f"{profile}'s flight failed {TRIES} times (the logs above)")


def main() -> None:
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)-7s %(name)s: %(message)s")
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="docs/progress.png", help="PNG to write (default: docs/progress.png)")
    parser.add_argument("--task", default="C", choices=("A", "B", "C"), help="the task flown (default: C)")
    parser.add_argument("--speed", type=float, default=1.0,
                        help="simulated seconds per wall second (default: 1; faster trips the failsafe "
                        "on a busy machine)")
    parser.add_argument("--db", default=None, help="progress store URL or path (default: a fresh temporary file)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        db = args.db or str(Path(tmp) / "progress.db")
        asyncio.run(fly_all(db, args.task, args.speed))
        store = ProgressStore(db)
        try:
            progress = store.progress(store.find(TRAINEE)["id"])
        finally:
            store.close()
    flown = [s for s in progress["sessions"] if s["task_fraction"] >= WHOLE]
    print(f"{len(progress['sessions']) - len(flown)} sessions cut short by a failed flight left out")
    progress["sessions"] = flown
    print(format_progress(progress))
    print(f"wrote {plot_progress(progress, args.out)}")


if __name__ == "__main__":
    main()
