"""Seconds per Gibbs sweep of our HSMM against pyhsmm 0.1.7, and ARI after 50 sweeps.

The set-up is the one pyhsmm was measured on (0.58 s per sweep on the 2-core build machine, its C++
messages; pyhsmm no longer builds, so that figure is kept as a constant): 3 true states, D = 6, T = 3000, durations 1 + Poisson(50), means 3 * randn(3, 6),
unit noise, next state (s + 1 + randint(2)) % 3; a model of 20 states, duration truncation
200, alpha = gamma = init concentration = 6, NIW(0, I, 0.25, D + 2), Gamma(60, 2) durations;
50 sweeps after one warm-up. Target: <= 0.058 s per sweep (10x) with equal or better ARI.
Also times ``copilot train hsmm`` on the paper-size datasets when ``data/`` holds them.

    .venv/bin/python bench/hsmm.py
"""

import tempfile
import time
from pathlib import Path

import numpy as np

from trainer.hsmm import GibbsSampler, HSMMConfig, adjusted_rand_index
from figures import Figures  # bench/figures.py: the printed figures, kept for the docs

PYHSMM_SECONDS_PER_SWEEP = 0.58
SWEEPS = 50


def benchmark_data(rng: np.random.Generator, T: int = 3000, D: int = 6):
    means = 3 * rng.standard_normal((3, D))
    z = np.empty(T, dtype=np.int64)
    t, s = 0, 0
    while t < T:
        d = 1 + rng.poisson(50)
        z[t:t + d] = s
        t += d
        s = (s + 1 + rng.integers(2)) % 3
    return means[z] + rng.standard_normal((T, D)), z


def gibbs_seconds_per_sweep(seed: int = 0) -> tuple[float, float, int]:
    rng = np.random.default_rng(seed)
    X, truth = benchmark_data(rng)
    config = HSMMConfig(max_states=20, trunc=200, alpha=6.0, gamma=6.0, init_concentration=6.0,
                        mu0=0.0, sigma0=1.0, kappa0=0.25, nu0=X.shape[1] + 2,
                        dur_alpha0=60.0, dur_beta0=2.0)
    sampler = GibbsSampler([X], config, rng)
    sampler.sweep()  # warm-up: numba compile or cache load
    start = time.perf_counter()
    for _ in range(SWEEPS):
        sampler.sweep()
    per_sweep = (time.perf_counter() - start) / SWEEPS
    return per_sweep, adjusted_rand_index(truth, sampler.states), int(sampler.fell_back.sum())


def time_labelling(data: Path = Path("data")) -> None:
    """``copilot train hsmm`` with its defaults on data/ (outputs to a temp dir): runtime (target
    <= 2 min) and agreement with the designed segments (expert >= 92%, novice >= 85%)."""
    if not all((data / f"{name}.parquet").is_file() for name in ("expert", "novice")):
        print(f"labelling: no {data}/expert.parquet and novice.parquet (run `copilot data generate`)")
        return
    from trainer.labels import LabelConfig, label_datasets

    with tempfile.TemporaryDirectory() as out:
        start = time.perf_counter()
        agreement = label_datasets(LabelConfig(data=data, out=Path(out), progress=False, trace_every=0, figure=False))
        elapsed = time.perf_counter() - start
    print(f"copilot train hsmm: learnt and labelled in {elapsed:.1f} s (target <= 120 s), agreement "
          f"expert {100 * agreement['expert'].overall:.1f}% (target >= 92%), "
          f"novice {100 * agreement['novice'].overall:.1f}% (target >= 85%)")


def main() -> None:
    per_sweep, ari, fallbacks = gibbs_seconds_per_sweep()
    print(f"ours   {per_sweep:.4f} s/sweep   ARI after {SWEEPS} sweeps {ari:.3f}"
          f"   (log-space fallbacks in the last sweep: {fallbacks})")
    print(f"pyhsmm {PYHSMM_SECONDS_PER_SWEEP:.4f} s/sweep   (0.1.7, C++ messages, measured earlier on the 2-core build machine)")
    print(f"speed-up {PYHSMM_SECONDS_PER_SWEEP / per_sweep:.1f}x   (target >= 10x, <= 0.058 s/sweep)")
    time_labelling()


if __name__ == "__main__":
    with Figures("hsmm"):
        main()
