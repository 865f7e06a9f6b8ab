"""DTW barycenter averaging (Petitjean et al., Pattern Recognition 2011): alternately align every sequence
to the barycenter and replace each barycenter sample by the mean of the samples matched to it; the sum of
squared DTW distances never increases."""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax
from jaxtyping import Array, Float

from .._checks import check_finite, is_concrete
from ._inputs import _as_series, _check_count, _stack
from .dtw import _dtw_kernel, _dtw_path_kernel, dtw


class DBAResult(NamedTuple):
    """``barycenter`` ``(T, D)``; ``cost`` ``(n_iter + 1,)``: the sum over sequences of squared DTW
    distances to the barycenter before each iteration and after the last (non-increasing)."""

    barycenter: Float[Array, "T D"]
    cost: Float[Array, " n"]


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
            pair = np.asarray(dtw(seqs[:, None], seqs[None, :], x_len=lens[:, None], y_len=lens[None, :]))
            init = int(np.argmin(np.sum(pair**2, axis=1)))
        if not 0 <= init < seqs.shape[0]:
            raise ValueError(f"init index must lie in [0, {seqs.shape[0]}), got {init}.")
        bary = seqs[init, : int(lens[init])]
    else:
        bary = _as_series("init", init).astype(seqs.dtype)
        if bary.shape[1] != seqs.shape[2]:
            raise ValueError(f"init has {bary.shape[1]} channel(s), but the sequences have {seqs.shape[2]}.")
        if is_concrete(bary):
            check_finite("init", np.asarray(bary))
        else:
            bary = check_finite("init", jnp.asarray(bary))
    bary, cost = _dba_core(bary, seqs, lens, n_iter)
    return DBAResult(bary, cost)
