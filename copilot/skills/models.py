"""The learned skill models (paper II.C, II.D): torch modules the service and the trainer share.

All of them read *normalised* inputs (:class:`copilot.skills.features.Normaliser`); the bundle
applies the statistics, so a module never sees raw units.

* :class:`SubskillClassifier`, eq. (4)-(5): a unidirectional LSTM over a window of ``[x, u]``
  with a linear head to the sub-skill logits at every tick. Trained on chunks from a zero state
  and supervised past a burn-in; online it streams (:mod:`copilot.skills.stream`), each answer
  from 76 to 150 ticks after a zero state, prefixes of the kind it was trained on.
* :class:`Discriminator`, eq. (6)-(11): an MLP with a sigmoid output on one tick. One class
  covers the three variants by its input sizes: the paper's conditional D (``[x, u]`` plus the
  one-hot sub-skill), the SD-SC D (no condition) and ours, the reference-aware conditional D
  (``[x, u]``, the tracking error and the one-hot sub-skill).

Their sizes (:mod:`copilot.skills.shapes`) are torch-free: the service runs numpy forwards of
them (:mod:`copilot.skills.lstm`, :mod:`copilot.skills.mlp`) and never imports this module.
"""

from __future__ import annotations

import torch
from torch import nn

from copilot.skills.shapes import ClassifierShape, DiscriminatorShape

__all__ = ["ClassifierShape", "DiscriminatorShape", "SubskillClassifier", "Discriminator"]


class SubskillClassifier(nn.Module):
    """LSTM sub-skill classifier: (B, T, 16) normalised ``[x, u]`` -> (B, T, 5) logits."""

    def __init__(self, shape: ClassifierShape = ClassifierShape()):
        super().__init__()
        self.shape = shape
        self.lstm = nn.LSTM(shape.inputs, shape.hidden, shape.layers, batch_first=True)
        self.head = nn.Linear(shape.hidden, shape.classes)

    def forward(self, window: torch.Tensor) -> torch.Tensor:
        hidden, _ = self.lstm(window)
        return self.head(hidden)

    def last_logits(self, window: torch.Tensor) -> torch.Tensor:
        """Logits after the last tick only (the online call): the head runs once, not per tick."""
        hidden, _ = self.lstm(window)
        return self.head(hidden[:, -1])


class Discriminator(nn.Module):
    """Per-tick skill discriminator D(x, u [, e] | z) in (0, 1); 1 means expert-like."""

    def __init__(self, shape: DiscriminatorShape = DiscriminatorShape()):
        super().__init__()
        self.shape = shape
        layers: list[nn.Module] = []
        width = shape.inputs + shape.conditions
        for size in shape.hidden:
            layers += [nn.Linear(width, size), nn.ReLU()]
            width = size
        layers.append(nn.Linear(width, 1))
        self.net = nn.Sequential(*layers)

    def logit(self, features: torch.Tensor, condition: torch.Tensor | None = None) -> torch.Tensor:
        """(B,) pre-sigmoid output; ``condition`` (B, conditions) one-hot, None when unconditioned."""
        inputs = features if condition is None else torch.cat([features, condition], dim=-1)
        return self.net(inputs).squeeze(-1)

    def forward(self, features: torch.Tensor, condition: torch.Tensor | None = None) -> torch.Tensor:
        return torch.sigmoid(self.logit(features, condition))
