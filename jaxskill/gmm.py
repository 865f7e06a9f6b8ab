"""Gaussian mixture models by EM and Gaussian mixture regression, in JAX.

* :func:`fit_gmm`: expectation-maximization in log space with a fixed number of iterations
  (``lax.scan``; iterations after convergence leave the parameters unchanged), masks for padded data,
  explicit covariance regularization ``Sigma + reg I``, and k-means++, time-based or random
  initialization. Jit-able with fixed shapes and vmappable over datasets.
* :func:`gmr`: the conditional distribution of the output dimensions given the inputs, mean
  ``sum_k h_k (mu_o + S_oi S_ii^-1 (x - mu_i))`` and covariance by the law of total covariance
  (the multimodal HSMM paper eq. 8-10 with the GMM responsibilities as ``h``).

Written here rather than using scikit-learn's ``GaussianMixture`` (numpy, no masks for padded
demonstrations, no ``vmap`` over datasets, no gradient through GMR) or a JAX mixture library (none
maintained offers masked EM with GMR); the EM is the textbook one and small.
"""

from __future__ import annotations

import functools

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float

from ._checks import as_float_array, check_choice, check_finite, check_positive, is_concrete

__all__ = ["GMM", "FitInfo", "fit_gmm", "gmr", "conditional_mixture", "log_likelihood", "log_gaussian",
           "responsibilities"]


class GMM(eqx.Module):
    """Mixture weights ``(K,)``, means ``(K, D)`` and full covariances ``(K, D, D)``."""

    weights: Float[Array, " K"]
    means: Float[Array, "K D"]
    covariances: Float[Array, "K D D"]


class FitInfo(eqx.Module):
    """``log_likelihood`` ``(n_iter,)`` mean log likelihood per (unmasked) sample after each iteration;
    ``n_iter`` iterations until convergence; ``converged``; ``min_eigenvalue`` of the fitted covariances
    (below ``reg`` means the regularization was binding: a flag, not an error)."""

    log_likelihood: Float[Array, " n_iter"]
    n_iter: Array
    converged: Bool[Array, ""]
    min_eigenvalue: Float[Array, ""]


@jax.jit
def log_gaussian(x, mean, cov):
    """``log N(x; mean, cov)`` for ``x`` ``(..., D)`` via a Cholesky factor."""
    d = mean.shape[-1]
    chol = jnp.linalg.cholesky(cov)
    diff = x - mean
    sol = jax.scipy.linalg.solve_triangular(chol, diff[..., None], lower=True)[..., 0]
    logdet = 2.0 * jnp.sum(jnp.log(jnp.diagonal(chol, axis1=-2, axis2=-1)), axis=-1)
    return -0.5 * (jnp.sum(sol**2, axis=-1) + logdet + d * jnp.log(2 * jnp.pi))


@jax.jit
def responsibilities(gmm: GMM, x):
    """Posterior component probabilities ``(N, K)`` of samples ``x`` ``(N, D)``."""
    lp = _component_logpdf(gmm, x)
    return jnp.exp(lp - jax.nn.logsumexp(lp, axis=1, keepdims=True))


@jax.jit
def log_likelihood(gmm: GMM, x, mask=None):
    """Mean log likelihood per sample (over samples where ``mask`` holds)."""
    lse = jax.nn.logsumexp(_component_logpdf(gmm, x), axis=1)
    w = jnp.ones(x.shape[0], x.dtype) if mask is None else jnp.asarray(mask, x.dtype)
    return jnp.sum(w * lse) / jnp.maximum(jnp.sum(w), 1.0)


def _m_step(x, w, resp, reg):
    """Weighted means and covariances as matrix products (``x`` should be centred for accuracy)."""
    r = resp * w[:, None]
    nk = jnp.sum(r, axis=0) + 1e-12
    means = (r.T @ x) / nk[:, None]
    # second moments sum_n r_nk x_n x_n^T for all k with one (N, K*D)^T (N, D) product
    rx = (r[:, :, None] * x[:, None, :]).reshape(x.shape[0], -1)
    second = (rx.T @ x).reshape(-1, x.shape[1], x.shape[1]) / nk[:, None, None]
    cov = second - means[:, :, None] * means[:, None, :] + reg * jnp.eye(x.shape[1], dtype=x.dtype)
    return GMM(nk / jnp.sum(nk), means, 0.5 * (cov + jnp.swapaxes(cov, 1, 2)))


def _component_logpdf(gmm: GMM, x):
    """``(N, K)`` of ``log pi_k + log N(x_n; mu_k, S_k)``, through the inverse Cholesky factors: one
    (N, D) x (D, K*D) product instead of a triangular solve per component."""
    n, d = x.shape
    chol = jnp.linalg.cholesky(gmm.covariances)
    eye = jnp.broadcast_to(jnp.eye(d, dtype=x.dtype), chol.shape)
    linv = jax.scipy.linalg.solve_triangular(chol, eye, lower=True)  # (K, D, D), L^-1
    logdet = 2.0 * jnp.sum(jnp.log(jnp.diagonal(chol, axis1=-2, axis2=-1)), axis=-1)
    proj = (x @ linv.reshape(-1, d).T).reshape(n, -1, d)  # (N, K, D): L^-1 x
    mproj = jnp.einsum("kij,kj->ki", linv, gmm.means)  # L^-1 mu
    maha = jnp.sum((proj - mproj[None]) ** 2, axis=-1)
    return -0.5 * (maha + logdet[None] + d * jnp.log(2 * jnp.pi)) + jnp.log(gmm.weights)[None]


def _init_resp(key, x, w, k, init):
    n = x.shape[0]
    if init == "random":
        return jax.random.dirichlet(key, jnp.ones(k, x.dtype), (n,))
    if init == "time":
        # equal-occupancy bins of the first column (time, or the phase of a demonstration)
        order = jnp.argsort(jnp.where(w > 0, x[:, 0], jnp.inf))
        rank = jnp.zeros(n, jnp.int32).at[order].set(jnp.arange(n, dtype=jnp.int32))
        n_valid = jnp.maximum(jnp.sum(w), 1.0)
        label = jnp.clip(jnp.floor(rank * k / n_valid).astype(jnp.int32), 0, k - 1)
        return jax.nn.one_hot(label, k, dtype=x.dtype)
    # k-means++ seeding, then hard assignment to the nearest centre
    keys = jax.random.split(key, k)
    first = jax.random.choice(keys[0], n, p=w / jnp.sum(w))
    centres = jnp.zeros((k, x.shape[1]), x.dtype).at[0].set(x[first])

    def pick(c, i):
        d2 = jnp.min(jnp.sum((x[:, None, :] - c[None, :, :]) ** 2, -1)
                     + jnp.where(jnp.arange(k)[None, :] < i, 0.0, jnp.inf), axis=1)
        p = d2 * w
        p = jnp.where(jnp.sum(p) > 0, p / jnp.sum(p), w / jnp.sum(w))
        idx = jax.random.choice(keys[i], n, p=p)
        return c.at[i].set(x[idx]), None

    centres, _ = jax.lax.scan(pick, centres, jnp.arange(1, k))
    label = jnp.argmin(jnp.sum((x[:, None, :] - centres[None]) ** 2, -1), axis=1)
    return jax.nn.one_hot(label, k, dtype=x.dtype)


def fit_gmm(key, x, n_components: int, *, n_iter: int = 100, tol: float = 1e-6, reg: float = 1e-6,
            init: str = "kmeans++", mask=None):
    """Fit a GMM by expectation-maximization.

    Args:
        key: PRNG key (initialization).
        x: data ``(N, D)``; vmap over datasets.
        n_components: K.
        n_iter: maximum EM iterations (a fixed-length scan).
        tol: stop (freeze the parameters) when the mean log likelihood improves by less than this.
        reg: added to every covariance diagonal (keeps them positive definite).
        init: ``"kmeans++"``, ``"time"`` (equal bins of column 0) or ``"random"``.
        mask: optional ``(N,)`` boolean of the samples to use (padding is False).

    Returns:
        ``(GMM, FitInfo)``. The log likelihood never decreases over the iterations.
    """
    # checks on the host (values only where concrete), then one compiled program (_fit_gmm_kernel)
    check_choice("init", init, {"kmeans++", "time", "random"})
    x = as_float_array("x", x, min_ndim=2)
    if x.ndim != 2:
        raise ValueError(f"x must have shape (N, D); vmap over datasets; got {x.shape}.")
    if not isinstance(n_components, (int, np.integer)) or n_components < 1:
        raise ValueError(f"n_components must be a positive integer, got {n_components!r}.")
    if x.shape[0] < n_components:
        raise ValueError(f"x has {x.shape[0]} samples, fewer than n_components = {n_components}.")
    if reg < 0:
        raise ValueError(f"reg must be >= 0, got {reg}.")
    check_positive("n_iter", n_iter)
    if mask is not None and jnp.shape(mask) != x.shape[:1]:
        raise ValueError(f"mask must have shape ({x.shape[0]},), got {jnp.shape(mask)}.")
    concrete = is_concrete(x) and is_concrete(mask)
    if concrete:
        used = np.ones(x.shape, bool)
        if mask is not None:
            used = used & (np.asarray(mask, float)[:, None] > 0)
        check_finite("x", x, jnp.asarray(used))  # (an Array, as annotated; no program)
    return _fit_gmm_kernel(key, x, mask, n_components=int(n_components), n_iter=int(n_iter), tol=float(tol),
                           reg=float(reg), init=init, check=not concrete)


@functools.partial(jax.jit, static_argnames=("n_components", "n_iter", "tol", "reg", "init", "check"))
def _fit_gmm_kernel(key, x, mask, *, n_components: int, n_iter: int, tol: float, reg: float, init: str,
                    check: bool):
    """:func:`fit_gmm`'s EM on checked options; ``check``: the data are traced (checked here)."""
    w = jnp.ones(x.shape[0], x.dtype) if mask is None else jnp.asarray(mask).astype(x.dtype)
    if check:
        x = check_finite("x", x, (w > 0)[:, None] & jnp.ones(x.shape, bool))
    x = jnp.where((w > 0)[:, None], x, 0.0)
    # EM runs on data centred at their mean (the moment form of the covariance update needs it for
    # accuracy); the means are shifted back at the end.
    centre = jnp.sum(w[:, None] * x, axis=0) / jnp.maximum(jnp.sum(w), 1.0)
    x = jnp.where((w > 0)[:, None], x - centre, 0.0)
    gmm = _m_step(x, w, _init_resp(key, x, w, n_components, init), reg)
    wsum = jnp.maximum(jnp.sum(w), 1.0)

    def e_step(g):
        lp = _component_logpdf(g, x)
        lse = jax.nn.logsumexp(lp, axis=1, keepdims=True)
        return jnp.exp(lp - lse), jnp.sum(w * lse[:, 0]) / wsum

    resp0, ll0 = e_step(gmm)

    def step(carry, _):
        g, resp, ll, done, it = carry
        new = _m_step(x, w, resp, reg)
        resp_new, ll_new = e_step(new)  # also the next iteration's E-step
        # EM cannot lower the likelihood; with the covariance regularization a step could by a
        # rounding-level amount, and such a step is rejected and ends the fit.
        accept = ~done & (ll_new >= ll)
        converged = done | (ll_new - ll < tol)
        pick = lambda a, b: jnp.where(accept, b, a)  # noqa: E731
        return (jax.tree.map(pick, g, new), pick(resp, resp_new), pick(ll, ll_new), converged,
                it + jnp.where(accept, 1, 0)), pick(ll, ll_new)

    (gmm, _, _, converged, iters), history = jax.lax.scan(
        step, (gmm, resp0, ll0, jnp.asarray(False), jnp.asarray(0)), None, length=n_iter)
    gmm = eqx.tree_at(lambda g: g.means, gmm, gmm.means + centre)
    min_eig = jnp.min(jnp.linalg.eigvalsh(gmm.covariances))
    return gmm, FitInfo(history, iters, converged, min_eig)


def conditional_mixture(means, covariances, h, x_in, in_idx, out_idx):
    """Moments of a Gaussian mixture's conditional ``p(x_out | x_in)`` with component weights ``h``.

    Each component's conditional is ``N(mu_o + S_oi S_ii^-1 (x - mu_i), S_oo - S_oi S_ii^-1 S_io)``; the
    mixture's mean is the ``h``-weighted mean and its covariance follows the law of total covariance.

    Args:
        means, covariances: ``(K, D)`` and ``(K, D, D)``.
        h: ``(M, K)`` weights of the components at each input (GMR responsibilities, HSMM forward weights).
        x_in: ``(M, d_in)``.
        in_idx, out_idx: index sequences (concrete integers).

    Returns:
        ``(mean, cov)``: ``(M, d_out)`` and ``(M, d_out, d_out)``.
    """
    return _conditional_mixture(means, covariances, h, x_in, _index_tuple(in_idx), _index_tuple(out_idx))


def _index_tuple(idx) -> tuple:
    """Index sequence -> a tuple of ints (hashable, for the static arguments of the kernels)."""
    return tuple(int(i) for i in np.asarray(idx, dtype=int).reshape(-1))


@functools.partial(jax.jit, static_argnames=("in_idx", "out_idx"))
def _conditional_mixture(means, covariances, h, x_in, in_idx: tuple, out_idx: tuple):
    i, o = np.asarray(in_idx, dtype=int), np.asarray(out_idx, dtype=int)
    s_ii = covariances[:, i][:, :, i]
    s_oi = covariances[:, o][:, :, i]
    s_oo = covariances[:, o][:, :, o]
    gain = jnp.swapaxes(jnp.linalg.solve(s_ii, jnp.swapaxes(s_oi, 1, 2)), 1, 2)  # S_oi S_ii^-1, (K, o, i)
    cond_cov = s_oo - gain @ jnp.swapaxes(s_oi, 1, 2)
    mu_i, mu_o = means[:, i], means[:, o]
    cond_mean = mu_o[None] + jnp.einsum("koi,mki->mko", gain, x_in[:, None, :] - mu_i[None])  # (M, K, o)
    mean = jnp.einsum("mk,mko->mo", h, cond_mean)
    second = jnp.einsum("mk,koq->moq", h, cond_cov) + jnp.einsum("mk,mko,mkq->moq", h, cond_mean, cond_mean)
    return mean, second - mean[:, :, None] * mean[:, None, :]


def gmr(gmm: GMM, x_in, in_idx, out_idx):
    """Gaussian mixture regression: ``p(x_out | x_in)`` summarized by its mean and covariance.

    Args:
        gmm: a fitted :class:`GMM` over ``D`` dimensions.
        x_in: inputs ``(M, d_in)`` (or ``(d_in,)``).
        in_idx, out_idx: index sequences of the input and output dimensions (static).

    Returns:
        ``(mean, cov)``: ``(M, d_out)`` and ``(M, d_out, d_out)`` (no leading axis for 1-D input).
    """
    in_idx, out_idx = _index_tuple(in_idx), _index_tuple(out_idx)
    d = gmm.means.shape[-1]
    for name, idx in (("in_idx", in_idx), ("out_idx", out_idx)):
        if len(idx) == 0 or min(idx) < 0 or max(idx) >= d:
            raise ValueError(f"{name} must index dimensions 0..{d - 1}, got {list(idx)}.")
    if set(in_idx) & set(out_idx):
        raise ValueError(f"in_idx and out_idx overlap: {sorted(set(in_idx) & set(out_idx))}.")
    x_in = as_float_array("x_in", x_in, min_ndim=1)
    if x_in.shape[-1] != len(in_idx):
        raise ValueError(f"x_in must have {len(in_idx)} input dimension(s), got shape {x_in.shape}.")
    if is_concrete(gmm.covariances):
        eig = np.linalg.eigvalsh(np.asarray(gmm.covariances))
        if np.any(eig <= 0):
            raise ValueError("gmm has a covariance that is not positive definite; refit with a larger reg.")
    return _gmr(gmm, x_in, in_idx, out_idx)


@functools.partial(jax.jit, static_argnames=("in_idx", "out_idx"))
def _gmr(gmm: GMM, x_in, in_idx: tuple, out_idx: tuple):
    single = x_in.ndim == 1
    xs = x_in[None] if single else x_in
    i = np.asarray(in_idx, dtype=int)
    logp = jax.vmap(lambda m, c: log_gaussian(xs, m, c), out_axes=1)(
        gmm.means[:, i], gmm.covariances[:, i][:, :, i]) + jnp.log(gmm.weights)
    h = jnp.exp(logp - jax.nn.logsumexp(logp, axis=1, keepdims=True))  # (M, K)
    mean, cov = _conditional_mixture(gmm.means, gmm.covariances, h, xs, in_idx, out_idx)
    return (mean[0], cov[0]) if single else (mean, cov)
