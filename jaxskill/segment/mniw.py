"""The matrix-normal inverse-Wishart (MNIW) prior of the VAR dynamics: prior, conjugate posterior, draws,
log density and log marginal likelihood (Fox, Sudderth, Jordan, Willsky 2009).

Each feature's dynamics ``A_k = [A_1 .. A_r, b]`` and noise ``Sigma_k`` have the prior
``Sigma ~ IW(nu0, S0)``, ``A | Sigma ~ MN(M0, Sigma, K0^-1)`` with Fox's ``nu0 = D + 2`` and
``S0 = 0.75 cov(first differences)``. Two departures, both options of
:class:`jaxskill.segment.SegmentConfig`: the prior mean is the random walk ``M0 = [I 0 .. 0]`` (Fox: 0; on
positions sampled at 20 Hz a zero mean fights every feature's data, and the sampler then finds far worse
segmentations), and ``K0 = k0 mean(x x^T)`` is a g-prior worth ``k0`` samples (Fox: ``K0 = k0 I``, whose
strength depends on the data's scale).

The sampler's regressors are taken in a difference basis (:func:`_difference_basis`) that keeps VAR(2+)
accurate in float32; :func:`_prior_in_basis` maps the prior to it.

The public kernels are jitted (one program per input shapes; eagerly, op by op, each call compiled dozens of
small ones); under a caller's ``jit`` / ``vmap`` / ``grad`` they trace inline as before.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.scipy.linalg import cho_solve, solve_triangular
from jax.scipy.special import multigammaln
from jaxtyping import Array, Float

from .preprocessing import _regressors
from .stream import _budget, _gamma, _Stream

_LOG2PI = math.log(2.0 * math.pi)


class MNIW(NamedTuple):
    """Matrix-normal inverse-Wishart ``Sigma ~ IW(nu, S)``, ``A | Sigma ~ MN(M, Sigma, K^-1)``: ``M``
    ``(D, m)`` mean, ``K`` ``(m, m)`` column precision, ``nu`` degrees of freedom, ``S`` ``(D, D)`` scale."""

    M: Float[Array, "D m"]
    K: Float[Array, "m m"]
    nu: Float[Array, ""]
    S: Float[Array, "D D"]


def mniw_prior(data, mask, *, ar_order: int = 1, bias: bool = True, k0: float = 0.1, s0: float = 0.75,
               nu0: float | None = None, random_walk: bool = False, scaled: bool = False) -> MNIW:
    """The MNIW prior of Fox et al.: ``M0 = 0``, ``K0 = k0 I``, ``nu0 = D + 2`` and ``S0 = s0`` times the
    pooled covariance of the first differences (plus ``1e-3 I``, so that constant channels stay regular).

    ``random_walk``: ``M0 = [I 0 .. 0]`` (``y_t = y_{t-1}`` a priori) instead of 0. ``scaled``:
    ``K0 = k0 mean(x x^T)`` over all regressors (a g-prior worth ``k0`` samples, whatever the data's
    scale) instead of ``k0 I``."""
    data = np.asarray(data, np.float64)
    mask = np.asarray(mask)
    d = data.shape[-1]
    m = d * ar_order + int(bias)
    m0 = np.zeros((d, m))
    if random_walk:
        m0[:, :d] = np.eye(d)
    dif = np.diff(data, axis=1)[mask[:, 1:] & mask[:, :-1]]
    cov = np.cov(dif.T).reshape(d, d) if dif.shape[0] > 1 else np.eye(d)
    if scaled:
        x, _, valid = _regressors(data, mask, ar_order, bias)
        xv = x[valid]
        k_mat = k0 * (xv.T @ xv / max(len(xv), 1) + 1e-6 * np.eye(m))
    else:
        k_mat = k0 * np.eye(m)
    dtype = jnp.result_type(float)
    return MNIW(jnp.asarray(m0, dtype), jnp.asarray(k_mat, dtype), jnp.asarray(d + 2.0 if nu0 is None else nu0, dtype),
                jnp.asarray(s0 * cov + 1e-3 * np.eye(d), dtype))


def _sym(a):
    return 0.5 * (a + jnp.swapaxes(a, -1, -2))


def _difference_basis(d: int, r: int, bias: bool) -> np.ndarray:
    """``T (m, m)`` taking the lags ``x = [y_{t-1} .. y_{t-r}, 1]`` to ``T x = [y_{t-1}, y_{t-1} - y_{t-2}, ..,
    y_{t-r+1} - y_{t-r}, 1]`` (the identity for ``r = 1``).

    The sampler works in this basis because on smooth data the lags are nearly collinear: at ``r = 2`` on
    the water-lifting demonstrations cond(K0) is ~8e6 and the posteriors' up to ~1e8, beyond float32, whose
    Choleskys then gave NaN scores and stuck chains. The model is unchanged: ``A x = (A T^-1)(T x)``, and the
    MNIW prior maps to ``M0 T^-1``, ``T K0 T^T`` (:func:`_prior_in_basis`), so every likelihood and collapsed
    score is the same in exact arithmetic."""
    m = d * r + int(bias)
    basis = np.eye(m)
    eye = np.eye(d)
    for j in range(1, r):
        basis[j * d:(j + 1) * d, (j - 1) * d:j * d] = eye
        basis[j * d:(j + 1) * d, j * d:(j + 1) * d] = -eye
    return basis


def _prior_in_basis(prior: MNIW, basis) -> MNIW:
    """The MNIW prior of ``A`` as the prior of ``A' = A T^-1``, the dynamics on the regressors ``T x``;
    ``basis`` ``T`` a concrete (numpy) ``(m, m)`` array, inverted on the host."""
    basis = np.asarray(basis, np.float64)
    return _map_prior(prior, basis, np.linalg.inv(basis))  # both exact (entries 0, +-1)


@jax.jit
def _map_prior(prior: MNIW, t, t_inv) -> MNIW:
    t, t_inv = t.astype(prior.K.dtype), t_inv.astype(prior.K.dtype)
    return MNIW(prior.M @ t_inv, t @ prior.K @ t.T, prior.nu, prior.S)


@jax.jit
def mniw_posterior(prior: MNIW, x, y, weights) -> MNIW:
    """Conjugate MNIW posterior of a VAR ``y_t = A x_t + e_t`` from weighted samples.

    ``K_n = K + sum w x x^T``, ``M_n = (M K + sum w y x^T) K_n^-1``, ``nu_n = nu + sum w`` and
    ``S_n = S + sum w y y^T + M K M^T - M_n K_n M_n^T``, evaluated in the equal, positive form
    ``S + sum w (y - M_n x)(y - M_n x)^T + (M_n - M) K (M_n - M)^T`` (no cancellation in float32).

    Args:
        prior: the prior.
        x: regressors ``(..., m)``; y: observations ``(..., D)``; weights: ``(...)`` (0/1 one-hot state
            indicators times the mask; any non-negative weights).
    """
    x = x.reshape(-1, x.shape[-1])
    y = y.reshape(-1, y.shape[-1])
    w = weights.reshape(-1).astype(x.dtype)
    xw = x * w[:, None]
    kn = _sym(prior.K + xw.T @ x)
    chol = jnp.linalg.cholesky(kn)
    mn = cho_solve((chol, True), (prior.M @ prior.K + (y * w[:, None]).T @ x).T).T
    res = y - x @ mn.T
    dm = mn - prior.M
    sn = _sym(prior.S + (res * w[:, None]).T @ res + dm @ prior.K @ dm.T)
    return MNIW(mn, kn, prior.nu + jnp.sum(w), sn)


def _stats_posterior(prior: MNIW, sxx, syx, syy, n) -> MNIW:
    """MNIW posterior from sufficient statistics taken about the prior mean: ``sxx = sum x x^T``,
    ``syx = sum e x^T``, ``syy = sum e e^T`` with ``e = y - M0 x``, ``n`` samples (all possibly weighted).

    ``K_n = K0 + sxx``, ``M_n = M0 + syx K_n^-1``, ``S_n = S0 + syy - syx K_n^-1 syx^T``; with the random-walk
    prior mean ``e`` is a first difference, and the subtracted term is formed as ``|L^-1 syx^T|^2``
    (``K_n = L L^T``), which keeps float32 accurate."""
    kn = _sym(prior.K + sxx)
    chol = jnp.linalg.cholesky(kn)
    half = solve_triangular(chol, syx.T, lower=True)  # (m, D)
    delta = solve_triangular(chol, half, lower=True, trans=1).T
    sn = _sym(prior.S + syy - half.T @ half)
    return MNIW(prior.M + delta, kn, prior.nu + n, sn)


def _sample_stats(prior: MNIW, x, y):
    """Per-sample outer products ``(x x^T, e x^T, e e^T)`` with ``e = y - M0 x``."""
    e = y - jnp.einsum("dm,...m->...d", prior.M, x)
    return (jnp.einsum("...a,...b->...ab", x, x), jnp.einsum("...a,...b->...ab", e, x),
            jnp.einsum("...a,...b->...ab", e, e))


def _grouped_stats(stats, ids, valid, num: int, beta=1.0):
    """Sums of the per-sample ``stats`` ``(N, T, ..)`` by group ``ids`` ``(N, T)`` in ``[0, num)`` over the
    real steps, times ``beta``: ``(num, ..)`` each, and the counts ``(num,)``. A one-hot contraction (a
    matmul), which XLA:CPU runs several times faster than a segment sum (a scatter)."""
    w = (jax.nn.one_hot(ids, num, dtype=stats[0].dtype) * valid[..., None]).reshape(-1, num)
    out = tuple(jnp.tensordot(w, st.reshape((w.shape[0],) + st.shape[2:]), axes=(0, 0)) * beta for st in stats)
    return out + (jnp.sum(w, 0) * beta,)


def _logdet_pd(a):
    return 2.0 * jnp.sum(jnp.log(jnp.diagonal(jnp.linalg.cholesky(a), axis1=-2, axis2=-1)), axis=-1)


def _mniw_draw(rs: _Stream, p: MNIW):
    """``(A (D, m), Sigma (D, D))`` from the MNIW ``p``: ``Sigma^-1 ~ Wishart(nu, S^-1)`` by the Bartlett
    decomposition (``Sigma^-1 = C^-T B B^T C^-1`` with ``S = C C^T``, ``B`` lower triangular with
    ``B_ii^2 ~ chi2(nu - i)`` and standard normals below the diagonal), then ``A = M + F Z G^T`` with
    ``F F^T = Sigma``, ``G G^T = K^-1`` and ``Z`` standard normal."""
    d, m = p.M.shape
    dt = p.M.dtype
    gam = _gamma(rs, 0.5 * (p.nu - jnp.arange(d, dtype=dt)))
    b = jnp.tril(rs.normal((d, d)), -1) + jnp.diag(jnp.sqrt(2.0 * gam))
    c = jnp.linalg.cholesky(p.S)
    f = c @ solve_triangular(b, jnp.eye(d, dtype=dt), lower=True).T  # F F^T = C B^-T B^-1 C^T
    sigma = _sym(f @ f.T)
    g = solve_triangular(jnp.linalg.cholesky(p.K), jnp.eye(m, dtype=dt), lower=True).T
    return p.M + f @ rs.normal((d, m)) @ g.T, sigma


@jax.jit
def mniw_sample(key, p: MNIW):
    """Draw ``(A (D, m), Sigma (D, D))`` from ``p`` (Bartlett decomposition, see ``_mniw_draw``)."""
    n_u, n_n = _budget(_mniw_draw, p, dtype=p.M.dtype)
    return _mniw_draw(_Stream.from_key(key, n_u, n_n, p.M.dtype), p)


@jax.jit
def mniw_logpdf(p: MNIW, a, sigma):
    """``log MN(A; M, Sigma, K^-1) + log IW(Sigma; nu, S)``."""
    d, m = p.M.shape
    cs = jnp.linalg.cholesky(sigma)
    ld_sigma = 2.0 * jnp.sum(jnp.log(jnp.diag(cs)))
    dm = a - p.M
    q = solve_triangular(cs, dm, lower=True)  # Sigma^-1/2 (A - M)
    log_mn = (-0.5 * d * m * _LOG2PI - 0.5 * m * ld_sigma + 0.5 * d * _logdet_pd(p.K)
              - 0.5 * jnp.trace(q @ p.K @ q.T))
    sinv_s = cho_solve((cs, True), p.S)
    log_iw = (0.5 * p.nu * _logdet_pd(p.S) - 0.5 * p.nu * d * math.log(2.0) - multigammaln(0.5 * p.nu, d)
              - 0.5 * (p.nu + d + 1) * ld_sigma - 0.5 * jnp.trace(sinv_s))
    return log_mn + log_iw


@jax.jit
def mniw_log_marginal(prior: MNIW, post: MNIW):
    """``log p(Y | X)`` of the data that turned ``prior`` into ``post`` (A and Sigma integrated out)."""
    d = prior.M.shape[0]
    n = post.nu - prior.nu
    return (-0.5 * n * d * math.log(math.pi) + 0.5 * d * (_logdet_pd(prior.K) - _logdet_pd(post.K))
            + 0.5 * prior.nu * _logdet_pd(prior.S) - 0.5 * post.nu * _logdet_pd(post.S)
            + multigammaln(0.5 * post.nu, d) - multigammaln(0.5 * prior.nu, d))
