"""Event-loop lag, measured all the time: how late the co-pilot's loop wakes, and its stalls.

Every callback on the co-pilot's loop runs between two others: one that holds the loop (a first
call into a library, a slow handler, a GC pause, a machine short of CPU) delays every tick, every
pilot frame and every telemetry frame behind it. ``LoopMonitor.run`` sleeps ``interval_s`` again
and again on that loop and measures how much later than asked it wakes; a lag over
``threshold_s`` is a stall, counted, kept if it is the longest, logged, and served in
``GET /health`` (``loop``) and ``/metrics`` (``copilot_loop_*``). ``observe`` is the sans-IO part.
"""

from __future__ import annotations

import asyncio
import logging

__all__ = ["LoopMonitor", "loop_metrics"]

log = logging.getLogger(__name__)

THRESHOLD_S = 0.05  # 2.5 ticks at 50 Hz: pilot frames wait, well before the vehicle's 0.5 s failsafe
INTERVAL_S = 0.01


class LoopMonitor:
    def __init__(self, threshold_s: float = THRESHOLD_S, interval_s: float = INTERVAL_S):
        self.threshold_s, self.interval_s = threshold_s, interval_s
        self.samples = 0
        self.stalls = 0
        self.longest_s = 0.0  # the longest stall (0: none yet)
        self.stalled_s = 0.0  # all stalls together
        self.lag_s = 0.0  # the latest lag
        self.max_lag_s = 0.0  # the largest lag, stall or not

    def observe(self, lag_s: float) -> bool:
        """One wake-up ``lag_s`` late; True if that was a stall."""
        self.samples += 1
        self.lag_s = lag_s
        self.max_lag_s = max(self.max_lag_s, lag_s)
        if lag_s <= self.threshold_s:
            return False
        self.stalls += 1
        self.stalled_s += lag_s
        self.longest_s = max(self.longest_s, lag_s)
        return True

    async def run(self) -> None:
        """Measure the running loop's lag until cancelled."""
        loop = asyncio.get_running_loop()
        while True:
            asked = loop.time() + self.interval_s
            await asyncio.sleep(self.interval_s)
            if self.observe(loop.time() - asked):
                log.warning("the co-pilot's event loop stalled %.3f s (stall %d, longest %.3f s)",
                            self.lag_s, self.stalls, self.longest_s)

    def health(self) -> dict:
        return {"threshold_s": self.threshold_s, "stalls": self.stalls, "longest_stall_s": self.longest_s,
                "stalled_s": self.stalled_s, "lag_s": self.lag_s, "max_lag_s": self.max_lag_s}


def loop_metrics(health: dict) -> list[str]:
    """The Prometheus lines of a ``LoopMonitor.health()``."""
    return ["# TYPE copilot_loop_stalls_total counter", f"copilot_loop_stalls_total {health['stalls']}",
            "# TYPE copilot_loop_stalled_seconds_total counter",
            f"copilot_loop_stalled_seconds_total {health['stalled_s']:.6f}",
            "# TYPE copilot_loop_longest_stall_seconds gauge",
            f"copilot_loop_longest_stall_seconds {health['longest_stall_s']:.6f}",
            "# TYPE copilot_loop_lag_seconds gauge", f"copilot_loop_lag_seconds {health['lag_s']:.6f}"]
