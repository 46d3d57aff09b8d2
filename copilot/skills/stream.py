"""The streaming sub-skill classifier: the paper's LSTM on every tick, at O(1) cost per tick.

The window classifier (``window.py``) answers from the last L = 150 ticks, replayed from a zero
state: 150 LSTM steps per answer. Here ``states`` (2) LSTM states run side by side, restarted
from zero in turn, one every ``stride = L // states`` ticks (75). Each tick steps every state
once and answers from the one restarted longest ago, which has seen the ticks since its restart:
between (states - 1) stride + 1 and states stride <= L of them (76 to 150), inside the 51 to 200
ticks the classifier is trained on (``trainer/train_classifier.py``: chunks from a zero state,
supervised past a 50-tick burn-in). Nothing is approximated: each answer is the trained model on a window from a
zero state, only the window's length varies. Before the first L ticks the answering state has
seen every tick, so the answer is exactly the window classifier's.

``streams`` runs that many classifiers in lockstep, one per run of a batch (``batch.py``): one
tick of all of them is one LSTM step, and each stream's answer is the bits it would be alone.

It reads the pilot's own command u_h, never the blended one: the classifier and the
discriminators judge the pilot, and the co-pilot's commands would judge the MPC.

:func:`restart_of` is the schedule; ``tests/test_stream.py`` checks each answer equals torch on
the window it names.
"""

from __future__ import annotations

import numpy as np

from copilot.conventions import STATE_DIM, WINDOW
from copilot.skills.features import Normaliser
from copilot.skills.lstm import NumpyLstm

__all__ = ["StreamingClassifier", "restart_of"]


def restart_of(tick: int, window: int = WINDOW, states: int = 2) -> int:
    """The tick whose restart the answer at ``tick`` (0-based) starts from: its window is restart..tick."""
    stride = window // states
    return max(0, (tick // stride - (states - 1)) * stride)


class StreamingClassifier:
    """``push(x, u)`` per tick -> (5,) p(z) once ``min_ticks`` ticks were pushed, else None.

    ``push_rows`` is the same for ``streams`` runs at once: (streams, 16) ``[x, u]`` -> (streams, 5).
    """

    def __init__(self, lstm: NumpyLstm, features: Normaliser, min_ticks: int, window: int = WINDOW,
                 states: int = 2, streams: int = 1):
        if not 1 <= states <= window:
            raise ValueError(f"states must be in 1..{window}; got {states}")
        self.lstm, self.features, self.min_ticks = lstm, features, min_ticks
        self.window, self.states, self.stride = window, states, window // states
        self.state = lstm.zeros(streams * states)  # stream s's states are sequences s * states .. s * states + states - 1
        self._row = np.zeros((1, len(features.mean)))
        self.count = 0  # ticks pushed

    def push(self, x: np.ndarray, u: np.ndarray) -> np.ndarray | None:
        self._row[0, :STATE_DIM], self._row[0, STATE_DIM:] = x, u
        probs = self.push_rows(self._row)
        return None if probs is None else probs[0]

    def push_rows(self, rows: np.ndarray) -> np.ndarray | None:
        tick, states = self.count, self.states
        if tick % self.stride == 0:  # this tick restarts one state of every stream
            self.state.restart(slice((tick // self.stride) % states, None, states))
        inputs = (rows - self.features.mean) / self.features.std
        self.lstm.step(np.repeat(inputs, states, axis=0) if states > 1 else inputs, self.state)
        self.count += 1
        if self.count < self.min_ticks:
            return None
        slot = (restart_of(tick, self.window, states) // self.stride) % states
        logits = self.lstm.logits(self.state, slice(slot, None, states)).astype(np.float64)
        p = np.exp(logits - logits.max(axis=1, keepdims=True))
        return p / p.sum(axis=1, keepdims=True)
