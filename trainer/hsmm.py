"""Explicit-duration Bayesian HSMM for skill identification (paper II.B, III.B).

The paper fits pyhsmm's weak-limit HDP-HSMM; pyhsmm no longer installs, so this is the same
model written for speed:

- Gaussian emissions with full covariance under a Normal-Inverse-Wishart prior (eq. 2);
- Poisson durations shifted to start at one, ``d = 1 + Poisson(rate)``, Gamma prior on the rate;
- transitions between different states only, under a weak-limit HDP prior with at most
  ``max_states`` states (self-transitions are augmented back as geometric "ghost" counts so
  the Dirichlet rows stay conjugate, as pyhsmm does);
- an initial-state distribution under a symmetric Dirichlet prior.

Inference is blocked Gibbs sampling over many sequences at once: HSMM backward messages with
duration truncation and forward sampling of whole state sequences (``trainer.hsmm_messages``),
then conjugate updates of every parameter. :func:`fit` runs sweeps until the log-likelihood
has converged (see :func:`has_converged`); :func:`viterbi` gives the most probable
segmentation under the learned parameters (eq. 3).

Randomness comes only from the ``np.random.Generator`` passed in: a seed fixes every result.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.special import gammaln
from tqdm import tqdm

from trainer import hsmm_messages as messages

log = logging.getLogger(__name__)



@dataclass(frozen=True)
class HSMMConfig:
    """Hyperparameters of the model and of the Gibbs run; defaults follow paper III.B."""

    max_states: int = 20
    """Weak-limit truncation of the HDP: the most latent states the model can use."""
    trunc: int = 200
    """Longest segment in frames; longer durations get probability zero. Cost is linear in it."""
    alpha: float = 6.0
    """Concentration of every transition row around the shared state weights ``beta``."""
    gamma: float = 6.0
    """Concentration of the shared state weights ``beta`` (the HDP top level)."""
    init_concentration: float = 6.0
    """Total Dirichlet concentration of the initial-state distribution (this / N per state)."""
    mu0: float = 0.0
    """NIW prior mean of every emission component (features are normalised: 0)."""
    kappa0: float = 0.25
    """NIW pseudo-count of the emission mean: small lets the means follow the data."""
    sigma0: float = 1.0
    """NIW inverse-Wishart scale matrix ``sigma0 * I``."""
    nu0: float | None = None
    """NIW inverse-Wishart degrees of freedom; None means D + 2."""
    dur_alpha0: float = 60.0
    """Gamma prior shape of each Poisson duration rate."""
    dur_beta0: float = 2.0
    """Gamma prior rate; the prior mean duration is 1 + dur_alpha0 / dur_beta0 frames."""
    max_sweeps: int = 300
    """Gibbs sweeps at most, converged or not."""
    min_sweeps: int = 30
    """Gibbs sweeps at least before convergence is tested (burn-in)."""
    window: int = 10
    """Convergence window: compare the mean log-likelihood of the last two windows of sweeps."""
    tol: float = 2e-3
    """Convergence tolerance on that difference, in nats per frame."""

    def __post_init__(self):
        if self.max_states < 2 or self.trunc < 1:
            raise ValueError("max_states must be >= 2 and trunc >= 1")
        positive = ("alpha", "gamma", "init_concentration", "kappa0", "sigma0",
                    "dur_alpha0", "dur_beta0", "tol")
        bad = [name for name in positive if not getattr(self, name) > 0]
        if bad:
            raise ValueError(f"hyperparameters must be > 0: {', '.join(bad)}")
        if not 1 <= self.min_sweeps <= self.max_sweeps or self.window < 1:
            raise ValueError("need 1 <= min_sweeps <= max_sweeps and window >= 1")


@dataclass(frozen=True)
class HSMMParams:
    """One sample of the model parameters Theta (paper II.B)."""

    init: np.ndarray
    """(N,) initial-state distribution pi_0."""
    trans_full: np.ndarray
    """(N, N) transition rows including the self-transition mass the HSMM never uses."""
    beta: np.ndarray
    """(N,) shared state weights of the HDP."""
    rates: np.ndarray
    """(N,) Poisson rates: a segment of state i lasts 1 + Poisson(rates[i]) frames."""
    means: np.ndarray
    """(N, D) emission means."""
    covs: np.ndarray
    """(N, D, D) emission covariances."""
    trunc: int
    """Longest segment in frames."""

    @property
    def num_states(self) -> int:
        return self.init.shape[0]

    @property
    def transitions(self) -> np.ndarray:
        """(N, N) transitions between different states: zero diagonal, rows sum to one."""
        off = np.maximum(self.trans_full, messages._TINY)
        np.fill_diagonal(off, 0.0)
        return off / off.sum(axis=1, keepdims=True)

    def save(self, path: str | Path) -> None:
        """Write the parameters to an ``.npz`` file."""
        np.savez(path, init=self.init, trans_full=self.trans_full, beta=self.beta,
                 rates=self.rates, means=self.means, covs=self.covs, trunc=self.trunc)

    @classmethod
    def load(cls, path: str | Path) -> HSMMParams:
        with np.load(path) as f:
            fields = {name: f[name] for name in f.files}
        fields["trunc"] = int(fields["trunc"])
        return cls(**fields)


@dataclass(frozen=True)
class FitResult:
    """What :func:`fit` learned."""

    params: HSMMParams
    """The sample with the highest log-likelihood in the final convergence window."""
    trace: np.ndarray
    """log p(data | params) at every sweep."""
    converged: bool
    """Whether :func:`has_converged` held before ``max_sweeps``."""
    states: list[np.ndarray]
    """The last Gibbs sample of the state sequences."""


def check_sequences(sequences: Sequence[np.ndarray]) -> list[np.ndarray]:
    """Float64 (T, D) arrays with one D, T >= 1 and finite values, or a ValueError that says which."""
    if len(sequences) == 0:
        raise ValueError("no sequences given")
    out = [np.ascontiguousarray(seq, dtype=np.float64) for seq in sequences]
    dims = {seq.shape[1] if seq.ndim == 2 else None for seq in out}
    if len(dims) != 1 or None in dims:
        raise ValueError(f"sequences must be (T, D) arrays with one D, got dims {sorted(map(str, dims))}")
    for k, seq in enumerate(out):
        if seq.shape[0] == 0:
            raise ValueError(f"sequence {k} is empty")
        if not np.isfinite(seq).all():
            raise ValueError(f"sequence {k} holds NaN or infinite values")
    return out


def emission_loglik(X: np.ndarray, means: np.ndarray, covs: np.ndarray) -> np.ndarray:
    """(T, N) Gaussian log-densities of every frame under every state."""
    chol = np.linalg.cholesky(covs)
    whiten = np.ascontiguousarray(np.linalg.inv(chol))
    log_norm = np.log(np.diagonal(chol, axis1=1, axis2=2)).sum(axis=1) + 0.5 * X.shape[1] * np.log(2 * np.pi)
    return messages.gaussian_loglik(X, np.ascontiguousarray(means), whiten, log_norm)


def duration_tables(rates: np.ndarray, trunc: int) -> tuple[np.ndarray, np.ndarray]:
    """(trunc, N) log p(D = d) and log p(d <= D <= trunc) of the shifted Poisson, rows d = 1..trunc.

    The survival term scores the censored last segment of a sequence; summing the truncated
    pmf keeps it exact (and finite) far into the tail, where ``gammainc`` underflows.
    """
    k = np.arange(trunc, dtype=np.float64)[:, None]  # d - 1
    logpmf = k * np.log(rates) - rates - gammaln(k + 1)
    logsf = np.logaddexp.accumulate(logpmf[::-1], axis=0)[::-1]
    return logpmf, np.ascontiguousarray(logsf)


def has_converged(trace: Sequence[float], frames: int, window: int, tol: float) -> bool:
    """The convergence criterion of :func:`fit`.

    True when the mean log-likelihood of the last ``window`` sweeps differs from that of the
    ``window`` sweeps before by less than ``tol`` nats per frame: the sampler has stopped
    climbing and only fluctuates around its stationary level.
    """
    if len(trace) < 2 * window:
        return False
    last = np.mean(trace[-window:])
    before = np.mean(trace[-2 * window:-window])
    return abs(last - before) / frames < tol


def _dirichlet(rng: np.random.Generator, conc: np.ndarray) -> np.ndarray:
    return rng.dirichlet(np.maximum(conc, 1e-10))


def _sample_niw(rng, mean, kappa, nu, scale):
    """One (mu, Sigma) from NIW: Sigma ~ IW(scale, nu) by Bartlett, mu ~ N(mean, Sigma / kappa)."""
    D = mean.shape[0]
    bartlett = np.tril(rng.standard_normal((D, D)), -1)
    bartlett[np.diag_indices(D)] = np.sqrt(rng.chisquare(nu - np.arange(D)))
    factor = np.linalg.cholesky(scale) @ np.linalg.inv(bartlett).T
    cov = factor @ factor.T
    cov = 0.5 * (cov + cov.T)
    mu = mean + np.linalg.cholesky(cov) @ rng.standard_normal(D) / np.sqrt(kappa)
    return mu, cov


def _crt(rng, counts: np.ndarray, conc: np.ndarray) -> np.ndarray:
    """Chinese-restaurant table counts m_ij ~ CRT(counts_ij, conc_ij), vectorised over customers."""
    flat = counts.ravel()
    cell = np.repeat(np.arange(flat.size), flat)
    seat = np.arange(cell.size) - np.repeat(np.cumsum(flat) - flat, flat)
    c = conc.ravel()[cell]
    new_table = rng.random(cell.size) < c / (c + seat)
    return np.bincount(cell, weights=new_table, minlength=flat.size).reshape(counts.shape)


class GibbsSampler:
    """Blocked Gibbs sampler of the HSMM over a set of sequences (frames kept concatenated)."""

    def __init__(self, sequences: Sequence[np.ndarray], config: HSMMConfig,
                 rng: np.random.Generator):
        self.config = config
        self.rng = rng
        self.X, self.bounds = _concatenated(sequences)
        self.dim = self.X.shape[1]
        self.nu0 = config.nu0 if config.nu0 is not None else self.dim + 2.0
        if self.nu0 <= self.dim - 1:
            raise ValueError(f"nu0 must exceed D - 1 = {self.dim - 1}")
        self.states = np.zeros(len(self.X), dtype=np.int64)
        self.fell_back = np.zeros(len(self.bounds) - 1, dtype=np.bool_)
        self.params = self._sample_params(None)

    @property
    def state_sequences(self) -> list[np.ndarray]:
        return np.split(self.states.copy(), self.bounds[1:-1])

    def sweep(self) -> float:
        """One Gibbs sweep: states given parameters, then parameters given states.

        Returns log p(data | the parameters the states were sampled under).
        """
        p = self.params
        loglik = emission_loglik(self.X, p.means, p.covs)
        seq_loglik = np.empty(len(self.bounds) - 1)
        messages.sample_states_batch(
            loglik, self.bounds, *kernel_tables(p), self.rng.random(2 * len(self.X)),
            self.states, seq_loglik, self.fell_back)
        self.params = self._sample_params(self.states)
        return float(seq_loglik.sum())

    def _segments(self, z):
        """Run-length code of ``z``: start index, state, length, and whether it ends a sequence."""
        change = np.ones(len(z), dtype=bool)
        change[1:] = z[1:] != z[:-1]
        change[self.bounds[:-1]] = True
        starts = np.flatnonzero(change)
        lengths = np.diff(np.append(starts, len(z)))
        last = np.isin(starts + lengths, self.bounds[1:])
        return starts, z[starts], lengths, last

    def _sample_params(self, z: np.ndarray | None) -> HSMMParams:
        """Parameters from their conditional given states ``z``, or from the prior if None."""
        cfg, rng, N = self.config, self.rng, self.config.max_states
        trans_counts = np.zeros((N, N), dtype=np.int64)
        init_counts = dur_n = dur_sum = np.zeros(N)
        beta = np.full(N, 1.0 / N)  # CRT tables are all zero without counts, whatever beta is
        if z is not None:
            _, states, lengths, last = self._segments(z)
            inner = ~last[:-1]
            np.add.at(trans_counts, (states[:-1][inner], states[1:][inner]), 1)
            init_counts = np.bincount(z[self.bounds[:-1]], minlength=N)
            # The last segment of a sequence is censored: its duration is left out. Like
            # pyhsmm, the rate update ignores the truncation (trunc sits far above the rates).
            dur_n = np.bincount(states[~last], minlength=N)
            dur_sum = np.bincount(states[~last], weights=lengths[~last] - 1, minlength=N)
            # Self-transitions the HSMM skipped: geometric per departure, given the full rows.
            departures = trans_counts.sum(axis=1)
            stay = np.clip(np.diag(self.params.trans_full), 0.0, 1.0 - 1e-12)
            ghosts = rng.negative_binomial(np.maximum(departures, 1), 1.0 - stay)
            trans_counts[np.diag_indices(N)] = np.where(departures > 0, ghosts, 0)
            beta = self.params.beta
        tables = _crt(rng, trans_counts, cfg.alpha * np.broadcast_to(beta, (N, N)))
        beta = _dirichlet(rng, cfg.gamma / N + tables.sum(axis=0))
        trans_full = np.stack([_dirichlet(rng, cfg.alpha * beta + row) for row in trans_counts])
        init = _dirichlet(rng, cfg.init_concentration / N + init_counts)
        rates = rng.gamma(cfg.dur_alpha0 + dur_sum, 1.0 / (cfg.dur_beta0 + dur_n))
        means, covs = self._sample_emissions(z)
        return HSMMParams(init, trans_full, beta, rates, means, covs, cfg.trunc)

    def _sample_emissions(self, z: np.ndarray | None):
        cfg, N, D = self.config, self.config.max_states, self.dim
        mu0 = np.full(D, cfg.mu0)
        psi0 = cfg.sigma0 * np.eye(D)
        counts = np.zeros(N, dtype=np.int64) if z is None else np.bincount(z, minlength=N)
        order = np.argsort(z, kind="stable") if z is not None else None
        offsets = np.cumsum(counts) - counts
        means, covs = np.empty((N, D)), np.empty((N, D, D))
        for i in range(N):
            n = counts[i]
            mean, kappa, nu, scale = mu0, cfg.kappa0, self.nu0, psi0
            if n > 0:
                Xi = self.X[order[offsets[i]:offsets[i] + n]]
                xbar = Xi.mean(axis=0)
                centred = Xi - xbar
                kappa, nu = cfg.kappa0 + n, self.nu0 + n
                mean = (cfg.kappa0 * mu0 + n * xbar) / kappa
                shift = xbar - mu0
                scale = psi0 + centred.T @ centred + (cfg.kappa0 * n / kappa) * np.outer(shift, shift)
            means[i], covs[i] = _sample_niw(self.rng, mean, kappa, nu, scale)
        return means, covs


def fit(sequences: Sequence[np.ndarray], config: HSMMConfig = HSMMConfig(),
        rng: np.random.Generator | None = None, progress: bool = True,
        on_sweep: Callable[[int, float, GibbsSampler], None] | None = None) -> FitResult:
    """Gibbs-sample the HSMM until the log-likelihood converges (:func:`has_converged`).

    ``on_sweep(sweep, loglik, sampler)`` is called after every sweep (for a printed trace).
    """
    rng = rng if rng is not None else np.random.default_rng()
    sampler = GibbsSampler(sequences, config, rng)
    frames = len(sampler.X)
    trace: list[float] = []
    scored: list[HSMMParams] = []
    converged = False
    bar = tqdm(range(config.max_sweeps), desc="HSMM Gibbs", unit="sweep", disable=not progress)
    for sweep in bar:
        scored.append(sampler.params)
        trace.append(sampler.sweep())
        scored = scored[-config.window:]
        bar.set_postfix(loglik_per_frame=f"{trace[-1] / frames:.4f}")
        if on_sweep is not None:
            on_sweep(sweep, trace[-1], sampler)
        if sweep + 1 >= config.min_sweeps and has_converged(trace, frames, config.window, config.tol):
            converged = True
            break
    bar.close()
    if sampler.fell_back.any():
        log.info("log-space fallback used for %d of %d sequences in the last sweep",
                 sampler.fell_back.sum(), len(sampler.fell_back))
    best = int(np.argmax(trace[-len(scored):]))
    return FitResult(scored[best], np.array(trace), converged, sampler.state_sequences)


def kernel_tables(params: HSMMParams):
    """``(pmf, sf, log pmf, log sf, transitions, init)`` as the sampling and likelihood kernels take them."""
    logpmf, logsf = duration_tables(params.rates, params.trunc)
    return np.exp(logpmf), np.exp(logsf), logpmf, logsf, params.transitions, params.init


def log_tables(params: HSMMParams):
    """``(log pmf, log sf, log transitions, log init)`` as the log-space kernels take them."""
    logpmf, logsf = duration_tables(params.rates, params.trunc)
    with np.errstate(divide="ignore"):
        return logpmf, logsf, np.log(params.transitions), np.log(params.init)


def _concatenated(sequences: Sequence[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    seqs = check_sequences(sequences)
    return np.concatenate(seqs), np.cumsum([0] + [len(s) for s in seqs]).astype(np.int64)


def viterbi(params: HSMMParams, sequences: Sequence[np.ndarray], weight: float = 1.0) -> list[np.ndarray]:
    """Most probable state sequence of each sequence under ``params`` (paper eq. 3).

    ``weight`` tempers the emission log-densities against the duration and transition terms:
    1 for independent observations, less where neighbouring observations share evidence.
    """
    X, bounds = _concatenated(sequences)
    z = np.empty(len(X), dtype=np.int64)
    messages.viterbi_batch(weight * emission_loglik(X, params.means, params.covs), bounds,
                           *log_tables(params), z)
    return np.split(z, bounds[1:-1])


def log_likelihood(params: HSMMParams, sequences: Sequence[np.ndarray], weight: float = 1.0) -> np.ndarray:
    """log p(sequence | params) of each sequence, states summed out (emissions tempered by
    ``weight`` as in :func:`viterbi`)."""
    X, bounds = _concatenated(sequences)
    out = np.empty(len(bounds) - 1)
    messages.loglik_batch(weight * emission_loglik(X, params.means, params.covs), bounds, *kernel_tables(params),
                          out)
    return out


def backward_messages(params: HSMMParams, X: np.ndarray, scaled: bool = True):
    """Log backward messages ``(log bstar (T, N), log b (T + 1, N), log p(X))`` of one sequence.

    ``scaled`` picks the probability-space recursion (undone to logs here) or the log-space
    one; raises FloatingPointError where the scaled one underflows. ``b[0]`` is NaN: no
    segment ends before the first frame. For tests and diagnostics.
    """
    X = check_sequences([X])[0]
    loglik = emission_loglik(X, params.means, params.covs)
    logpmf, logsf, logtrans, loginit = log_tables(params)
    T, N = loglik.shape
    bstar, b = np.empty((T, N)), np.full((T + 1, N), np.nan)
    if scaled:
        m = loglik.max(axis=1)
        el = np.exp(loglik - m[:, None])
        c = np.empty(T)
        if not messages.backward_scaled(el, np.exp(logpmf), np.exp(logsf), params.transitions,
                                        bstar, b, c):
            raise FloatingPointError("scaled HSMM messages underflowed")
        tail = np.append(np.cumsum((m + np.log(c))[::-1])[::-1], 0.0)  # sum over k >= t
        with np.errstate(divide="ignore"):
            bstar, b = np.log(bstar) + tail[:-1, None], np.log(b) + tail[:, None]
    else:
        messages.backward_log(messages.prefix_sum(loglik), logpmf, logsf, logtrans, bstar, b)
    with np.errstate(divide="ignore"):
        total = np.logaddexp.reduce(loginit + bstar[0])
    return bstar, b, float(total)


def sample(params: HSMMParams, length: int, rng: np.random.Generator):
    """Draw ``(X (length, D), z (length,))`` from the generative process (paper eq. 1)."""
    trans = params.transitions
    z = np.empty(length, dtype=np.int64)
    t, state = 0, rng.choice(params.num_states, p=params.init)
    while t < length:
        d = min(1 + rng.poisson(params.rates[state]), params.trunc, length - t)
        z[t:t + d] = state
        t += d
        state = rng.choice(params.num_states, p=trans[state])
    chol = np.linalg.cholesky(params.covs)
    noise = rng.standard_normal((length, params.means.shape[1]))
    X = params.means[z] + np.einsum("tij,tj->ti", chol[z], noise)
    return X, z


def adjusted_rand_index(a: np.ndarray, b: np.ndarray) -> float:
    """Adjusted Rand index of two labellings of the same frames (1 = same partition)."""
    a, b = np.asarray(a).ravel(), np.asarray(b).ravel()
    if a.shape != b.shape:
        raise ValueError("labellings differ in length")
    _, ai = np.unique(a, return_inverse=True)
    _, bi = np.unique(b, return_inverse=True)
    table = np.zeros((ai.max() + 1, bi.max() + 1))
    np.add.at(table, (ai, bi), 1)

    def pairs(x):
        return (x * (x - 1) / 2).sum()

    both, rows, cols = pairs(table), pairs(table.sum(axis=1)), pairs(table.sum(axis=0))
    expected = rows * cols / pairs(np.array([a.size]))
    ceiling = (rows + cols) / 2
    return 1.0 if ceiling == expected else float((both - expected) / (ceiling - expected))
