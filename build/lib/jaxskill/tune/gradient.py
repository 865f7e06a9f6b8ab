"""Gradient tuning: optax Adam on the batch-mean objective, value and gradient through the MJX rollout."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import optax

from .._checks import check_positive
from .loss import _COMPILED, LossWeights, _replicated, objective
from .problem import (
    FIELDS,
    BandTask,
    Bounds,
    Params,
    Variations,
    _check_count,
    _check_fields,
    _check_variations,
    _mask,
    constrain,
    init_params,
)
from .results import Trace, TuneResult


def tune(task: BandTask, var: Variations, *, steps: int = 40, learning_rate: float = 0.05,
         init: Params | None = None, train=FIELDS, weights: LossWeights = LossWeights(),
         bounds: Bounds = Bounds(), progress: bool = False) -> TuneResult:
    """Tune the stiffness profile and damping ratio by Adam on the batch-mean :func:`objective`.

    Args:
        task: the problem (:func:`make_task`).
        var: training variations, three ``(B,)`` arrays.
        steps: optimizer steps (each ``B`` value-and-gradient rollouts), ``> 0``.
        learning_rate: Adam step size on the unconstrained parameters, ``> 0``.
        init: starting parameters (default: the original profile, ``init_params(task)``).
        train: which of :data:`FIELDS` are tuned (the rest stay at ``init``).
        weights, bounds: the objective's weights and the parameter bounds.
        progress: show a tqdm bar over the steps.

    Returns:
        :class:`TuneResult`.
    """
    _check_count("steps", steps)
    check_positive("learning_rate", learning_rate)
    train = _check_fields(train)
    var = _check_variations(var)
    b = var.band_scale.shape[0]
    params = init_params(task, bounds=bounds) if init is None else init
    opt = optax.adam(learning_rate)
    params, state = _replicated((params, opt.init(params)))
    key = ("step", id(task), weights, bounds, train, float(learning_rate))
    if key in _COMPILED:
        step = _COMPILED[key][1]
    else:
        step = _step(task, weights, bounds, train, opt)
        _COMPILED[key] = (task, step)

    from tqdm import tqdm

    rows, norms, finites = [], [], []
    bar = tqdm(range(steps), desc="tune (Adam through MJX)", unit="step", disable=not progress)
    for i in bar:
        params, state, stats, norm, finite = step(params, state, var)
        stats = [float(s) for s in stats]
        rows.append([(i + 1) * b] + stats)
        norms.append(float(norm))
        finites.append(bool(finite))
        bar.set_postfix(loss=f"{stats[0]:.4f}", success=f"{stats[1]:.2f}", K=f"{stats[2]:.0f}")
    # the final params' training stats from the same compiled step (its update is dropped): no second
    # compilation of a forward-only rollout
    final = [float(v) for v in step(params, state, var)[2]]
    rows.append([(steps + 1) * b] + final)
    tr = Trace(*(np.asarray(c) for c in zip(*rows)))
    losses = tr.loss[:-1]  # the loss at the params each step started from
    return TuneResult(params=params, profile=constrain(params, task, bounds), loss=losses,
                      grad_norm=np.asarray(norms), grad_finite=np.asarray(finites), trace=tr,
                      rollouts=(steps + 1) * b, success_rate=final[1])


def _step(task, weights, bounds, train, opt):
    """One jitted Adam step on the batch-mean objective; the per-variation value-and-gradient is
    vmapped (sharded over the devices) and averaged. A non-finite gradient is recorded, not applied."""
    from ..sim import engine

    vg = engine.sharded_vmap(jax.value_and_grad(lambda p, v: objective(p, task, v, weights, bounds), has_aux=True),
                             (None, 0))

    @jax.jit
    def step(params, state, var):
        (loss, aux), grads = vg(params, var)
        grads = _mask(jax.tree.map(lambda g: jnp.mean(g, axis=0), grads), train)
        norm = optax.tree.norm(grads)
        finite = jnp.isfinite(norm)
        updates, new_state = opt.update(grads, state, params)
        new = jax.tree.map(lambda a, u: jnp.where(finite, a + u, a), params, updates)
        new_state = jax.tree.map(lambda a, c: jnp.where(finite, c, a), state, new_state)
        stats = (jnp.mean(loss), jnp.mean(aux["success"].astype(loss.dtype)), jnp.mean(aux["mean_stiffness"]),
                 jnp.mean(aux["peak_force"]))
        return new, new_state, stats, norm, finite

    return step

