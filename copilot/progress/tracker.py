"""Where one session's run begins and ends, seen from the decisions (sans-IO, O(1) per tick).

A session (``copilot/skills/session.py``) runs while it is active; its run ends at the task's
end or when the vehicle disarms or leaves OFFBOARD (the session's state turns ``ended``, its
``end_reason`` says why), on ``DELETE /session`` (the session is cleared), or when a new session
is armed over it. ``SessionTracker.observe(decision, session)`` takes every decision with the
session current after it, and returns a run's summary on the tick that shows it finished;
``ended(session)`` does the same between ticks (a session the pilot's silence ended: no tick
comes then); ``close()`` ends the run still open when the service stops. A run shorter than ``min_ticks``
(an arm undone at once) is not kept.
"""

from __future__ import annotations

from collections.abc import Callable
from datetime import UTC, datetime

import numpy as np

from copilot.progress.summary import SessionSummary, SummaryAccumulator

__all__ = ["SessionTracker"]

STOPPED = "stopped (DELETE /session)"
REPLACED = "replaced by a new session"
SERVICE_STOPPED = "co-pilot stopped"


class SessionTracker:
    """``references``: task -> (T, >=3) position per tick (the decision core's ``references``)."""

    def __init__(self, references: dict[str, np.ndarray], bundle: str | None = None, min_ticks: int = 50,
                 clock: Callable[[], datetime] = lambda: datetime.now(UTC)):
        self.references, self.bundle, self.min_ticks, self.clock = references, bundle, min_ticks, clock
        self._session = None  # the Session whose run is open
        self._open: SummaryAccumulator | None = None

    def observe(self, decision, session) -> SessionSummary | None:
        finished = self.ended(session)
        if session is not None and session.state == "active" and decision.k is not None:
            if self._open is None:
                self._session = session
                self._open = SummaryAccumulator(session.trainee, session.task, self.clock(),
                                                self.references[session.task], self.bundle)
            self._open.add(decision)
        return finished

    def ended(self, session) -> SessionSummary | None:
        """The open run's summary if ``session`` (the current one) shows it is over, else None."""
        if self._open is None or (session is self._session and session.state == "active"):
            return None
        if session is None:
            reason = STOPPED
        elif session is not self._session:
            reason = REPLACED
        else:
            reason = session.end_reason or session.state
        return self._finish(reason)

    def close(self) -> SessionSummary | None:
        """The open run's summary, if any (the service is stopping)."""
        return None if self._open is None else self._finish(SERVICE_STOPPED)

    def _finish(self, reason: str) -> SessionSummary | None:
        accumulator, self._open, self._session = self._open, None, None
        return accumulator.summary(reason) if accumulator.ticks >= self.min_ticks else None
