"""Numba kernels of the explicit-duration HSMM: emission densities, backward messages,
state sampling, Viterbi.

Pure array code, no model objects; ``trainer.hsmm`` builds the tables and calls these.
Conventions for one sequence of ``T`` frames, ``N`` states and durations ``1..K``
(``K`` = the duration truncation):

- ``loglik[t, i]``: log p(y_t | state i).
- ``pmf[d - 1, i]`` = p(D = d | i); ``sf[d - 1, i]`` = p(d <= D <= K | i). Durations above
  ``K`` have probability zero. The last segment of a sequence is right-censored (the
  recording stops inside it), so it scores ``sf``, not ``pmf``.
- ``trans[i, j]``: p(next segment is j | segment i ended), zero diagonal (no self-transitions).
- ``bstar[t, i]`` = p(y_{t:T} | a segment of state i starts at t);
  ``b[t, i]`` = p(y_{t:T} | a segment of state i ended at t - 1) = sum_j trans[i, j] bstar[t, j],
  with ``b[T] = 1``.

Two forms of the backward recursion:

- *Scaled* (probability space, the fast path): emissions enter as ``el = exp(loglik - max_i)``
  and every ``bstar[t]`` is divided by its sum ``c[t]``; a segment spanning ``t..t+d-1``
  then carries the running product ``prod el[k, i] * prod_{k>t} 1 / c[k]``, updated once per
  extra frame, so the inner loop over (d, i) is multiply-adds only. Returns False when a
  normaliser leaves the double range (the messages underflowed).
- *Log space* (the fallback for such a sequence, and Viterbi): segment scores from one prefix
  sum of ``loglik`` over time, reduced over durations with logsumexp (or max).

The batched drivers run many sequences at once (``prange`` over sequences, concatenated
frames, ``bounds`` = row offsets). Sampling draws its randomness from a caller-supplied array
of uniforms (two per frame at most), so results depend only on the caller's Generator.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

_TINY = 1e-300
_HUGE = 1e300
_NEGLIGIBLE = -40.0


@njit(parallel=True, cache=True)
def gaussian_loglik(X, means, whiten, log_norm):
    """(T, N) Gaussian log-densities: ``whiten[i]`` = L_i^-1 (lower) of covariance i = L_i L_i^T,
    ``log_norm[i]`` = log det L_i + D/2 log 2 pi."""
    T, D = X.shape
    N = means.shape[0]
    out = np.empty((T, N))
    for t in prange(T):
        for i in range(N):
            q = 0.0
            for a in range(D):
                r = 0.0
                for c in range(a + 1):
                    r += whiten[i, a, c] * (X[t, c] - means[i, c])
                q += r * r
            out[t, i] = -0.5 * q - log_norm[i]
    return out


@njit(cache=True)
def backward_scaled(el, pmf, sf, trans, bstar, b, c):
    """Scaled backward messages into ``bstar`` (T, N), ``b`` (T + 1, N), ``c`` (T,).

    ``bstar[t]`` sums to one; the true messages are these times
    ``exp(sum_{k>=t} (m[k] + log c[k]))`` with ``m`` the row maxima removed from ``el``.
    Returns False (and leaves the outputs partial) when the scaling underflows.
    """
    T, N = el.shape
    K = pmf.shape[0]
    elc = np.empty_like(el)  # el[k] / c[k]: a segment's running product gains one per frame
    run = np.empty(N)
    acc = np.empty(N)
    b[T, :] = 1.0
    for t in range(T - 1, -1, -1):
        dmax = min(K, T - t)
        for i in range(N):
            run[i] = el[t, i]
            acc[i] = 0.0
        for d in range(1, dmax + 1):
            end = t + d
            if d > 1:
                for i in range(N):
                    run[i] *= elc[end - 1, i]
            if end == T:
                for i in range(N):
                    acc[i] += sf[d - 1, i] * run[i]
            else:
                for i in range(N):
                    acc[i] += pmf[d - 1, i] * run[i] * b[end, i]
        total = acc.sum()
        if not (total > _TINY and total < _HUGE):
            return False
        c[t] = total
        for i in range(N):
            bstar[t, i] = acc[i] / total
            elc[t, i] = el[t, i] / total
        if t > 0:
            for i in range(N):
                s = 0.0
                for j in range(N):
                    s += trans[i, j] * bstar[t, j]
                b[t, i] = s
    return True


@njit(cache=True)
def _pick(weights, u):
    """Index drawn with probability proportional to ``weights`` (non-negative), by one uniform."""
    target = u * weights.sum()
    cum = 0.0
    last = 0
    for j in range(weights.shape[0]):
        if weights[j] > 0.0:
            last = j
            cum += weights[j]
            if cum >= target:
                return j
    return last


@njit(cache=True)
def sample_scaled(el, pmf, sf, trans, init, bstar, b, c, u, z):
    """Forward-sample a state sequence into ``z`` from scaled messages; ``u``: 2T uniforms."""
    T, N = el.shape
    K = pmf.shape[0]
    weights = np.empty(N)
    t, prev, n = 0, -1, 0
    while t < T:
        for j in range(N):
            weights[j] = (init[j] if prev < 0 else trans[prev, j]) * bstar[t, j]
        state = _pick(weights, u[n])
        target = u[n + 1] * bstar[t, state] * c[t]
        n += 2
        run = el[t, state]
        cum = 0.0
        chosen = 1
        for d in range(1, min(K, T - t) + 1):
            end = t + d
            if d > 1:
                run *= el[end - 1, state] / c[end - 1]
            w = sf[d - 1, state] * run if end == T else pmf[d - 1, state] * run * b[end, state]
            if w > 0.0:
                chosen = d
                cum += w
                if cum >= target:
                    break
        z[t:t + chosen] = state
        t += chosen
        prev = state


@njit(cache=True)
def prefix_sum(loglik):
    """``cum[t] = sum_{k<t} loglik[k]``, shape (T + 1, N): segment scores by one subtraction."""
    T, N = loglik.shape
    cum = np.zeros((T + 1, N))
    for t in range(T):
        for i in range(N):
            cum[t + 1, i] = cum[t, i] + loglik[t, i]
    return cum


@njit(cache=True)
def _segment_scores(cum, logpmf, logsf, b, t, scores):
    """Fill ``scores[d - 1, i]`` = log p(duration d, frames t..t+d-1, rest | segment i at t).

    Returns the largest admissible duration ``min(K, T - t)``; rows past it are untouched.
    """
    T = cum.shape[0] - 1
    N = cum.shape[1]
    dmax = min(logpmf.shape[0], T - t)
    for d in range(1, dmax + 1):
        end = t + d
        for i in range(N):
            emit = cum[end, i] - cum[t, i]
            if end == T:
                scores[d - 1, i] = logsf[d - 1, i] + emit
            else:
                scores[d - 1, i] = logpmf[d - 1, i] + emit + b[end, i]
    return dmax


@njit(cache=True)
def _logsumexp(x):
    m = x.max()
    if m == -np.inf:
        return m
    return m + np.log(np.exp(x - m).sum())


@njit(cache=True)
def _logsumexp_sum(a, b):
    """``logsumexp(a + b)`` of two vectors without a temporary."""
    m = -np.inf
    for j in range(a.shape[0]):
        m = max(m, a[j] + b[j])
    if m == -np.inf:
        return m
    s = 0.0
    for j in range(a.shape[0]):
        s += np.exp(a[j] + b[j] - m)
    return m + np.log(s)


@njit(cache=True)
def backward_log(cum, logpmf, logsf, logtrans, bstar, b):
    """Log-space backward messages into ``bstar`` (T, N) and ``b`` (T + 1, N)."""
    T = cum.shape[0] - 1
    N = cum.shape[1]
    scores = np.empty((logpmf.shape[0], N))
    top = np.empty(N)
    acc = np.empty(N)
    b[T, :] = 0.0
    for t in range(T - 1, -1, -1):
        dmax = _segment_scores(cum, logpmf, logsf, b, t, scores)
        top[:] = -np.inf
        acc[:] = 0.0
        for d in range(dmax):
            for i in range(N):
                top[i] = max(top[i], scores[d, i])
        for d in range(dmax):
            for i in range(N):
                x = scores[d, i] - top[i]
                if x > _NEGLIGIBLE:  # exp(-40) < eps / 2**8: below rounding, and spares the exp
                    acc[i] += np.exp(x)
        for i in range(N):
            bstar[t, i] = top[i] + np.log(acc[i]) if top[i] > -np.inf else -np.inf
        if t > 0:
            for i in range(N):
                b[t, i] = _logsumexp_sum(logtrans[i], bstar[t])


@njit(cache=True)
def sample_log(cum, logpmf, logsf, logtrans, loginit, bstar, b, u, z):
    """Forward-sample a state sequence into ``z`` from log-space messages; ``u``: 2T uniforms."""
    T = cum.shape[0] - 1
    N = cum.shape[1]
    scores = np.empty((logpmf.shape[0], N))
    t, prev, n = 0, -1, 0
    while t < T:
        logw = (loginit if prev < 0 else logtrans[prev]) + bstar[t]
        state = _pick(np.exp(logw - logw.max()), u[n])
        dmax = _segment_scores(cum, logpmf, logsf, b, t, scores)
        col = scores[:dmax, state]
        chosen = _pick(np.exp(col - col.max()), u[n + 1]) + 1
        n += 2
        z[t:t + chosen] = state
        t += chosen
        prev = state


@njit(cache=True)
def viterbi(cum, logpmf, logsf, logtrans, loginit, z):
    """Most probable state sequence (paper eq. 3) into ``z``: max-product backward, then trace."""
    T = cum.shape[0] - 1
    N = cum.shape[1]
    scores = np.empty((logpmf.shape[0], N))
    vstar = np.empty((T, N))
    v = np.empty((T + 1, N))
    best_d = np.empty((T, N), dtype=np.int64)
    best_next = np.empty((T, N), dtype=np.int64)
    v[T, :] = 0.0
    for t in range(T - 1, -1, -1):
        dmax = _segment_scores(cum, logpmf, logsf, v, t, scores)
        vstar[t, :] = -np.inf
        best_d[t, :] = 1
        for d in range(dmax):
            for i in range(N):
                if scores[d, i] > vstar[t, i]:
                    vstar[t, i] = scores[d, i]
                    best_d[t, i] = d + 1
        if t > 0:
            for i in range(N):
                v[t, i] = -np.inf
                best_next[t, i] = 0
                for j in range(N):
                    x = logtrans[i, j] + vstar[t, j]
                    if x > v[t, i]:
                        v[t, i] = x
                        best_next[t, i] = j
    state = np.argmax(loginit + vstar[0])
    t = 0
    while t < T:
        d = best_d[t, state]
        z[t:t + d] = state
        t += d
        if t < T:
            state = best_next[t, state]


@njit(cache=True)
def _scaled_emissions(loglik):
    """``exp(loglik - row max)`` and the row maxima."""
    m = np.empty(loglik.shape[0])
    el = np.empty_like(loglik)
    for t in range(loglik.shape[0]):
        m[t] = loglik[t].max()
        for i in range(loglik.shape[1]):
            el[t, i] = np.exp(loglik[t, i] - m[t])
    return el, m


@njit(cache=True)
def _messages(ll, pmf, sf, logpmf, logsf, trans, logtrans, init, loginit):
    """Backward messages of one sequence: scaled, or log-space where scaling underflows.

    Returns ``(scaled, el, bstar, b, c, cum, log p(y))``; ``el, c`` serve the scaled form,
    ``cum`` the log one (each left empty for the other).
    """
    T, N = ll.shape
    bstar = np.empty((T, N))
    b = np.empty((T + 1, N))
    el, m = _scaled_emissions(ll)
    c = np.empty(T)
    if backward_scaled(el, pmf, sf, trans, bstar, b, c):
        total = m.sum() + np.log(c).sum() + np.log((init * bstar[0]).sum())
        return True, el, bstar, b, c, np.empty((0, N)), total
    cum = prefix_sum(ll)
    backward_log(cum, logpmf, logsf, logtrans, bstar, b)
    return False, el, bstar, b, c, cum, _logsumexp(loginit + bstar[0])


@njit(parallel=True, cache=True)
def sample_states_batch(loglik, bounds, pmf, sf, logpmf, logsf, trans, init, uniforms,
                        z, seq_loglik, fell_back):
    """One blocked-Gibbs state update of every sequence (frames concatenated, ``bounds`` offsets).

    Writes the sampled states into ``z``, log p(y | params) of each sequence into
    ``seq_loglik`` and whether it needed the log-space fallback into ``fell_back``.
    ``uniforms`` holds two per frame.
    """
    logtrans = np.log(trans)  # log(0) = -inf without a warning inside numba
    loginit = np.log(init)
    for s in prange(bounds.shape[0] - 1):
        lo, hi = bounds[s], bounds[s + 1]
        scaled, el, bstar, b, c, cum, total = _messages(
            loglik[lo:hi], pmf, sf, logpmf, logsf, trans, logtrans, init, loginit)
        seq_loglik[s] = total
        fell_back[s] = not scaled
        u = uniforms[2 * lo:2 * hi]
        if scaled:
            sample_scaled(el, pmf, sf, trans, init, bstar, b, c, u, z[lo:hi])
        else:
            sample_log(cum, logpmf, logsf, logtrans, loginit, bstar, b, u, z[lo:hi])


@njit(parallel=True, cache=True)
def loglik_batch(loglik, bounds, pmf, sf, logpmf, logsf, trans, init, seq_loglik):
    """log p(y | params) of every sequence into ``seq_loglik``."""
    logtrans = np.log(trans)
    loginit = np.log(init)
    for s in prange(bounds.shape[0] - 1):
        seq_loglik[s] = _messages(loglik[bounds[s]:bounds[s + 1]], pmf, sf, logpmf, logsf,
                                  trans, logtrans, init, loginit)[6]


@njit(parallel=True, cache=True)
def viterbi_batch(loglik, bounds, logpmf, logsf, logtrans, loginit, z):
    """HSMM Viterbi of every sequence (frames concatenated, ``bounds`` offsets) into ``z``."""
    for s in prange(bounds.shape[0] - 1):
        lo, hi = bounds[s], bounds[s + 1]
        viterbi(prefix_sum(loglik[lo:hi]), logpmf, logsf, logtrans, loginit, z[lo:hi])
