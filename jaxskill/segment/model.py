"""The BP-AR-HMM of the adaptive-skills paper (eq. 1-7; Fox, Sudderth, Jordan, Willsky 2009): likelihoods and
the collapsed score the sampler works with.

Model, with a library of ``L`` features shared by the ``N`` demonstrations:

* eq. 1-2, truncated beta process: feature-inclusion probabilities ``omega_k ~ Beta(alpha / L, 1)``
  (the finite approximation of the Indian buffet process of mass ``alpha``) with feature parameters
  ``theta_k = {A_k, Sigma_k}``; ``omega`` is integrated out, so
  ``p(f_ik = 1 | f_-ik) = (m_-ik + alpha / L) / (N + alpha / L)``.
* eq. 3-4: each demonstration's binary feature vector ``f_i`` (at least one feature on).
* eq. 5: feature-constrained sticky transitions ``pi_j^(i) ~ Dir([gamma, .., gamma + kappa, .., gamma] (x) f_i)``,
  represented as ``pi_jk^(i) = eta_jk^(i) f_ik / sum_l eta_jl^(i) f_il`` with
  ``eta_jk^(i) ~ Gamma(gamma + kappa delta_jk, 1)``, so flipping a feature renormalizes the rows; the first
  state is uniform over the active features.
* eq. 6-7: states ``z_t ~ pi_{z_{t-1}}`` and VAR(r) observations
  ``y_t = sum_{j=1}^r A_{j,z_t} y_{t-j} + b_{z_t} + e_t``, ``e_t ~ N(0, Sigma_{z_t})``; the offset ``b``
  (``bias=True``, as in Fox's "MNIW-N" variant) lets one feature mean "move this way", which motion data
  needs. ``A_k = [A_1 .. A_r, b]`` and ``Sigma_k`` have the matrix-normal inverse-Wishart prior of
  :mod:`jaxskill.segment.mniw`.

The collapsed score ``log p(y, z, F)`` (:func:`_score`; dynamics, transitions and ``omega`` integrated
out) is Fox's and the adaptive-skills paper's "log likelihood of the feature settings": it selects the
best sample and drives the split-merge move.

The entry points the sampler's setup and the tests call directly (:func:`_prepare`'s array work,
:func:`_posteriors`, :func:`_score`, :func:`_emissions`, :func:`_marginal`, :func:`_neighbours`) are jitted,
so each compiles one program per shapes instead of one per operation; inside the sampler's own ``jit``
they trace inline.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.scipy.linalg import solve_triangular
from jax.scipy.special import betaln, gammaln

from .hmm import forward_filter
from .mniw import (
    _LOG2PI,
    MNIW,
    _difference_basis,
    _grouped_stats,
    _prior_in_basis,
    _sample_stats,
    _stats_posterior,
    mniw_log_marginal,
)
from .preprocessing import Preprocessed, _regressors


class _SweepConfig(NamedTuple):
    """The sweep's static settings (a ``jit`` static argument, hashed by value), derived from a
    :class:`jaxskill.segment.SegmentConfig` and the data by :func:`jaxskill.segment.sampler._sweep_config`:
    ``window`` the birth window in model samples, ``max_runs`` the runs the split-merge move can hold,
    ``eps`` the uniform share of the flip proposal."""

    n_features: int
    alpha: float
    gamma: float
    kappa: float
    window: int
    init_features: int
    max_runs: int
    bias: bool = True
    eps: float = 0.1


class _Data(NamedTuple):
    x: jax.Array  # (N, T, m) regressors
    y: jax.Array  # (N, T, D) observations
    valid: jax.Array  # (N, T) real steps (a prefix of each row)
    lengths: jax.Array  # (N,) real steps
    stats: tuple  # per-sample outer products (_sample_stats), zero on padding
    cum: tuple  # their cumulative sums over the flattened (N T) axis, with a leading 0: run sums


def _var_loglik(a, sigma, x, y):
    """``(T, L)`` ``log N(y_t; A_k x_t, Sigma_k)`` for ``x`` ``(T, m)``, ``y`` ``(T, D)``."""
    d = y.shape[-1]
    chol = jnp.linalg.cholesky(sigma)  # (L, D, D)
    eye = jnp.broadcast_to(jnp.eye(d, dtype=y.dtype), chol.shape)
    w = solve_triangular(chol, eye, lower=True)  # L^-1: whitens the residual
    # whitened residuals W (y - A x) as two small matmuls (a batched triangular solve over T is slow on CPU)
    res = jnp.einsum("lde,te->tld", w, y) - jnp.einsum("ldm,tm->tld", w @ a, x)
    logdet = jnp.sum(jnp.log(jnp.diagonal(chol, axis1=-2, axis2=-1)), axis=-1)
    return -0.5 * jnp.sum(res**2, axis=-1) - logdet - 0.5 * d * _LOG2PI


def _hmm_params(eta, f):
    """Initial log probabilities (uniform over the active features) and transitions (eq. 5)."""
    w = eta * f[None, :]
    trans = w / jnp.sum(w, axis=1, keepdims=True)
    log_pi0 = jnp.where(f, -jnp.log(jnp.sum(f)), -jnp.inf)
    return log_pi0, trans


@jax.jit
def _marginal(eta, f, log_b, valid):
    """``log p(y_i | f, theta, eta)`` by the forward algorithm; ``-inf`` when ``f`` is empty."""
    ok = jnp.any(f)
    log_pi0, trans = _hmm_params(eta, jnp.where(ok, f, jnp.ones_like(f)))
    return jnp.where(ok, forward_filter(log_pi0, trans, log_b, valid)[1], -jnp.inf)


@jax.jit
def _neighbours(eta, f, log_b, valid):
    """Marginal likelihoods ``(L,)`` of the one-feature flips of ``f``."""
    flips = f[None, :] ^ jnp.eye(f.shape[0], dtype=bool)
    return jax.vmap(lambda g: _marginal(eta, g, log_b, valid))(flips)


def _ibp_log_odds(m, n, alpha_l):
    """``log p(f = 1 | m of the other n - 1 demos) - log p(f = 0 | ..)`` of the collapsed finite IBP."""
    return jnp.log(m + alpha_l) - jnp.log(n - m)


def _transition_counts(z, valid, nf):
    """``(L, L)`` counts of ``j -> k`` transitions between real steps."""
    oh = jax.nn.one_hot(z, nf, dtype=jnp.result_type(float)) * valid[:, None]
    return oh[:-1].T @ oh[1:]


@functools.partial(jax.jit, static_argnames=("nf",))
def _posteriors(prior, data, z, nf, beta=1.0):
    """MNIW posteriors of every feature given the state sequences (likelihood tempered by ``beta``)."""
    return jax.vmap(lambda *st: _stats_posterior(prior, *st))(*_grouped_stats(data.stats, z, data.valid, nf, beta))


@functools.partial(jax.jit, static_argnames=("cfg",))
def _score(cfg, prior, post, f, z, valid):
    """Collapsed ``log p(y, z, F)`` given the feature posteriors ``post`` (see :func:`_score_parts`)."""
    counts = jax.vmap(_transition_counts, (0, 0, None))(z, valid, f.shape[1])
    return _score_parts(cfg, prior, post, f, counts)


def _score_parts(cfg, prior, post, f, counts):
    """Collapsed ``log p(y, z, F)``: MNIW evidence per feature, Dirichlet-multinomial transitions per
    demonstration (uniform first state) and the finite IBP over the feature matrix."""
    n, nf = f.shape
    ll_dyn = jnp.sum(jax.vmap(lambda p: mniw_log_marginal(prior, p))(post))
    a = cfg.gamma + cfg.kappa * jnp.eye(nf, dtype=counts.dtype)
    act = f[:, :, None] & f[:, None, :]
    tot_a = jnp.sum(jnp.where(act, a, 0.0), -1)
    tot_n = jnp.sum(jnp.where(act, counts, 0.0), -1)
    row = jnp.where(f, gammaln(jnp.where(f, tot_a, 1.0)) - gammaln(jnp.where(f, tot_a + tot_n, 1.0)), 0.0)
    cell = jnp.where(act, gammaln(a + counts) - gammaln(a), 0.0)
    ff = f.astype(counts.dtype)
    ll_z = jnp.sum(row) + jnp.sum(cell) - jnp.sum(jnp.log(jnp.sum(ff, 1)))
    m = jnp.sum(ff, 0)
    al = cfg.alpha / nf
    ll_f = jnp.sum(betaln(m + al, n - m + 1.0) - betaln(al, 1.0))
    return ll_dyn + ll_z + ll_f


def _collapsed_score(cfg, prior, fstats, f, counts):
    """``log p(y, z, F)`` from per-feature statistics ``fstats`` and transition counts ``(N, L, L)``."""
    post = jax.vmap(lambda *st: _stats_posterior(prior, *st))(*fstats)
    return _score_parts(cfg, prior, post, f, counts)


@jax.jit
def _emissions(a, sigma, data):
    return jax.vmap(_var_loglik, (None, None, 0, 0))(a, sigma, data.x, data.y)


def _prepare(pre: Preprocessed, prior: MNIW, ar_order: int, bias: bool, basis=None) -> _Data:
    """The sampler's arrays: regressors (times ``basis.T`` if given, see :func:`_difference_basis`; ``prior``
    must then be in that basis), targets, the real-step mask and per-sample statistics (zero on padding, so
    padding contributes nothing whatever it holds)."""
    x, y, valid = _regressors(pre.data, pre.mask, ar_order, bias)  # numpy, on the host
    if basis is not None:
        x = x @ np.asarray(basis).T
    dtype = jnp.result_type(float)
    return _data_arrays(prior, jnp.asarray(x, dtype), jnp.asarray(y, dtype), jnp.asarray(valid),
                        jnp.asarray(pre.lengths - ar_order))


@jax.jit
def _data_arrays(prior: MNIW, x, y, valid, lengths) -> _Data:
    """:func:`_prepare`'s array work, one program: the statistics and their cumulative sums."""
    dtype = x.dtype
    st = tuple(s * valid[..., None, None] for s in _sample_stats(prior, x, y))
    n_flat = valid.size
    flat = [s.reshape((n_flat,) + s.shape[2:]) for s in st + (valid.astype(dtype),)]
    cum = tuple(jnp.concatenate([jnp.zeros((1,) + f.shape[1:], dtype), jnp.cumsum(f, 0)]) for f in flat)
    return _Data(x, y, valid, lengths, st, cum)


def _prepare_in_difference_basis(pre: Preprocessed, prior: MNIW, ar_order: int, bias: bool):
    """``(prior', data, T)``: the sampler's problem, with the lag prior ``prior`` and the regressors both in
    the difference basis ``T`` of :func:`_difference_basis` (map posterior dynamics back with ``A' T``)."""
    basis = _difference_basis(pre.data.shape[-1], ar_order, bias)
    prior = _prior_in_basis(prior, basis)
    return prior, _prepare(pre, prior, ar_order, bias, basis), basis
