"""Training sessions: which task the trainee flies, and its clock k (sans-IO, one call per tick).

The MPC needs a reference, so assistance needs a session. ``arm(task, trainee)`` (``copilot
proxy --task C`` or ``POST /session``) arms one. It is **ready** once the vehicle, armed and in
a piloted mode (OFFBOARD, or a stick mode: MANUAL, STABILIZED, ALTCTL), has been within
``start_radius`` of the task's start (the expert distribution's first mean) and slower than
``rest_speed`` for ``rest_ticks`` in a row (held there, not climbing through it), and
**starts** when the vehicle then leaves that sphere: k jumps to the reference's own departure,
the first tick its mean is ``start_radius`` from the start, and from there counts 50 Hz ticks.
Starting on arrival instead would run the clock while the trainee still holds at the start
(``copilot pilot`` holds 3 s after its climb, and a task may open with a hover), and the MPC
would pull the vehicle seconds ahead of the trainee's plan. While ready there is no assistance.
It **ends** at the task's end (k reaches T), or when the vehicle disarms or leaves the piloted
modes (a landing switches PX4 to LAND). An armed session runs once per flight: after it ends it
waits for the vehicle to leave them before it can be ready again. ``arm(..., immediate=True)``
starts it at k = 0 on the next tick, wherever the vehicle is (offline evaluation, where no
vehicle reports its mode).

A task is flown from where the vehicle took off, as ``copilot pilot`` flies it (the tasks
start above the origin; a second flight takes off where the first landed). So ``home`` is the
horizontal position at the vehicle's last arming, and the task's start, the models' positions
and the MPC's reference are all taken relative to it (``relative``); offline it stays 0.

Known limit: a novice whose hover wanders more than ``start_radius`` leaves the sphere before
the task does (the clock then starts early), or never enters it (no session, no assistance).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from copilot.conventions import DT
from copilot.mavlink.state import main_mode_name

__all__ = ["PILOTED_MODES", "Session", "Sessions", "is_piloted"]

PILOTED_MODES = frozenset(("offboard", "manual", "stabilized", "altctl"))
"""PX4 main modes in which the trainee's commands fly the vehicle: a setpoint stream or the sticks."""


def is_piloted(custom_mode: int | None) -> bool:
    return main_mode_name(custom_mode) in PILOTED_MODES


@dataclass
class Session:
    task: str
    trainee: str
    length: int  # T, ticks of the task's expert distribution
    state: str = "armed"  # armed -> ready -> active -> ended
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
    """The one session of this vehicle, for tasks given by their expert mean paths (T, 3), m NED."""

    paths: dict[str, np.ndarray]
    start_radius: float = 1.0  # m
    rest_speed: float = 0.5  # m/s
    rest_ticks: int = 50  # 1 s
    current: Session | None = None
    home: np.ndarray = field(default_factory=lambda: np.zeros(2))  # m N, E where the vehicle last armed
    _left_offboard: bool = field(default=True, repr=False)
    _was_armed: bool = field(default=False, repr=False)
    _resting: int = field(default=0, repr=False)  # consecutive ticks near the start and slow

    def __post_init__(self):
        self.starts = {task: path[0] for task, path in self.paths.items()}
        self.departures = {}  # task -> the first tick its path is start_radius from its start
        for task, path in self.paths.items():
            away = np.nonzero(np.linalg.norm(path - path[0], axis=1) > self.start_radius)[0]
            self.departures[task] = int(away[0]) if len(away) else 0

    def arm(self, task: str, trainee: str = "", immediate: bool = False) -> Session:
        if task not in self.paths:
            raise ValueError(f"unknown task {task!r}; the bundle has {', '.join(sorted(self.paths))}")
        self.current = Session(task, trainee, len(self.paths[task]), immediate=immediate)
        return self.current

    def clear(self) -> None:
        self.current = None

    def tick(self, now: float, x: np.ndarray | None, armed: bool | None, custom_mode: int | None) -> Session | None:
        """Advance by one 50 Hz tick; the active session (k of this tick) or None.

        ``armed`` None means no vehicle status is known (offline): only the task's end ends it.
        """
        if armed and not self._was_armed and x is not None:
            self.home = x[:2].copy()
        self._was_armed = bool(armed)
        flying = armed is None or (armed and is_piloted(custom_mode))
        if not flying:
            self._left_offboard = True
        s = self.current
        if s is None:
            return None
        if s.immediate:
            self._start(s, now, 0)
        elif s.state == "active":
            s.k += 1
            if not flying:
                self._end(s, now, "disarmed or left the piloted modes")
            elif s.k >= s.length:
                self._end(s, now, "task complete")
        elif x is not None and flying:
            near = np.linalg.norm(self.relative(x)[:3] - self.starts[s.task]) <= self.start_radius
            self._resting = self._resting + 1 if near and np.linalg.norm(x[3:6]) < self.rest_speed else 0
            if s.state == "ready" and not near:
                self._start(s, now, self.departures[s.task])
            elif s.state != "ready" and self._resting >= self.rest_ticks and self._left_offboard:
                s.state, s.end_reason = "ready", None
        elif s.state == "ready":
            s.state = "armed"  # it left the piloted modes (or disarmed) before it left the start
        return s if s.state == "active" else None

    def relative(self, x: np.ndarray) -> np.ndarray:
        """``x`` with its position taken from ``home`` (a copy)."""
        x = x.copy()
        x[:2] -= self.home
        return x

    def _start(self, s: Session, now: float, k: int) -> None:
        s.state, s.k, s.started_at, s.end_reason, s.immediate = "active", k, now, None, False
        self._left_offboard = False

    @staticmethod
    def _end(s: Session, now: float, reason: str) -> None:
        s.state, s.ended_at, s.end_reason = "ended", now, reason
