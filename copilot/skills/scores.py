"""Smoothed skill scores: one per sub-skill (MD-SC) or one global (SD-SC).

A discriminator scores one tick; one tick of a human hand is noise. Each score is an
exponential moving average with time constant ``tau_s``::

    s <- s + b (d - s),   b = w (1 - exp(-dt / tau_s))

where ``d`` is the tick's discriminator output and ``w`` in [0, 1] the weight of the update.
A score's first update sets it to ``d`` (nothing to average yet); before that it is None.
(Under ``weight`` a score is seeded only on a tick where its sub-skill is the argmax.)
Each sub-skill keeps its own score while another is active, so a sub-skill the pilot returns
to resumes the score it had, rather than inheriting the last sub-skill's.

Confidence. Under a mismatched sub-skill the condition-aware loss (paper eq. 8) drives D low,
so a wrong z gives a confidently wrong score. Three rules, selectable so evaluation can
compare them:

* ``argmax`` (the paper): update the most probable sub-skill's score with D under it, w = 1;
* ``gate`` (default): the same, but only when the classifier's top probability is at least
  ``min_confidence`` and z has been the argmax for ``min_stable_s`` (not near a switch);
  otherwise nothing is updated and every score holds;
* ``weight``: every sub-skill's score moves towards D under it with w = p(z | window), so an
  unsure classifier moves each score a little and a sure one moves its own fully.

The score used for authority is the argmax sub-skill's (its smoothed value), or the global
score for SD-SC.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from copilot.conventions import CONFIDENCE_RULES, SUBSKILLS

__all__ = ["CONFIDENCE_RULES", "ScoreConfig", "SmoothedScore", "SubskillScores"]


@dataclass(frozen=True)
class ScoreConfig:
    tau_s: float = 1.0
    """s, time constant of the moving average (the paper's score window is 3 s; this is its third)."""
    confidence: str = "gate"
    """How classifier uncertainty enters: gate, weight or argmax (module docstring)."""
    min_confidence: float = 0.6
    """Gate: lowest top probability of the classifier at which a score is updated."""
    min_stable_s: float = 0.2
    """Gate: s the argmax must have held before its score is updated."""

    def __post_init__(self):
        if self.confidence not in CONFIDENCE_RULES:
            raise ValueError(f"confidence must be one of {', '.join(CONFIDENCE_RULES)}; got {self.confidence!r}")
        if not self.tau_s > 0:
            raise ValueError(f"tau_s must be > 0; got {self.tau_s}")


class SmoothedScore:
    """One exponential moving average of per-tick scores (SD-SC's global proficiency)."""

    def __init__(self, tau_s: float):
        self.tau_s = tau_s
        self.value: float | None = None

    def update(self, d: float, dt: float, weight: float = 1.0) -> float:
        if self.value is None:
            self.value = float(d)
        else:
            self.value += weight * (1.0 - math.exp(-dt / self.tau_s)) * (float(d) - self.value)
        return self.value


class SubskillScores:
    """The five smoothed per-sub-skill scores under one confidence rule."""

    def __init__(self, config: ScoreConfig = ScoreConfig()):
        self.config = config
        self.scores = [SmoothedScore(config.tau_s) for _ in SUBSKILLS]
        self._argmax: int | None = None
        self._argmax_since = -math.inf

    def update(self, probs: np.ndarray, d: np.ndarray, dt: float, now: float) -> tuple[int, bool]:
        """Fold one tick in: classifier ``probs`` (5,), D under each sub-skill ``d`` (5,).

        Returns the argmax sub-skill and whether any score was updated.
        """
        z = int(np.argmax(probs))
        if z != self._argmax:
            self._argmax, self._argmax_since = z, now
        rule = self.config.confidence
        if rule == "weight":
            for i, (score, p, dz) in enumerate(zip(self.scores, probs, d)):
                if score.value is not None or i == z:  # a score is first seeded by its own argmax tick
                    score.update(dz, dt, float(p))
            return z, True
        if rule == "gate" and (probs[z] < self.config.min_confidence or now - self._argmax_since < self.config.min_stable_s - 1e-9):
            return z, False
        self.scores[z].update(d[z], dt)
        return z, True

    def values(self) -> list[float | None]:
        return [s.value for s in self.scores]
