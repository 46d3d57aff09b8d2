"""Training sessions: which task the trainee flies, and its clock k (sans-IO, driven by ``now``).

The MPC needs a reference, so assistance needs a session. ``arm(task, trainee)`` (``copilot
proxy --task C`` or ``POST /session``) arms one; it **starts** on the first tick that the
vehicle is armed, in OFFBOARD and within ``start_radius`` of the task's start (the expert
distribution's first mean), and from then ``k`` counts 50 Hz ticks. It **ends** at the task's
end (k reaches T), or when the vehicle disarms or leaves OFFBOARD (a landing switches PX4 to
LAND). An armed session starts once per flight: after it ends it waits for the vehicle to
leave OFFBOARD before it can start again. ``arm(..., immediate=True)`` starts it on the next
tick wherever the vehicle is (offline evaluation, where no vehicle reports its mode).

Known limit: a pilot that takes off to the start and holds there before flying the task
(``copilot pilot`` holds 3 s) starts the clock when it arrives, so k leads the pilot's own
plan by that hold.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from copilot.conventions import DT

__all__ = ["OFFBOARD_MAIN_MODE", "Session", "Sessions", "is_offboard"]

OFFBOARD_MAIN_MODE = 6  # PX4 custom main mode (custom_mode bits 16-23)


def is_offboard(custom_mode: int | None) -> bool:
    return custom_mode is not None and (custom_mode >> 16) & 0xFF == OFFBOARD_MAIN_MODE


@dataclass
class Session:
    task: str
    trainee: str
    length: int  # T, ticks of the task's expert distribution
    state: str = "armed"  # armed -> active -> ended
    immediate: bool = False  # start on the next tick, whatever the vehicle does
    k: int | None = None
    started_at: float | None = None
    ended_at: float | None = None
    end_reason: str | None = None

    def as_dict(self) -> dict:
        return {"task": self.task, "trainee": self.trainee, "state": self.state, "k": self.k, "length": self.length,
                "t": None if self.k is None else self.k * DT, "end_reason": self.end_reason}


@dataclass
class Sessions:
    """The one session of this vehicle; ``starts`` maps a task to its start position (3,), m NED."""

    starts: dict[str, np.ndarray]
    lengths: dict[str, int]
    start_radius: float = 1.0  # m
    current: Session | None = None
    _left_offboard: bool = field(default=True, repr=False)

    def arm(self, task: str, trainee: str = "", immediate: bool = False) -> Session:
        if task not in self.starts:
            raise ValueError(f"unknown task {task!r}; the bundle has {', '.join(sorted(self.starts))}")
        self.current = Session(task, trainee, self.lengths[task], immediate=immediate)
        return self.current

    def clear(self) -> None:
        self.current = None

    def tick(self, now: float, x: np.ndarray | None, armed: bool | None, custom_mode: int | None) -> Session | None:
        """Advance by one 50 Hz tick; the active session (k of this tick) or None.

        ``armed`` None means no vehicle status is known (offline): only the task's end ends it.
        """
        s = self.current
        flying = armed is None or (armed and is_offboard(custom_mode))
        if not flying:
            self._left_offboard = True
        if s is None:
            return None
        if s.state == "active":
            s.k += 1
            if not flying:
                self._end(s, now, "disarmed or left OFFBOARD")
            elif s.k >= s.length:
                self._end(s, now, "task complete")
        elif s.immediate or (flying and self._left_offboard and x is not None
                             and np.linalg.norm(x[:3] - self.starts[s.task]) <= self.start_radius):
            s.state, s.k, s.started_at, s.end_reason, s.immediate = "active", 0, now, None, False
            self._left_offboard = False
        return s if s.state == "active" else None

    @staticmethod
    def _end(s: Session, now: float, reason: str) -> None:
        s.state, s.ended_at, s.end_reason = "ended", now, reason
