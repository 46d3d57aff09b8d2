"""The HSMM: messages against brute-force enumeration, sampler, Viterbi, recovery, determinism."""

import itertools

import numpy as np
import pytest

from trainer import hsmm_messages as messages
from trainer.hsmm import (
    HSMMConfig,
    HSMMParams,
    adjusted_rand_index,
    backward_messages,
    check_sequences,
    duration_tables,
    emission_loglik,
    fit,
    kernel_tables,
    log_likelihood,
    log_tables,
    sample,
    viterbi,
)


def make_params(means, rates, trunc, trans=None, init=None, scale=1.0):
    means = np.asarray(means, dtype=float)
    N, D = means.shape
    if trans is None:
        trans = np.ones((N, N)) - np.eye(N)
    trans = np.asarray(trans, dtype=float)
    return HSMMParams(
        init=np.full(N, 1.0 / N) if init is None else np.asarray(init, dtype=float),
        trans_full=trans / trans.sum(axis=1, keepdims=True),
        beta=np.full(N, 1.0 / N),
        rates=np.asarray(rates, dtype=float),
        means=means,
        covs=np.tile(scale * np.eye(D), (N, 1, 1)),
        trunc=trunc,
    )


def tiny_problem():
    """3 states, 7 frames, truncation 4 < T: small enough to enumerate every state path."""
    params = make_params(
        means=[[0.0, 0.0], [1.0, 0.5], [-0.5, 1.0]], rates=[1.5, 0.5, 2.5], trunc=4,
        trans=[[0, 0.7, 0.3], [0.4, 0, 0.6], [0.5, 0.5, 0]], init=[0.5, 0.3, 0.2])
    X = np.random.default_rng(3).normal(scale=0.8, size=(7, 2))
    return params, X


def segments_logprob(path, loglik, logpmf, logsf, logA):
    """log p(frames, path | its first segment starts at frame 0), or None past the truncation."""
    runs = [(s, len(list(g))) for s, g in itertools.groupby(path)]
    if max(length for _, length in runs) > logpmf.shape[0]:
        return None
    lp = loglik[np.arange(len(path)), path].sum()
    for k, (state, length) in enumerate(runs):
        lp += (logsf if k == len(runs) - 1 else logpmf)[length - 1, state]  # the last is censored
        lp += logA[runs[k - 1][0], state] if k > 0 else 0.0
    return lp


def enumerate_paths(params, X):
    """Every admissible frame-level state path of X (no self-transitions: path = segmentation),
    with log p(X, path | a segment starts at frame 0)."""
    loglik = emission_loglik(X, params.means, params.covs)
    logpmf, logsf = duration_tables(params.rates, params.trunc)
    logA = np.log(params.transitions + 1e-300)
    for path in itertools.product(range(params.num_states), repeat=len(X)):
        lp = segments_logprob(path, loglik, logpmf, logsf, logA)
        if lp is not None:
            yield path, lp


def brute_force(params, X):
    """log p(X, z) of every admissible state path z."""
    return {path: np.log(params.init[path[0]]) + lp for path, lp in enumerate_paths(params, X)}


def run_sampler(params, sequences, seed):
    """One state-sampling step of the Gibbs sampler on ``sequences``; returns (z, loglik, fell_back)."""
    X = np.concatenate(sequences)
    bounds = np.cumsum([0] + [len(s) for s in sequences]).astype(np.int64)
    z = np.empty(len(X), dtype=np.int64)
    seq_loglik = np.empty(len(sequences))
    fell_back = np.zeros(len(sequences), dtype=bool)
    messages.sample_states_batch(
        emission_loglik(X, params.means, params.covs), bounds, *kernel_tables(params),
        np.random.default_rng(seed).random(2 * len(X)), z, seq_loglik, fell_back)
    return np.split(z, bounds[1:-1]), seq_loglik, fell_back


def test_marginal_likelihood_matches_enumeration_in_both_recursions():
    params, X = tiny_problem()
    exact = np.logaddexp.reduce(list(brute_force(params, X).values()))
    for scaled in (True, False):
        _, _, total = backward_messages(params, X, scaled=scaled)
        assert total == pytest.approx(exact, abs=1e-9)


def test_backward_messages_match_enumeration_of_the_suffix():
    """bstar[t, i] = sum over paths of frames t.. that start a segment of i at t."""
    params, X = tiny_problem()
    bstar, _, _ = backward_messages(params, X)
    for t in (len(X) - 1, 4, 2):
        suffix = list(enumerate_paths(params, X[t:]))
        for i in range(params.num_states):
            exact = np.logaddexp.reduce([lp for path, lp in suffix if path[0] == i])
            assert bstar[t, i] == pytest.approx(exact, abs=1e-9)


def test_sampled_state_marginals_match_enumeration():
    params, X = tiny_problem()
    joint = brute_force(params, X)
    paths = np.array(list(joint))
    post = np.exp(np.array(list(joint.values())) - np.logaddexp.reduce(list(joint.values())))
    exact = np.stack([(post[:, None] * (paths == i)).sum(axis=0) for i in range(3)], axis=1)
    copies = 20000
    z, _, fell_back = run_sampler(params, [X] * copies, seed=0)
    assert not fell_back.any()
    empirical = np.stack([(np.stack(z) == i).mean(axis=0) for i in range(3)], axis=1)
    np.testing.assert_allclose(empirical, exact, atol=0.02)  # 5 standard errors
    top = np.argmax(post)
    share = np.mean([tuple(s) == tuple(paths[top]) for s in z])
    assert share == pytest.approx(post[top], abs=0.02)


def test_viterbi_matches_enumeration():
    params, X = tiny_problem()
    joint = brute_force(params, X)
    best = max(joint, key=joint.get)
    np.testing.assert_array_equal(viterbi(params, [X])[0], best)


def test_viterbi_returns_the_known_path_of_a_hand_built_model():
    params = make_params(means=[[0.0, 0.0, 0.0], [4.0, 0.0, 0.0], [0.0, 4.0, 0.0]],
                         rates=[29.0, 49.0, 19.0], trunc=80)
    truth = np.repeat([0, 1, 2, 0, 2, 1], [30, 50, 20, 30, 20, 50])
    X = params.means[truth] + np.random.default_rng(1).normal(scale=0.5, size=(len(truth), 3))
    np.testing.assert_array_equal(viterbi(params, [X])[0], truth)


def test_viterbi_lets_durations_overrule_a_one_frame_glitch():
    """A single frame nearer another state's mean stays in its segment: 1-frame durations are
    improbable under Poisson(29), so the semi-Markov path differs from frame-wise argmax."""
    params = make_params(means=[[0.0], [3.0]], rates=[29.0, 29.0], trunc=60)
    truth = np.repeat([0, 1], [30, 30])
    X = params.means[truth].copy()
    X[10] = 2.0
    loglik = emission_loglik(X, params.means, params.covs)
    assert loglik[10].argmax() == 1
    np.testing.assert_array_equal(viterbi(params, [X])[0], truth)


def test_log_space_sampler_draws_the_same_paths_as_the_scaled_one():
    params, X = tiny_problem()
    loglik = emission_loglik(X, params.means, params.covs)
    logpmf, logsf = duration_tables(params.rates, params.trunc)
    T, N = loglik.shape
    m = loglik.max(axis=1)
    el = np.exp(loglik - m[:, None])
    bstar_s, b_s, c = np.empty((T, N)), np.empty((T + 1, N)), np.empty(T)
    assert messages.backward_scaled(el, np.exp(logpmf), np.exp(logsf), params.transitions,
                                    bstar_s, b_s, c)
    cum = messages.prefix_sum(loglik)
    _, _, logA, loginit = log_tables(params)
    bstar_l, b_l = np.empty((T, N)), np.empty((T + 1, N))
    messages.backward_log(cum, logpmf, logsf, logA, bstar_l, b_l)
    np.testing.assert_allclose(backward_messages(params, X)[0], bstar_l, atol=1e-9)
    rng = np.random.default_rng(5)
    for _ in range(200):
        u = rng.random(2 * T)
        z_s, z_l = np.empty(T, dtype=np.int64), np.empty(T, dtype=np.int64)
        messages.sample_scaled(el, np.exp(logpmf), np.exp(logsf), params.transitions,
                               params.init, bstar_s, b_s, c, u, z_s)
        messages.sample_log(cum, logpmf, logsf, logA, loginit, bstar_l, b_l, u, z_l)
        np.testing.assert_array_equal(z_s, z_l)


def test_underflowing_sequence_falls_back_to_log_space():
    """One 400-frame segment under Poisson(1): p(D >= 400) ~ e^-2000 is 0 in doubles, so the
    scaled recursion underflows; the log-space one still gives the right path and likelihood."""
    params = make_params(means=[[0.0], [50.0]], rates=[1.0, 1.0], trunc=400)
    X = np.zeros((400, 1))
    ok = np.zeros((20, 1))
    with pytest.raises(FloatingPointError):
        backward_messages(params, X, scaled=True)
    z, seq_loglik, fell_back = run_sampler(params, [X, ok], seed=0)
    assert fell_back.tolist() == [True, False]
    assert (z[0] == 0).all()
    assert seq_loglik[0] == pytest.approx(backward_messages(params, X, scaled=False)[2])
    assert seq_loglik[1] == pytest.approx(backward_messages(params, ok, scaled=True)[2])
    assert np.isfinite(seq_loglik[0])
    np.testing.assert_allclose(log_likelihood(params, [X, ok]), seq_loglik)


def true_model():
    return make_params(
        means=[[0.0, 0.0, 0.0, 0.0], [2.5, 0.0, 0.0, 0.0], [0.0, 2.5, 0.0, 0.0], [0.0, 0.0, 2.5, 2.5]],
        rates=[30.0, 60.0, 20.0, 40.0], trunc=150)


# A weak duration prior (mean 40 frames, sd 28) lets the rates follow the data.
FAST = HSMMConfig(max_states=10, trunc=150, min_sweeps=50, max_sweeps=150, dur_alpha0=2.0,
                  dur_beta0=0.05)


def test_fit_recovers_a_known_segmentation():
    truth_model = true_model()
    rng = np.random.default_rng(11)
    data = [sample(truth_model, 700, rng) for _ in range(3)]
    result = fit([X for X, _ in data], FAST, np.random.default_rng(0), progress=False)
    assert result.converged
    labels = np.concatenate(viterbi(result.params, [X for X, _ in data]))
    assert adjusted_rand_index(np.concatenate([z for _, z in data]), labels) >= 0.9
    main_states = np.argsort(np.bincount(labels, minlength=10))[-4:]
    np.testing.assert_allclose(np.sort(result.params.rates[main_states]), [20, 30, 40, 60], rtol=0.3)


def test_fit_is_deterministic_for_a_seed():
    rng = np.random.default_rng(2)
    X = [sample(true_model(), 400, rng)[0]]
    config = HSMMConfig(max_states=8, trunc=120, min_sweeps=5, max_sweeps=5)
    first = fit(X, config, np.random.default_rng(7), progress=False)
    again = fit(X, config, np.random.default_rng(7), progress=False)
    other = fit(X, config, np.random.default_rng(8), progress=False)
    np.testing.assert_array_equal(first.trace, again.trace)
    np.testing.assert_array_equal(first.params.means, again.params.means)
    np.testing.assert_array_equal(first.states[0], again.states[0])
    assert not np.array_equal(first.trace, other.trace)


def test_params_survive_a_save_and_load(tmp_path):
    params, _ = tiny_problem()
    params.save(tmp_path / "hsmm.npz")
    loaded = HSMMParams.load(tmp_path / "hsmm.npz")
    for name in ("init", "trans_full", "beta", "rates", "means", "covs"):
        np.testing.assert_array_equal(getattr(loaded, name), getattr(params, name))
    assert loaded.trunc == params.trunc


def test_bad_sequences_are_refused_with_a_reason():
    with pytest.raises(ValueError, match="NaN"):
        check_sequences([np.array([[0.0, np.nan]])])
    with pytest.raises(ValueError, match="one D"):
        check_sequences([np.zeros((3, 2)), np.zeros((3, 4))])
    with pytest.raises(ValueError, match="empty"):
        check_sequences([np.zeros((0, 2))])
    with pytest.raises(ValueError, match="no sequences"):
        check_sequences([])
    with pytest.raises(ValueError, match="> 0"):
        HSMMConfig(alpha=0.0)


def test_adjusted_rand_index_known_values():
    assert adjusted_rand_index([0, 0, 1, 1], [5, 5, 3, 3]) == 1.0
    assert adjusted_rand_index([0, 0, 1, 1], [0, 0, 1, 2]) == pytest.approx(4 / 7)
    assert adjusted_rand_index([0, 0, 0, 0], [0, 1, 2, 3]) == pytest.approx(0.0)
    assert adjusted_rand_index([0, 1, 0, 1], [0, 0, 1, 1]) == pytest.approx(-0.5)
