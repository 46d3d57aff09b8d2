"""The window classifier, the paper's online form: the LSTM over the last L ticks from a zero state.

Each answer replays the whole window (150 LSTM steps, about 31 M multiply-adds), so it ran
every 5th tick with its answer held between. The co-pilot now classifies with the streaming
classifier (``stream.py``); this one stays as the reference it is measured against
(``bench/decision.py``, ``bench/classifier.py``, ``tests/test_stream.py``).

Before it is full the window is as long as the ticks seen so far; it answers only once it holds
``min_ticks`` of them.
"""

from __future__ import annotations

import numpy as np

from copilot.conventions import FEATURE_DIM, STATE_DIM, WINDOW

__all__ = ["Window", "WindowClassifier"]


class Window:
    """A ring buffer of ``length`` rows of ``[x, u]`` stored twice over, so every view is contiguous."""

    def __init__(self, length: int = WINDOW):
        self.length = length
        self._rows = np.zeros((2 * length, FEATURE_DIM))
        self._next = 0
        self.count = 0  # ticks pushed since the last clear

    def push(self, x: np.ndarray, u: np.ndarray) -> None:
        i = self._next
        for row in (i, i + self.length):
            self._rows[row, :STATE_DIM] = x
            self._rows[row, STATE_DIM:] = u
        self._next = (i + 1) % self.length
        self.count += 1

    def __len__(self) -> int:
        return min(self.count, self.length)

    def view(self) -> np.ndarray:
        """(n, 16) the last n = len(self) ticks, oldest first (a view: copy it to keep it)."""
        n = len(self)
        end = self._next + self.length
        return self._rows[end - n : end]

    def clear(self) -> None:
        self._next = self.count = 0


class WindowClassifier:
    """``push(x, u)`` per tick -> p(z) from ``bundle.classify`` on the window every ``every`` ticks, held between."""

    def __init__(self, bundle, min_ticks: int, every: int = 5):
        self.bundle, self.min_ticks, self.every = bundle, min_ticks, every
        self.window = Window(bundle.window)
        self._probs: np.ndarray | None = None

    def push(self, x: np.ndarray, u: np.ndarray) -> np.ndarray | None:
        self.window.push(x, u)
        if len(self.window) < self.min_ticks:
            return None
        if self._probs is None or self.window.count % self.every == 0:
            self._probs = self.bundle.classify(self.window.view())
        return self._probs
