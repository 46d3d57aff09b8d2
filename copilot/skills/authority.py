"""Control authority alpha from a skill score: the paper's mapping and ours (paper II.E).

``PaperAuthority`` is the step map of paper II.E: ``s <= 0.3 -> 0.1``, ``<= 0.7 -> 0.5``, else
``1.0`` (``copilot.conventions``). A score near a threshold flips alpha every tick it crosses,
and a pilot whose stick suddenly weighs ten times less cannot tell why: the mode confusion the
paper warns of. ``SmoothAuthority`` keeps the same levels and thresholds but

* leaves a level only when the score is ``hysteresis`` past the threshold,
* stays at a level at least ``min_dwell_s`` before the next change,
* moves alpha towards the level's value at most ``slew_per_s`` per second.

Its defaults are the setting ``bench/authority.py`` picks on the pilots held out of training:
at most 15 level switches per minute while giving up at most 10% of the step map's error
reduction (figures in docs/evaluation.md).

Both take ``update(score, now) -> alpha``; ``score`` None (nothing to judge yet) targets full
authority, 1.0. They are sans-IO: time is passed in. Evaluation chooses which one ships. The
thresholds and levels default to the paper's and can come from a bundle's manifest, where a
bundle whose scores are calibrated differently says so.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

from copilot.conventions import AUTHORITY_LEVELS, SCORE_THRESHOLDS

__all__ = ["PaperAuthority", "SmoothAuthority", "AUTHORITIES"]


@dataclass
class PaperAuthority:
    """The paper's step mapping, memoryless."""

    thresholds: tuple[float, ...] = SCORE_THRESHOLDS
    """Upper score bounds of each level but the last."""
    levels: tuple[float, ...] = AUTHORITY_LEVELS
    """alpha at each level, the last full authority (1.0)."""

    name = "paper"

    def update(self, score: float | None, now: float) -> float:
        return 1.0 if score is None else self.levels[bisect.bisect_left(self.thresholds, score)]

    def reset(self) -> None:
        pass


@dataclass
class SmoothAuthority:
    """The step mapping with hysteresis, a minimum dwell and a slew limit (module docstring)."""

    thresholds: tuple[float, ...] = SCORE_THRESHOLDS
    """Upper score bounds of each level but the last."""
    levels: tuple[float, ...] = AUTHORITY_LEVELS
    """alpha at each level, the last full authority (1.0)."""
    hysteresis: float = 0.1
    """Score margin past a threshold before the level changes."""
    min_dwell_s: float = 0.5
    """s at a level before it may change again."""
    slew_per_s: float = 1.0
    """Largest change of alpha per second (0.1 -> 1.0 takes 0.9 s)."""

    name = "smooth"

    def __post_init__(self):
        self.reset()

    def reset(self) -> None:
        self.level = len(self.levels) - 1
        self.alpha = 1.0
        self._since = -math.inf
        self._last: float | None = None

    def update(self, score: float | None, now: float) -> float:
        target = len(self.levels) - 1 if score is None else self._hysteretic(score)
        if target != self.level and now - self._since >= self.min_dwell_s:
            self.level, self._since = target, now
        dt = 0.0 if self._last is None else max(0.0, now - self._last)
        self._last = now
        goal = self.levels[self.level]
        step = self.slew_per_s * dt
        self.alpha = min(goal, self.alpha + step) if goal > self.alpha else max(goal, self.alpha - step)
        return self.alpha

    def _hysteretic(self, score: float) -> int:
        """The level for ``score``, kept while the score stays within ``hysteresis`` of its bounds."""
        level = self.level
        while level > 0 and score <= self.thresholds[level - 1] - self.hysteresis:
            level -= 1
        while level < len(self.levels) - 1 and score > self.thresholds[level] + self.hysteresis:
            level += 1
        return level


AUTHORITIES = {"paper": PaperAuthority, "smooth": SmoothAuthority}
"""Selectable authority mappings by name (``--authority``)."""
