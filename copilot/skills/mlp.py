"""A numpy forward of :class:`copilot.skills.models.Discriminator` for one tick at a time.

A torch call on a (5, 21) batch costs tens of microseconds of dispatch per layer; the same
four small matrix products in numpy take a few (``bench/skills.py`` prints both). The weights
are copied out of the trained module; ``tests/test_skill_models.py`` checks the outputs agree.
"""

from __future__ import annotations

import numpy as np
from torch import nn

__all__ = ["NumpyMlp"]


class NumpyMlp:
    """ReLU layers then a sigmoid, float64: ``(B, in) -> (B,)`` in (0, 1)."""

    def __init__(self, weights: list[np.ndarray], biases: list[np.ndarray]):
        self.weights = [np.ascontiguousarray(w.T, dtype=np.float64) for w in weights]  # (in, out)
        self.biases = [np.asarray(b, dtype=np.float64) for b in biases]

    @classmethod
    def from_module(cls, net: nn.Sequential) -> NumpyMlp:
        linear = [m for m in net if isinstance(m, nn.Linear)]
        return cls([m.weight.detach().numpy() for m in linear], [m.bias.detach().numpy() for m in linear])

    def __call__(self, inputs: np.ndarray) -> np.ndarray:
        h = inputs
        for w, b in zip(self.weights[:-1], self.biases[:-1]):
            h = np.maximum(h @ w + b, 0.0)
        logit = (h @ self.weights[-1] + self.biases[-1])[:, 0]
        return 1.0 / (1.0 + np.exp(-logit))
