"""CMA-ES baseline (gradient free) over the same unconstrained parameters as the gradient tuner.

The algorithm is evosax's ``CMA_ES`` (Lange 2023, "evosax: JAX-based Evolution Strategies"), which
follows Hansen 2016, "The CMA Evolution Strategy: A Tutorial" (Hansen and Ostermeier 2001, "Completely
Derandomized Self-Adaptation in Evolution Strategies"): weighted recombination with negative weights
for the worse half (active CMA), rank-one and rank-mu covariance updates and cumulative step-size
adaptation. Its ask/tell steps are jitted; the population is evaluated by the sharded vmap of
:func:`jaxskill.tune.loss._evaluate_many` as one batch of (candidate, variation) rollouts.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .._checks import check_positive
from .loss import LossWeights, _evaluate_many, _forward
from .problem import (
    FIELDS,
    BandTask,
    Bounds,
    Params,
    Variations,
    _check_count,
    _check_fields,
    _check_variations,
    constrain,
    init_params,
)
from .results import SearchResult, Trace, _trace_of


class CMAResult(NamedTuple):
    """:func:`minimize`'s result: the best evaluated ``x`` (a pytree like ``x0``), its ``loss`` (inf if
    every evaluation failed, ``x`` then being ``x0``) and the ``evaluations`` made."""

    x: object
    loss: float
    evaluations: int


@functools.lru_cache(maxsize=8)
def _strategy(popsize: int, treedef, leaves: tuple):
    """One evosax CMA_ES per (population size, solution structure): its jitted ask/tell take the
    strategy as a static argument, so a cached one is compiled once."""
    from evosax.algorithms import CMA_ES

    template = jax.tree.unflatten(treedef, [jnp.zeros(s, d) for s, d in leaves])
    return CMA_ES(population_size=popsize, solution=template)


def minimize(fn: Callable, x0, *, generations: int, popsize: int, sigma: float, seed: int = 0,
             callback: Callable | None = None) -> CMAResult:
    """Minimize ``fn`` by evosax's CMA-ES from the mean ``x0`` (``generations * popsize`` evaluations).

    Args:
        fn: a population (``x0``'s pytree, each leaf with a leading axis ``popsize``) -> ``(popsize,)``
            losses; non-finite ones are failed evaluations (ranked last, never the best).
        x0: the initial mean, a pytree of float arrays (``n`` numbers in all).
        generations: ask/tell rounds, ``> 0``.
        popsize: candidates per generation, ``>= 2``.
        sigma: initial step size, in the units of ``x0``, ``> 0``.
        seed: seed of the sampler's ``jax.random`` key.
        callback: called as ``callback(generation, best_loss)`` after each generation.

    Returns:
        :class:`CMAResult`.
    """
    _check_count("generations", generations)
    _check_count("popsize", popsize)
    if popsize < 2:
        raise ValueError(f"popsize must be >= 2 (CMA-ES ranks candidates against each other), got {popsize}.")
    check_positive("sigma", sigma)
    leaves, treedef = jax.tree.flatten(x0)
    es = _strategy(int(popsize), treedef, tuple((jnp.shape(a), jnp.result_type(a)) for a in leaves))
    params = es.default_params.replace(std_init=jnp.asarray(sigma, jnp.result_type(float)))
    key, k_init = jax.random.split(jax.random.PRNGKey(seed))
    state = es.init(k_init, x0, params)
    best_x, best_f = x0, math.inf
    for g in range(generations):
        key, k_ask, k_tell = jax.random.split(key, 3)
        pop, state = es.ask(k_ask, state, params)
        cands = jax.tree.map(lambda a, r: a.astype(jnp.result_type(r)), pop, x0)  # the sampler's dtype -> x0's
        f = np.asarray(fn(cands), float).reshape(popsize)
        f = np.where(np.isfinite(f), f, np.nan)
        if not np.all(np.isnan(f)) and np.nanmin(f) < best_f:
            i = int(np.nanargmin(f))
            best_x, best_f = jax.tree.map(lambda a, i=i: a[i], cands), float(f[i])
        state, _ = es.tell(k_tell, pop, jnp.asarray(f, jnp.result_type(float)), state, params)
        if callback is not None:
            callback(g, best_f)
    return CMAResult(best_x, best_f, generations * popsize)


def cma_search(task: BandTask, var: Variations, *, budget: int, init: Params | None = None, train=FIELDS,
               sigma: float = 0.3, popsize: int | None = None, seed: int = 0,
               weights: LossWeights = LossWeights(), bounds: Bounds = Bounds(), progress: bool = False) -> SearchResult:
    """Gradient-free baseline: CMA-ES (:func:`minimize`) over the same unconstrained parameters as
    :func:`jaxskill.tune.tune`, on the batch-mean training loss.

    Args:
        task, var: the problem and its training variations (three ``(B,)`` arrays).
        budget: rollouts allowed (each candidate costs ``B``); ``budget // (popsize B)`` generations run.
        init: the starting mean (default: the original profile); the fields not in ``train`` stay at it.
        sigma: initial step size on the unconstrained parameters.
        popsize: candidates per generation (default ``4 + floor(3 ln n)``, ``n`` the tuned numbers).
        seed: seed of the sampler.
        weights, bounds: the objective's weights and the parameter bounds; progress: a tqdm bar.

    Returns:
        :class:`SearchResult` with the best candidate by training loss and one trace row per candidate.
    """
    _check_count("budget", budget)
    check_positive("sigma", sigma)
    train = _check_fields(train)
    var = _check_variations(var)
    b = var.band_scale.shape[0]
    init = init_params(task, bounds=bounds) if init is None else init
    sub0 = tuple(getattr(init, f) for f in train)
    n = sum(int(np.size(a)) for a in sub0)
    lam = popsize or 4 + int(3 * math.log(n))
    _check_count("popsize", lam)
    if lam * b > budget:
        raise ValueError(f"budget = {budget} rollouts does not cover one generation of {lam} candidates x "
                         f"{b} variations.")
    fwd = _forward(task, weights, bounds)
    rows: list[Trace] = []

    def with_fields(sub, lead=()):  # the tuned fields from ``sub``, the others from ``init`` (broadcast)
        return Params(*(sub[train.index(f)] if f in train else
                        jnp.broadcast_to(getattr(init, f), lead + jnp.shape(getattr(init, f))) for f in FIELDS))

    def fitness(sub):
        loss, aux = _evaluate_many(fwd, with_fields(sub, (lam,)), var)
        rows.append(_trace_of(loss, aux, len(rows) * lam * b))
        return rows[-1].loss

    from tqdm import tqdm

    gens = budget // (lam * b)
    with tqdm(total=gens, desc="CMA-ES (evosax)", unit="gen", disable=not progress) as bar:
        res = minimize(fitness, sub0, generations=gens, popsize=lam, sigma=sigma, seed=seed,
                       callback=lambda g, f: (bar.update(1), bar.set_postfix(best=f"{f:.4f}")))
    trace = Trace(*(np.concatenate(c) for c in zip(*rows)))
    params = with_fields(res.x)
    f = np.where(np.isfinite(trace.loss), trace.loss, np.inf)
    success = float(trace.success[int(np.argmin(f))]) if np.isfinite(res.loss) else 0.0
    return SearchResult(params, constrain(params, task, bounds), res.loss, success, trace, gens * lam * b)
