"""The classifier's window: the last L ticks of ``[x, u_h]``, oldest first.

It always holds the pilot's own command u_h, never the blended one: the classifier and the
discriminators judge the pilot, and a window of the co-pilot's commands would judge the MPC.

Before it is full the window is as long as the ticks seen so far; the decision core
classifies only once it holds ``min_ticks`` of them (``DecisionConfig.min_window``).
"""

from __future__ import annotations

import numpy as np

from copilot.conventions import FEATURE_DIM, STATE_DIM, WINDOW

__all__ = ["Window"]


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
