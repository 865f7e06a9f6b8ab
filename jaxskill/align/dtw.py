"""Exact dynamic time warping (the adaptive-skills paper eq. 8, ``min ||U R_x - V R_y||^2`` over the
replication matrices of monotone, continuous warping paths).

The accumulated cost ``R[i, j] = c(i, j) + min(R[i-1, j-1], R[i-1, j], R[i, j-1])`` is computed one
anti-diagonal ``i + j = k`` at a time (each diagonal in one vectorized operation), so ``n + m - 1``
sequential steps of ``lax.scan``; the local costs of a diagonal are formed as it is reached, so only the
path variant stores ``O(n (n + m))`` (one byte per cell). Values follow tslearn: the squared Euclidean local
cost, and the distance is ``sqrt(R[n-1, m-1])``; the path is backtracked with tslearn's tie-breaking
(diagonal, then ``(i-1, j)``, then ``(i, j-1)``). The kernels take one pair or batches of pairs
``(..., T, D)``; variable lengths as ``x_len`` / ``y_len`` with zero- or NaN-padded arrays.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax
from jaxtyping import Array, Float, Int

from .._checks import check_choice
from ._inputs import _flat_pair, _pair
from ._recursion import _scan_diagonals

METRICS = ("sqeuclidean", "euclidean")


class DTWPath(NamedTuple):
    """An optimal warping path (with leading batch axes for a batch of pairs).

    Attributes:
        path: ``(..., n + m - 1, 2)`` int32 index pairs ``(i, j)`` from ``(0, 0)`` to
            ``(x_len - 1, y_len - 1)``, padded with ``-1`` after ``length`` rows.
        length: ``(...)`` number of pairs in the path (int32).
        distance: ``(...)`` DTW distance (as :func:`dtw`).
    """

    path: Int[Array, "*batch L 2"]
    length: Int[Array, "*batch"]
    distance: Float[Array, "*batch"]


def _hard_min(diag, up, left, valid):
    best = jnp.minimum(jnp.minimum(diag, up), left)
    # first minimum in the order (diag, up, left), as tslearn's argmin
    direction = jnp.where(diag <= jnp.minimum(up, left), 0, jnp.where(up <= left, 1, 2)).astype(jnp.int8)
    return best, direction


def _distance(total, metric):
    return jnp.sqrt(total) if metric == "sqeuclidean" else total


def dtw(x, y, *, x_len=None, y_len=None, metric: str = "sqeuclidean") -> jax.Array:
    """Exact DTW distance between ``x`` ``(n, D)`` and ``y`` ``(m, D)`` (the adaptive-skills paper eq. 8).

    Args:
        x, y: sequences (``(T,)`` is one channel), or batches ``(..., n, D)``, ``(..., m, D)`` whose batch
            shapes broadcast (one call over a batch is faster than ``vmap`` of single pairs, which also
            works); padded rows beyond ``x_len`` / ``y_len`` are ignored (they may be NaN).
        x_len, y_len: optional valid lengths (integers broadcasting to the batch shape; may be traced).
        metric: ``"sqeuclidean"``: local cost ``||x_i - y_j||^2`` and the distance
            ``sqrt(min_path sum cost)`` (tslearn's ``dtw``); ``"euclidean"``: local cost
            ``||x_i - y_j||`` and the distance ``min_path sum cost``.

    Returns:
        The distance, of the batch shape (a scalar for one pair) and the inputs' dtype.
    """
    check_choice("metric", metric, set(METRICS))
    full = x_len is None and y_len is None
    x, y, x_len, y_len, batch = _pair(x, y, x_len, y_len)
    return _dtw_kernel(x, y, x_len, y_len, metric=metric, full=full, batch=batch)


@functools.partial(jax.jit, static_argnames=("metric", "full", "batch"))
def _dtw_kernel(x, y, x_len, y_len, *, metric, full, batch=None):
    """Distances ``(B,)`` of flat, masked pairs; with ``batch``, the pair as :func:`_pair` leaves it
    (broadcast, flattened and masked here, one program) and distances of shape ``batch``."""
    if batch is not None:
        x, y = _flat_pair(x, y, x_len, y_len, batch)
    total, _ = _scan_diagonals(x, y, x_len, y_len, metric, _hard_min, full, False)
    return _distance(total, metric) if batch is None else _distance(total, metric).reshape(batch)


def dtw_path(x, y, *, x_len=None, y_len=None, metric: str = "sqeuclidean") -> DTWPath:
    """DTW distance and an optimal path (tslearn's ``dtw_path`` tie-breaking).

    Args: as :func:`dtw` (batches too).

    Returns:
        :class:`DTWPath` ``(path (..., n + m - 1, 2) padded with -1, length (...), distance (...))``;
        convert one path with :func:`path_to_list`.
    """
    check_choice("metric", metric, set(METRICS))
    x, y, x_len, y_len, batch = _pair(x, y, x_len, y_len)
    return _dtw_path_kernel(x, y, x_len, y_len, metric=metric, batch=batch)


@functools.partial(jax.jit, static_argnames=("metric", "batch"))
def _dtw_path_kernel(x, y, x_len, y_len, *, metric, batch=None):
    """:class:`DTWPath` of flat, masked pairs (leading axis ``B``); with ``batch``, as :func:`_dtw_kernel`."""
    if batch is not None:
        res = _dtw_path_kernel(*_flat_pair(x, y, x_len, y_len, batch), x_len, y_len, metric=metric)
        return DTWPath(res.path.reshape(batch + res.path.shape[1:]), res.length.reshape(batch),
                       res.distance.reshape(batch))
    total, directions = _scan_diagonals(x, y, x_len, y_len, metric, _hard_min, False, True)
    assert directions is not None  # keep=True: the directions of every step, stacked
    n_steps = directions.shape[0]

    def one(dirs, n_x, n_y):  # dirs (n + m - 1, n) of one pair
        def back(carry, _):
            i, j, done = carry
            emit = jnp.where(done, -1, jnp.stack([i, j]))
            d = dirs[i + j, i]
            stop = done | ((i == 0) & (j == 0))
            ni = jnp.where(stop | (d == 2), i, i - 1)
            nj = jnp.where(stop | (d == 1), j, j - 1)
            return (ni, nj, stop), emit

        _, rev = lax.scan(back, (n_x - 1, n_y - 1, jnp.asarray(False)), None, length=n_steps)
        length = jnp.sum(rev[:, 0] >= 0).astype(jnp.int32)
        t = jnp.arange(n_steps, dtype=jnp.int32)
        return jnp.where((t < length)[:, None], rev[jnp.clip(length - 1 - t, 0, n_steps - 1)], -1), length

    path, length = jax.vmap(one)(jnp.moveaxis(directions, 2, 0), x_len, y_len)
    return DTWPath(path, length, _distance(total, metric))


def path_to_list(path, length=None) -> list[tuple[int, int]]:
    """A padded path (or a :class:`DTWPath` of one pair) as a Python list of ``(i, j)`` tuples (tslearn's
    format)."""
    if isinstance(path, DTWPath):
        path, length = path.path, path.length
    p = np.asarray(path)
    if p.ndim != 2 or p.shape[1] != 2:
        raise ValueError(f"path must have shape (L, 2) (one pair), got {p.shape}.")
    n = int(np.sum(p[:, 0] >= 0)) if length is None else int(length)
    return [(int(a), int(b)) for a, b in p[:n]]
