"""HMM kernels in log space for one sequence: the forward algorithm, backward sampling (FFBS) and Viterbi
decoding, exactly, with an optional minimum segment duration.

Every kernel takes a ``mask`` of real steps (a prefix): steps after a sequence's end (padding) leave the
forward variables unchanged and repeat the last real state, so padded sequences batch under ``vmap``.

The public kernels are jitted (one program per input shapes rather than one per operation); under a
caller's ``jit`` / ``vmap`` / ``grad`` they trace inline.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from .stream import _Stream


@jax.jit
def forward_filter(log_pi0, trans, log_b, mask=None):
    """Forward algorithm in log space for one sequence.

    ``log alpha_t(k) = log b_t(k) + log sum_j exp(log alpha_{t-1}(j)) pi_jk`` (the log-sum-exp is taken
    with the maximum factored out, as a product with ``trans``); masked steps (padding after the end)
    pass ``alpha`` through unchanged.

    Args:
        log_pi0: ``(K,)`` log initial probabilities (``-inf`` allowed).
        trans: ``(K, K)`` transition probabilities, row ``j`` -> column ``k`` (zeros allowed).
        log_b: ``(T, K)`` log observation likelihoods.
        mask: ``(T,)`` True on real steps (a prefix; default all).

    Returns:
        ``(log_alpha (T, K), log_likelihood)``.
    """
    if mask is None:
        mask = jnp.ones(log_b.shape[0], bool)
    a0 = log_pi0 + log_b[0]

    def step(prev, inp):
        lb, m = inp
        c = jnp.max(prev)
        # sum_j e_j pi_jk as a broadcast product: under vmap a batched matvec is slower on CPU
        cur = jnp.log(jnp.sum(jnp.exp(prev - c)[:, None] * trans, axis=0)) + c + lb
        cur = jnp.where(m, cur, prev)
        return cur, cur

    last, alphas = jax.lax.scan(step, a0, (log_b[1:], mask[1:]))
    return jnp.concatenate([a0[None], alphas]), jax.nn.logsumexp(last)


def _backward_sample(rs: _Stream, log_alpha, trans, mask):
    t, k = log_alpha.shape
    log_trans = jnp.log(trans)
    g = rs.gumbel((t, k))
    z_last = jnp.argmax(log_alpha[-1] + g[-1])

    def step(z_next, inp):
        la, m_next, gt = inp
        z = jnp.where(m_next, jnp.argmax(la + log_trans[:, z_next] + gt), z_next)
        return z, z

    _, zs = jax.lax.scan(step, z_last, (log_alpha[:-1], mask[1:], g[:-1]), reverse=True)
    return jnp.concatenate([zs, z_last[None]]).astype(jnp.int32)


@jax.jit
def backward_sample(key, log_alpha, trans, mask=None):
    """Sample ``z (T,)`` from ``p(z_1..T | y)`` given the forward variables of :func:`forward_filter`
    (``z_T ~ alpha_T``, then ``z_t ~ alpha_t(j) pi_{j, z_t+1}`` by the Gumbel-max trick); steps after the
    end repeat the last real state."""
    t, k = log_alpha.shape
    if mask is None:
        mask = jnp.ones(t, bool)
    return _backward_sample(_Stream.from_key(key, t * k, 0, log_alpha.dtype), log_alpha, trans, mask)


@jax.jit
def ffbs(key, log_pi0, trans, log_b, mask=None):
    """Forward filtering, backward sampling: ``(z (T,), log p(y))``. Arguments as :func:`forward_filter`."""
    if mask is None:
        mask = jnp.ones(log_b.shape[0], bool)
    log_alpha, ll = forward_filter(log_pi0, trans, log_b, mask)
    return backward_sample(key, log_alpha, trans, mask), ll


def _expand_min_duration(log_pi0, trans, log_b, d: int):
    """The HMM with every state ``k`` split into a chain ``(k, 0) -> .. -> (k, d - 1)`` (steps weighted by
    ``pi_kk``) of which only ``(k, d - 1)`` may leave, so every visit lasts at least ``d`` steps (a last one
    cut by the end of the data excepted) and every allowed path keeps its probability."""
    k = trans.shape[0]
    log_trans = jnp.log(trans)
    big = jnp.full((k, d, k, d), -jnp.inf, log_b.dtype)
    ks = jnp.arange(k)
    if d > 1:  # the forced steps keep the self-transition probability: a path's probability is unchanged
        js = jnp.arange(d - 1)
        stay = jnp.broadcast_to(jnp.diag(log_trans)[:, None], (k, d - 1))
        big = big.at[ks[:, None], js[None, :], ks[:, None], js[None, :] + 1].set(stay)
    out = jnp.where(jnp.eye(k, dtype=bool), log_trans, -jnp.inf)  # stay in (k, d - 1)
    big = big.at[:, d - 1, :, d - 1].set(out)
    big = big.at[:, d - 1, :, 0].set(jnp.where(jnp.eye(k, dtype=bool), -jnp.inf, log_trans))
    init = jnp.full((k, d), -jnp.inf, log_b.dtype).at[:, 0].set(log_pi0)
    return init.reshape(-1), big.reshape(k * d, k * d), jnp.repeat(log_b, d, axis=1)


def viterbi(log_pi0, trans, log_b, mask=None, *, min_duration: int = 1):
    """Most likely state path ``(T,)`` (steps after the end repeat the last real state).

    ``min_duration`` > 1 decodes under the constraint that every segment lasts at least that many steps
    (the last one may be cut by the end of the data), exactly, on the chain-expanded state space."""
    if not isinstance(min_duration, (int, np.integer)) or min_duration < 1:
        raise ValueError(f"min_duration must be a positive integer number of steps, got {min_duration!r}.")
    return _viterbi(log_pi0, trans, log_b, mask, int(min_duration))


@functools.partial(jax.jit, static_argnums=(4,))
def _viterbi(log_pi0, trans, log_b, mask, d: int):
    """:func:`viterbi` after its checks, one program per shapes and ``d``."""
    if mask is None:
        mask = jnp.ones(log_b.shape[0], bool)
    if d > 1:
        log_pi0, log_trans, log_b = _expand_min_duration(log_pi0, trans, log_b, d)
    else:
        log_trans = jnp.log(trans)
    d0 = log_pi0 + log_b[0]

    def fwd(prev, inp):
        lb, m = inp
        cand = prev[:, None] + log_trans
        best = jnp.argmax(cand, axis=0)
        cur = jnp.where(m, jnp.max(cand, axis=0) + lb, prev)
        return cur, jnp.where(m, best, jnp.arange(prev.shape[0]))

    last, back = jax.lax.scan(fwd, d0, (log_b[1:], mask[1:]))
    z_last = jnp.argmax(last)

    def bwd(z_next, bp):
        z = bp[z_next]
        return z, z

    _, zs = jax.lax.scan(bwd, z_last, back, reverse=True)
    path = jnp.concatenate([zs, z_last[None]])
    return (path // d if d > 1 else path).astype(jnp.int32)
