"""BP-AR-HMM segmentation: HMM kernels against brute-force enumeration, the MNIW conjugate update against
numpy/scipy, the sampler on switching VAR(1) data, padding invariance and bad input."""

import dataclasses
import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import float64, raises_naming
from scipy.special import logsumexp
from scipy.stats import invwishart, matrix_normal

from jaxskill import segment as S
from jaxskill.segment import mniw, model, preprocessing, stream


def _small_hmm(k=3, t=5, seed=0, inactive=None):
    rng = np.random.default_rng(seed)
    trans = rng.dirichlet(np.full(k, 2.0), size=k)
    pi0 = rng.dirichlet(np.ones(k))
    if inactive is not None:  # a feature switched off: no mass into it, no start in it
        trans[:, inactive] = 0.0
        trans /= trans.sum(1, keepdims=True)
        pi0[inactive] = 0.0
        pi0 /= pi0.sum()
    return pi0, trans, rng.normal(size=(t, k))


def _paths(pi0, trans, log_b):
    """Every state path and its log joint probability."""
    t, k = log_b.shape
    paths = np.array(list(itertools.product(range(k), repeat=t)))
    with np.errstate(divide="ignore"):
        logp = np.log(pi0[paths[:, 0]]) + log_b[np.arange(t)[None], paths].sum(1)
        logp = logp + np.log(trans[paths[:, :-1], paths[:, 1:]]).sum(1)
    return paths, logp


def _marginals(paths, logp, k):
    p = np.exp(logp - logsumexp(logp))
    return np.stack([np.bincount(paths[:, t], weights=p, minlength=k) for t in range(paths.shape[1])])


@pytest.mark.parametrize("inactive", [None, 1])
def test_forward_filter_equals_brute_force(x64, inactive):
    hmms = [_small_hmm(4, 5, seed=s, inactive=inactive) for s in range(3)]
    want = [logsumexp(_paths(*h)[1]) for h in hmms]
    pi0, trans, log_b = (jnp.asarray(np.stack(a)) for a in zip(*hmms))
    with np.errstate(divide="ignore"):
        log_pi0 = jnp.log(pi0)
    log_alpha, ll = jax.jit(jax.vmap(S.forward_filter))(log_pi0, trans, log_b)
    np.testing.assert_allclose(ll, want, rtol=1e-12)
    # alpha_T(k) = p(y_1..T, z_T = k)
    for h, la in zip(hmms, np.asarray(log_alpha)):
        paths, logp = _paths(*h)
        last = [logsumexp(logp[paths[:, -1] == j]) if np.any(np.isfinite(logp[paths[:, -1] == j])) else -np.inf
                for j in range(4)]
        np.testing.assert_allclose(np.exp(la[-1]), np.exp(last), rtol=1e-12, atol=1e-300)


def test_ffbs_marginals_and_viterbi(x64):
    pi0, trans, log_b = _small_hmm(3, 6, seed=3)
    paths, logp = _paths(pi0, trans, log_b)
    want = _marginals(paths, logp, 3)
    args = (jnp.log(jnp.asarray(pi0)), jnp.asarray(trans), jnp.asarray(log_b))
    n = 4000
    z, ll = jax.jit(jax.vmap(lambda k: S.ffbs(k, *args)))(jax.random.split(jax.random.PRNGKey(0), n))
    z = np.asarray(z)
    np.testing.assert_allclose(ll, logsumexp(logp), rtol=1e-12)
    emp = np.stack([np.bincount(z[:, t], minlength=3) / n for t in range(6)])
    np.testing.assert_allclose(emp, want, atol=0.03)
    # the backward step's conditional: consecutive pairs
    p = np.exp(logp - logsumexp(logp))
    pair = np.zeros((3, 3))
    np.add.at(pair, (paths[:, 2], paths[:, 3]), p)
    pair_emp = np.zeros((3, 3))
    np.add.at(pair_emp, (z[:, 2], z[:, 3]), 1.0 / n)
    np.testing.assert_allclose(pair_emp, pair, atol=0.03)
    np.testing.assert_array_equal(S.viterbi(*args), paths[np.argmax(logp)])
    # minimum duration 2: every run but the last lasts >= 2 steps
    def ok(path):
        runs = [len(list(g)) for _, g in itertools.groupby(path)]
        return all(r >= 2 for r in runs[:-1])

    allowed = np.array([ok(pth) for pth in paths])
    np.testing.assert_array_equal(S.viterbi(*args, min_duration=2), paths[np.argmax(np.where(allowed, logp, -np.inf))])


def test_padding_leaves_likelihood_and_path_unchanged(x64):
    pi0, trans, log_b = _small_hmm(3, 7, seed=5)
    args = (jnp.log(jnp.asarray(pi0)), jnp.asarray(trans))
    junk = np.random.default_rng(0).normal(scale=50.0, size=(5, 3))
    padded = jnp.asarray(np.concatenate([log_b, junk]))
    mask = jnp.arange(12) < 7
    la, ll = S.forward_filter(*args, jnp.asarray(log_b))
    la_p, ll_p = S.forward_filter(*args, padded, mask)
    np.testing.assert_allclose(ll_p, ll, rtol=1e-13)
    np.testing.assert_allclose(la_p[:7], la, rtol=1e-13)
    np.testing.assert_array_equal(S.viterbi(*args, padded, mask)[:7], S.viterbi(*args, jnp.asarray(log_b)))


def test_sampler_likelihood_and_statistics_ignore_padding(x64):
    """The sampler's per-demonstration marginal likelihood and the dynamics' posteriors do not depend on
    what the padding after a demonstration's end holds."""
    rng = np.random.default_rng(2)
    t, d, nf = 40, 3, 4
    data = rng.normal(size=(1, t, d)).cumsum(1)
    pre = S.Preprocessed(data, np.ones((1, t), bool), np.array([t]), 20.0, np.zeros(d), np.ones(d), 20.0,
                         np.array([t]))
    junk = np.concatenate([data, rng.normal(scale=30.0, size=(1, 15, d))], axis=1)
    pre_p = pre._replace(data=junk, mask=np.arange(t + 15)[None] < t)
    prior = S.mniw_prior(data, pre.mask, scaled=True, random_walk=True)
    a = jnp.asarray(rng.normal(scale=0.3, size=(nf, d, d + 1)) + np.eye(d, d + 1))
    sig = jnp.asarray(np.stack([np.eye(d) * (0.5 + k) for k in range(nf)]))
    eta = jnp.asarray(rng.gamma(2.0, size=(nf, nf)) + 5 * np.eye(nf))
    f = jnp.asarray([True, True, False, True])
    z = rng.integers(0, nf, size=t + 15)
    out = []
    for p in (pre, pre_p):
        dat = model._prepare(p, prior, 1, True)
        lb = model._emissions(a, sig, dat)[0]
        n = dat.valid.shape[1]
        post = model._posteriors(prior, dat, jnp.asarray(z[None, :n]), nf)
        out.append((model._marginal(eta, f, lb, dat.valid[0]), model._neighbours(eta, f, lb, dat.valid[0]), post))
    np.testing.assert_allclose(out[1][0], out[0][0], rtol=1e-12)
    np.testing.assert_allclose(out[1][1], out[0][1], rtol=1e-12)
    for u, v in zip(out[1][2], out[0][2]):
        np.testing.assert_allclose(u, v, rtol=1e-12, atol=1e-12)


def _mniw_case(seed=0, d=3, m=4, n=40):
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(d, d))
    prior = S.MNIW(jnp.asarray(rng.normal(size=(d, m))), jnp.asarray(np.diag(rng.uniform(0.5, 2.0, m))),
                   jnp.asarray(d + 4.0), jnp.asarray(a @ a.T + d * np.eye(d)))
    x = rng.normal(size=(n, m))
    y = x @ rng.normal(size=(m, d)) + 0.3 * rng.normal(size=(n, d))
    w = (rng.uniform(size=n) < 0.7).astype(float)
    return prior, x, y, w


def test_mniw_posterior_equals_closed_form(x64):
    prior, x, y, w = _mniw_case()
    post = jax.jit(S.mniw_posterior)(prior, jnp.asarray(x), jnp.asarray(y), jnp.asarray(w))
    m0, k0, nu0, s0 = (np.asarray(v) for v in prior)
    kn = k0 + (x * w[:, None]).T @ x
    mn = (m0 @ k0 + (y * w[:, None]).T @ x) @ np.linalg.inv(kn)
    sn = s0 + (y * w[:, None]).T @ y + m0 @ k0 @ m0.T - mn @ kn @ mn.T
    np.testing.assert_allclose(post.K, kn, rtol=1e-12)
    np.testing.assert_allclose(post.M, mn, rtol=1e-10)
    np.testing.assert_allclose(post.S, sn, rtol=1e-10)
    np.testing.assert_allclose(post.nu, nu0 + w.sum(), rtol=1e-14)
    # log densities against scipy, and the evidence by Bayes' rule at an arbitrary (A, Sigma)
    a_t, s_t = np.asarray(post.M) + 0.1, np.asarray(post.S) / 30.0
    want = (matrix_normal(m0, s_t, np.linalg.inv(k0)).logpdf(a_t) + invwishart(float(nu0), s0).logpdf(s_t))
    np.testing.assert_allclose(S.mniw_logpdf(prior, jnp.asarray(a_t), jnp.asarray(s_t)), want, rtol=1e-10)
    r = y - x @ a_t.T
    sol = np.linalg.solve(np.linalg.cholesky(s_t), r.T)
    loglik = np.sum(w * (-0.5 * np.sum(sol**2, 0) - 0.5 * np.linalg.slogdet(s_t)[1] - 1.5 * np.log(2 * np.pi)))
    evidence = loglik + want - float(S.mniw_logpdf(post, jnp.asarray(a_t), jnp.asarray(s_t)))
    np.testing.assert_allclose(S.mniw_log_marginal(prior, post), evidence, rtol=1e-10)


def _collapsed_score(pre, z, r, basis, nf=4):
    """The sampler's collapsed score of the labels ``z`` at VAR order ``r``, its regressors in the
    difference basis or not, and the posterior-mean dynamics mapped back to the lags."""
    prior = S.mniw_prior(pre.data, pre.mask, ar_order=r, scaled=True, random_walk=True)
    if basis:
        prior, dat, t = model._prepare_in_difference_basis(pre, prior, r, True)
    else:
        dat = model._prepare(pre, prior, r, True)
    zj = jnp.asarray(z[:, : dat.valid.shape[1]])
    f = jnp.asarray(np.stack([np.isin(np.arange(nf), zi) for zi in np.asarray(zj)]))
    post = model._posteriors(prior, dat, zj, nf)
    score = model._score(model._SweepConfig(nf, 1.0, 1.0, 50.0, 20, 3, 64, True), prior, post, f, zj, dat.valid)
    a = np.asarray(post.M)
    return float(score), (a @ t if basis else a)


@pytest.mark.parametrize("r", [2, 3])
def test_difference_basis_leaves_the_model_unchanged(x64, r):
    """The sampler's regressors ``[y_{t-1}, y_{t-1} - y_{t-2}, .., 1]`` with the prior mapped to them give the
    collapsed score and the dynamics of the lags ``[y_{t-1} .. y_{t-r}, 1]`` (a reparameterization)."""
    rng = np.random.default_rng(4)
    t, d = 60, 3
    data = rng.normal(size=(2, t, d)).cumsum(1).cumsum(1) * 0.1  # smooth: nearly collinear lags
    pre = S.Preprocessed(data, np.ones((2, t), bool), np.array([t, t]), 20.0, np.zeros(d), np.ones(d), 20.0,
                         np.array([t, t]))
    z = np.repeat(rng.integers(0, 4, size=(2, 6)), 10, axis=1)
    basis = mniw._difference_basis(d, r, True)
    assert basis.shape == (d * r + 1, d * r + 1) and abs(np.linalg.det(basis)) == 1.0
    lags = preprocessing._regressors(data, pre.mask, r, True)[0]
    np.testing.assert_allclose((lags @ basis.T)[..., d:2 * d], lags[..., :d] - lags[..., d:2 * d])
    (s_lag, a_lag), (s_dif, a_dif) = (_collapsed_score(pre, z, r, b) for b in (False, True))
    np.testing.assert_allclose(s_dif, s_lag, rtol=1e-10)
    np.testing.assert_allclose(a_dif, a_lag, rtol=1e-8, atol=1e-8)
    # the random-walk prior mean y_t = y_{t-1} is the same in both bases
    prior = S.mniw_prior(data, pre.mask, ar_order=r, scaled=True, random_walk=True)
    np.testing.assert_allclose(mniw._prior_in_basis(prior, basis).M, prior.M, atol=1e-12)


def test_mniw_sample_and_gamma_moments(x64):
    prior, *_ = _mniw_case(seed=1)
    prior = prior._replace(nu=jnp.asarray(13.0))
    a, s = jax.jit(jax.vmap(S.mniw_sample, (0, None)))(jax.random.split(jax.random.PRNGKey(1), 4000), prior)
    np.testing.assert_allclose(np.mean(s, 0), np.asarray(prior.S) / (13.0 - 3 - 1), rtol=0.06, atol=0.02)
    sd_a = np.sqrt(np.diag(np.asarray(prior.S)) / 9.0).max()  # a rough scale of A's spread
    np.testing.assert_allclose(np.mean(a, 0), prior.M, atol=6 * sd_a / np.sqrt(4000))
    # one program for the three shapes (eagerly, _gamma compiled each of its operations); moments in numpy
    draw = jax.jit(lambda a: stream._gamma(stream._Stream.from_key(jax.random.PRNGKey(2), 9 * 20000, 8 * 20000,
                                                                   jnp.float64), jnp.full(20000, a)))
    for shape in (0.3, 1.0, 5.0):
        g = np.asarray(draw(jnp.asarray(shape, jnp.float64)))
        assert float(np.min(g)) > 0
        np.testing.assert_allclose([np.mean(g), np.var(g)], [shape, shape], rtol=0.06)


def _rot(th):
    c, s = np.cos(th), np.sin(th)
    return np.array([[c, -s], [s, c]])


def _switching_var(seed=0, seqs=((0, 1, 2), (1, 2, 0), (2, 0, 1, 2), (0, 2, 0)), dur=(30, 50), noise=0.15):
    """Switching VAR(1) around three attractors (two rotating, one contracting), 20 Hz; the last
    demonstration lacks behaviour 1."""
    rng = np.random.default_rng(seed)
    a = [0.9 * _rot(0.3), 0.9 * _rot(-0.3), 0.6 * np.eye(2)]
    c = [np.array([3.0, 0.0]), np.array([-3.0, 0.0]), np.array([0.0, 3.0])]
    demos, labels = [], []
    for seq in seqs:
        y = [c[seq[0]] + rng.normal(size=2)]
        lab = []
        for k in seq:
            for _ in range(rng.integers(*dur)):
                y.append(c[k] + a[k] @ (y[-1] - c[k]) + noise * rng.standard_normal(2))
                lab.append(k)
        demos.append(np.array(y[1:]))
        labels.append(np.array(lab))
    return demos, labels


SMALL = S.SegmentConfig(n_features=8, n_chains=4, n_sweeps=150, smooth=None)  # at fs = 20 Hz


@pytest.fixture(scope="module")
def var_result():
    demos, labels = _switching_var()
    return demos, labels, S.segment(jax.random.PRNGKey(0), demos, SMALL, fs=20.0)


@pytest.mark.slow  # an MCMC run (kept out of make test's 15-minute budget)
def test_segment_recovers_switching_var(var_result):
    demos, labels, res = var_result
    n = len(demos)
    t_in = max(len(d) for d in demos)
    assert res.labels.shape == (n, t_in) and res.features.shape == (n, 8)
    pred = [np.asarray(res.labels[i, : len(lab)]) for i, lab in enumerate(labels)]
    assert all(np.all(np.asarray(res.labels[i, len(lab):]) == -1) for i, lab in enumerate(labels))
    assert S.hamming_error(labels, pred) <= 0.10
    true_b = [S.labels_to_boundaries(lab) / 20.0 for lab in labels]
    assert S.boundary_f1(true_b, list(res.boundary_times), 0.25) >= 0.9
    # one feature per behaviour, shared by every demonstration showing it; the last one lacks behaviour 1
    match = {}
    for lab, p in zip(labels, pred):
        for k in np.unique(lab):
            match.setdefault(int(k), set()).add(int(np.bincount(p[lab == k]).argmax()))
    assert all(len(v) == 1 for v in match.values()) and len(set.union(*match.values())) == 3
    assert int(np.asarray(res.used).sum()) == 3
    assert not bool(res.features[3, next(iter(match[1]))])
    np.testing.assert_array_equal(res.boundaries[0], S.labels_to_boundaries(res.labels[0]))
    assert res.log_likelihood.shape == res.log_score.shape == (4, 150)
    assert np.all(np.isfinite(np.asarray(res.log_score)))


@pytest.mark.slow  # an MCMC run (kept out of make test's 15-minute budget)
def test_segment_in_chain_batches(var_result):
    """Chains run two at a time (the XLA:CPU stall workaround) still recover the behaviours, and the
    traces cover every chain."""
    demos, labels, _ = var_result
    res = S.segment(jax.random.PRNGKey(0), demos, dataclasses.replace(SMALL, chain_batch=2), fs=20.0)
    pred = [np.asarray(res.labels[i, : len(lab)]) for i, lab in enumerate(labels)]
    assert S.hamming_error(labels, pred) <= 0.10
    assert res.log_score.shape == (4, 150) and 0 <= res.best_chain < 4
    assert float(res.log_score[res.best_chain].max()) == float(np.asarray(res.log_score).max())


@pytest.mark.slow  # an MCMC run (kept out of make test's 15-minute budget)
def test_segment_padded_input_with_junk_equals_list(var_result):
    demos, labels, res = var_result
    t = max(len(d) for d in demos)
    rng = np.random.default_rng(1)
    padded = rng.normal(scale=100.0, size=(len(demos), t, 2))  # junk after each demo's end
    for i, d in enumerate(demos):
        padded[i, : len(d)] = d
    lengths = np.array([len(d) for d in demos])
    res_p = S.segment(jax.random.PRNGKey(0), padded, SMALL, fs=20.0, lengths=lengths)
    np.testing.assert_array_equal(res_p.labels, res.labels)
    np.testing.assert_array_equal(res_p.log_score, res.log_score)


def test_preprocess_scaling_and_rate():
    rng = np.random.default_rng(0)
    demos = [np.cumsum(rng.normal(size=(n, 3)), 0) for n in (1000, 700)]
    pre = S.preprocess(demos, 100.0)
    assert pre.fs == 20.0 and list(pre.lengths) == [200, 140]
    assert pre.data.shape == (2, 200, 3) and pre.mask.sum() == 340
    real = np.concatenate([pre.data[i, : pre.lengths[i]] for i in range(2)])
    dif = np.concatenate([np.diff(pre.data[i, : pre.lengths[i]], axis=0) for i in range(2)])
    np.testing.assert_allclose(real.mean(0), 0.0, atol=1e-9)
    np.testing.assert_allclose(dif.std(0), 1.0, rtol=1e-9)
    assert np.all(pre.data[1, 140:] == 0.0)


def test_metrics():
    assert S.hamming_error([0, 0, 1, 1], [5, 5, 7, 7]) == 0.0
    assert S.hamming_error([[0, 0, 1, 1, -1]], [[1, 1, 1, 0, -1]]) == 0.25
    assert S.boundary_f1([[1.0, 2.0]], [[1.1, 3.0]], 0.25) == 0.5
    assert S.boundary_f1([[1.0]], [[1.0, 1.05]], 0.25) == pytest.approx(2 / 3)


def test_bad_input():
    rng = np.random.default_rng(0)
    good = [rng.normal(size=(200, 3)), rng.normal(size=(150, 3))]
    with pytest.raises(ValueError, match=r"same number of channels; demos\[0\] has 3, demos\[1\] has 2"):
        S.segment(jax.random.PRNGKey(0), [good[0], good[1][:, :2]], fs=100.0)
    short = r"demos\[1\] is too short to hold one segment: 4 samples at 20.0 Hz give 4 at 20.0 Hz, expected at least 5"
    with pytest.raises(ValueError, match=short):
        S.segment(jax.random.PRNGKey(0), [good[0], good[1][:4]], fs=20.0)
    bad = good[1].copy()
    bad[3, 1] = np.nan
    with pytest.raises(ValueError, match=r"demos\[1\] contains 1 non-finite"):
        S.segment(jax.random.PRNGKey(0), [good[0], bad], fs=100.0)
    with pytest.raises(ValueError, match="chain_batch must be n_chains = 4 with tempering"):
        S.SegmentConfig(n_chains=4, tempering=0.5, chain_batch=2)
    with pytest.raises(ValueError, match="chain_batch must be a positive integer, got 0"):
        S.SegmentConfig(chain_batch=0)
    with pytest.raises(ValueError, match="fs must be a positive"):
        S.segment(jax.random.PRNGKey(0), good, fs=-1.0)
    with pytest.raises(ValueError, match="n_features must be a positive integer, got 0"):
        S.SegmentConfig(n_features=0)
    with pytest.raises(ValueError, match=r"padded \(N, T, D\) array, got shape \(200, 3\)"):
        S.segment(jax.random.PRNGKey(0), good[0], fs=100.0)
    with pytest.raises(TypeError, match=r"demos\[0\] must be a real numeric array"):
        S.segment(jax.random.PRNGKey(0), [good[0].astype(complex), good[1]], fs=100.0)
    with pytest.raises(ValueError, match="lengths must lie in"):
        S.segment(jax.random.PRNGKey(0), np.zeros((2, 50, 3)), fs=20.0, lengths=np.array([50, 60]))


_NAN, _INF = float("nan"), float("inf")


@pytest.mark.parametrize("field,value,exc,match", [
    ("n_features", 0, ValueError, "n_features must be a positive integer, got 0"),
    ("n_chains", 2.5, ValueError, "n_chains must be a positive integer, got 2.5"),
    ("n_sweeps", _NAN, ValueError, "n_sweeps must be a positive integer, got nan"),
    ("n_sweeps", "10", TypeError, r"n_sweeps must be a positive integer, got '10' \(str\)"),
    ("ar_order", True, TypeError, "ar_order must be a positive integer, got True"),
    ("chunk", -3, ValueError, "chunk"),
    ("init_features", None, TypeError, "init_features"),
    ("chain_batch", 0, ValueError, "chain_batch must be a positive integer, got 0"),
    ("alpha", _NAN, ValueError, "alpha must be a positive finite number, got nan"),
    ("gamma", 0.0, ValueError, "gamma must be a positive finite number, got 0.0"),
    ("k0", _INF, ValueError, "k0 must be a positive finite number, got inf"),
    ("s0", -1.0, ValueError, "s0"),
    ("target_fs", None, TypeError, "target_fs"),
    ("birth_window", _NAN, ValueError, "birth_window"),
    ("kappa", _NAN, ValueError, "kappa must be a non-negative finite number, got nan"),
    ("min_duration", -0.5, ValueError, "min_duration"),
    ("smooth", _NAN, ValueError, "smooth"),
    ("smooth", "0.1", TypeError, "smooth"),
    ("nu0", _NAN, ValueError, "nu0"),
    ("tempering", _NAN, ValueError, r"tempering must be None or a number in \(0, 1\), got nan"),
    ("tempering", 1.0, ValueError, "tempering"),
    ("tempering", "0.5", TypeError, "tempering"),
    ("bias", 1, TypeError, r"bias must be a bool, got 1 \(int\)"),
    ("random_walk", "yes", TypeError, "random_walk"),
])
def test_segment_config_rejects_bad_values(field, value, exc, match):
    with raises_naming(field, match, exc):
        S.SegmentConfig(**{field: value})


def test_segment_config_is_frozen_normalized_and_hashable():
    with pytest.raises(ValueError, match="init_features must be <= n_features = 2, got 3"):
        S.SegmentConfig(n_features=2)
    with pytest.raises(ValueError, match="chain_batch must be n_chains = 4 with tempering"):
        S.SegmentConfig(n_chains=4, tempering=0.5, chain_batch=3)
    with pytest.raises(TypeError):
        S.SegmentConfig(12)  # keyword-only
    cfg = S.SegmentConfig(n_chains=4)
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.n_chains = 5
    with pytest.raises(ValueError, match="n_chains"):  # replace validates too
        dataclasses.replace(cfg, n_chains=0)
    # numbers are stored as int / float, so equal settings compare and hash equal (integral floats and numpy
    # scalars are normalized by the field checks; the tests' type checker refuses them at the constructor)
    same = S.SegmentConfig(n_chains=4, alpha=1, kappa=50, tempering=None, chain_batch=None)
    assert same == cfg and hash(same) == hash(cfg) and type(same.kappa) is float and type(same.alpha) is float
    from jaxskill.segment.config import _as_float, _as_int
    assert type(_as_int("n_chains", 4.0)) is int and type(_as_int("n_chains", np.int64(4))) is int
    assert type(_as_float("kappa", np.float32(50.0), positive=False)) is float
    assert dataclasses.replace(cfg, alpha=2.0) != cfg
    with raises_naming("config", "config must be a SegmentConfig", TypeError):
        S.segment(jax.random.PRNGKey(0), [np.zeros((50, 2))], {"n_chains": 4}, fs=20.0)
    with pytest.raises(ValueError, match=r"nu0 must exceed D - 1 = 2, got 1.5"):
        S.segment(jax.random.PRNGKey(0), [np.random.default_rng(0).normal(size=(50, 3))], S.SegmentConfig(nu0=1.5),
                  fs=20.0)


def _reuse_case():
    demos, _ = _switching_var(seqs=((0, 1), (1, 2)), dur=(12, 15))
    a = S.SegmentConfig(n_features=3, n_chains=2, n_sweeps=2, init_features=2, min_duration=0.5, smooth=None)
    b = S.SegmentConfig(n_features=3, n_chains=2, n_sweeps=2, init_features=2, min_duration=0.5, smooth=None, alpha=1)
    assert a == b and hash(a) == hash(b) and a is not b
    return demos, a, b


def test_equal_configs_give_equal_static_sampler_settings():
    """The jitted sampler's static argument (what its compile cache is keyed on, with the shapes) is equal
    and hashes equal for equal configs, and differs when an option of the sweep does."""
    from jaxskill.segment import sampler

    demos, a, b = _reuse_case()
    pre = S.preprocess(demos, 20.0, smooth=None)
    sa, sb = sampler._sweep_config(a, pre), sampler._sweep_config(b, pre)
    assert sa == sb and hash(sa) == hash(sb)
    assert sampler._sweep_config(dataclasses.replace(a, kappa=10.0), pre) != sa
    assert sampler._sweep_config(dataclasses.replace(a, n_sweeps=7), pre) == sa  # the schedule is not static


@pytest.mark.slow  # compiles the sampler once (~30 s), though its MCMC run is tiny
def test_equal_configs_reuse_the_compiled_sampler(monkeypatch):
    """A second call with the same shapes and an equal (not identical) config traces nothing again."""
    from jaxskill.segment import sampler

    traces = {"init": 0, "sweep": 0}

    def counting(name, fn):
        def wrapped(*args, **kwargs):
            traces[name] += 1
            return fn(*args, **kwargs)

        return wrapped

    monkeypatch.setattr(sampler, "_init_body", counting("init", sampler._init_body))
    monkeypatch.setattr(sampler, "_sweep_body", counting("sweep", sampler._sweep_body))
    demos, a, b = _reuse_case()
    first = S.segment(jax.random.PRNGKey(0), demos, a, fs=20.0)
    after_first = dict(traces)
    assert after_first["init"] > 0 and after_first["sweep"] > 0
    second = S.segment(jax.random.PRNGKey(0), demos, b, fs=20.0)
    assert traces == after_first
    np.testing.assert_array_equal(second.labels, first.labels)
    np.testing.assert_array_equal(second.log_score, first.log_score)


def _water_lifting(seed=0, n_demos=6, fs=100.0):
    """The adaptive-skills paper's task, synthetic: 7 joint angles and a stiffness, five phases (reach, pick up, reach,
    carry over, place) of which the first and third are the same primitive (the same joint displacement
    and stiffness level); minimum-jerk joint motion, first-order stiffness changes, per-demo durations."""
    rng = np.random.default_rng(seed)
    prim, d = [0, 1, 0, 2, 3], 7
    disp = [rng.normal(0, s, d) for s in (0.4, 0.15, 0.5, 0.4)]
    level = [0.2, 0.8, 0.5, 1.0]
    demos, labels = [], []
    for i in range(n_demos):
        dur = np.array([2.0, 1.5, 2.0, 2.5, 2.0]) * rng.uniform(0.75, 1.3, 5)
        edges = np.concatenate([[0], np.cumsum(dur)])
        t = np.arange(int(edges[-1] * fs) + 1) / fs
        seg = np.clip(np.searchsorted(edges, t, side="right") - 1, 0, 4)
        u = np.clip((t - edges[seg]) / dur[seg], 0, 1)
        s = 10 * u**3 - 15 * u**4 + 6 * u**5
        starts = np.cumsum([rng.normal(0, 0.05, d)] + [disp[p] * rng.uniform(0.9, 1.1) for p in prim], axis=0)
        q = starts[seg] + (starts[seg + 1] - starts[seg]) * s[:, None]
        k = np.empty(len(t))
        kv = 0.3
        for j in range(len(t)):
            kv += (level[prim[seg[j]]] * (1 + 0.1 * (i % 2)) - kv) / (0.15 * fs)
            k[j] = kv
        noisy = (q + 0.002 * rng.standard_normal(q.shape), k + 0.02 * rng.standard_normal(len(t)))
        demos.append(np.column_stack(noisy))
        labels.append(np.array(prim)[seg])
    return demos, labels


@pytest.mark.slow
def test_segment_water_lifting():
    """The adaptive-skills paper's experiment at its size: 6 demonstrations, 10 chains x 500 sweeps (about 90 s).

    Key 1: with key 0 the best chain splits the last phase into an accelerating and a decelerating
    feature in every demonstration, a mode whose collapsed score is within ~20 nats of the four-feature
    one (minimum-jerk motion is not VAR(1)); keys 1-3 give the four behaviours (about 1 run in 8 over all
    the seeds tried finds an extra feature)."""
    demos, labels = _water_lifting()
    res = S.segment(jax.random.PRNGKey(1), demos, fs=100.0)
    pred = [np.asarray(res.labels[i, : len(lab)]) for i, lab in enumerate(labels)]
    assert S.hamming_error(labels, pred) <= 0.10
    true_b = [S.labels_to_boundaries(lab) / 100.0 for lab in labels]
    assert S.boundary_f1(true_b, list(res.boundary_times), 0.25) >= 0.9
    for lab, p in zip(labels, pred):
        b = np.r_[0, S.labels_to_boundaries(lab), len(lab)]
        major = [np.bincount(p[b[j] : b[j + 1]]).argmax() for j in range(5)]
        assert major[0] == major[2] and len(set(major)) == 4
    assert int(np.asarray(res.used).sum()) == 4


@pytest.mark.slow  # an MCMC run (about 25 s)
def test_segment_var2_in_float32():
    """VAR(2) on the smooth water-lifting demonstrations in float32: every score and likelihood of the
    traces is finite and the phases are found (with the lags themselves as regressors the first sweeps
    gave NaN, all four chains stuck at one score, and a Hamming error of 0.54)."""
    from jaxskill.synth import water

    with float64():
        d = water.water_lifting_demonstrations(jax.random.key(0), 6, load=water.SEED_LOADS)
    res = S.segment(jax.random.PRNGKey(1), d.observations(), S.SegmentConfig(n_chains=4, n_sweeps=40, ar_order=2),
                    lengths=d.lengths, fs=d.fs)
    assert res.A.shape[-1] == 2 * 8 + 1
    assert np.all(np.isfinite(np.asarray(res.log_score))) and np.all(np.isfinite(np.asarray(res.log_likelihood)))
    lengths = np.asarray(d.lengths)
    true, found = np.asarray(d.labels), np.asarray(res.labels)
    assert S.hamming_error([true[i, :n] for i, n in enumerate(lengths)],
                           [found[i, :n] for i, n in enumerate(lengths)]) <= 0.2


@pytest.mark.slow  # two short MCMC runs
def test_var2_chains_run_in_groups_of_five_on_the_cpu():
    """Without ``chain_batch``, VAR(2) chains on the CPU run 5 at a time (the XLA:CPU wedge): the same
    traces as asking for it."""
    demos, _ = _switching_var()
    cfg = dataclasses.replace(SMALL, n_chains=6, n_sweeps=4, ar_order=2)
    res, res5 = (S.segment(jax.random.PRNGKey(0), demos, dataclasses.replace(cfg, chain_batch=b), fs=20.0)
                 for b in (None, 5))
    np.testing.assert_array_equal(res.log_score, res5.log_score)
    assert res.log_score.shape == (6, 4)
