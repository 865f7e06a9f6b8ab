"""The DTW recursion one anti-diagonal (``i + j = k``) at a time, shared by DTW and soft-DTW."""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax import lax


def _sq_dist(a: jax.Array, b: jax.Array) -> jax.Array:
    """``sum_c (a - b)_c^2`` over the first axis, summed channel by channel in order (as tslearn does,
    so that accumulated costs, and hence path ties, agree)."""
    diff = a - b
    if diff.shape[0] > 32:
        return jnp.sum(diff * diff, axis=0)
    acc = diff[0] * diff[0]
    for c in range(1, diff.shape[0]):
        acc = acc + diff[c] * diff[c]
    return acc


def _shift(v: jax.Array, fill) -> jax.Array:
    """``out[i] = v[i - 1]`` along the first axis, ``out[0] = fill``."""
    return jnp.concatenate([jnp.full((1,) + v.shape[1:], fill, v.dtype), v[:-1]])


def _diagonals(x, y, x_len, y_len, metric, full=False):
    """Local costs and validity ``(n, B)`` of the cells ``(i, k - i)``, ``i = 0..n-1``, of anti-diagonal
    ``k`` for ``x`` ``(B, n, D)`` and ``y`` ``(B, m, D)``. The batch is the minor axis: XLA:CPU ran this
    layout 1.1-1.4x faster than the batch-leading one that ``vmap`` of single pairs gives."""
    b, n, d = x.shape
    m = y.shape[1]
    xt = jnp.transpose(x, (2, 1, 0))  # (D, n, B)
    pad = jnp.zeros((d, n - 1, b), x.dtype)
    yrev = jnp.concatenate([pad, jnp.transpose(y[:, ::-1], (2, 1, 0)), pad], axis=1)  # [.., m+n-2-k+i, ..] = y[k-i]
    i = jnp.arange(n, dtype=jnp.int32)[:, None]

    def at(k):
        c = _sq_dist(xt, lax.dynamic_slice_in_dim(yrev, m + n - 2 - k, n, axis=1))
        if metric == "euclidean":
            c = jnp.sqrt(c)
        j = k - i
        if full:
            return c, (j >= 0) & (j < m)
        return c, (j >= 0) & (j < y_len[None, :]) & (i < x_len[None, :])

    return at


def _scan_diagonals(x, y, x_len, y_len, metric, combine, full, keep):
    """Run ``R[i, j] = c(i, j) + combine(R[i-1, j-1], R[i-1, j], R[i, j-1], valid)`` over the
    anti-diagonals; returns ``R[x_len - 1, y_len - 1]`` ``(B,)`` and the per-step outputs of ``combine``'s
    second result (``keep``) stacked ``(n + m - 1, n, B)``."""
    b, n = x.shape[:2]
    m = y.shape[1]
    at = _diagonals(x, y, x_len, y_len, metric, full)
    inf = jnp.asarray(jnp.inf, x.dtype)
    end = x_len + y_len - 2
    cols = jnp.arange(b)

    def step(carry, k):
        # R on diagonal k - 1 (indexed by i), and the previous step's `up`, which is R[i-1, j-1] now
        prev, diag, out = carry
        cost, valid = at(k)
        up, left = _shift(prev, jnp.inf), prev  # R[i-1, j], R[i, j-1]
        best, extra = combine(diag, up, left, valid)
        cur = jnp.where(valid, cost + best, inf)
        if not full:
            out = jnp.where(k == end, cur[x_len - 1, cols], out)
        return (cur, up, out), (extra if keep else None)

    # R[-1, -1] = 0 starts the path at (0, 0); every other cell outside the grid is inf
    init = (jnp.full((n, b), inf), jnp.full((n, b), inf).at[0].set(0.0), jnp.full((b,), inf))
    (last, _, total), extras = lax.scan(step, init, jnp.arange(n + m - 1, dtype=jnp.int32))
    return (last[n - 1] if full else total), extras
