"""Temporal alignment of demonstrations: DTW, soft-DTW, DTW barycenters and generalized time warping.

* :func:`dtw`, :func:`dtw_path`: exact dynamic time warping (the adaptive-skills paper eq. 8, ``min ||U R_x - V
R_y||^2``
  over the replication matrices of monotone, continuous warping paths). The accumulated cost
  ``R[i, j] = c(i, j) + min(R[i-1, j-1], R[i-1, j], R[i, j-1])`` is computed one anti-diagonal
  ``i + j = k`` at a time (each diagonal in one vectorized operation), so ``n + m - 1`` sequential steps
  of ``lax.scan``; the local costs of a diagonal are formed as it is reached, so only the path variant
  stores ``O(n (n + m))`` (one byte per cell). Values follow tslearn: the squared Euclidean local cost,
  and the distance is ``sqrt(R[n-1, m-1])``; the path is backtracked with tslearn's tie-breaking
  (diagonal, then ``(i-1, j)``, then ``(i, j-1)``).
* :func:`soft_dtw`, :func:`soft_dtw_divergence`: soft-DTW (Cuturi & Blondel, ICML 2017), the same
  recursion with ``min`` replaced by ``softmin_gamma(a) = -gamma log sum exp(-a / gamma)``; the value is
  ``R[n-1, m-1]`` (not normalized), as tslearn's ``soft_dtw``. Gradients by autodiff through the scan.
* :func:`dba`: DTW barycenter averaging (Petitjean et al., Pattern Recognition 2011): alternately
  align every sequence to the barycenter and replace each barycenter sample by the mean of the samples
  matched to it; the sum of squared DTW distances never increases.
* :func:`gtw`: generalized time warping of several sequences at once (Zhou & De la Torre, CVPR 2012;
  the adaptive-skills paper eq. 9): minimizes ``sum_i sum_j 1/2 ||V_i^T U_i W_i - V_j^T U_j W_j||^2 + sum_i phi(W_i)``
  alternating a spatial projection ``V_i`` (shared PCA or multiset CCA) with Gauss-Newton
  (Levenberg-Marquardt) steps on the warps, coarse to fine (the residuals blurred over the common axis
  at first). Each warp is a nonnegative combination of monotone ramp bases whose weights sum to one,
  so it is monotone with both ends fixed by construction; it can align to any chosen output length.

The DTW kernels take one pair or batches of pairs (``(..., T, D)``, one call being faster than
``vmap`` of single pairs, which also works); DBA and GTW take one set of sequences (vmap over sets).
Variable lengths are passed as ``x_len`` / ``y_len`` / ``lengths`` with zero- or NaN-padded arrays.
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax import lax
from jaxtyping import Array, Float, Int

from ._checks import as_float_array, check_choice, check_finite, check_positive, is_concrete

__all__ = ["DTWPath", "DBAResult", "GTWResult", "dtw", "dtw_path", "path_to_list", "soft_dtw",
           "soft_dtw_divergence", "dba", "gtw", "apply_warp", "METRICS", "PROJECTIONS"]

METRICS = ("sqeuclidean", "euclidean")
PROJECTIONS = ("pca", "mcca")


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


class DBAResult(NamedTuple):
    """``barycenter`` ``(T, D)``; ``cost`` ``(n_iter + 1,)``: the sum over sequences of squared DTW
    distances to the barycenter before each iteration and after the last (non-increasing)."""

    barycenter: Float[Array, "T D"]
    cost: Float[Array, " n"]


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


# --------------------------------------------------------------------------------------------------
# Input handling


def _as_series(name: str, x) -> jax.Array:
    """One ``(T, D)`` float array (``(T,)`` is one channel)."""
    x = as_float_array(name, x, min_ndim=1)
    if x.ndim == 1:
        x = x[:, None]
    if x.ndim != 2:
        raise ValueError(f"{name} must be one sequence of shape (T, D) or (T,), got shape {x.shape}.")
    if x.shape[0] == 0 or x.shape[1] == 0:
        raise ValueError(f"{name} must have at least one sample and one channel, got shape {x.shape}.")
    return x


def _as_sequences(name: str, x) -> jax.Array:
    """A ``(..., T, D)`` float array (``(T,)`` is one channel)."""
    x = as_float_array(name, x, min_ndim=1)
    if x.ndim == 1:
        x = x[:, None]
    if x.shape[-2] == 0 or x.shape[-1] == 0:
        raise ValueError(f"{name} must have at least one sample and one channel, got shape {x.shape}.")
    return x


def _as_lengths(name: str, value, n: int, batch: tuple) -> jax.Array:
    """Valid lengths as int32 ``(B,)`` over the flattened batch; ``None`` means all ``n`` samples."""
    if value is None:
        return jnp.full((math.prod(batch),), n, jnp.int32)
    arr = jnp.asarray(value)
    if not jnp.issubdtype(arr.dtype, jnp.integer):
        raise TypeError(f"{name} must be an integer (array), got dtype {arr.dtype}.")
    if is_concrete(arr) and arr.size and not (1 <= int(jnp.min(arr)) and int(jnp.max(arr)) <= n):
        raise ValueError(f"{name} must lie in [1, {n}] (the padded length), got {np.asarray(arr)}.")
    return jnp.broadcast_to(arr, batch).reshape(-1).astype(jnp.int32)


def _mask_rows(name: str, x: jax.Array, n_valid: jax.Array) -> jax.Array:
    """For ``x`` ``(B, T, D)``: check the valid rows are finite and zero the padding (so that NaN
    padding cannot reach a gradient)."""
    valid = (jnp.arange(x.shape[1], dtype=jnp.int32)[None, :] < n_valid[:, None])[..., None]
    x = check_finite(name, x, valid)
    return jnp.where(valid, x, jnp.zeros((), x.dtype))


def _pair(x, y, x_len, y_len):
    """Validated ``x`` ``(B, n, D)``, ``y`` ``(B, m, D)``, lengths ``(B,)`` and the batch shape."""
    x, y = _as_sequences("x", x), _as_sequences("y", y)
    if x.shape[-1] != y.shape[-1]:
        raise ValueError(f"x and y must have the same number of channels, got x {x.shape} and y {y.shape}.")
    shapes = [x.shape[:-2], y.shape[:-2]] + [np.shape(v) for v in (x_len, y_len) if v is not None]
    try:
        batch = tuple(np.broadcast_shapes(*shapes))
    except ValueError as err:
        raise ValueError(f"the batch shapes of x {x.shape[:-2]}, y {y.shape[:-2]} and of x_len / y_len "
                         f"{shapes[2:]} do not broadcast.") from err
    dtype = jnp.promote_types(x.dtype, y.dtype)
    x = jnp.broadcast_to(x.astype(dtype), batch + x.shape[-2:]).reshape((-1,) + x.shape[-2:])
    y = jnp.broadcast_to(y.astype(dtype), batch + y.shape[-2:]).reshape((-1,) + y.shape[-2:])
    x_len, y_len = _as_lengths("x_len", x_len, x.shape[1], batch), _as_lengths("y_len", y_len, y.shape[1], batch)
    return _mask_rows("x", x, x_len), _mask_rows("y", y, y_len), x_len, y_len, batch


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


# --------------------------------------------------------------------------------------------------
# DTW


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
    return _dtw_kernel(x, y, x_len, y_len, metric=metric, full=full).reshape(batch)


@functools.partial(jax.jit, static_argnames=("metric", "full"))
def _dtw_kernel(x, y, x_len, y_len, *, metric, full):
    total, _ = _scan_diagonals(x, y, x_len, y_len, metric, _hard_min, full, False)
    return _distance(total, metric)


def dtw_path(x, y, *, x_len=None, y_len=None, metric: str = "sqeuclidean") -> DTWPath:
    """DTW distance and an optimal path (tslearn's ``dtw_path`` tie-breaking).

    Args: as :func:`dtw` (batches too).

    Returns:
        :class:`DTWPath` ``(path (..., n + m - 1, 2) padded with -1, length (...), distance (...))``;
        convert one path with :func:`path_to_list`.
    """
    check_choice("metric", metric, set(METRICS))
    x, y, x_len, y_len, batch = _pair(x, y, x_len, y_len)
    res = _dtw_path_kernel(x, y, x_len, y_len, metric=metric)
    return DTWPath(res.path.reshape(batch + res.path.shape[1:]), res.length.reshape(batch),
                   res.distance.reshape(batch))


@functools.partial(jax.jit, static_argnames=("metric",))
def _dtw_path_kernel(x, y, x_len, y_len, *, metric):
    total, directions = _scan_diagonals(x, y, x_len, y_len, metric, _hard_min, False, True)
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


# --------------------------------------------------------------------------------------------------
# Soft-DTW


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
    if is_concrete(gamma) and np.ndim(gamma) == 0:
        check_positive("gamma", float(gamma))
    x, y, x_len, y_len, batch = _pair(x, y, x_len, y_len)
    gamma = jnp.asarray(gamma, x.dtype)
    if gamma.ndim != 0:
        raise ValueError(f"gamma must be a scalar, got shape {gamma.shape}.")
    return _soft_dtw_kernel(x, y, x_len, y_len, gamma).reshape(batch)


@jax.jit
def _soft_dtw_kernel(x, y, x_len, y_len, gamma):
    combine = lambda diag, up, left, valid: (_softmin3(diag, up, left, gamma, valid), None)  # noqa: E731
    value, _ = _scan_diagonals(x, y, x_len, y_len, "sqeuclidean", combine, False, False)
    return value


def soft_dtw_divergence(x, y, gamma=1.0, *, x_len=None, y_len=None) -> jax.Array:
    """``sdtw(x, y) - (sdtw(x, x) + sdtw(y, y)) / 2`` (Blondel et al., AISTATS 2021): zero for ``x = y``,
    nonnegative for the squared Euclidean cost."""
    xy = soft_dtw(x, y, gamma, x_len=x_len, y_len=y_len)
    xx = soft_dtw(x, x, gamma, x_len=x_len, y_len=x_len)
    yy = soft_dtw(y, y, gamma, x_len=y_len, y_len=y_len)
    return xy - 0.5 * (xx + yy)


# --------------------------------------------------------------------------------------------------
# Sets of sequences


def _stack(name: str, sequences, lengths, min_length: int):
    """Padded ``(m, N, D)`` array (zeros beyond each length) and int32 lengths ``(m,)``."""
    if isinstance(sequences, (list, tuple)):
        if lengths is not None:
            raise ValueError(f"lengths is only for a padded array; {name} is a list, whose items give the "
                             "lengths.")
        if len(sequences) == 0:
            raise ValueError(f"{name} is empty.")
        items = [_as_series(f"{name}[{k}]", s) for k, s in enumerate(sequences)]
        d = items[0].shape[1]
        for k, s in enumerate(items):
            if s.shape[1] != d:
                raise ValueError(f"{name}[{k}] has {s.shape[1]} channel(s), but {name}[0] has {d}.")
            check_finite(f"{name}[{k}]", s)
        dtype = functools.reduce(jnp.promote_types, [s.dtype for s in items])
        n_max = max(s.shape[0] for s in items)
        padded = jnp.stack([jnp.pad(s.astype(dtype), ((0, n_max - s.shape[0]), (0, 0))) for s in items])
        lens = jnp.asarray([s.shape[0] for s in items], jnp.int32)
    else:
        padded = as_float_array(name, sequences, min_ndim=2)
        if padded.ndim == 2:
            padded = padded[..., None]
        if padded.ndim != 3 or 0 in padded.shape:
            raise ValueError(f"{name} must be a list of (T_i, D) arrays or a padded (m, T, D) array, got "
                             f"shape {padded.shape}.")
        m, n_max = padded.shape[:2]
        if lengths is None:
            lens = jnp.full((m,), n_max, jnp.int32)
        else:
            lens = jnp.asarray(lengths)
            if not jnp.issubdtype(lens.dtype, jnp.integer):
                raise TypeError(f"lengths must be integers, got dtype {lens.dtype}.")
            if lens.shape != (m,):
                raise ValueError(f"lengths must have shape ({m},) (one per sequence), got {lens.shape}.")
            lens = lens.astype(jnp.int32)
            if is_concrete(lens) and (np.any(np.asarray(lens) > n_max) or np.any(np.asarray(lens) < 1)):
                raise ValueError(f"lengths must lie in [1, {n_max}] (the padded length), got {np.asarray(lens)}.")
        valid = jnp.arange(n_max, dtype=jnp.int32)[None, :, None] < lens[:, None, None]
        padded = jnp.where(valid, check_finite(name, padded, valid), jnp.zeros((), padded.dtype))
    if is_concrete(lens) and int(np.min(np.asarray(lens))) < min_length:
        k = int(np.argmin(np.asarray(lens)))
        raise ValueError(f"{name}[{k}] has {int(np.asarray(lens)[k])} samples; at least {min_length} are "
                         "needed.")
    return padded, lens


def _check_count(name: str, value, low: int = 1) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
        raise ValueError(f"{name} must be an integer >= {low}, got {value!r}.")
    return int(value)


@functools.partial(jax.jit, static_argnames=("n_iter",))
def _dba_core(bary, seqs, lens, n_iter):
    t_len = bary.shape[0]

    def assign(b):
        many = jnp.broadcast_to(b, (seqs.shape[0],) + b.shape)
        return _dtw_path_kernel(many, seqs, jnp.full_like(lens, t_len), lens, metric="sqeuclidean")

    def step(b, _):
        res = assign(b)
        p = res.path  # (m, L, 2)
        ok = p[..., 0] >= 0
        bi = jnp.where(ok, p[..., 0], 0)
        si = jnp.where(ok, p[..., 1], 0)
        vals = jnp.take_along_axis(seqs, si[..., None], axis=1) * ok[..., None].astype(seqs.dtype)
        sums = jnp.zeros_like(b).at[bi.reshape(-1)].add(vals.reshape(-1, b.shape[1]))
        counts = jnp.zeros((t_len,), b.dtype).at[bi.reshape(-1)].add(ok.reshape(-1).astype(b.dtype))
        return sums / counts[:, None], jnp.sum(res.distance**2)

    bary, costs = lax.scan(step, bary, None, length=n_iter)
    many = jnp.broadcast_to(bary, (seqs.shape[0],) + bary.shape)
    final = jnp.sum(_dtw_kernel(many, seqs, jnp.full_like(lens, t_len), lens, metric="sqeuclidean", full=False) ** 2)
    return bary, jnp.concatenate([costs, final[None]])


def dba(sequences, lengths=None, *, init=None, n_iter: int = 10) -> DBAResult:
    """DTW barycenter averaging (Petitjean et al. 2011) of several sequences.

    Each iteration aligns every sequence to the barycenter (:func:`dtw_path`, squared Euclidean cost)
    and sets each barycenter sample to the mean of all the samples matched to it (tslearn's
    ``dtw_barycenter_averaging`` with the same initial barycenter gives the same iterates).

    Args:
        sequences: list of ``(T_i, D)`` arrays, or a padded ``(m, T, D)`` array with ``lengths``.
        lengths: ``(m,)`` valid lengths of a padded array.
        init: initial barycenter ``(T0, D)`` (its length is the barycenter's), or the index of a sequence;
            default the medoid (least sum of squared DTW distances to the others; needs concrete input).
        n_iter: number of iterations.

    Returns:
        :class:`DBAResult`.
    """
    n_iter = _check_count("n_iter", n_iter)
    seqs, lens = _stack("sequences", sequences, lengths, 1)
    if init is None or isinstance(init, (int, np.integer)):
        if not is_concrete(lens):
            raise ValueError("init must be an array when lengths are traced (the barycenter length must be "
                             "known at trace time).")
        if init is None:
            pair = dtw(seqs[:, None], seqs[None, :], x_len=lens[:, None], y_len=lens[None, :])
            init = int(jnp.argmin(jnp.sum(pair**2, axis=1)))
        if not 0 <= init < seqs.shape[0]:
            raise ValueError(f"init index must lie in [0, {seqs.shape[0]}), got {init}.")
        bary = seqs[init, : int(lens[init])]
    else:
        bary = _as_series("init", init).astype(seqs.dtype)
        if bary.shape[1] != seqs.shape[2]:
            raise ValueError(f"init has {bary.shape[1]} channel(s), but the sequences have {seqs.shape[2]}.")
        bary = check_finite("init", bary)
    bary, cost = _dba_core(bary, seqs, lens, n_iter)
    return DBAResult(bary, cost)


# --------------------------------------------------------------------------------------------------
# Generalized time warping


def apply_warp(x, warp, *, x_len=None) -> jax.Array:
    """Sample ``x`` ``(n, D)`` at fractional indices ``warp`` ``(L,)`` by linear interpolation.

    ``warp`` is clipped to ``[0, x_len - 1]`` (valid samples only). Use it to carry warps found by
    :func:`gtw` on some channels over to others (e.g. force profiles recorded with the motion).
    """
    x = _as_series("x", x)
    warp = jnp.asarray(warp, x.dtype)
    if warp.ndim != 1:
        raise ValueError(f"warp must have shape (L,), got {warp.shape}.")
    x_len = _as_lengths("x_len", x_len, x.shape[0], ())
    return _interp(_mask_rows("x", x[None], x_len)[0], warp, x_len[0])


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
    m, _, d = seqs.shape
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
