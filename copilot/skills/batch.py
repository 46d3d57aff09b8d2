"""Decision cores stepped in lockstep, their skill models run once for all of them.

Evaluation flies many runs side by side (``trainer/eval_campaign.py``). Each run keeps its own
:class:`DecisionCore` (session, scores, authority, MPC: everything that makes a decision), and a
tick of the batch is each core's ``begin``, then one streaming-classifier step for every run
and one call per discriminator in use, then each core's ``finish``: the same two halves
``DecisionCore.step`` runs around the same model calls for one run. The products are row-exact
(``rowwise.py``), so every decision is the one its core would make alone; ``tests/test_batch.py``
checks it decision by decision. The MPC stays per run: its solve is sequential work of its own.

The batch owns the classifier state of its scored cores (those with a bundle), one stream each,
so a core in a batch is stepped only by the batch, every tick, with telemetry (offline).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from copilot.skills.decision import Decision, DecisionCore

__all__ = ["DecisionBatch"]


class DecisionBatch:
    """``step(now, x (N, 12), u_h (N, 4))`` -> N decisions, one per core, in order."""

    def __init__(self, cores: Sequence[DecisionCore]):
        self.cores = list(cores)
        self.scored = [i for i, core in enumerate(self.cores) if core.bundle is not None]
        bundles = {id(self.cores[i].bundle) for i in self.scored}
        windows = {self.cores[i].config.min_window for i in self.scored}
        if len(bundles) > 1 or len(windows) > 1:
            raise ValueError("a batch's cores share one bundle and one min_window")
        self.bundle = self.cores[self.scored[0]].bundle if self.scored else None
        self.classifier = None if self.bundle is None else self.bundle.streaming(windows.pop(), len(self.scored))

    def step(self, now: float, x: np.ndarray, u_h: np.ndarray) -> list[Decision]:
        pending = [core.begin(now, x[i], u_h[i]) for i, core in enumerate(self.cores)]
        probs, d = self._models([pending[i] for i in self.scored])
        judged = dict(zip(self.scored, zip(probs, d)))
        return [core.finish(p, *judged.get(i, (None, None))) for i, (core, p) in enumerate(zip(self.cores, pending))]

    def _models(self, pending: list) -> tuple[list, np.ndarray]:
        """The classifier's p(z) (None before ``min_window``) and the discriminators' (n, 5) for ``pending``."""
        if not pending:
            return [], np.empty((0, 0))
        x, u = np.stack([p.x for p in pending]), np.stack([p.u_h for p in pending])
        d = np.empty((len(pending), len(self.bundle.subskills)))
        names = np.array([p.discriminator for p in pending])
        for name in dict.fromkeys(names):
            rows = np.flatnonzero(names == name)
            error = np.stack([pending[i].error for i in rows]) if name == "reference" else None
            d[rows] = self.bundle.score_rows(name, x[rows], u[rows], error)
        probs = self.classifier.push_rows(np.hstack([x, u]))
        return [None] * len(pending) if probs is None else list(probs), d
