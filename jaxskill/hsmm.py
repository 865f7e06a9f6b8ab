"""Hidden semi-Markov models with Gaussian durations, and HSMM-GMR (the multimodal HSMM paper eq. 1-13).

Model (eq. 1): initial probabilities ``pi``, transitions ``a_ij`` between different states (no
self-loops), Gaussian durations ``N(d; mu_D, sigma_D)`` on ``d = 1..t_max`` samples (eq. 2, normalized
over that support) with ``t_max = gamma T_max / K`` and ``gamma = 2`` (eq. 3), Gaussian emissions (eq. 4).

:func:`forward` computes, in log space, the forward variable ``alpha_{i,t} = P(x_1..t, a segment of state
i ends at t)``::

    alpha_{i,t} = pi_i p_i(t) prod_{s<=t} N_i(x_s)
                  + sum_{d=1}^{min(t_max, t-1)} sum_j alpha_{j,t-d} a_{j,i} p_i(d) prod_{s=t-d+1}^t N_i(x_s)

The multimodal HSMM paper eq. 12-13 write the second line and start the recursion with ``alpha_{i,1} = pi_i N_i(x_1)``;
the first line is the exact initial-segment term (it reduces to eq. 13 at t = 1 up to ``p_i(1)``), and
the brute-force test checks this definition. ``h_{i,t}`` (eq. 11) normalizes ``alpha`` over states.

:func:`fit_hsmm` runs Baum-Welch (EM in log space, monotone log likelihood) for the emissions and the
transition structure over several demonstrations with masks, then reads the durations off the state
occupancy (run lengths of the most likely state), and removes the self-loops, as is usual for HSMMs
learned from few demonstrations. :func:`hsmm_gmr` gives eq. 8-10; :func:`fit_modalities` trains the
separate models ``P(x, xd)``, ``P(x, k)``, ``P(x, F)`` of the multimodal HSMM paper in one call.

Written here: dynamax (the maintained JAX library for state-space models) has hidden Markov models but
no explicit-duration semi-Markov model, and the HSMM-GMR of the paper is not in any maintained
package; the forward variable is checked against a brute-force sum over segmentations in the tests.
"""

from __future__ import annotations

import functools
import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ._checks import as_float_array, check_finite, is_concrete
from .gmm import _index_tuple, conditional_mixture, log_gaussian

__all__ = ["HSMM", "forward", "duration_logpmf", "fit_hsmm", "hsmm_gmr", "fit_modalities",
           "reproduce_modalities", "HSMMFitInfo"]


class HSMM(eqx.Module):
    """HSMM parameters: ``init`` ``(K,)``, ``trans`` ``(K, K)`` (row i -> column j, zero diagonal),
    ``dur_mean``, ``dur_std`` ``(K,)`` in samples, ``means`` ``(K, D)``, ``covariances`` ``(K, D, D)``,
    ``t_max`` the largest duration in samples (static)."""

    init: Float[Array, " K"]
    trans: Float[Array, "K K"]
    dur_mean: Float[Array, " K"]
    dur_std: Float[Array, " K"]
    means: Float[Array, "K D"]
    covariances: Float[Array, "K D D"]
    t_max: int = eqx.field(static=True)

    @property
    def n_states(self) -> int:
        return self.init.shape[0]


@jax.jit
def duration_logpmf(hsmm: HSMM):
    """``(t_max, K)`` log of the Gaussian duration densities on ``d = 1..t_max``, normalized per state."""
    d = jnp.arange(1, hsmm.t_max + 1, dtype=hsmm.means.dtype)[:, None]
    logp = -0.5 * ((d - hsmm.dur_mean) / hsmm.dur_std) ** 2
    return logp - jax.nn.logsumexp(logp, axis=0, keepdims=True)


def _component_loglik(means, covariances, x):
    """``(T, K)`` Gaussian log likelihood of every sample ``x`` ``(T, D)`` under every state."""
    return jax.vmap(lambda m, c: log_gaussian(x, m, c), out_axes=1)(means, covariances)


def _emission_loglik(hsmm: HSMM, x, in_idx: tuple):
    idx = np.asarray(in_idx, dtype=int)
    return _component_loglik(hsmm.means[:, idx], hsmm.covariances[:, idx][:, :, idx], x)


def _forward_from_loglik(hsmm: HSMM, log_b):
    """Log forward variable ``(T, K)`` from per-sample emission log likelihoods ``(T, K)``."""
    n, k = log_b.shape
    tm = hsmm.t_max
    log_pd = duration_logpmf(hsmm)  # (tm, K)
    log_a = jnp.log(jnp.where(jnp.eye(k, dtype=bool), 0.0, hsmm.trans))
    csum = jnp.concatenate([jnp.zeros((1, k), log_b.dtype), jnp.cumsum(log_b, axis=0)])  # C(t), t = 0..T
    neg = jnp.full((k,), -jnp.inf, log_b.dtype)
    # inflow[m] = log of the probability mass entering each state at time (t - m), for m = 1..tm;
    # entering at time 1 (segment starting at the first sample) is the initial distribution.
    inflow0 = jnp.concatenate([jnp.log(hsmm.init)[None], jnp.tile(neg, (tm - 1, 1))], axis=0)
    d = jnp.arange(1, tm + 1)

    def step(inflow, t):  # t = 1..T
        start = t - d  # C index of the sample before each candidate segment
        valid = start >= 0
        seg = csum[t][None, :] - csum[jnp.clip(start, 0, n)]
        terms = jnp.where(valid[:, None], inflow + log_pd + seg, -jnp.inf)
        alpha = jax.nn.logsumexp(terms, axis=0)
        new_in = jax.nn.logsumexp(alpha[:, None] + log_a, axis=0)
        return jnp.concatenate([new_in[None], inflow[:-1]], axis=0), alpha

    _, alpha = jax.lax.scan(step, inflow0, jnp.arange(1, n + 1))
    return alpha


def forward(hsmm: HSMM, x=None, in_idx=None, *, n_steps: int | None = None):
    """Forward variable (log) and the state weights ``h`` (eq. 11-13).

    Args:
        hsmm: the model.
        x: observations ``(T, d)`` of the dimensions ``in_idx`` (default all); ``None`` for the
            duration-only variant (time-based reproduction), which then needs ``n_steps``.
        in_idx: which model dimensions ``x`` holds.
        n_steps: length of the duration-only forward pass.

    Returns:
        ``(log_alpha, h)``, each ``(T, K)``.
    """
    # checks on the host, then one compiled program per shapes (_forward_kernel)
    if x is None:
        if n_steps is None:
            raise ValueError("the duration-only forward pass needs n_steps.")
        return _forward_kernel(hsmm, None, (), int(n_steps), False)
    idx = tuple(range(hsmm.means.shape[-1])) if in_idx is None else _index_tuple(in_idx)
    x, check = _checked_obs("x", x, len(idx))
    return _forward_kernel(hsmm, x, idx, None, check)


def _checked_obs(name: str, x, width: int):
    """``x`` ``(T, width)`` as a float array, its values checked on the host where concrete; returns it and
    whether the kernel must check them (traced)."""
    x = as_float_array(name, x, min_ndim=2)
    if x.ndim != 2 or x.shape[1] != width:
        raise ValueError(f"{name} must have shape (T, {width}), got {x.shape}.")
    concrete = is_concrete(x)
    if concrete:
        check_finite(name, x)
    return x, not concrete


def _alpha_h(hsmm: HSMM, x, in_idx: tuple, n_steps: int | None, check: bool):
    """``(log_alpha, h)`` (traced code of :func:`forward` and :func:`hsmm_gmr`)."""
    if x is None:
        log_b = jnp.zeros((n_steps, hsmm.n_states), hsmm.means.dtype)
    else:
        if check:
            x = check_finite("x", x)
        log_b = _emission_loglik(hsmm, x, in_idx)
    log_alpha = _forward_from_loglik(hsmm, log_b)
    h = jnp.exp(log_alpha - jax.nn.logsumexp(log_alpha, axis=1, keepdims=True))
    return log_alpha, h


_forward_kernel = jax.jit(_alpha_h, static_argnums=(2, 3, 4))


def hsmm_gmr(hsmm: HSMM, x_ref, in_idx, out_idx):
    """Expected outputs along a reference input trajectory (eq. 8-10), with ``h`` from :func:`forward`.

    Args:
        hsmm: model over the input and output dimensions.
        x_ref: ``(T, d_in)`` reference inputs (e.g. the position).
        in_idx, out_idx: input and output dimension indices.

    Returns:
        ``(mean, cov, h)``: ``(T, d_out)``, ``(T, d_out, d_out)`` (law of total covariance) and ``(T, K)``.
    """
    in_idx, out_idx = _index_tuple(in_idx), _index_tuple(out_idx)
    x, check = _checked_obs("x", x_ref, len(in_idx))
    return _hsmm_gmr_kernel(hsmm, x, in_idx, out_idx, check)


@functools.partial(jax.jit, static_argnums=(2, 3, 4))
def _hsmm_gmr_kernel(hsmm: HSMM, x, in_idx: tuple, out_idx: tuple, check: bool):
    _, h = _alpha_h(hsmm, x, in_idx, None, check)
    mean, cov = conditional_mixture(hsmm.means, hsmm.covariances, h, x, in_idx, out_idx)
    return mean, cov, h


# --------------------------------------------------------------------------- learning


class HSMMFitInfo(eqx.Module):
    """``log_likelihood`` ``(n_iter,)``: the Baum-Welch objective per sample at each iteration (the log
    likelihood plus the covariance prior's log density, which EM never decreases)."""

    log_likelihood: Float[Array, " n_iter"]


def _hmm_posteriors(log_pi, log_a, log_b, mask):
    """Forward-backward in log space for one sequence; masked steps are pass-through."""
    n, k = log_b.shape
    log_b = jnp.where(mask[:, None], log_b, 0.0)
    ident = jnp.where(jnp.eye(k, dtype=bool), 0.0, -jnp.inf)

    def fwd(prev, inp):
        lb, m = inp
        la = jnp.where(m, log_a, ident)
        cur = jax.nn.logsumexp(prev[:, None] + la, axis=0) + lb
        return cur, cur

    a0 = log_pi + log_b[0]
    _, alphas = jax.lax.scan(fwd, a0, (log_b[1:], mask[1:]))
    alphas = jnp.concatenate([a0[None], alphas])

    def bwd(nxt, inp):
        lb_next, m_next = inp
        la = jnp.where(m_next, log_a, ident)
        cur = jax.nn.logsumexp(la + (lb_next + nxt)[None, :], axis=1)
        return cur, cur

    bn = jnp.zeros(k, log_b.dtype)
    _, betas = jax.lax.scan(bwd, bn, (log_b[1:], mask[1:]), reverse=True)
    betas = jnp.concatenate([betas, bn[None]])
    loglik = jax.nn.logsumexp(alphas[-1])
    gamma = jnp.exp(alphas + betas - loglik)
    xi = jnp.exp(alphas[:-1, :, None] + log_a[None] + (log_b[1:] + betas[1:])[:, None, :] - loglik)
    xi = xi * (mask[1:])[:, None, None]
    return gamma * mask[:, None], xi, loglik


def fit_hsmm(key, demos, n_states: int, *, mask=None, n_iter: int = 50, reg: float = 1e-4,
             gamma: float = 2.0, min_std: float = 1.0) -> tuple[HSMM, HSMMFitInfo]:
    """Learn an HSMM from demonstrations ``(M, T, D)`` (pad unequal lengths and pass ``mask`` ``(M, T)``).

    Initialization: ``K`` equal time segments of every demonstration (left-to-right structure).
    Baum-Welch iterations then re-estimate ``pi``, the transitions and the Gaussian emissions (a prior
    on the covariances adds about ``reg`` times each dimension's overall variance to their diagonals,
    see the code for its exact MAP form); durations are the mean and standard deviation (at least
    ``min_std`` samples) of the run lengths of the most likely state; ``t_max = ceil(gamma T_max / K)``.
    ``key`` is accepted for a uniform API (the initialization is deterministic).

    The mask must be concrete (``t_max``, a shape, comes from the longest demonstration); the demonstrations
    may be traced.
    """
    del key
    demos = as_float_array("demos", demos, min_ndim=3)
    if demos.ndim != 3:
        raise ValueError(f"demos must have shape (M, T, D), got {demos.shape}.")
    m_demos, n, _ = demos.shape
    if not isinstance(n_states, (int, np.integer)) or n_states < 2:
        raise ValueError(f"n_states must be an integer >= 2, got {n_states!r}.")
    # on the host: the lengths fix t_max (a shape) and are checked; the EM is one compiled program
    mask_np = np.ones((m_demos, n), bool) if mask is None else np.asarray(mask, bool)
    if mask_np.shape != (m_demos, n):
        raise ValueError(f"mask must have shape ({m_demos}, {n}), got {mask_np.shape}.")
    lengths = np.sum(mask_np, axis=1)
    if np.min(lengths) < n_states:
        raise ValueError(f"every demonstration needs at least n_states = {n_states} samples; the shortest "
                         f"has {int(np.min(lengths))}.")
    concrete = is_concrete(demos)
    if concrete:
        check_finite("demos", demos, jnp.asarray(np.broadcast_to(mask_np[..., None], demos.shape)))
    t_max = int(math.ceil(gamma * int(np.max(lengths)) / n_states))
    pi, off, runs_mean, runs_std, means, cov, history = _fit_hsmm_kernel(
        demos, mask_np, int(n_states), int(n_iter), float(reg), float(min_std), not concrete)
    return HSMM(pi, off, runs_mean, runs_std, means, cov, t_max), HSMMFitInfo(history)


@functools.partial(jax.jit, static_argnums=(2, 3, 4, 5, 6))
def _fit_hsmm_kernel(demos, mask, n_states: int, n_iter: int, reg: float, min_std: float, check: bool):
    """:func:`fit_hsmm`'s Baum-Welch and run-length durations; ``check``: the demonstrations are traced."""
    if check:
        demos = check_finite("demos", demos, mask[..., None] & jnp.ones(demos.shape, bool))
    dim = demos.shape[-1]
    lengths = jnp.sum(mask, axis=1)
    x = jnp.where(mask[..., None], demos, 0.0)
    dtype = x.dtype
    # regularization relative to each dimension's variance, so channels in m, N/m and N are treated alike
    n_valid = jnp.sum(mask)
    mean_all = jnp.sum(x, axis=(0, 1)) / n_valid
    var_all = jnp.sum(jnp.where(mask[..., None], (x - mean_all) ** 2, 0.0), axis=(0, 1)) / n_valid
    t_idx = jnp.arange(x.shape[1])[None, :]
    seg = jnp.clip((t_idx * n_states) // lengths[:, None], 0, n_states - 1)
    resp = jax.nn.one_hot(seg, n_states, dtype=dtype) * mask[..., None]
    prior = jnp.diag(jnp.maximum(var_all, jnp.finfo(dtype).tiny))
    # A fixed-strength prior -c/2 tr(V Sigma^-1) per state (V the data variances) makes the update
    # Sigma = S_k + (c / N_k) V the exact MAP step, so the penalized likelihood never decreases;
    # c is set so that a state holding an average share of the samples gets reg * V.
    c_prior = reg * n_valid / n_states

    def m_step(resp, xi_sum, first):
        w = resp.reshape(-1, n_states)
        xf = x.reshape(-1, dim)
        nk = jnp.sum(w, axis=0) + 1e-12
        means = (w.T @ xf) / nk[:, None]
        diff = xf[None] - means[:, None]
        cov = jnp.einsum("nk,kni,knj->kij", w, diff, diff) / nk[:, None, None] + (c_prior / nk)[:, None, None] * prior
        trans = xi_sum / jnp.maximum(jnp.sum(xi_sum, axis=1, keepdims=True), 1e-12)
        pi = first / jnp.sum(first)
        return pi, trans, means, 0.5 * (cov + jnp.swapaxes(cov, 1, 2))

    # left-to-right start: stay or move on with the occupancy of the initial segmentation
    stay = 1.0 - n_states / jnp.mean(lengths.astype(dtype))
    a0 = jnp.eye(n_states, dtype=dtype) * stay + jnp.eye(n_states, k=1, dtype=dtype) * (1 - stay)
    a0 = a0.at[-1, -1].set(1.0)
    params = m_step(resp, a0, resp[:, 0].sum(0) + 1e-3)

    def e_step(params):
        pi, trans, means, cov = params
        log_b = jax.vmap(lambda d: _component_loglik(means, cov, d))(x)
        g, xi, ll = jax.vmap(lambda lb, mk: _hmm_posteriors(jnp.log(pi + 1e-300), jnp.log(trans + 1e-300),
                                                            lb, mk))(log_b, mask)
        penalty = -0.5 * c_prior * jnp.sum(jnp.trace(jnp.linalg.solve(cov, jnp.broadcast_to(prior, cov.shape)),
                                                      axis1=1, axis2=2))
        return g, xi.sum(axis=(0, 1)), (ll.sum() + penalty) / jnp.sum(lengths)

    def em(params, _):
        g, xi_sum, ll = e_step(params)
        return m_step(g, xi_sum + 1e-12, g[:, 0].sum(0) + 1e-12), ll

    params, history = jax.lax.scan(em, params, None, length=n_iter)
    g, _, _ = e_step(params)
    pi, trans, means, cov = params
    # durations from the occupancy: run lengths of the most likely state
    state = jnp.argmax(g, axis=-1)
    runs_mean, runs_std = _run_length_stats(state, mask, n_states, dtype)
    off = trans * (1 - jnp.eye(n_states, dtype=dtype))
    row = jnp.sum(off, axis=1, keepdims=True)
    # a state never left (the last one) gets uniform exits, which a reproduction never uses
    off = jnp.where(row > 1e-12, off / jnp.maximum(row, 1e-12), (1 - jnp.eye(n_states, dtype=dtype))
                    / (n_states - 1))
    return pi, off, runs_mean, jnp.maximum(runs_std, min_std), means, cov, history


def _run_length_stats(state, mask, k, dtype):
    """Mean and std of the run lengths of each state over ``(M, T)`` label sequences (masked)."""
    def per_demo(s, m):
        n = s.shape[0]
        change = jnp.concatenate([jnp.ones(1, bool), s[1:] != s[:-1]]) & m
        run_id = jnp.cumsum(change) - 1
        lengths = jax.ops.segment_sum(m.astype(dtype), run_id, num_segments=n)
        run_state = jax.ops.segment_max(jnp.where(m, s, -1), run_id, num_segments=n)
        return lengths, run_state

    lengths, run_state = jax.vmap(per_demo)(state, mask)
    lengths, run_state = lengths.reshape(-1), run_state.reshape(-1)
    onehot = jax.nn.one_hot(run_state, k, dtype=dtype) * (lengths > 0)[:, None]
    count = jnp.maximum(onehot.sum(0), 1.0)
    mean = (onehot * lengths[:, None]).sum(0) / count
    var = (onehot * (lengths[:, None] - mean) ** 2).sum(0) / count
    return mean, jnp.sqrt(var)


def fit_modalities(key, x, modalities: dict, n_states: int, **kwargs) -> dict:
    """The multimodal HSMM paper's separate models: one HSMM on ``[x, m]`` for each modality ``m`` (e.g. velocity,
    stiffness, force). ``x`` is ``(M, T, dx)``, each modality ``(M, T, dm)``; returns name -> HSMM."""
    x = as_float_array("x", x, min_ndim=3)
    out = {}
    for i, (name, m) in enumerate(modalities.items()):
        m = as_float_array(name, m, min_ndim=3)
        if m.shape[:2] != x.shape[:2]:
            raise ValueError(f"modality {name!r} must have shape {x.shape[:2]} + (d,), got {m.shape}.")
        # concrete data are joined in numpy: eagerly, jnp.concatenate compiles a program per shape
        both = (np.concatenate([np.asarray(x), np.asarray(m)], axis=-1) if is_concrete(x) and is_concrete(m)
                else jnp.concatenate([x, m], axis=-1))
        out[name], _ = fit_hsmm(jax.random.fold_in(key, i), both, n_states, **kwargs)
    return out


def reproduce_modalities(models: dict, x_ref) -> dict:
    """Expected value of every modality along ``x_ref`` ``(T, dx)`` (eq. 8-10): name -> ``(T, dm)``."""
    x_ref = as_float_array("x_ref", x_ref, min_ndim=2)
    dx = x_ref.shape[1]
    out = {}
    for name, model in models.items():
        d = model.means.shape[-1]
        mean, _, _ = hsmm_gmr(model, x_ref, range(dx), range(dx, d))
        out[name] = mean
    return out
