"""The BP-AR-HMM sampler and :func:`segment`, its entry point.

Inference is MCMC, one sweep a pure function (:func:`_sweep_body`, the moves of
:mod:`jaxskill.segment.moves`), sweeps by ``lax.scan`` in chunks (a progress bar updates between them),
chains by ``vmap`` (independent, or a parallel-tempering ladder with replica exchange). Each chain keeps the
sample with the highest collapsed score ``log p(y, z, F)`` (Fox's and the adaptive-skills paper's "log
likelihood of the feature settings"); the result is the best chain's best sample, labelled by the Viterbi
path (with a minimum segment duration) under the posterior-mean parameters given its states. Gradients are
not meaningful here (the output is a Monte Carlo sample of discrete structure); nothing in this module is
meant to be differentiated.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from .config import SegmentConfig
from .hmm import viterbi
from .mniw import MNIW, _mniw_draw, mniw_posterior, mniw_prior
from .model import (
    _Data,
    _emissions,
    _posteriors,
    _prepare_in_difference_basis,
    _score,
    _SweepConfig,
    _transition_counts,
)
from .moves import _birth_move, _flip_move, _sample_eta, _sample_states, _shared_move, _split_merge, _State, _windows
from .preprocessing import Preprocessed, preprocess
from .result import SegmentResult, _result
from .stream import _budget, _gamma, _Stream, _vmap_rand


def _sweep_body(rs, cfg: _SweepConfig, prior: MNIW, data: _Data, state: _State, beta, energy: bool = False):
    """One sweep of one chain at inverse temperature ``beta`` (moves 1-6 of :mod:`jaxskill.segment.moves`);
    ``energy``: also return the new state's complete-data log likelihood (for replica exchange)."""
    nf = cfg.n_features
    log_b = beta * _emissions(state.a, state.sigma, data)
    f, acc1, n1 = _flip_move(rs, cfg, state, log_b, data)
    # the moves return the emission columns of the dynamics they changed where those are used
    f, a, s, log_b, acc2, n2 = _birth_move(rs, cfg, prior, state._replace(f=f), log_b, data, beta)
    f, a, s, log_b, acc3, n3 = _shared_move(rs, cfg, prior, state._replace(f=f, a=a, sigma=s), log_b, data, beta)
    z, ll = _sample_states(rs, state.eta, f, log_b, data.valid)
    z, f, acc4, n4 = _split_merge(rs, cfg, prior, z, f, data, beta)
    counts = jax.vmap(_transition_counts, (0, 0, None))(z, data.valid, nf)
    eta = _vmap_rand(rs, lambda r, fi, c: _sample_eta(r, cfg, fi, c), f, counts)
    a, s = _vmap_rand(rs, _mniw_draw, _posteriors(prior, data, z, nf, beta))
    post1 = _posteriors(prior, data, z, nf)
    score = _score(cfg, prior, post1, f, z, data.valid)
    e = jnp.zeros((), a.dtype)
    if energy:
        lb1 = jnp.take_along_axis(_emissions(a, s, data), z[..., None], -1)[..., 0]
        e = jnp.sum(jnp.where(data.valid, lb1, 0.0))
    better = score > state.best_score
    state = _State(f, z, a, s, eta, jnp.where(better, score, state.best_score), jnp.where(better, f, state.best_f),
                   jnp.where(better, z, state.best_z),
                   state.accepted + jnp.stack([acc1, acc2, acc3, acc4]).astype(a.dtype),
                   state.proposed + jnp.stack([n1, n2, n3, n4]).astype(a.dtype))
    return state, (jnp.sum(ll) / beta, score, e)


def _init_body(rs, cfg: _SweepConfig, prior: MNIW, data: _Data) -> _State:
    """Features ``0 .. init_features - 1`` on in every demonstration, their dynamics drawn from the MNIW
    posterior of random windows of random demonstrations, the others from the prior; then one FFBS."""
    n = data.y.shape[0]
    nf = cfg.n_features
    demo = jnp.minimum(jnp.floor(rs.uniform((nf,)) * n), n - 1).astype(jnp.int32)
    win = _windows(rs, data.lengths[demo], data.valid[demo], cfg.window, nf)
    q = jax.vmap(lambda i, w: mniw_posterior(prior, data.x[i], data.y[i], w))(demo, win)
    a_q, s_q = _vmap_rand(rs, _mniw_draw, q)
    a_p, s_p = _vmap_rand(rs, lambda r, _: _mniw_draw(r, prior), jnp.arange(nf))
    on = jnp.arange(nf) < cfg.init_features
    a = jnp.where(on[:, None, None], a_q, a_p)
    s = jnp.where(on[:, None, None], s_q, s_p)
    f = jnp.broadcast_to(on, (n, nf))
    eta = _gamma(rs, jnp.broadcast_to(cfg.gamma + cfg.kappa * jnp.eye(nf, dtype=a.dtype), (n, nf, nf)))
    z, _ = _sample_states(rs, eta, f, _emissions(a, s, data), data.valid)
    zero = jnp.zeros(4, a.dtype)
    return _State(f, z, a, s, eta, jnp.asarray(-jnp.inf, a.dtype), f, z, zero, zero)


@jax.jit(static_argnums=0)
def _init_chains(cfg, prior, data, keys):
    dt = data.x.dtype
    n_u, n_n = _budget(lambda rs, p, d: _init_body(rs, cfg, p, d), prior, data, dtype=dt)
    return jax.vmap(lambda k: _init_body(_Stream.from_key(k, n_u, n_n, dt), cfg, prior, data))(keys)


@jax.jit(static_argnums=(0, 1))
def _run_chunk(cfg, exchange, prior, data, states, keys, betas, parity):
    """``keys`` ``(S, 2)``: ``S`` sweeps of the ``C`` chains at inverse temperatures ``betas`` ``(C,)``,
    each sweep followed by replica-exchange proposals between neighbouring temperatures (pairs
    ``(c, c + 1)`` with ``c`` of the sweep's parity, accepted with probability
    ``min(1, exp((beta_c - beta_c+1) (E_c+1 - E_c)))``, ``E`` the complete-data log likelihood)."""
    c_n = betas.shape[0]
    one = jax.tree.map(lambda x: x[0], states)
    dt = data.x.dtype
    body = lambda rs, st, b: _sweep_body(rs, cfg, prior, data, st, b, exchange)
    n_u, n_n = _budget(body, one, betas[0], dtype=dt)

    def sweep(st, k, b):
        return body(_Stream.from_key(k, n_u, n_n, dt), st, b)

    def step(carry, k):
        sts, t = carry
        ks = jax.random.split(k, c_n + 1)
        sts, (ll, sc, e) = jax.vmap(sweep)(sts, ks[:c_n], betas)
        c = jnp.arange(c_n)
        lead = (c % 2 == t % 2) & (c + 1 < c_n)  # c pairs with c + 1
        e_next = jnp.roll(e, -1)
        b_next = jnp.roll(betas, -1)
        log_a = (betas - b_next) * (e_next - e)
        swap = exchange & lead & (jnp.log(jax.random.uniform(ks[c_n], (c_n,), dt)) < log_a)
        partner_swap = jnp.roll(swap, 1)  # c - 1 swapped with c
        perm = jnp.where(swap, c + 1, jnp.where(partner_swap, c - 1, c))
        sts = jax.tree.map(lambda x: x[perm], sts)
        return (sts, t + 1), (ll, sc, swap)

    (states, _), (ll, sc, swaps) = jax.lax.scan(step, (states, parity), keys)
    return states, (ll.T, sc.T, swaps.T)


@jax.jit(static_argnums=(0, 1))
def _finish(cfg, d_min, prior, data, f, z):
    """Viterbi labels under the posterior-mean dynamics and transitions given the states ``z``."""
    nf = cfg.n_features
    post = _posteriors(prior, data, z, nf)
    d = prior.M.shape[0]
    a = post.M
    sigma = post.S / (post.nu - d - 1.0)[:, None, None]
    counts = jax.vmap(_transition_counts, (0, 0, None))(z, data.valid, nf)
    w = (cfg.gamma + cfg.kappa * jnp.eye(nf, dtype=a.dtype) + counts) * f[:, None, :]
    trans = w / jnp.sum(w, -1, keepdims=True)
    log_b = _emissions(a, sigma, data)

    def vit(fi, tr, lb, v):
        return viterbi(jnp.where(fi, -jnp.log(jnp.sum(fi)), -jnp.inf), tr, lb, v, min_duration=d_min)

    return jax.vmap(vit)(f, trans, log_b, data.valid), a, sigma, trans


def _largest_divisor(n, cap):
    return max(d for d in range(1, min(n, cap) + 1) if n % d == 0)


def _problem(demos, fs, lengths, config: SegmentConfig):
    """``(pre, prior, data, basis)``: the preprocessed demonstrations, and the MNIW prior and the
    sampler's arrays in the difference basis ``basis`` (float32 accuracy at VAR(2+), see
    :func:`jaxskill.segment.mniw._difference_basis`)."""
    r = config.ar_order
    pre = preprocess(demos, fs, lengths=lengths, target_fs=config.target_fs, smooth=config.smooth, ar_order=r)
    d = pre.data.shape[-1]
    if config.nu0 is not None and not config.nu0 > d - 1:
        raise ValueError(f"nu0 must exceed D - 1 = {d - 1}, got {config.nu0!r}.")
    prior = mniw_prior(pre.data, pre.mask, ar_order=r, bias=config.bias, k0=config.k0, s0=config.s0, nu0=config.nu0,
                       random_walk=config.random_walk, scaled=True)
    prior, data, basis = _prepare_in_difference_basis(pre, prior, r, config.bias)
    return pre, prior, data, basis


def _sweep_config(config: SegmentConfig, pre: Preprocessed) -> _SweepConfig:
    """The sweep's static settings: ``config``'s, the birth window in model samples, and room for the
    split-merge move's runs."""
    n, t, _ = pre.data.shape
    window = max(2, int(round(config.birth_window * pre.fs)))
    return _SweepConfig(config.n_features, config.alpha, config.gamma, config.kappa, window, config.init_features,
                        int(min(n * t, max(64, 16 * n))), config.bias)


def _chain_batch(config: SegmentConfig) -> int:
    """``config.chain_batch``, or its default: all chains, except 5 at a time for VAR(2+) on the CPU (the
    XLA:CPU wedge, see :class:`SegmentConfig`)."""
    if config.chain_batch is not None:
        return config.chain_batch
    wedges = config.ar_order >= 2 and config.tempering is None and jax.default_backend() == "cpu"
    return min(config.n_chains, 5) if wedges else config.n_chains


def _run_chains(key, cfg: _SweepConfig, config: SegmentConfig, prior: MNIW, data: _Data, progress: bool):
    """Initialize and run all chains, ``chain_batch`` at a time in chunks of sweeps: ``(states, ll, score)``,
    the final chain states (with each chain's best sample) and the ``(C, S)`` traces."""
    n_chains, n_sweeps, tempering = config.n_chains, config.n_sweeps, config.tempering
    chain_batch = _chain_batch(config)
    k_init, k_run = jax.random.split(key)
    states = _init_chains(cfg, prior, data, jax.random.split(k_init, n_chains))
    step = _largest_divisor(n_sweeps, config.chunk)
    if tempering is None or n_chains == 1:
        betas = np.ones(n_chains)
    else:
        betas = tempering ** (np.arange(n_chains) / (n_chains - 1))
    betas = jnp.asarray(betas, jnp.result_type(float))
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=n_sweeps * n_chains, desc="BP-AR-HMM sweeps x chains")
    groups, lls, scores = [], [], []
    for g0 in range(0, n_chains, chain_batch):
        sl_c = slice(g0, min(g0 + chain_batch, n_chains))
        group = jax.tree.map(lambda x, sl_c=sl_c: x[sl_c], states)
        # the first group keeps k_run, so results with one group do not depend on chain_batch
        keys = jax.random.split(k_run if g0 == 0 else jax.random.fold_in(k_run, g0), n_sweeps)
        g_ll, g_sc = [], []
        for c in range(n_sweeps // step):
            sl = slice(c * step, (c + 1) * step)
            group, (ll, sc, _) = _run_chunk(cfg, tempering is not None, prior, data, group, keys[sl],
                                            betas[sl_c], jnp.asarray(c * step))
            g_ll.append(ll)
            g_sc.append(sc)
            if bar is not None:
                jax.block_until_ready(sc)  # the bar shows finished work, not dispatched work
                bar.update(step * (sl_c.stop - sl_c.start))
        groups.append(group)
        lls.append(jnp.concatenate(g_ll, axis=1))
        scores.append(jnp.concatenate(g_sc, axis=1))
    if bar is not None:
        bar.close()
    states = jax.tree.map(lambda *xs: jnp.concatenate(xs), *groups)
    return states, jnp.concatenate(lls, axis=0), jnp.concatenate(scores, axis=0)


def segment(key, demos, config: SegmentConfig = SegmentConfig(), *, fs: float, lengths=None,
            progress: bool = False) -> SegmentResult:
    """Segment demonstrations with the BP-AR-HMM (the adaptive-skills paper eq. 1-7) by MCMC over
    ``config.n_chains`` chains.

    The sampler is jitted (chunks of ``lax.scan`` sweeps, chains by ``vmap``); a second call with the same
    shapes and an equal ``config`` reuses the compiled code. There is no gradient: the result is a Monte
    Carlo sample of discrete structure.

    Args:
        key: PRNG key.
        demos: list of ``(T_i, D)`` arrays (different lengths allowed), or a padded ``(N, T, D)`` array with
            ``lengths``; the same channels in every demonstration (e.g. 7 joint angles and a stiffness).
        config: the model, preprocessing and sampler options (:class:`SegmentConfig`; vary one with
            ``dataclasses.replace``).
        fs: input sample rate, Hz.
        lengths: ``(N,)`` real samples per row of a padded array (what follows is ignored).
        progress: show a tqdm progress bar.

    Returns:
        :class:`SegmentResult` of the chain whose best sample has the highest collapsed score
        ``log p(y, z, F)`` (Fox's and the adaptive-skills paper's choice of the run with the highest log
        likelihood).
    """
    if not isinstance(config, SegmentConfig):
        raise TypeError(f"config must be a SegmentConfig, got {type(config).__name__}; pass the options as "
                        "SegmentConfig(n_chains=..., ...).")
    pre, prior, data, basis = _problem(demos, fs, lengths, config)
    cfg = _sweep_config(config, pre)
    states, ll, sc = _run_chains(key, cfg, config, prior, data, progress)
    best = int(jnp.argmax(states.best_score))
    d_min = max(1, int(round(config.min_duration * pre.fs)))
    out = _finish(cfg, d_min, prior, data, states.best_f[best], states.best_z[best])
    zv, a, sigma, trans = (np.asarray(o) for o in out)
    a = a @ basis.astype(a.dtype)  # back to the lags: A = A' T
    acc = states.accepted / jnp.maximum(states.proposed, 1.0)
    return _result(pre, config.ar_order, zv, states.best_f[best], a, sigma, trans, ll, sc, best, acc)
