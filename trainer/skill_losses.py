"""The discriminator's loss terms, eq. (7)-(11), as pure functions of a model and a batch.

``D`` is any callable ``D(features, condition) -> score in (0, 1)`` (a
:class:`copilot.skills.models.Discriminator`); ``logit`` its pre-sigmoid form. The BCE terms use
the logits (``binary_cross_entropy_with_logits``), which is the same loss without the
``log(sigmoid)`` underflow.
"""

from __future__ import annotations

from collections.abc import Callable

import torch
import torch.nn.functional as F
from torch import nn

__all__ = ["identity_loss", "condition_aware_loss", "weight_norm", "gradient_penalty", "wrong_subskills"]


def identity_loss(expert_logit: torch.Tensor, novice_logit: torch.Tensor) -> torch.Tensor:
    """Eq. (7): ``-E_E[log D] - E_N[log(1 - D)]``: experts -> 1, novices -> 0."""
    return (F.binary_cross_entropy_with_logits(expert_logit, torch.ones_like(expert_logit))
            + F.binary_cross_entropy_with_logits(novice_logit, torch.zeros_like(novice_logit)))


def condition_aware_loss(mismatched_logit: torch.Tensor) -> torch.Tensor:
    """Eq. (8): ``-E[log(1 - D(x, u | z_mis))]``: an expert tick under a wrong sub-skill -> 0."""
    return F.binary_cross_entropy_with_logits(mismatched_logit, torch.zeros_like(mismatched_logit))


def weight_norm(model: nn.Module) -> torch.Tensor:
    """Eq. (9): ``||Phi||^2``, the squared L2 norm of every parameter."""
    return sum((p * p).sum() for p in model.parameters())


def gradient_penalty(score: Callable[[torch.Tensor], torch.Tensor], inputs: torch.Tensor) -> torch.Tensor:
    """Eq. (10): ``E[(||grad_inputs score|| - 1)^2]`` at ``inputs`` (B, D), differentiable (double backprop)."""
    inputs = inputs.detach().requires_grad_(True)
    (grad,) = torch.autograd.grad(score(inputs).sum(), inputs, create_graph=True)
    return ((grad.norm(dim=-1) - 1.0) ** 2).mean()


def wrong_subskills(subskill: torch.Tensor, count: int, generator: torch.Generator) -> torch.Tensor:
    """For each index a uniformly drawn *different* one of ``count`` sub-skills."""
    shift = torch.randint(1, count, subskill.shape, generator=generator)  # a CPU generator: same draws on any device
    return (subskill + shift.to(subskill.device)) % count
