"""Train the skill discriminators (paper II.D, III.B, III.D) on HSMM-labelled expert and novice ticks.

Loss, eq. (11): ``10 L_I + 1 L_CA + w_wd L_WD + 5 L_GP`` (:mod:`trainer.skill_losses`). The paper
gives no ``w_wd``; we take 1e-4: ``||Phi||^2`` grows from ~150 (fresh) to ~300 (trained), so the
term is ~1.5% of the final loss, a mild weight decay that leaves the fit to L_I and L_GP. The three variants
(:data:`copilot.skills.bundle.DISCRIMINATORS`):

* ``conditional`` (MD-SC): normalised ``[x, u]`` + one-hot HSMM sub-skill, all four terms;
* ``unconditioned`` (SD-SC): ``[x, u]`` only, without L_CA (there is no condition to mismatch);
* ``reference`` (ours): ``[x, u]`` + normalised tracking error + one-hot sub-skill, all four terms.

Batches are balanced (:class:`trainer.skill_data.BalancedSampler`): half expert, half novice,
each half spread equally over the sub-skills, so 0.5 is neutral under every sub-skill. The
gradient penalty and the mismatched pairs use the batch's expert half.

Strided ticks: consecutive 50 Hz ticks are nearly identical, so an *epoch* is as many balanced
samples as every ``tick_stride``-th training tick (about 20 k at 50: 80 steps), drawn from all ticks.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F
from tqdm import tqdm

from copilot.conventions import SUBSKILLS
from copilot.skills.bundle import DISCRIMINATORS
from copilot.skills.models import Discriminator
from trainer.run_log import RunLog
from trainer.skill_data import BalancedSampler
from trainer.skill_losses import condition_aware_loss, gradient_penalty, identity_loss, weight_norm, wrong_subskills
from trainer.skill_metrics import auc

__all__ = ["DiscriminatorConfig", "LOSS_TERMS", "loss_terms", "weighted_total", "model_inputs", "train_discriminator"]


@dataclass
class DiscriminatorConfig:
    """How each discriminator trains (paper III.B: 200 epochs, batch 256, Adam 1e-4, weights 10/1/5)."""

    epochs: int = 200
    """training epochs (paper: 200); an epoch is the training ticks / ``tick_stride`` samples"""
    batch: int = 256
    """samples per Adam step, balanced per class and sub-skill"""
    lr: float = 1e-4
    """Adam learning rate"""
    tick_stride: int = 50
    """epoch size: one sample per this many training ticks (1 s at 50 Hz)"""
    w_identity: float = 10.0
    """omega_i, weight of L_I (eq. 7)"""
    w_condition: float = 1.0
    """omega_ca, weight of L_CA (eq. 8); unused by the unconditioned discriminator"""
    w_weight_decay: float = 1e-4
    """omega_wd, weight of L_WD = ||Phi||^2 (eq. 9); the paper gives none"""
    w_gradient: float = 5.0
    """omega_gp, weight of L_GP (eq. 10)"""


def model_inputs(kind: str, xu: np.ndarray, error: np.ndarray) -> np.ndarray:
    """The continuous inputs of discriminator ``kind`` from normalised ``xu`` (N, 16) and ``error`` (N, 7)."""
    return np.hstack([xu, error]) if DISCRIMINATORS[kind].inputs > xu.shape[1] else xu


LOSS_TERMS = ("identity", "condition_aware", "weight_norm", "gradient_penalty")


def loss_terms(model: Discriminator, expert: torch.Tensor, expert_z: torch.Tensor, novice: torch.Tensor,
               novice_z: torch.Tensor, generator: torch.Generator) -> dict[str, torch.Tensor]:
    """The four terms of eq. (11) on one batch; L_CA is 0 for an unconditioned ``model``."""
    conditioned = model.shape.conditions > 0

    def condition(z: torch.Tensor) -> torch.Tensor | None:
        return F.one_hot(z, len(SUBSKILLS)).float() if conditioned else None

    mismatched = (condition_aware_loss(model.logit(expert, condition(wrong_subskills(expert_z, len(SUBSKILLS), generator))))
                  if conditioned else torch.zeros((), device=expert.device))
    return {
        "identity": identity_loss(model.logit(expert, condition(expert_z)), model.logit(novice, condition(novice_z))),
        "condition_aware": mismatched,
        "weight_norm": weight_norm(model),
        "gradient_penalty": gradient_penalty(lambda v: model(v, condition(expert_z)), expert),
    }


def weighted_total(terms: dict[str, torch.Tensor], config: DiscriminatorConfig) -> torch.Tensor:
    """``w_i L_I + w_ca L_CA + w_wd L_WD + w_gp L_GP``."""
    return (config.w_identity * terms["identity"] + config.w_condition * terms["condition_aware"]
            + config.w_weight_decay * terms["weight_norm"] + config.w_gradient * terms["gradient_penalty"])


def train_discriminator(kind: str, config: DiscriminatorConfig, train: dict[str, np.ndarray],
                        holdout: dict[str, np.ndarray], log: RunLog, rng: np.random.Generator,
                        device: torch.device = torch.device("cpu"), progress: bool = True) -> Discriminator:
    """Fit discriminator ``kind`` on normalised tick arrays ``train`` (``inputs``, ``label``, ``expert``)."""
    shape = DISCRIMINATORS[kind]
    model = Discriminator(shape).to(device)
    optimiser = torch.optim.Adam(model.parameters(), lr=config.lr)
    generator = torch.Generator().manual_seed(int(rng.integers(2**31)))
    inputs = torch.from_numpy(train["inputs"]).to(device)
    labels = torch.from_numpy(train["label"].astype(np.int64)).to(device)
    expert = torch.from_numpy(train["expert"]).to(device)
    held_inputs = torch.from_numpy(holdout["inputs"]).to(device)
    conditioned = shape.conditions > 0
    held_condition = F.one_hot(torch.from_numpy(holdout["label"].astype(np.int64)), len(SUBSKILLS)).float().to(device)

    sampler = BalancedSampler(train["expert"], train["label"])
    steps = max(1, len(labels) // config.tick_stride // config.batch)
    bar = tqdm(range(config.epochs), desc=f"discriminator {kind}", unit="epoch", disable=not progress)
    for epoch in bar:
        model.train()
        sums = dict.fromkeys((*LOSS_TERMS, "total"), 0.0)
        for _ in range(steps):
            index = torch.from_numpy(sampler(config.batch, rng)).to(device)
            x, z, is_expert = inputs[index], labels[index], expert[index]
            terms = loss_terms(model, x[is_expert], z[is_expert], x[~is_expert], z[~is_expert], generator)
            total = weighted_total(terms, config)
            optimiser.zero_grad()
            total.backward()
            optimiser.step()
            for name, value in (*terms.items(), ("total", total)):
                sums[name] += value.item() / steps
        model.eval()
        with torch.no_grad():
            score = model(held_inputs, held_condition if conditioned else None).cpu().numpy()
        row = {f"losses/{name}": value for name, value in sums.items()}
        row["metrics/holdout_auc"] = auc(score[holdout["expert"]], score[~holdout["expert"]])
        log.log(epoch + 1, **row)
        bar.set_postfix(loss=f"{sums['total']:.3f}", auc=f"{row['metrics/holdout_auc']:.3f}")
    return model.cpu().eval()
