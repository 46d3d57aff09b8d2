"""A numpy forward of :class:`copilot.skills.models.Discriminator` for one tick at a time.

A torch call on a (5, 21) batch costs tens of microseconds of dispatch per layer; the same
four small matrix products in numpy take a few (``bench/skills.py`` prints both). The weights
are the trained module's, as the bundle holds them; ``tests/test_skill_models.py`` checks the
outputs agree.
"""

from __future__ import annotations

import numpy as np

from copilot.skills.rowwise import narrow, product

__all__ = ["NumpyMlp"]


class NumpyMlp:
    """ReLU layers then a sigmoid, float64: ``(B, in) -> (B,)`` in (0, 1), each row the same whatever B."""

    def __init__(self, weights: list[np.ndarray], biases: list[np.ndarray]):
        self.weights = [np.ascontiguousarray(w.T, dtype=np.float64) for w in weights[:-1]]  # (in, out)
        self.last = np.asarray(weights[-1], dtype=np.float64)  # (1, in): a narrow product (``rowwise``)
        self.biases = [np.asarray(b, dtype=np.float64) for b in biases]

    @classmethod
    def from_state(cls, state: dict[str, np.ndarray]) -> NumpyMlp:
        """From a discriminator's weights by name (``net.<i>.weight``, ``net.<i>.bias``), as a bundle holds them."""
        layers = sorted({int(name.split(".")[1]) for name in state})
        return cls([state[f"net.{i}.weight"] for i in layers], [state[f"net.{i}.bias"] for i in layers])

    def __call__(self, inputs: np.ndarray) -> np.ndarray:
        h = inputs
        for w, b in zip(self.weights, self.biases):
            h = np.maximum(product(h, w) + b, 0.0)
        logit = (narrow(h, self.last) + self.biases[-1])[:, 0]
        return 1.0 / (1.0 + np.exp(-logit))
