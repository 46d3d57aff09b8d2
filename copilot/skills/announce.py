"""What the pilot's ground station is told: a change of sub-skill or assistance, rate-limited.

``Announcer.update(decision)`` returns a line such as "co-pilot: turn, assistance 50%" when
the sub-skill or the assistance level differs from what was last said and at least
``min_interval_s`` has passed since; otherwise None. A flickering classifier thus costs the
pilot at most one line per interval, and the line always says the latest state.
"""

from __future__ import annotations

import math

__all__ = ["Announcer"]


class Announcer:
    def __init__(self, min_interval_s: float = 2.0):
        self.min_interval_s = min_interval_s
        self._said: tuple | None = None
        self._at = -math.inf

    def update(self, decision) -> str | None:
        assistance = round(100 * decision.assistance)
        state = (decision.subskill, assistance)
        if state == self._said or decision.t - self._at < self.min_interval_s or decision.subskill is None:
            return None
        self._said, self._at = state, decision.t
        return f"co-pilot: {decision.subskill}, " + (f"assistance {assistance}%" if assistance else "no assistance")
