"""What the API's snapshot costs the co-pilot's loop each tick, against building all of it every tick.

A real ``Copilot`` (the shipped bundle, md-sc, a session armed on task C, two pilot links and the
vehicle link open on UDP 127.0.0.1) hears a heartbeat from each of N pilot sockets (``--peers``,
shared by the two links), so /health and /metrics carry N per-peer rows. Then, on the co-pilot's
loop, with the state's clock stepping one 50 Hz tick per call, it times per call:

* eager: what a tick built before: every read whole, the per-peer rows and the /metrics text included;
* tick: ``CopilotState.snapshot()`` as a tick builds it now (the per-peer rows every
  ``PEER_ROWS_S``, the /metrics text left to its reader);
* read: rendering /metrics from a published snapshot, on the reader's thread.

It prints p50 and mean in microseconds for each, and eager / tick. No timing is asserted.

    .venv/bin/python bench/snapshot.py [--peers 16,1000] [--calls 3000]
"""

from __future__ import annotations

import argparse
import asyncio
import itertools
import socket
import time

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from copilot.api import metrics_text
from copilot.conventions import DT
from copilot.options import CopilotOptions
from copilot.proxy import ProxyConfig
from copilot.service import Copilot
from figures import Figures


def timed(call, calls: int) -> np.ndarray:
    """Microseconds per call, after 50 warm-up calls."""
    for _ in range(50):
        call()
    out = np.empty(calls)
    for i in range(calls):
        start = time.perf_counter()
        call()
        out[i] = time.perf_counter() - start
    return 1e6 * out


async def measure(peers: int, calls: int) -> dict[str, np.ndarray]:
    config = ProxyConfig(vehicle="udpin:127.0.0.1:0", pilots=["udpin:127.0.0.1:0"] * 2, stats_every_s=0)
    copilot = Copilot(config, CopilotOptions(api="127.0.0.1:0", task="C", progress_db=None))
    await copilot.start()
    mav = mavlink.MAVLink(None, 255, 190)
    sockets = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(peers)]
    try:
        for i, sock in enumerate(sockets):
            sock.bind(("127.0.0.1", 0))
            sock.sendto(mav.heartbeat_encode(6, 8, 0, 0, 0).pack(mav),
                        ("127.0.0.1", copilot.proxy.links[f"pilot{i % 2}"].address[1]))
        await asyncio.sleep(0.5)  # heard
        state = copilot.state
        ticks = itertools.count()
        start = time.monotonic()
        state.clock = lambda: start + DT * next(ticks)

        def eager() -> dict:
            health = state.health()  # its per-peer rows copied now
            return {"skills": state.skills(), "session": state.session(), "mode": state.mode(), "health": health,
                    "metrics": metrics_text(health, state._metric_figures())}

        return {"eager": timed(eager, calls), "tick": timed(state.snapshot, calls),
                "read": timed(state.snapshot()["metrics"], calls)}
    finally:
        for sock in sockets:
            sock.close()
        await copilot.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--peers", default="16,1000", help="pilot sockets heard (shared by the two pilot links), "
                                                          "a comma-separated list: one measurement each")
    parser.add_argument("--calls", type=int, default=3000)
    args = parser.parse_args()
    for peers in map(int, args.peers.split(",")):
        times = asyncio.run(measure(peers, args.calls))
        print(f"snapshot per tick, {peers} peers, {args.calls} ticks (microseconds)")
        for name, what in (("eager", "all of it every tick (before)"), ("tick", "the tick's snapshot (now)"),
                           ("read", "/metrics text, on read")):
            t = times[name]
            print(f"  {name:<6} {what:<30} p50 {np.percentile(t, 50):8.1f}  mean {t.mean():8.1f}")
        print(f"  eager / tick: p50 {np.percentile(times['eager'], 50) / np.percentile(times['tick'], 50):.1f}x, "
              f"mean {times['eager'].mean() / times['tick'].mean():.1f}x")


if __name__ == "__main__":
    with Figures("snapshot"):
        main()
