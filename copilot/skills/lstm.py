"""A numpy forward of :class:`copilot.skills.models.SubskillClassifier`, one tick at a time.

At batch 1 or 2 a torch LSTM step costs tens of microseconds of dispatch; the same few small
matrix products in numpy take less (``bench/skills.py`` prints both). The weights are copied
out of the trained module in float64; ``tests/test_stream.py`` checks the outputs agree.

Each layer's gates come from one ``tanh``: torch's gate order is (i, f, g, o) and
sigmoid(v) = (1 + tanh(v / 2)) / 2, so the i, f and o rows are stored halved.
"""

from __future__ import annotations

import numpy as np

from copilot.skills.models import SubskillClassifier

__all__ = ["NumpyLstm"]


class NumpyLstm:
    """Stacked LSTM plus linear head: ``step`` advances states ``(layers, B, hidden)`` in place."""

    def __init__(self, classifier: SubskillClassifier):
        lstm, hidden = classifier.lstm, classifier.shape.hidden
        half = np.ones(4 * hidden)
        half[:2 * hidden] = half[3 * hidden:] = 0.5  # i, f and o go through a sigmoid
        self.hidden, self.layers = hidden, classifier.shape.layers
        self.input_weights, self.hidden_weights, self.biases = [], [], []
        for layer in range(self.layers):
            w_ih, w_hh, b_ih, b_hh = (getattr(lstm, f"{name}_l{layer}").detach().double().numpy()
                                      for name in ("weight_ih", "weight_hh", "bias_ih", "bias_hh"))
            self.input_weights.append(np.ascontiguousarray((w_ih * half[:, None]).T))  # (in, 4 hidden)
            self.hidden_weights.append(np.ascontiguousarray((w_hh * half[:, None]).T))
            self.biases.append((b_ih + b_hh) * half)
        self.head_weight = np.ascontiguousarray(classifier.head.weight.detach().double().numpy().T)
        self.head_bias = classifier.head.bias.detach().double().numpy()

    def zeros(self, batch: int) -> tuple[np.ndarray, np.ndarray]:
        """Fresh (h, c) for ``batch`` sequences: the zero state the classifier was trained from."""
        return np.zeros((self.layers, batch, self.hidden)), np.zeros((self.layers, batch, self.hidden))

    def step(self, inputs: np.ndarray, h: np.ndarray, c: np.ndarray) -> None:
        """Feed one normalised tick ``inputs`` (features,), the same to every sequence of (h, c)."""
        n = self.hidden
        below = inputs
        for layer in range(self.layers):
            gates = np.tanh(below @ self.input_weights[layer] + h[layer] @ self.hidden_weights[layer]
                            + self.biases[layer])
            sig = 0.5 + 0.5 * gates
            c[layer] *= sig[:, n:2 * n]
            c[layer] += sig[:, :n] * gates[:, 2 * n:3 * n]
            h[layer] = sig[:, 3 * n:] * np.tanh(c[layer])
            below = h[layer]

    def logits(self, top: np.ndarray) -> np.ndarray:
        """(classes,) head output on the last layer's hidden state ``top`` (hidden,)."""
        return top @ self.head_weight + self.head_bias
