"""The sampler's MCMC moves on one chain; each is a Metropolis-Hastings or Gibbs step that leaves the
(tempered) posterior invariant. A sweep (:func:`jaxskill.segment.sampler._sweep_body`) runs them in order:

1. feature flips (:func:`_flip_move`): for every demonstration, the marginal likelihood
   ``p(y_i | f_i, theta, eta_i)`` (states summed out by the forward algorithm) of every one-feature flip of
   ``f_i`` is computed in one batched pass; a flip is proposed with probability ``~ sqrt`` of its
   likelihood ratio (a locally balanced proposal, mixed with 10 % uniform) and accepted by
   Metropolis-Hastings with the IBP prior ratio and the reverse proposal probability (a second batched
   pass). The proposals depend only on the demonstration's own data, so they are drawn for all
   demonstrations at once and accepted in turn with the prior given the other demonstrations' current
   features;
2. births and deaths in one demonstration (:func:`_birth_move`): a feature no other demonstration has is
   switched on, its dynamics drawn from the MNIW posterior of a random window of the data (a data-driven
   proposal; the reverse move draws the freed dynamics from the prior), or a feature only it has is
   switched off;
3. shared births and deaths (:func:`_shared_move`): the same over all demonstrations that have another
   feature (or all), so that a behaviour seen in many demonstrations pays a new feature's prior cost once;
4. states (:func:`_sample_states`): forward filtering in log space and backward sampling
   (:func:`jaxskill.segment.hmm.ffbs`);
5. split-merge over runs of the states (:func:`_split_merge`) on the collapsed posterior ``p(z, F | y)``
   (dynamics, transitions and ``omega`` integrated out), with sequential allocation by the MNIW predictive
   (after Dahl, and Hughes, Fox and Sudderth 2012): what merges duplicated features and splits merged
   behaviours;
6. transitions ``eta | z, f`` (:func:`_sample_eta`: Dirichlet over the active features times a Gamma
   total) and dynamics ``A_k, Sigma_k | z, y`` from the MNIW posterior (sufficient statistics are one-hot
   weighted sums, so all features update at once; unused features are drawn from the prior).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax.scipy.special import betaln

from .hmm import _backward_sample, forward_filter
from .mniw import _grouped_stats, _mniw_draw, _stats_posterior, mniw_log_marginal, mniw_logpdf, mniw_posterior
from .model import _collapsed_score, _hmm_params, _ibp_log_odds, _marginal, _neighbours, _transition_counts, _var_loglik
from .stream import _gamma, _vmap_rand


class _State(NamedTuple):
    f: jax.Array  # (N, L) bool
    z: jax.Array  # (N, T) int32
    a: jax.Array  # (L, D, m)
    sigma: jax.Array  # (L, D, D)
    eta: jax.Array  # (N, L, L)
    best_score: jax.Array
    best_f: jax.Array
    best_z: jax.Array
    accepted: jax.Array  # (4,) flips, births/deaths, shared births/deaths, split-merges
    proposed: jax.Array  # (4,)


def _log_proposal(ll_nb, ll_cur, eps):
    """Log probabilities ``(L,)`` of the locally balanced flip proposal (``-inf`` for invalid flips)."""
    ok = jnp.isfinite(ll_nb)
    soft = jax.nn.softmax(jnp.where(ok, 0.5 * (ll_nb - ll_cur), -jnp.inf))
    return jnp.log((1.0 - eps) * soft + eps * ok / jnp.maximum(jnp.sum(ok), 1))


def _flip_move(rs, cfg, state, log_b, data):
    """Metropolis-Hastings flips of one feature per demonstration (locally balanced proposals)."""
    n, nf = state.f.shape
    both = lambda e, f, lb, v: jnp.concatenate([_neighbours(e, f, lb, v), _marginal(e, f, lb, v)[None]])
    ll_all = jax.vmap(both)(state.eta, state.f, log_b, data.valid)
    ll_nb, ll_cur = ll_all[:, :nf], ll_all[:, nf]
    lq = jax.vmap(_log_proposal, (0, 0, None))(ll_nb, ll_cur, cfg.eps)
    k = jnp.argmax(lq + rs.gumbel((n, nf)), axis=1).astype(jnp.int32)
    pick = lambda a: jnp.take_along_axis(a, k[:, None], 1)[:, 0]
    f_new = state.f ^ jax.nn.one_hot(k, nf, dtype=bool)
    ll_new = pick(ll_nb)
    ll_nb2 = jax.vmap(_neighbours)(state.eta, f_new, log_b, data.valid)
    lq2 = jax.vmap(_log_proposal, (0, 0, None))(ll_nb2, ll_new, cfg.eps)
    log_r = ll_new - ll_cur + pick(lq2) - pick(lq)
    log_u = jnp.log(rs.uniform((n,)))

    def accept(f, inp):
        i, ki, lr, lu = inp
        m = (jnp.sum(f[:, ki]) - f[i, ki]).astype(lr.dtype)
        on = ~f[i, ki]
        odds = _ibp_log_odds(m, n, cfg.alpha / nf)
        ok = jnp.isfinite(lr) & (lu < lr + jnp.where(on, odds, -odds))
        return f.at[i, ki].set(jnp.where(ok, on, f[i, ki])), ok

    f, ok = jax.lax.scan(accept, state.f, (jnp.arange(n), k, log_r, log_u))
    return f, jnp.sum(ok), n


def _windows(rs, lengths, valid, window, n):
    """``(n, T)`` masks of random windows of ``window`` real steps, one per row of ``lengths``/``valid``."""
    t = valid.shape[-1]
    span = jnp.maximum(lengths - window, 0)
    start = jnp.floor(rs.uniform((n,)) * (span + 1)).astype(jnp.int32)
    tt = jnp.arange(t)
    return (tt[None] >= start[:, None]) & (tt[None] < start[:, None] + window) & valid


def _birth_move(rs, cfg, prior, state, log_b, data, beta):
    """Births (a feature no other demonstration uses is switched on, its dynamics drawn from the MNIW
    posterior of a random window) and deaths (a feature only this demonstration uses is switched off,
    the freed dynamics drawn from the prior), one proposal per demonstration."""
    n, nf = state.f.shape
    k = jnp.minimum(jnp.floor(rs.uniform((n,)) * nf), nf - 1).astype(jnp.int32)
    win = _windows(rs, data.lengths, data.valid, cfg.window, n)
    q = jax.vmap(lambda x, y, w: mniw_posterior(prior, x, y, w))(data.x, data.y, win)
    a_new, s_new = _vmap_rand(rs, _mniw_draw, q)
    a_pri, s_pri = _vmap_rand(rs, lambda r, _: _mniw_draw(r, prior), jnp.arange(n))
    a_cur, s_cur = state.a[k], state.sigma[k]
    lq_new = jax.vmap(mniw_logpdf)(q, a_new, s_new)
    lq_cur = jax.vmap(mniw_logpdf)(q, a_cur, s_cur)
    lp_new = jax.vmap(mniw_logpdf, (None, 0, 0))(prior, a_new, s_new)
    lp_cur = jax.vmap(mniw_logpdf, (None, 0, 0))(prior, a_cur, s_cur)

    def lik(eta, f, lb, v, ki, an, sn, x, y):
        birth = ~f[ki]
        col = beta * _var_loglik(an[None], sn[None], x, y)[:, 0]
        lb_new = jnp.where(birth & (jnp.arange(nf) == ki)[None, :], col[:, None], lb)
        return _marginal(eta, f.at[ki].set(birth), lb_new, v), _marginal(eta, f, lb, v), col

    ll_new, ll_cur, cols = jax.vmap(lik)(state.eta, state.f, log_b, data.valid, k, a_new, s_new, data.x, data.y)
    birth = ~jnp.take_along_axis(state.f, k[:, None], 1)[:, 0]
    log_r = ll_new - ll_cur + jnp.where(birth, lp_new - lq_new, lq_cur - lp_cur)
    log_u = jnp.log(rs.uniform((n,)))
    odds = _ibp_log_odds(jnp.zeros((), log_b.dtype), n, cfg.alpha / nf)

    def accept(carry, inp):
        f, a, s = carry
        i, ki, lr, lu, bi, an, sn, ap, sp = inp
        free = (jnp.sum(f[:, ki]) - f[i, ki]) == 0
        ok = free & jnp.isfinite(lr) & (lu < lr + jnp.where(bi, odds, -odds))
        f = f.at[i, ki].set(jnp.where(ok, bi, f[i, ki]))
        a = a.at[ki].set(jnp.where(ok, jnp.where(bi, an, ap), a[ki]))
        s = s.at[ki].set(jnp.where(ok, jnp.where(bi, sn, sp), s[ki]))
        return (f, a, s), ok

    (f, a, s), ok = jax.lax.scan(accept, (state.f, state.a, state.sigma),
                                 (jnp.arange(n), k, log_r, log_u, birth, a_new, s_new, a_pri, s_pri))
    # a born feature's column is only needed where it was born (and a dead one nowhere)
    born = (ok & birth)[:, None, None] & (jnp.arange(nf) == k[:, None])[:, None, :]
    return f, a, s, jnp.where(born, cols[..., None], log_b), jnp.sum(ok), n


def _shared_move(rs, cfg, prior, state, log_b, data, beta):
    """Shared birth or death of one feature ``k`` over a set ``S`` of demonstrations: ``S`` is the set of
    demonstrations using another feature ``k0``, or all of them. If no demonstration uses ``k``, it is
    switched on in all of ``S`` with dynamics from the MNIW posterior of a random window of a random
    member of ``S``; if exactly ``S`` uses ``k``, it is switched off there (freed dynamics from the
    prior). The pair ``(k0, k)`` is drawn uniformly, and ``S`` is unchanged by the move, so the two
    directions pair up in one reversible Metropolis-Hastings kernel. A birth in many demonstrations at once
    pays the new feature's prior cost once, which single-demonstration births often cannot."""
    n, nf = state.f.shape
    dt = log_b.dtype
    k0 = jnp.minimum(jnp.floor(rs.uniform(()) * (nf + 1)), nf).astype(jnp.int32)
    k = jnp.minimum(jnp.floor(rs.uniform(()) * nf), nf - 1).astype(jnp.int32)
    members = jnp.where(k0 == nf, jnp.ones(n, bool), state.f[:, jnp.minimum(k0, nf - 1)])
    col = state.f[:, k]
    birth = ~jnp.any(col)
    applicable = (k != k0) & jnp.any(members) & (birth | jnp.all(col == members))
    demo = jnp.argmax(jnp.where(members, 0.0, -jnp.inf) + rs.gumbel((n,)))
    win = _windows(rs, data.lengths[demo][None], data.valid[demo][None], cfg.window, 1)[0]
    q = mniw_posterior(prior, data.x[demo], data.y[demo], win)
    a_new, s_new = _mniw_draw(rs, q)
    a_pri, s_pri = _mniw_draw(rs, prior)
    a_cur, s_cur = state.a[k], state.sigma[k]
    f_new = state.f.at[:, k].set(jnp.where(birth, members, False))
    col_b = beta * jax.vmap(lambda x, y: _var_loglik(a_new[None], s_new[None], x, y)[:, 0])(data.x, data.y)
    lb_new = jnp.where(birth & (jnp.arange(nf) == k)[None, None, :], col_b[..., None], log_b)
    both = lambda e, f0, f1, lb0, lb1, v: (_marginal(e, f1, lb1, v), _marginal(e, f0, lb0, v))
    ll_new, ll_cur = jax.vmap(both)(state.eta, state.f, f_new, log_b, lb_new, data.valid)
    s = jnp.sum(members).astype(dt)
    al = cfg.alpha / nf
    ibp = betaln(s + al, n - s + 1.0) - betaln(al, n + 1.0)  # column k: S instead of none
    log_r = jnp.sum(ll_new - ll_cur) + jnp.where(birth, ibp + mniw_logpdf(prior, a_new, s_new)
                                                 - mniw_logpdf(q, a_new, s_new),
                                                 -ibp + mniw_logpdf(q, a_cur, s_cur) - mniw_logpdf(prior, a_cur, s_cur))
    ok = applicable & jnp.isfinite(log_r) & (jnp.log(rs.uniform(())) < log_r)
    f = jnp.where(ok, f_new, state.f)
    a = state.a.at[k].set(jnp.where(ok, jnp.where(birth, a_new, a_pri), a_cur))
    sg = state.sigma.at[k].set(jnp.where(ok, jnp.where(birth, s_new, s_pri), s_cur))
    log_b = jnp.where(ok & birth & (jnp.arange(nf) == k)[None, None, :], col_b[..., None], log_b)
    return f, a, sg, log_b, ok, applicable


def _sample_eta(rs, cfg, f, counts):
    """``eta | z, f`` for one demonstration: over the active features ``pi_j ~ Dir(gamma + kappa delta_j
    + n_j)`` scaled by a ``Gamma(sum of the prior's active weights)`` total; elsewhere the prior."""
    nf = f.shape[0]
    prior = cfg.gamma + cfg.kappa * jnp.eye(nf, dtype=counts.dtype)
    g = _gamma(rs, prior + counts * f[None, :])
    act = jnp.where(f[None, :], g, 0.0)
    tot = _gamma(rs, jnp.sum(jnp.where(f[None, :], prior, 0.0), axis=1))
    eta_act = tot[:, None] * act / jnp.sum(act, axis=1, keepdims=True)
    return jnp.where(f[None, :], eta_act, _gamma(rs, prior))


def _runs(z, valid, r_max: int):
    """Maximal constant stretches ("runs") of the state sequences, numbered over all demonstrations.

    Returns ``rid`` ``(N, T)`` (``r_max`` on padding and on runs past ``r_max``), the number of runs,
    each run's feature ``(r_max,)``, and the flattened index of each run's first step ``(r_max + 1,)``
    (``N T`` past the last run; padding between runs holds zero statistics, so run ``r`` sums
    ``cum[first[r + 1]] - cum[first[r]]``)."""
    n, t = z.shape
    start = valid & jnp.concatenate([jnp.ones((n, 1), bool), z[:, 1:] != z[:, :-1]], axis=1)
    rid = (jnp.cumsum(start.reshape(-1)) - 1).reshape(n, t)
    n_runs = jnp.sum(start)
    rid = jnp.where(valid & (rid < r_max), rid, r_max)
    first = jnp.nonzero(start.reshape(-1), size=r_max + 1, fill_value=n * t)[0].astype(jnp.int32)
    feat = z.reshape(-1)[jnp.minimum(first[:r_max], n * t - 1)]
    return rid, n_runs, feat, first


def _split_merge(rs, cfg, prior, z, f, data, beta):
    """Split-merge of features over whole runs of the state sequences (after Dahl's sequentially
    allocated split-merge and Hughes, Fox and Sudderth 2012), on the collapsed ``p(z, F | y)``.

    Two distinct runs are drawn. Same feature ``k``: split; the first run keeps ``k``, the second moves to
    a feature no demonstration has (drawn uniformly), and every other run of ``k`` follows, in random
    order, the side whose MNIW predictive (given the runs placed so far) explains it better, by a draw;
    the new feature is switched on where it got a run. Different features ``k_a``, ``k_b``: merge ``k_b``
    into ``k_a`` (``k_a`` on wherever either was), allowed where it is the reverse of a split: no
    ``k_a``/``k_b`` transitions and ``k_b`` on exactly where it is used (a split leaves ``k`` on, or off with
    probability 1/2, in a demonstration left with runs of the new feature only). Acceptance uses the collapsed
    score (dynamics, transitions and ``omega`` integrated out) and the allocation probability. The
    dynamics and transitions are redrawn from their conditionals afterwards, by the Gibbs steps."""
    n, nf = f.shape
    r_max = cfg.max_runs
    dt = data.x.dtype
    rid, n_runs, rfeat, first = _runs(z, data.valid, r_max)
    rstats = tuple((c[first[1:]] - c[first[:-1]]) * beta for c in data.cum)  # (R, ..) each
    nr = jnp.maximum(n_runs, 2).astype(dt)
    a = jnp.minimum(jnp.floor(rs.uniform(()) * nr), nr - 1).astype(jnp.int32)
    # the second anchor: uniform, or (half the time) favouring runs whose mean regressor and mean step
    # resemble the first's. The runs and their statistics are the same before and after a split or a
    # merge, so the anchor probabilities cancel in the acceptance ratio.
    real = (jnp.arange(r_max) < n_runs) & (jnp.arange(r_max) != a)
    cnt = jnp.maximum(rstats[3], 1e-12)
    mu = jnp.concatenate([rstats[1][:, :, -1], rstats[0][:, :-1, -1]], axis=1) / cnt[:, None]  # bias column
    sd = jnp.sqrt(jnp.sum(jnp.where(real[:, None], (mu - mu[a]) ** 2, 0.0), 0) / jnp.maximum(nr - 1, 1) + 1e-12)
    near = jnp.where(real, -0.5 * jnp.sum(((mu - mu[a]) / sd) ** 2, axis=1), -jnp.inf)
    logits = jnp.where(real, jnp.logaddexp(jnp.log(0.5) - jnp.log(nr - 1),
                                           jnp.log(0.5) + jax.nn.log_softmax(near)), -jnp.inf)
    if not cfg.bias:
        logits = jnp.where(real, 0.0, -jnp.inf)
    b = jnp.argmax(logits + rs.gumbel((r_max,))).astype(jnp.int32)
    ka, kb = rfeat[a], rfeat[b]
    split = ka == kb
    unused = ~jnp.any(f, axis=0)
    n_unused = jnp.sum(unused)
    knew = jnp.argmax(jnp.where(unused, 0.0, -jnp.inf) + rs.gumbel((nf,))).astype(jnp.int32)
    counts = jax.vmap(_transition_counts, (0, 0, None))(z, data.valid, nf)
    tot = jnp.sum(counts, 0)
    used_a = jnp.any((z == ka) & data.valid, axis=1)
    used_b = jnp.any((z == kb) & data.valid, axis=1)
    merge_ok = ((tot[ka, kb] + tot[kb, ka]) == 0) & jnp.all(f[:, kb] == used_b)
    applicable = (n_runs >= 2) & (n_runs <= r_max) & jnp.where(split, n_unused > 0, merge_ok)

    member = ((rfeat == ka) | (rfeat == kb)) & (jnp.arange(r_max) < n_runs)
    order = jnp.argsort(rs.uniform((r_max,)))
    u = rs.uniform((r_max,))
    take = lambda st, r: jax.tree.map(lambda x: x[r], st)
    logml = lambda st: mniw_log_marginal(prior, _stats_posterior(prior, *st))

    def alloc(carry, p):
        sa, sb, ma, mb, to_b, logq = carry  # side statistics and their log evidences
        r = order[p]
        act = member[r] & (r != a) & (r != b)
        sr = take(rstats, r)
        sa1, sb1 = jax.tree.map(jnp.add, sa, sr), jax.tree.map(jnp.add, sb, sr)
        ma1, mb1 = logml(sa1), logml(sb1)
        la, lb = ma1 - ma, mb1 - mb
        go_b = jnp.where(split, u[p] < jax.nn.sigmoid(lb - la), rfeat[r] == kb)
        lq = jnp.where(go_b, jax.nn.log_sigmoid(lb - la), jax.nn.log_sigmoid(la - lb))
        to_a, to_b_now = act & ~go_b, act & go_b
        sa = jax.tree.map(lambda x, y: jnp.where(to_a, y, x), sa, sa1)
        sb = jax.tree.map(lambda x, y: jnp.where(to_b_now, y, x), sb, sb1)
        carry = (sa, sb, jnp.where(to_a, ma1, ma), jnp.where(to_b_now, mb1, mb), to_b.at[r].set(to_b_now),
                 logq + jnp.where(act, lq, 0.0))
        return carry, None

    sa0, sb0 = take(rstats, a), take(rstats, b)
    init = (sa0, sb0, logml(sa0), logml(sb0), jnp.zeros(r_max, bool).at[b].set(True), jnp.zeros((), dt))
    (_, _, _, _, to_b, logq), _ = jax.lax.scan(alloc, init, jnp.arange(r_max))
    new_feat = jnp.where(split, jnp.where(to_b, knew, rfeat), jnp.where(rfeat == kb, ka, rfeat))
    z_new = jnp.where(data.valid, jnp.concatenate([new_feat, jnp.zeros(1, jnp.int32)])[rid], z)
    has_new = jnp.any((z_new == knew) & data.valid, axis=1)
    # a demonstration left with runs of the new feature only keeps k on or not, with probability 1/2 each;
    # the merge switches k_a on wherever k_b was (and counts the reverse choice)
    lone = jnp.where(split, has_new & ~jnp.any((z_new == ka) & data.valid, axis=1), used_b & ~used_a)
    coin = rs.uniform((n,)) < 0.5
    f_split = f.at[:, knew].set(has_new).at[:, ka].set(jnp.where(lone, coin, f[:, ka]))
    f_merge = f.at[:, ka].set(f[:, ka] | f[:, kb]).at[:, kb].set(False)
    f_new = jnp.where(split, f_split, f_merge)
    n_lone = jnp.sum(lone).astype(dt) * math.log(2.0)
    counts_new = jax.vmap(_transition_counts, (0, 0, None))(z_new, data.valid, nf)
    s_old = _collapsed_score(cfg, prior, _grouped_stats(data.stats, z, data.valid, nf, beta), f, counts)
    s_new = _collapsed_score(cfg, prior, _grouped_stats(data.stats, z_new, data.valid, nf, beta), f_new, counts_new)
    nu = n_unused.astype(dt)
    log_r = s_new - s_old + jnp.where(split, jnp.log(jnp.maximum(nu, 1.0)) - logq + n_lone,
                                      logq - jnp.log(nu + 1.0) - n_lone)
    ok = applicable & jnp.isfinite(log_r) & (jnp.log(rs.uniform(())) < log_r)
    return jnp.where(ok, z_new, z), jnp.where(ok, f_new, f), ok, applicable


def _sample_states(rs, eta, f, log_b, valid):
    """FFBS of every demonstration: ``(z (N, T), log p(y_i) (N,))``."""

    def one(r, e, fi, lb, v):
        log_pi0, trans = _hmm_params(e, fi)
        log_alpha, ll = forward_filter(log_pi0, trans, lb, v)
        return _backward_sample(r, log_alpha, trans, v), ll

    return _vmap_rand(rs, one, eta, f, log_b, valid)
