"""Skill-model inference latency and training throughput, on the shipped bundle by default.

Targets, one core: a classifier call on one 150-tick window p99 <= 2 ms; one
discriminator tick p99 <= 0.2 ms. A call is the whole bundle method (normalisation, the model,
the softmax or sigmoid). Both clocks are printed: ``cpu`` is the thread's CPU time (what a call
costs a core), ``wall`` the elapsed time, which on a shared machine also counts the time other
processes held the core. The torch forward of one conditional-discriminator tick is printed
beside the numpy forward the bundle uses; the streaming classifier's tick (a numpy step of its
two LSTM states and the head, ``copilot/skills/stream.py``) beside the same step in torch.

Training throughput (``--threads`` torch threads, 1 by default as the pipeline trains): the
classifier's Adam steps on batches of 32 chunks of 200 ticks, as tick-steps/s and as supervised
windows/s (each supervised tick is the end of one window); the conditional discriminator's
steps with all four loss terms, as samples/s. No timing is asserted anywhere.

    .venv/bin/python bench/skills.py [--bundle PATH] [--calls 2000] [--threads N]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from copilot.conventions import FEATURE_DIM, WINDOW
from copilot.skills.bundle import load_bundle
from copilot.skills.models import Discriminator, SubskillClassifier
from trainer.train_classifier import ClassifierConfig, chunk_loss
from trainer.train_discriminator import DiscriminatorConfig, loss_terms, weighted_total

TARGET_MS = {"classify": 2.0, "discriminator": 0.2}


def timed(call, calls: int) -> tuple[np.ndarray, np.ndarray]:
    """Per-call (cpu, wall) milliseconds over ``calls`` calls, after 20 warm-up calls."""
    for _ in range(20):
        call()
    cpu, wall = np.empty(calls), np.empty(calls)
    for i in range(calls):
        c, w = time.thread_time(), time.perf_counter()
        call()
        cpu[i], wall[i] = time.thread_time() - c, time.perf_counter() - w
    return 1e3 * cpu, 1e3 * wall


def row(name: str, cpu: np.ndarray, wall: np.ndarray, target: float | None) -> str:
    p = lambda a, q: np.percentile(a, q)  # noqa: E731
    verdict = "" if target is None else f"   target p99 <= {target} ms: {'met' if p(cpu, 99) <= target else 'MISSED'} (cpu)"
    return (f"{name:<34} cpu p50 {p(cpu, 50):7.3f} p99 {p(cpu, 99):7.3f} ms   "
            f"wall p50 {p(wall, 50):7.3f} p99 {p(wall, 99):7.3f} ms{verdict}")


def inference(path: str | None, calls: int) -> None:
    torch.set_num_threads(1)
    bundle = load_bundle(path)
    rng = np.random.default_rng(0)
    mean, std = bundle.features.mean, bundle.features.std
    window = mean + std * rng.normal(size=(WINDOW, FEATURE_DIM))
    x, u, error = window[-1, :12], window[-1, 12:], rng.normal(scale=0.1, size=7)
    print(f"inference, one thread, bundle {path or 'shipped'}:")
    print(row("classify (150-tick window)", *timed(lambda: bundle.classify(window), calls // 4), TARGET_MS["classify"]))
    stream = bundle.streaming()
    print(row("classify, streaming (one tick)", *timed(lambda: stream.push(x, u), calls), TARGET_MS["classify"]))
    lstm, step_input = bundle.classifier.lstm, torch.from_numpy(bundle.features(window[-1:]))[None].expand(2, 1, -1)
    state = tuple(torch.zeros(lstm.num_layers, 2, lstm.hidden_size) for _ in range(2))

    def torch_step():
        with torch.inference_mode():
            bundle.classifier.head(lstm(step_input, state)[0][0, -1])

    print(row("  same, torch LSTM step (for scale)", *timed(torch_step, calls), None))
    tick = TARGET_MS["discriminator"]
    print(row("score_conditional (5 sub-skills)", *timed(lambda: bundle.score_conditional(x, u), calls), tick))
    print(row("score_unconditioned", *timed(lambda: bundle.score_unconditioned(x, u), calls), tick))
    print(row("score_reference (5 sub-skills)", *timed(lambda: bundle.score_reference(x, u, error), calls), tick))
    model = bundle.discriminator("conditional")
    inputs = torch.from_numpy(np.hstack([np.tile(bundle.features(window[-1]), (5, 1)), np.eye(5)])).float()

    def torch_tick():
        with torch.inference_mode():
            model.net(inputs)

    print(row("  same, torch forward (for scale)", *timed(torch_tick, calls), None))


def seconds_per_step(step, steps: int) -> float:
    """Mean wall seconds of ``step()`` after one warm-up call."""
    step()
    start = time.perf_counter()
    for _ in range(steps):
        step()
    return (time.perf_counter() - start) / steps


def classifier_throughput(steps: int = 8) -> None:
    config = ClassifierConfig()
    model = SubskillClassifier()
    optimiser = torch.optim.Adam(model.parameters(), lr=config.lr)
    x = torch.randn(config.batch, config.chunk, FEATURE_DIM)
    y = torch.randint(0, 5, (config.batch, config.chunk - config.burn_in))

    def step():
        loss, _ = chunk_loss(model, x, y, config.burn_in)
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()

    per = seconds_per_step(step, steps)
    print(f"classifier training: {1e3 * per:.0f} ms per step of {config.batch} x {config.chunk} ticks: "
          f"{config.batch * config.chunk / per:,.0f} tick-steps/s, "
          f"{config.batch * (config.chunk - config.burn_in) / per:,.0f} supervised windows/s; "
          f"an epoch ({config.chunks_per_epoch} chunks) {config.chunks_per_epoch / config.batch * per:.1f} s")


def discriminator_throughput(steps: int = 200) -> None:
    config = DiscriminatorConfig()
    model = Discriminator()
    optimiser = torch.optim.Adam(model.parameters(), lr=config.lr)
    generator = torch.Generator().manual_seed(0)
    half = config.batch // 2
    expert, novice = torch.randn(half, FEATURE_DIM), torch.randn(half, FEATURE_DIM)
    z = torch.randint(0, 5, (half,))

    def step():
        loss = weighted_total(loss_terms(model, expert, z, novice, z, generator), config)
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()

    per = seconds_per_step(step, steps)
    print(f"discriminator training (conditional, all four terms): {1e3 * per:.2f} ms per step of {config.batch}: "
          f"{config.batch / per:,.0f} samples/s")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--bundle", default=None, help="bundle folder (default: the shipped one)")
    parser.add_argument("--calls", type=int, default=2000, help="timed discriminator calls (classifier: a quarter)")
    parser.add_argument("--threads", type=int, default=1, help="torch threads for the training throughput (the pipeline's 1)")
    args = parser.parse_args()
    inference(args.bundle, args.calls)
    torch.set_num_threads(args.threads)
    print(f"training throughput, {args.threads} torch threads:")
    classifier_throughput()
    discriminator_throughput()


if __name__ == "__main__":
    main()
