"""Soft-DTW (Cuturi & Blondel, ICML 2017): the DTW recursion with ``min`` replaced by
``softmin_gamma(a) = -gamma log sum exp(-a / gamma)``; the value is ``R[n-1, m-1]`` (not normalized), as
tslearn's ``soft_dtw``, and the divergence subtracts the two self-alignments. Gradients by autodiff through
the scan."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from .._checks import check_positive, is_concrete
from ._inputs import _flat_pair, _pair
from ._recursion import _scan_diagonals


def _softmin3(a, b, c, gamma, valid):
    """``-gamma log(e^{-a/gamma} + e^{-b/gamma} + e^{-c/gamma})`` where ``valid``; inputs may be inf
    (their term vanishes); invalid cells get a finite dummy so that no NaN reaches the gradient."""
    a, b, c = (jnp.where(valid, v, jnp.zeros((), v.dtype)) for v in (a, b, c))
    low = lax.stop_gradient(jnp.minimum(jnp.minimum(a, b), c))  # the result does not depend on it
    s = jnp.exp((low - a) / gamma) + jnp.exp((low - b) / gamma) + jnp.exp((low - c) / gamma)
    return low - gamma * jnp.log(s)


def soft_dtw(x, y, gamma=1.0, *, x_len=None, y_len=None) -> jax.Array:
    """Soft-DTW value ``R[n-1, m-1]`` with the squared Euclidean cost (Cuturi & Blondel 2017, eq. 2-3).

    ``R[i, j] = ||x_i - y_j||^2 + softmin_gamma(R[i-1, j-1], R[i-1, j], R[i, j-1])``; equals tslearn's
    ``soft_dtw`` (not normalized; may be negative). Differentiable in ``x``, ``y`` (and ``gamma``).

    Args:
        x, y: sequences ``(n, D)``, ``(m, D)`` or batches; x_len, y_len as in :func:`dtw`.
        gamma: smoothing ``> 0`` (as ``gamma -> 0`` the value tends to the squared DTW distance).

    Returns:
        The value, of the batch shape.
    """
    x, y, x_len, y_len, batch, gamma = _checked(x, y, gamma, x_len, y_len)
    return _soft_dtw_kernel(x, y, x_len, y_len, gamma, batch)


def _checked(x, y, gamma, x_len, y_len):
    """The pair as :func:`_pair` leaves it, and ``gamma`` checked (a positive scalar)."""
    if is_concrete(gamma) and np.ndim(gamma) == 0:
        check_positive("gamma", float(gamma))
    x, y, x_len, y_len, batch = _pair(x, y, x_len, y_len)
    if jnp.ndim(gamma) != 0:
        raise ValueError(f"gamma must be a scalar, got shape {jnp.shape(gamma)}.")
    return x, y, x_len, y_len, batch, gamma


def _value(x, y, x_len, y_len, gamma):
    combine = lambda diag, up, left, valid: (_softmin3(diag, up, left, gamma, valid), None)  # noqa: E731
    value, _ = _scan_diagonals(x, y, x_len, y_len, "sqeuclidean", combine, False, False)
    return value


@functools.partial(jax.jit, static_argnums=(5,))
def _soft_dtw_kernel(x, y, x_len, y_len, gamma, batch):
    """One program: the pair broadcast, flattened and masked (:func:`_flat_pair`), then the recursion."""
    x, y = _flat_pair(x, y, x_len, y_len, batch)
    return _value(x, y, x_len, y_len, jnp.asarray(gamma).astype(x.dtype)).reshape(batch)


def soft_dtw_divergence(x, y, gamma=1.0, *, x_len=None, y_len=None) -> jax.Array:
    """``sdtw(x, y) - (sdtw(x, x) + sdtw(y, y)) / 2`` (Blondel et al., AISTATS 2021): zero for ``x = y``,
    nonnegative for the squared Euclidean cost."""
    x, y, x_len, y_len, batch, gamma = _checked(x, y, gamma, x_len, y_len)
    return _divergence_kernel(x, y, x_len, y_len, gamma, batch)


@functools.partial(jax.jit, static_argnums=(5,))
def _divergence_kernel(x, y, x_len, y_len, gamma, batch):
    """The three soft-DTW values in one program (the self-alignments over the broadcast batch)."""
    x, y = _flat_pair(x, y, x_len, y_len, batch)
    gamma = jnp.asarray(gamma).astype(x.dtype)
    xy, xx, yy = _value(x, y, x_len, y_len, gamma), _value(x, x, x_len, x_len, gamma), _value(y, y, y_len, y_len, gamma)
    return (xy - 0.5 * (xx + yy)).reshape(batch)
