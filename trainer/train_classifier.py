"""Train the LSTM sub-skill classifier (paper II.C, III.B) on HSMM-labelled expert and novice runs.

Efficient training. The paper's ~1.2 M overlapping 150-tick windows x 60 epochs would take days
on two cores, and consecutive windows share 149 of their 150 ticks. Instead the LSTM runs over
chunks of ``chunk`` ticks from a zero state and every tick past ``burn_in`` is supervised with
its HSMM label: one forward pass scores windows of every length from ``burn_in + 1`` to
``chunk`` (the online window, 150 ticks from a zero state, is one of them). An *epoch* is
``chunks_per_epoch`` chunks drawn from a fresh random-phase tiling of the training runs (about
38% of their ticks at the defaults), in batches of ``batch`` chunks.

The classifier is measured as it runs online (:func:`trainer.skill_metrics.online_predictions`):
streaming, every tick (``copilot/skills/stream.py``), scored at every tick; beside it the window
classifier it replaced, the last 150 ticks every ``online_every`` ticks, its answer held between.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F
from tqdm import tqdm

from copilot.skills.features import Normaliser
from copilot.skills.models import SubskillClassifier
from trainer.run_log import RunLog
from trainer.skill_data import LabelledRun, chunk_starts

__all__ = ["ClassifierConfig", "chunk_loss", "train_classifier"]


@dataclass
class ClassifierConfig:
    """How the classifier trains (the paper's: Adam, 60 epochs; batch and lr as documented)."""

    epochs: int = 60
    """training epochs (paper: 60); an epoch is ``chunks_per_epoch`` chunks"""
    chunks_per_epoch: int = 1920
    """chunks per epoch, drawn without replacement from a random-phase tiling of the training runs"""
    batch: int = 32
    """chunks per Adam step: 32 x (chunk - burn_in) = 4800 labelled ticks, vs the paper's 256 windows"""
    lr: float = 1e-3
    """Adam learning rate (paper: 1e-4, for ~280 k steps; we take 3.6 k larger ones)"""
    chunk: int = 200
    """ticks per training sequence, from a zero LSTM state; at least the window of 150"""
    burn_in: int = 50
    """leading ticks of a chunk left unsupervised (too little history to name a sub-skill)"""
    online_every: int = 5
    """evaluation: the window classifier's call period in ticks (5: 10 Hz, held between), the reference"""


def _batches(xs: Sequence[np.ndarray], ys: Sequence[np.ndarray], starts: np.ndarray, config: ClassifierConfig,
             device: torch.device):
    for first in range(0, len(starts), config.batch):
        rows = starts[first:first + config.batch]
        x = np.stack([xs[i][s:s + config.chunk] for i, s in rows])
        y = np.stack([ys[i][s + config.burn_in:s + config.chunk] for i, s in rows])
        yield torch.from_numpy(x).to(device), torch.from_numpy(y).to(device)


def chunk_loss(model: SubskillClassifier, x: torch.Tensor, y: torch.Tensor, burn_in: int):
    """Cross-entropy and accuracy over the ticks of chunks ``x`` (B, chunk, 16) past ``burn_in``; ``y`` their labels."""
    logits = model(x)[:, burn_in:]
    loss = F.cross_entropy(logits.reshape(-1, logits.shape[-1]), y.reshape(-1))
    return loss, (logits.argmax(-1) == y).float().mean()


def train_classifier(config: ClassifierConfig, train: Sequence[LabelledRun], holdout: Sequence[LabelledRun],
                     features: Normaliser, log: RunLog, rng: np.random.Generator,
                     device: torch.device = torch.device("cpu"), progress: bool = True) -> SubskillClassifier:
    """Fit the classifier on ``train``; log per epoch its loss and the chunk accuracy on ``holdout``."""
    if config.chunk < config.burn_in + 1:
        raise ValueError(f"chunk ({config.chunk}) must exceed burn_in ({config.burn_in})")
    xs, ys = [features(r.xu) for r in train], [r.label.astype(np.int64) for r in train]
    held_x, held_y = [features(r.xu) for r in holdout], [r.label.astype(np.int64) for r in holdout]
    held_starts = chunk_starts([len(x) for x in held_x], config.chunk, np.random.default_rng(0))[:512]
    model = SubskillClassifier().to(device)
    optimiser = torch.optim.Adam(model.parameters(), lr=config.lr)
    bar = tqdm(range(config.epochs), desc="classifier", unit="epoch", disable=not progress)
    for epoch in bar:
        starts = chunk_starts([len(x) for x in xs], config.chunk, rng)
        starts = starts[rng.permutation(len(starts))[:config.chunks_per_epoch]]
        model.train()
        losses, hits = [], []
        for x, y in _batches(xs, ys, starts, config, device):
            loss, hit = chunk_loss(model, x, y, config.burn_in)
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            losses.append(loss.item())
            hits.append(hit.item())
        model.eval()
        with torch.no_grad():
            held = [chunk_loss(model, x, y, config.burn_in) for x, y in _batches(held_x, held_y, held_starts, config, device)]
        row = {"losses/train_cross_entropy": np.mean(losses), "metrics/train_accuracy": np.mean(hits),
               "losses/holdout_cross_entropy": np.mean([h[0].item() for h in held]),
               "metrics/holdout_chunk_accuracy": np.mean([h[1].item() for h in held])}
        log.log(epoch + 1, **row)
        bar.set_postfix(loss=f"{row['losses/train_cross_entropy']:.3f}",
                        held=f"{row['metrics/holdout_chunk_accuracy']:.3f}")
    return model.cpu().eval()
