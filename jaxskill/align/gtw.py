"""Generalized time warping of several sequences at once (Zhou & De la Torre, CVPR 2012; the adaptive-skills
paper eq. 9).

Minimizes ``sum_i sum_j 1/2 ||V_i^T U_i W_i - V_j^T U_j W_j||^2 + sum_i phi(W_i)``, alternating a spatial
projection ``V_i`` (shared PCA or multiset CCA) with Gauss-Newton (Levenberg-Marquardt) steps on the warps,
coarse to fine (the residuals blurred over the common axis at first). Each warp is a nonnegative
combination of monotone ramp bases whose weights sum to one, so it is monotone with both ends fixed by
construction; it can align to any chosen output length. One set of sequences per call (vmap over sets).

Written here: GTW has no maintained implementation outside the authors' Matlab code. The few damped
Gauss-Newton steps are inline rather than optimistix's ``LevenbergMarquardt``, because each alternation
changes the projection (the residual function) and runs a fixed, small number of steps inside one
``lax.scan`` with a blur schedule; a fixed-step scan keeps the program one compile and its gradient
simple, where a solver's adaptive loop and termination would not add anything here.
"""

from __future__ import annotations

import functools

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax import lax
from jaxtyping import Array, Float

from .._checks import check_choice, check_positive, is_concrete
from ._inputs import _as_lengths, _as_series, _check_count, _check_rows, _flat_masked, _stack

PROJECTIONS = ("pca", "mcca")


class GTWResult(eqx.Module):
    """Result of :func:`gtw` for ``m`` sequences aligned to a common axis of ``L`` samples.

    Attributes:
        warps: ``(m, L)`` fractional sample index into sequence ``i`` at each common time
            (``warps[i, 0] = 0``, ``warps[i, -1] = n_i - 1``, non-decreasing).
        aligned: ``(m, L, D)`` the sequences sampled at their warps (linear interpolation), input units.
        mean: ``(L, D)`` mean of the aligned sequences.
        cost: final objective (data term plus warp regularization, see :func:`gtw`).
        history: ``(n_iter,)`` objective (unblurred) after each alternation.
        params: ``(m, B)`` warp parameters (log-rate basis weights, summing to zero over sequences).
        projections: ``(m, D, dim)`` spatial projections ``V_i`` of the standardized channels.
    """

    warps: Float[Array, "m L"]
    aligned: Float[Array, "m L D"]
    mean: Float[Array, "L D"]
    cost: Float[Array, ""]
    history: Float[Array, " n_iter"]
    params: Float[Array, "m B"]
    projections: Float[Array, "m D dim"]


def apply_warp(x, warp, *, x_len=None) -> jax.Array:
    """Sample ``x`` ``(n, D)`` at fractional indices ``warp`` ``(L,)`` by linear interpolation.

    ``warp`` is clipped to ``[0, x_len - 1]`` (valid samples only). Use it to carry warps found by
    :func:`gtw` on some channels over to others (e.g. force profiles recorded with the motion).
    """
    x = _as_series("x", x)
    if jnp.ndim(warp) != 1:
        raise ValueError(f"warp must have shape (L,), got {jnp.shape(warp)}.")
    x_len = _as_lengths("x_len", x_len, x.shape[0], ())
    return _apply_warp_kernel(_check_rows("x", x, x_len, ()), warp, x_len)


@jax.jit
def _apply_warp_kernel(x, warp, x_len):
    """:func:`apply_warp` after its checks, one program: the padding zeroed, then :func:`_interp`."""
    x = _flat_masked(x[None], x_len, (1,), x.dtype)[0]
    return _interp(x, jnp.asarray(warp).astype(x.dtype), x_len[0])


def _interp(x, w, n):
    """Linear interpolation of the rows of ``x`` at fractional indices ``w``, within ``[0, n - 1]``."""
    last = jnp.maximum(n - 1, 0).astype(x.dtype)
    w = jnp.clip(w, jnp.zeros((), x.dtype), last)
    lo = jnp.clip(jnp.floor(w).astype(jnp.int32), 0, jnp.maximum(n - 2, 0))
    hi = jnp.minimum(lo + 1, n - 1)
    frac = (w - lo.astype(x.dtype))[:, None]
    return x[lo] * (1 - frac) + x[hi] * frac


def _bases(length: int, n_bases: int, dtype):
    """Gaussian bases ``(L - 1, B)`` of the log-rate at the interval midpoints of the common axis."""
    mid = (np.arange(length - 1) + 0.5) / (length - 1)
    centres = np.linspace(0.0, 1.0, n_bases)
    width = 1.0 / max(n_bases - 1, 1)
    return jnp.asarray(np.exp(-0.5 * ((mid[:, None] - centres[None, :]) / width) ** 2), dtype)


def _warp_fn(phi, lens):
    """theta ``(m, B)`` -> (warps ``(m, L)`` in sample indices, log-rates ``(m, L - 1)``).

    The increments over the ``L - 1`` intervals are ``softmax(phi theta_i)`` (positive, summing to one),
    i.e. ``W_i(s) = (n_i - 1) sum_u a_iu r_u(s)`` with ramps ``r_u`` rising over interval ``u``;
    ``theta`` is centred over the sequences, which fixes the common axis (the average log-rate is
    uniform) and removes the one degree of freedom the cost does not see."""

    def warps(theta):
        theta = theta - jnp.mean(theta, axis=0, keepdims=True)
        logits = theta @ phi.T
        log_inc = logits - jax.nn.logsumexp(logits, axis=1, keepdims=True)
        g = jnp.cumsum(jnp.exp(log_inc), axis=1)
        g = jnp.concatenate([jnp.zeros_like(g[:, :1]), g[:, :-1] / g[:, -1:], jnp.ones_like(g[:, :1])], axis=1)
        return g * (lens - 1).astype(phi.dtype)[:, None], log_inc

    return warps


def _project(z, proj, centre):
    """``V_i^T`` applied to every aligned sample: ``(m, L, D)`` -> ``(m, L, dim)``."""
    return jnp.einsum("mld,mdk->mlk", z - centre, proj)


def _pca(z, dim):
    """A shared orthonormal projection onto the top ``dim`` principal axes of all aligned samples."""
    m, length, d = z.shape
    flat = z.reshape(-1, d)
    centre = jnp.mean(flat, axis=0, keepdims=True)
    _, vecs = jnp.linalg.eigh((flat - centre).T @ (flat - centre) / flat.shape[0])
    v = vecs[:, ::-1][:, :dim]
    return jnp.broadcast_to(v, (m, d, dim)), jnp.broadcast_to(centre, (m, 1, d))


def _mcca(z, dim, kappa):
    """Multiset CCA: ``max sum_{i != j} tr(V_i^T C_ij V_j)`` s.t. ``(1/m) sum_i V_i^T (C_ii + kappa I) V_i = I``
    (the generalized eigenproblem of the block covariances of the aligned, per-sequence centred data)."""
    m, length, d = z.shape
    centre = jnp.mean(z, axis=1, keepdims=True)
    zc = (z - centre).transpose(1, 0, 2).reshape(length, m * d)
    c = zc.T @ zc / length
    blocks = c.reshape(m, d, m, d)
    own = blocks[jnp.arange(m), :, jnp.arange(m), :] + kappa * jnp.eye(d, dtype=z.dtype)[None]  # (m, d, d)
    evals, evecs = jnp.linalg.eigh(own)
    inv_sqrt = jnp.einsum("mij,mj,mkj->mik", evecs, 1.0 / jnp.sqrt(evals), evecs)
    big = jax.scipy.linalg.block_diag(*inv_sqrt)
    _, u = jnp.linalg.eigh(big @ c @ big)
    v = (big @ u[:, ::-1][:, :dim]).reshape(m, d, dim) * jnp.sqrt(jnp.asarray(m, z.dtype))
    return v, centre


@functools.partial(jax.jit, static_argnames=("length", "n_bases", "n_iter", "n_inner", "dim", "projection",
                                             "smooth"))
def _gtw_core(seqs, lens, reg, kappa, *, length, n_bases, n_iter, n_inner, dim, projection, smooth):
    m, n_max, d = seqs.shape
    dtype = seqs.dtype
    valid = (jnp.arange(n_max, dtype=jnp.int32)[None, :] < lens[:, None])[..., None]
    count = jnp.sum(valid.astype(dtype))
    mu = jnp.sum(jnp.where(valid, seqs, 0.0), axis=(0, 1), keepdims=True) / count
    sd = jnp.sqrt(jnp.sum(jnp.where(valid, (seqs - mu) ** 2, 0.0), axis=(0, 1), keepdims=True) / count)
    z = jnp.where(valid, (seqs - mu) / jnp.where(sd > 0, sd, 1.0), 0.0)
    warps = _warp_fn(_bases(length, n_bases, dtype), lens)
    sample = jax.vmap(_interp)

    half = int(np.ceil(3.0 * smooth * (length - 1)))
    offsets = jnp.arange(-half, half + 1, dtype=dtype)

    def kernel(it):
        """Gaussian blur of the residuals over the common axis, its width shrinking linearly to zero at
        the middle alternation (coarse to fine: a wide basin first, the exact cost at the end)."""
        width = smooth * (length - 1) * jnp.maximum(1.0 - it / max(n_iter // 2, 1), 0.0).astype(dtype)
        safe = jnp.maximum(width, 1e-3)
        k = jnp.where(width > 0.25, jnp.exp(-0.5 * (offsets / safe) ** 2), (offsets == 0).astype(dtype))
        return k / jnp.sum(k)

    def blur(res, k):
        if half == 0:
            return res
        conv = jax.vmap(jax.vmap(lambda v: jnp.convolve(v, k, mode="same"), in_axes=1, out_axes=1))
        edge = jnp.convolve(jnp.ones((length,), dtype), k, mode="same")
        return conv(res) / edge[None, :, None]

    def residuals(theta, proj, centre, k):
        w, log_inc = warps(theta)
        y = _project(sample(z, w, lens), proj, centre)
        # sum_ij 1/2 ||Y_i - Y_j||^2 = m sum_i ||Y_i - mean Y||^2, per common sample and sequence pair
        r_data = blur(y - jnp.mean(y, axis=0, keepdims=True), k) / jnp.sqrt(jnp.asarray(length * m, dtype))
        # phi(W_i): squared derivative of the log-rate over the common axis (zero for a linear warp)
        rate = jnp.diff(log_inc, axis=1) * (length - 1)
        r_reg = rate * jnp.sqrt(reg / jnp.asarray(m * max(length - 2, 1), dtype))
        return jnp.concatenate([r_data.reshape(-1), r_reg.reshape(-1)])

    def spatial(theta, it):
        aligned = sample(z, warps(theta)[0], lens)
        if projection == "pca":
            return _pca(aligned, dim)
        # mCCA of badly aligned data finds poor projections: the first alternation uses the shared PCA
        return lax.cond(it < 1, lambda a: _pca(a, dim), lambda a: _mcca(a, dim, kappa), aligned)

    def lm(carry, _, proj, centre, k):
        theta, damp = carry
        jac, r = jax.jacfwd(lambda t: (residuals(t, proj, centre, k),) * 2, has_aux=True)(theta)
        jac = jac.reshape(r.shape[0], -1)
        cost = r @ r
        h = jac.T @ jac
        step = -jnp.linalg.solve(h + damp * jnp.mean(jnp.diag(h)) * jnp.eye(h.shape[0], dtype=dtype), jac.T @ r)
        cand = theta + step.reshape(theta.shape)
        cand = cand - jnp.mean(cand, axis=0, keepdims=True)
        r_new = residuals(cand, proj, centre, k)
        new_cost = r_new @ r_new
        accept = new_cost < cost
        theta = jnp.where(accept, cand, theta)
        damp = jnp.clip(jnp.where(accept, damp / 3.0, damp * 4.0), 1e-9, 1e9)
        return (theta, damp), jnp.minimum(cost, new_cost)

    def outer(carry, it):
        theta, damp = carry
        proj, centre = spatial(theta, it)
        k = kernel(it)
        (theta, damp), _ = lax.scan(functools.partial(lm, proj=proj, centre=centre, k=k), (theta, damp), None,
                                    length=n_inner)
        r = residuals(theta, proj, centre, kernel(n_iter))
        return (theta, damp), r @ r

    theta0 = jnp.zeros((m, n_bases), dtype)
    (theta, _), history = lax.scan(outer, (theta0, jnp.asarray(1e-2, dtype)), jnp.arange(n_iter))
    proj, centre = spatial(theta, n_iter)
    r = residuals(theta, proj, centre, kernel(n_iter))
    w = warps(theta)[0]
    aligned = sample(seqs, w, lens)
    return GTWResult(w, aligned, jnp.mean(aligned, axis=0), r @ r, history, theta, proj)


def gtw(sequences, lengths=None, *, length: int | None = None, n_bases: int = 12, n_iter: int = 10,
        n_inner: int = 5, dim: int | None = None, projection: str = "pca", reg: float = 1e-4,
        kappa: float = 1e-2, smooth: float = 0.03) -> GTWResult:
    """Generalized time warping of ``m`` sequences onto one common time axis (the adaptive-skills paper eq. 9).

    Minimizes over warps ``W_i`` and projections ``V_i``

        ``J = 1/(L m^2) sum_i sum_j 1/2 ||V_i^T Z_i(W_i) - V_j^T Z_j(W_j)||^2 + sum_i phi(W_i)``,

    where ``Z_i`` is sequence ``i`` with every channel standardized (mean 0, s.d. 1 over all
    sequences), ``Z_i(W_i)`` its samples at the warped times (linear interpolation), and
    ``phi(W_i) = reg / (m (L - 2)) sum_u (d log W_i' / ds)^2`` penalizes changes of the warp's rate over
    the normalized common time ``s`` (zero for a linear warp). Warps are
    ``W_i(s) = (n_i - 1) sum_u a_iu r_u(s)`` with ramps ``r_u`` rising over the common interval ``u`` and
    weights ``a_i = softmax(Phi theta_i)`` (``Phi``: ``n_bases`` Gaussian bases of the log-rate), hence
    monotone with ``W_i(0) = 0``, ``W_i(1) = n_i - 1`` by construction; ``sum_i theta_i = 0`` fixes the
    common axis (the sequences' average log-rate is uniform). Each of ``n_iter`` alternations recomputes
    the projection (``"pca"``: the top ``dim`` principal axes of all aligned samples, shared by all
    sequences; ``"mcca"``: multiset CCA with ridge ``kappa`` on each sequence's covariance, one ``V_i``
    per sequence; its first alternation uses the PCA, since the CCA of misaligned data is poor) and then
    takes ``n_inner`` Levenberg-Marquardt (damped Gauss-Newton) steps on all ``theta`` jointly. It starts
    from linear warps and goes coarse to fine: the data residuals are blurred over the common axis by a
    Gaussian of s.d. ``smooth * (L - 1)`` samples at the first alternation, shrinking linearly to none
    at the middle one, which widens the basin of the warps (the final cost is unblurred).

    Args:
        sequences: list of ``(n_i, D)`` arrays, or a padded ``(m, N, D)`` array with ``lengths``.
        lengths: ``(m,)`` valid lengths of a padded array.
        length: samples ``L`` of the common axis (default the rounded mean length; must be given when the
            lengths are traced).
        n_bases: number of log-rate bases (warp flexibility).
        n_iter, n_inner: alternations and LM steps per alternation.
        dim: projected channels (default ``D``; with ``"pca"`` and ``dim = D`` the projection is a rotation
            and the cost is the plain least-squares alignment of all channels).
        projection: ``"pca"`` or ``"mcca"``.
        reg: warp-smoothness weight (>= 0).
        kappa: mCCA ridge (> 0), in units of the standardized variance.
        smooth: initial blur width as a fraction of the common length (>= 0; 0 disables coarse to fine).

    Returns:
        :class:`GTWResult`; ``aligned`` and ``mean`` are in the input units.
    """
    check_choice("projection", projection, set(PROJECTIONS))
    n_bases = _check_count("n_bases", n_bases, 2)
    n_iter = _check_count("n_iter", n_iter)
    n_inner = _check_count("n_inner", n_inner)
    if not np.isfinite(reg) or reg < 0:
        raise ValueError(f"reg must be a finite number >= 0, got {reg!r}.")
    check_positive("kappa", kappa)
    if not np.isfinite(smooth) or not 0 <= smooth <= 0.5:
        raise ValueError(f"smooth must lie in [0, 0.5] (a fraction of the common length), got {smooth!r}.")
    seqs, lens = _stack("sequences", sequences, lengths, 4)
    m, _, d = (int(v) for v in seqs.shape)
    if m < 2:
        raise ValueError(f"sequences must hold at least 2 sequences to align, got {m}.")
    if length is None:
        if not is_concrete(lens):
            raise ValueError("length must be given when the lengths are traced.")
        length = int(round(float(np.mean(np.asarray(lens)))))
    length = _check_count("length", length, 3)
    dim = d if dim is None else _check_count("dim", dim)
    if dim > d:
        raise ValueError(f"dim must be at most the number of channels ({d}), got {dim}.")
    return _gtw_core(seqs, lens, jnp.asarray(reg, seqs.dtype), jnp.asarray(kappa, seqs.dtype), length=length,
                     n_bases=n_bases, n_iter=n_iter, n_inner=n_inner, dim=dim, projection=projection,
                     smooth=float(smooth))
