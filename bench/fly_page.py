"""The trainee's page during a real flight: how often it updates, what it costs the flight, docs/fly.png.

The co-pilot (md-sc, the shipped bundle, the built-in simulator in real time, in this process
like `copilot demo`) with `copilot pilot --profile novice-2 --task C --copilot-api` flying
through it. Two windows of --seconds in the same flight:

- without the page, from 15 s into the session: the co-pilot's late ticks, and the messages a
  plain WebSocket client gets from `/stream`;
- with headless Chromium (Debian's, through Playwright, launched as the tests launch it: unable
  to raise its own priority, as a user's browser) on `/fly` at 1280x800, from --at
  seconds: the same two, plus the stream messages the page received, the frames its chase view
  drew and the resolution it settled at (chase.js lowers it while frames are slow).

Then it writes the page's screenshot to --out.

    PYTHONPATH=. .venv/bin/python bench/fly_page.py [--out docs/fly.png] [--at 26] [--seconds 5]

About 70 s. The stream sends 20 messages a second; the page draws at most one frame per message.
"""

import argparse
import asyncio
import contextlib
import json
import os
import sys
import tempfile
import time
from pathlib import Path

from websockets.asyncio.client import connect

sys.path.append(str(Path(__file__).resolve().parents[1] / "tests"))  # the page tests' browser
from browsers import launch  # noqa: E402

from copilot.conventions import DT  # noqa: E402
from copilot.proxy import ProxyConfig  # noqa: E402
from copilot.service import Copilot, CopilotOptions  # noqa: E402

PROFILE, TASK = "novice-2", "C"
BASELINE_AT = 15.0  # s into the session: the window without the page


class Flight:
    """The co-pilot and simulator in this loop, a pilot flying task C through them."""

    async def __aenter__(self):
        self.copilot = Copilot(ProxyConfig(pilots=["udpin:127.0.0.1:0"], stats_every_s=0),
                               CopilotOptions(api="127.0.0.1:0"), builtin_vehicle=True)
        await self.copilot.start()
        self.running = asyncio.create_task(self.copilot.run())
        self.pilot = await asyncio.create_subprocess_exec(
            sys.executable, "-m", "copilot.cli", "pilot", "--profile", PROFILE, "--task", TASK, "--seed", "1",
            "--connect", f"udpout:127.0.0.1:{self.copilot.proxy.links['pilot0'].address[1]}",
            "--copilot-api", self.copilot.api_url, "--timeout", "200")
        return self

    async def __aexit__(self, *exc):
        self.pilot.terminate()
        await self.pilot.wait()
        self.running.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await self.running

    def session_s(self) -> float:
        session = self.copilot.core.sessions.current
        return 0.0 if session is None or session.k is None else session.k * DT

    async def until(self, seconds: float) -> None:
        while self.session_s() < seconds:
            if self.pilot.returncode is not None:
                raise SystemExit(f"the pilot stopped before the session reached {seconds:g} s")
            await asyncio.sleep(0.1)

    def late(self) -> int:
        return self.copilot.proxy.core.fallback_counts["late"]

    async def window(self, seconds: float) -> dict:
        """Late ticks and the messages a WebSocket client got over ``seconds``."""
        late, received = self.late(), 0
        async with connect(self.copilot.api_url.replace("http", "ws") + "/stream") as ws:
            start = time.monotonic()
            while (left := start + seconds - time.monotonic()) > 0:
                with contextlib.suppress(TimeoutError):
                    json.loads(await asyncio.wait_for(ws.recv(), left))
                    received += 1
        return {"late": self.late() - late, "messages_per_s": received / seconds, "load": os.getloadavg()[0]}


async def run(args) -> tuple[dict, dict]:
    from playwright.async_api import async_playwright

    async with Flight() as flight, async_playwright() as playwright:
        await flight.until(BASELINE_AT)
        without = await flight.window(args.seconds)
        browser = await launch(playwright, Path(tempfile.mkdtemp(prefix="fly-page-")))
        page = await browser.new_page(viewport={"width": 1280, "height": 800})
        errors, received = [], []  # the page's uncaught errors; when each stream message reached it
        page.on("pageerror", lambda error: errors.append(str(error)))
        page.on("websocket", lambda ws: ws.on("framereceived", lambda _: received.append(time.monotonic())))
        await page.goto(flight.copilot.api_url + "/fly")
        await flight.until(args.at)
        view = page.locator("#view")
        frames = int(await view.get_attribute("data-frames"))
        start = time.monotonic()
        with_page = await flight.window(args.seconds)
        elapsed = time.monotonic() - start
        with_page.update(page_messages_per_s=sum(start <= t <= start + elapsed for t in received) / elapsed,
                         frames_per_s=(int(await view.get_attribute("data-frames")) - frames) / elapsed,
                         scale=await view.get_attribute("data-scale") or "1.00")
        await page.screenshot(path=args.out)
        await browser.close()
    if errors:
        raise SystemExit(f"the page raised: {errors}")
    return without, with_page


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="docs/fly.png", help="screenshot to write (default: docs/fly.png)")
    parser.add_argument("--at", type=float, default=26.0,
                        help="session seconds when the page is measured (default: 26, the screenshot then falls in a strafe)")
    parser.add_argument("--seconds", type=float, default=5.0, help="length of each window (default: 5)")
    args = parser.parse_args()
    without, with_page = asyncio.run(run(args))
    ticks = round(args.seconds / DT)
    print(f"/fly during {PROFILE}'s flight of task {TASK}, two {args.seconds:g} s windows ({ticks} ticks each):")
    print(f"                                  without the page (at {BASELINE_AT:g} s)   with it (at {args.at:g} s)")
    print(f"  machine load (1 min)            {without['load']:>10.1f}                  {with_page['load']:>6.1f}")
    print(f"  co-pilot ticks late             {without['late']:>10}                  {with_page['late']:>6}")
    print(f"  /stream messages to a client    {without['messages_per_s']:>10.1f}/s                {with_page['messages_per_s']:>6.1f}/s")
    print(f"  /stream messages to the page                                    {with_page['page_messages_per_s']:>6.1f}/s"
          "  (target >= 20)")
    print(f"  chase-view frames drawn                                         {with_page['frames_per_s']:>6.1f}/s"
          f"  at {with_page['scale']} of full resolution")
    print(f"screenshot: {args.out}")


if __name__ == "__main__":
    main()
