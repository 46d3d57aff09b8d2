"""A finished session's summary, accumulated one decision at a time (sans-IO, O(1) per tick).

``SummaryAccumulator.add(decision)`` takes each tick of an active session (``decision.k`` not
None); ``summary(end_reason)`` gives the ``SessionSummary`` the store keeps. What is kept:

- the session's trainee, task, start (UTC wall time, passed in) and duration (its ticks x 50 Hz:
  flight time, so a sped-up simulator's session lasts as long as the task, not the wall clock),
  and how far into the task it got (the last tick's k + 1 over the task's length: a landing
  a few ticks before the end still reads as the whole task, whatever the end reason says);
- per sub-skill, as the classifier named it tick by tick: seconds in it, the mean of the score
  alpha came from (``decision.score``: the sub-skill's own score under md-sc, the global one under
  sd-sc), the mean assistance (1 - alpha) and the position RMSE;
- over the session: mean assistance, position RMSE, the modes flown (a mode switched mid-session
  is listed too), the bundle that scored it (scores of different bundles do not compare), and
  what the trainee flew with: each input and vehicle mode seen, as "sticks/stabilized".

The tracking error is the evaluation's position error (``trainer/eval_campaign.py``), taken
online against the bundle's expert reference at the session's tick (``reference_of``: the
expert mean path, which the expert runs track closely), from where the vehicle took off as
``decision.x`` is. Ticks before the classifier's first answer (about 1 s) count in the totals
and in no sub-skill.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from datetime import datetime

import numpy as np

from copilot.conventions import DT, SUBSKILLS

__all__ = ["SessionSummary", "SubskillSummary", "SummaryAccumulator"]


@dataclass(frozen=True)
class SubskillSummary:
    seconds: float
    mean_score: float | None  # None where no tick of it had a score
    mean_assistance: float
    tracking_rmse_m: float | None  # None where no tick of it had a state


@dataclass(frozen=True)
class SessionSummary:
    trainee: str
    task: str
    started: datetime  # UTC
    duration_s: float
    ticks: int
    task_fraction: float  # (last k + 1) / T
    mean_assistance: float
    tracking_rmse_m: float | None
    modes: tuple[str, ...]
    bundle: str | None
    end_reason: str
    subskills: dict[str, SubskillSummary]  # only the sub-skills flown
    inputs: tuple[str, ...] = ()  # "input/vehicle mode" in the order first flown ("sticks/stabilized")


@dataclass
class _Sums:
    ticks: int = 0
    assistance: float = 0.0
    scored: int = 0
    score: float = 0.0
    tracked: int = 0
    squared_error: float = 0.0

    def add(self, assistance: float, score: float | None, squared_error: float | None) -> None:
        self.ticks += 1
        self.assistance += assistance
        if score is not None:
            self.scored += 1
            self.score += score
        if squared_error is not None:
            self.tracked += 1
            self.squared_error += squared_error

    @property
    def rmse(self) -> float | None:
        return math.sqrt(self.squared_error / self.tracked) if self.tracked else None


@dataclass
class SummaryAccumulator:
    """Sums of one session's decisions; ``reference`` is (T, >=3), the task's position per tick, m NED."""

    trainee: str
    task: str
    started: datetime
    reference: np.ndarray
    bundle: str | None = None
    _total: _Sums = field(default_factory=_Sums)
    _by_subskill: dict[str, _Sums] = field(default_factory=lambda: {s: _Sums() for s in SUBSKILLS})
    _modes: dict[str, None] = field(default_factory=dict)  # in the order first flown
    _inputs: dict[str, None] = field(default_factory=dict)  # likewise
    _last_k: int = -1

    @property
    def ticks(self) -> int:
        return self._total.ticks

    def add(self, decision) -> None:
        """One tick of the active session (a ``Decision`` with ``k`` set)."""
        squared_error = None
        if decision.x is not None:
            ref = self.reference[min(decision.k, len(self.reference) - 1)]
            squared_error = ((decision.x[0] - ref[0]) ** 2 + (decision.x[1] - ref[1]) ** 2
                             + (decision.x[2] - ref[2]) ** 2)
        assistance = decision.assistance
        self._total.add(assistance, None, squared_error)
        if decision.subskill is not None:
            self._by_subskill[decision.subskill].add(assistance, decision.score, squared_error)
        self._modes.setdefault(decision.mode)
        self._inputs.setdefault(f"{decision.input}/{decision.vehicle_mode or '?'}")
        self._last_k = decision.k

    def summary(self, end_reason: str) -> SessionSummary:
        total = self._total
        subskills = {
            name: SubskillSummary(sums.ticks * DT, sums.score / sums.scored if sums.scored else None,
                                  sums.assistance / sums.ticks, sums.rmse)
            for name, sums in self._by_subskill.items() if sums.ticks}
        return SessionSummary(
            trainee=self.trainee, task=self.task, started=self.started, duration_s=total.ticks * DT,
            ticks=total.ticks, task_fraction=min(1.0, (self._last_k + 1) / len(self.reference)),
            mean_assistance=total.assistance / total.ticks if total.ticks else 0.0,
            tracking_rmse_m=total.rmse, modes=tuple(self._modes), bundle=self.bundle, end_reason=end_reason,
            subskills=subskills, inputs=tuple(self._inputs))
