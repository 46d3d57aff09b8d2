"""A numpy forward of :class:`copilot.skills.models.SubskillClassifier`, one tick at a time, without torch.

At batch 1 or 2 a torch LSTM step costs tens of microseconds of dispatch per call; the same few
small matrix products in numpy take less (``bench/skills.py`` prints both). The weights are
copied out of the trained module in float32, as torch runs them: a step reads all of them
(about 0.8 MB), so float64 would double the memory traffic that bounds it.
``tests/test_stream.py`` checks the outputs agree with torch.

Each layer is one matrix product and one ``tanh``: its input and its own previous h sit side by
side in one row (``LstmState.rows``), multiplied by the stacked ``[W_ih; W_hh]``; and since
torch's gate order is (i, f, g, o) and sigmoid(v) = (1 + tanh(v / 2)) / 2, the i, f and o
weights are stored halved.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from copilot.skills.rowwise import narrow, product

__all__ = ["LstmState", "NumpyLstm"]


@dataclass
class LstmState:
    """``batch`` sequences' states: per layer ``[input, h]`` rows (batch, in + hidden) and c (batch, hidden)."""

    rows: list[np.ndarray]
    c: list[np.ndarray]

    def restart(self, sequence: int | slice) -> None:
        """Sequence(s) ``sequence`` back to the zero state (its next step is its first)."""
        for rows, c in zip(self.rows, self.c):
            rows[sequence] = 0.0
            c[sequence] = 0.0


class NumpyLstm:
    """Stacked LSTM plus linear head: ``step`` advances an :class:`LstmState` in place."""

    def __init__(self, state: dict[str, np.ndarray]):
        """From the classifier's weights by name (``lstm.weight_ih_l0``, ..., ``head.bias``), as a bundle holds them."""
        hidden = state["lstm.weight_hh_l0"].shape[1]
        half = np.ones(4 * hidden)
        half[:2 * hidden] = half[3 * hidden:] = 0.5  # i, f and o go through a sigmoid
        self.hidden, self.inputs = hidden, state["lstm.weight_ih_l0"].shape[1]
        self.weights, self.biases = [], []
        for layer in range(sum(name.startswith("lstm.weight_ih_l") for name in state)):
            w_ih, w_hh, b_ih, b_hh = (np.asarray(state[f"lstm.{name}_l{layer}"], dtype=np.float64)
                                      for name in ("weight_ih", "weight_hh", "bias_ih", "bias_hh"))
            stacked = np.hstack([w_ih, w_hh]) * half[:, None]  # (4 hidden, in + hidden)
            self.weights.append(np.ascontiguousarray(stacked.T, dtype=np.float32))
            self.biases.append(((b_ih + b_hh) * half).astype(np.float32))
        self.head_weight = np.ascontiguousarray(state["head.weight"], dtype=np.float32)  # (classes, hidden)
        self.head_bias = np.asarray(state["head.bias"], dtype=np.float32)

    def zeros(self, batch: int) -> LstmState:
        """Fresh states for ``batch`` sequences: the zero state the classifier was trained from."""
        return LstmState([np.zeros((batch, len(w)), dtype=np.float32) for w in self.weights],
                         [np.zeros((batch, self.hidden), dtype=np.float32) for _ in self.weights])

    def step(self, inputs: np.ndarray, state: LstmState) -> None:
        """Feed one normalised tick: ``inputs`` (features,) to every sequence of ``state``, or (sequences, features)."""
        n = self.hidden
        state.rows[0][:, :self.inputs] = inputs
        for layer, (rows, c) in enumerate(zip(state.rows, state.c)):
            gates = np.tanh(product(rows, self.weights[layer]) + self.biases[layer])  # i, f, o halved: sig = (1 + t) / 2
            sig = 0.5 * gates + 0.5
            c *= sig[:, n:2 * n]
            c += sig[:, :n] * gates[:, 2 * n:3 * n]
            h = sig[:, 3 * n:] * np.tanh(c)
            rows[:, -n:] = h
            if layer + 1 < len(state.rows):
                state.rows[layer + 1][:, :n] = h

    def logits(self, state: LstmState, sequence: int | slice) -> np.ndarray:
        """(classes,) head output on sequence ``sequence``'s last-layer h; (n, classes) for a slice of n."""
        return narrow(state.rows[-1][sequence, -self.hidden:], self.head_weight) + self.head_bias
