"""The plan's sub-skill as z (``md-sc-plan``): inside a session the task, hence its designed
sub-skill at tick k, is known, so z need not be inferred from the pilot's own motion.

A classifier that infers z from the window can be fooled exactly where conditioning matters: a
hover flown with an unwanted yaw looks like a turn, and a turn's score would then rate it
expert. The plan cannot be fooled this way. The plan is wrong where the trainee is off it (ahead,
behind, or doing something else for a while); ``override_s`` then lets the classifier take over
once it has disagreed with the plan for that long without a break. The scores fold the chosen
z in as a certain one-hot, or the classifier's p(z) while it overrides (sans-IO, one call per tick).
"""

from __future__ import annotations

import numpy as np

from copilot.conventions import DT, SUBSKILLS

__all__ = ["PlannedSubskill"]


class PlannedSubskill:
    """Per tick: the p(z) the sub-skill scores fold in, from the plan or the overriding classifier."""

    def __init__(self, override_s: float | None):
        self.override_s = override_s
        self._disagreeing = 0  # consecutive ticks the classifier's argmax was not the plan's z

    def reset(self) -> None:
        self._disagreeing = 0

    def probs(self, planned: int, classified: np.ndarray | None) -> np.ndarray:
        """The plan's one-hot for sub-skill index ``planned``, or ``classified`` (p(z), None before the
        classifier's first window) once it has disagreed with the plan for ``override_s``."""
        disagrees = classified is not None and int(np.argmax(classified)) != planned
        self._disagreeing = self._disagreeing + 1 if disagrees else 0
        if self.override_s is not None and self._disagreeing * DT >= self.override_s - 1e-9:
            return classified
        one_hot = np.zeros(len(SUBSKILLS))
        one_hot[planned] = 1.0
        return one_hot
