"""Training sessions: which task the trainee flies, and its clock k (sans-IO, one call per tick).

The MPC needs a reference, so assistance needs a session. ``arm(task, trainee)`` (``copilot
proxy --task C``, ``POST /session``) arms one, and from there it runs by itself, for a person
with a gamepad as for a script:

* **armed**: waiting for the vehicle to fly (armed, in a piloted mode: OFFBOARD, or a stick
  mode: MANUAL, STABILIZED, ALTCTL);
* **guiding**: it flies. The MPC holds the task's start (the expert distribution at k = 0) at
  the authority the trainee's scores give, so a trainee who cannot hold still is brought
  there rather than left to wander;
* **countdown**: it has held within ``start_radius`` of the start, slower than
  ``rest_speed``, for ``rest_ticks`` in a row. ``countdown_ticks`` later (3 s, said each second
  over STATUSTEXT) the task starts;
* **active**: k counts 50 Hz ticks from 0, the task's first tick;
* **ended**: at the task's end, when the vehicle disarms or leaves the piloted modes (a
  failsafe, a landing), or when the pilot has been silent for ``silence_s`` (``silence``). It stays ended:
  the next flight needs a new arm (the API, ``--task`` at start-up, ``copilot pilot
  --copilot-api``).

``go()`` (the instructor's ``POST /session/start``) starts it on the next tick from armed,
guiding or countdown; ``arm(..., immediate=True)`` arms and starts it at once, wherever the
vehicle is (offline evaluation, where no vehicle reports its mode). Leaving the piloted modes before
the start sends a guided session back to armed. What the trainee must be told (where the task
stands, the countdown, the go) queues in ``announcements`` for the service to send.

A task is flown from where the vehicle took off, as ``copilot pilot`` flies it (the tasks
start above the origin; a second flight takes off where the first landed). So ``home`` is the
horizontal position at the vehicle's last arming, and the task's start, the models' positions
and the MPC's reference are all taken relative to it (``relative``); offline it stays 0.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np

from copilot.conventions import DT, go_text, guide_text
from copilot.mavlink.state import main_mode_name

__all__ = ["PILOTED_MODES", "Session", "Sessions", "is_piloted"]

PILOTED_MODES = frozenset(("offboard", "manual", "stabilized", "altctl"))
"""PX4 main modes in which the trainee's commands fly the vehicle: a setpoint stream or the sticks."""
TICKS_PER_S = round(1 / DT)


def is_piloted(custom_mode: int | None) -> bool:
    return main_mode_name(custom_mode) in PILOTED_MODES


@dataclass
class Session:
    task: str
    trainee: str
    length: int  # T, ticks of the task's expert distribution
    state: str = "armed"  # armed -> guiding -> countdown -> active -> ended
    immediate: bool = False  # start on the next tick, whatever the vehicle does
    k: int | None = None
    countdown: int | None = None  # ticks left before the start
    started_at: float | None = None
    ended_at: float | None = None
    end_reason: str | None = None

    def as_dict(self) -> dict:
        return {"task": self.task, "trainee": self.trainee, "state": self.state, "k": self.k, "length": self.length,
                "t": None if self.k is None else self.k * DT, "end_reason": self.end_reason,
                "countdown_s": None if self.countdown is None else self.countdown * DT}


@dataclass
class Sessions:
    """The one session of this vehicle, for tasks given by their expert mean paths (T, 3), m NED."""

    paths: dict[str, np.ndarray]
    start_radius: float = 1.0  # m
    rest_speed: float = 0.5  # m/s
    rest_ticks: int = 50  # 1 s
    countdown_ticks: int = 3 * TICKS_PER_S
    silence_s: float = 2.0  # s without a pilot command that end an active session
    current: Session | None = None
    home: np.ndarray = field(default_factory=lambda: np.zeros(2))  # m N, E where the vehicle last armed
    announcements: deque[str] = field(default_factory=lambda: deque(maxlen=16))  # for the trainee (``take``)
    _was_armed: bool = field(default=False, repr=False)
    _resting: int = field(default=0, repr=False)  # consecutive ticks near the start and slow

    def __post_init__(self):
        self.starts = {task: path[0] for task, path in self.paths.items()}

    def arm(self, task: str, trainee: str = "", immediate: bool = False) -> Session:
        if task not in self.paths:
            raise ValueError(f"unknown task {task!r}; the bundle has {', '.join(sorted(self.paths))}")
        self.current = Session(task, trainee, len(self.paths[task]), immediate=immediate)
        self._resting = 0
        return self.current

    def go(self) -> Session:
        """Start the armed session on the next tick; ValueError if there is none to start."""
        s = self.current
        if s is None or s.state in ("active", "ended"):
            raise ValueError("no session waiting to start: " + ("none armed (POST /session)" if s is None
                                                                  else f"it is {s.state}"))
        s.immediate = True
        return s

    def clear(self) -> None:
        self.current = None

    def take(self) -> list[str]:
        """The announcements queued since the last call."""
        said = list(self.announcements)
        self.announcements.clear()
        return said

    @property
    def guiding(self) -> bool:
        """Whether the MPC should hold the task's start (the trainee is flying to it, or counting down)."""
        return self.current is not None and self.current.state in ("guiding", "countdown")

    def tick(self, now: float, x: np.ndarray | None, armed: bool | None, custom_mode: int | None) -> Session | None:
        """Advance by one 50 Hz tick; the active session (k of this tick) or None.

        ``armed`` None means no vehicle status is known (offline): only the task's end ends it.
        """
        if armed and not self._was_armed and x is not None:
            self.home = x[:2].copy()
        self._was_armed = bool(armed)
        flying = armed is None or (armed and is_piloted(custom_mode))
        s = self.current
        if s is None or s.state == "ended":
            return None
        if s.immediate:
            self._start(s, now)
        elif s.state == "active":
            s.k += 1
            if not flying:
                self._end(s, now, "disarmed or left the piloted modes")
            elif s.k >= s.length:
                self._end(s, now, "task complete")
        elif not flying:
            s.state, s.countdown, self._resting = "armed", None, 0
        elif s.state == "armed":
            s.state = "guiding"
            self.announcements.append(guide_text(s.task))
        elif s.state == "guiding" and x is not None:
            near = np.linalg.norm(self.relative(x)[:3] - self.starts[s.task]) <= self.start_radius
            self._resting = self._resting + 1 if near and np.linalg.norm(x[3:6]) < self.rest_speed else 0
            if self._resting >= self.rest_ticks:
                s.state, s.countdown = "countdown", self.countdown_ticks
        if s.state == "countdown":
            if s.countdown % TICKS_PER_S == 0:
                self.announcements.append(f"co-pilot: task {s.task} in {s.countdown // TICKS_PER_S}")
            s.countdown -= 1
            if s.countdown <= 0:
                self._start(s, now)
        return s if s.state == "active" else None

    def silence(self, now: float, silent_for: float) -> Session | None:
        """The pilot has sent nothing for ``silent_for`` s: an active session ends past ``silence_s``
        (returned then), a guided one goes back to armed."""
        s = self.current
        if s is None or silent_for < self.silence_s or s.state in ("armed", "ended"):
            return None
        if s.state != "active":
            s.state, s.countdown, self._resting = "armed", None, 0
            return None
        self._end(s, now, f"pilot silent for {self.silence_s:g} s")
        return s

    def relative(self, x: np.ndarray) -> np.ndarray:
        """``x`` with its position taken from ``home`` (a copy)."""
        x = x.copy()
        x[:2] -= self.home
        return x

    def _start(self, s: Session, now: float) -> None:
        s.state, s.k, s.countdown, s.started_at, s.end_reason, s.immediate = "active", 0, None, now, None, False
        self.announcements.append(go_text(s.task))

    def _end(self, s: Session, now: float, reason: str) -> None:
        s.state, s.ended_at, s.end_reason = "ended", now, reason
        self.announcements.append(f"co-pilot: task {s.task} ended: {reason}"[:50])
