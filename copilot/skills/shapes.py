"""Sizes of the learned skill models and the tensors each holds, without torch.

The service checks and loads a bundle's weights as numpy arrays against these, so it never
imports torch (``bench/startup.py``: importing torch alone takes seconds and a few hundred MB).
The names are the torch modules' ``state_dict`` keys (:mod:`copilot.skills.models`; a test checks).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from itertools import pairwise

from copilot.conventions import FEATURE_DIM, SUBSKILLS

__all__ = ["ClassifierShape", "DiscriminatorShape"]


@dataclass(frozen=True)
class ClassifierShape:
    """Sizes of the LSTM classifier (paper III.B: 2 x 128 over 16 features, 5 sub-skills)."""

    inputs: int = FEATURE_DIM
    hidden: int = 128
    layers: int = 2
    classes: int = len(SUBSKILLS)

    def as_dict(self) -> dict:
        return asdict(self)

    def tensors(self) -> dict[str, tuple[int, ...]]:
        """Each weight's name and shape, as :class:`copilot.skills.models.SubskillClassifier` holds them."""
        gates, shapes = 4 * self.hidden, {}
        for layer in range(self.layers):
            shapes |= {f"lstm.weight_ih_l{layer}": (gates, self.inputs if layer == 0 else self.hidden),
                       f"lstm.weight_hh_l{layer}": (gates, self.hidden),
                       f"lstm.bias_ih_l{layer}": (gates,), f"lstm.bias_hh_l{layer}": (gates,)}
        return shapes | {"head.weight": (self.classes, self.hidden), "head.bias": (self.classes,)}


@dataclass(frozen=True)
class DiscriminatorShape:
    """Sizes of a discriminator: ``inputs`` continuous features, ``conditions`` one-hot entries (0: none)."""

    inputs: int = FEATURE_DIM
    conditions: int = len(SUBSKILLS)
    hidden: tuple[int, ...] = (256, 128, 64)

    def as_dict(self) -> dict:
        return {**asdict(self), "hidden": list(self.hidden)}

    @classmethod
    def from_dict(cls, d: dict) -> DiscriminatorShape:
        return cls(int(d["inputs"]), int(d["conditions"]), tuple(int(h) for h in d["hidden"]))

    def tensors(self) -> dict[str, tuple[int, ...]]:
        """Each weight's name and shape, as :class:`copilot.skills.models.Discriminator` holds them."""
        widths, shapes = [self.inputs + self.conditions, *self.hidden, 1], {}
        for i, (width, size) in enumerate(pairwise(widths)):  # Linear, ReLU, ...: Linears at even indices
            shapes |= {f"net.{2 * i}.weight": (size, width), f"net.{2 * i}.bias": (size,)}
        return shapes
