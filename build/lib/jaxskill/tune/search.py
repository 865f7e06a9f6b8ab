"""Forward-only baselines on the same rollouts: the paper's manual rule and a grid over one global scale."""

from __future__ import annotations

import numpy as np

from .loss import LossWeights, _evaluate_many, _forward, evaluate
from .problem import BandTask, Bounds, Variations, _check_variations, constrain, init_params
from .results import SearchResult, Trace, _trace_of


def manual(task: BandTask, var: Variations, *, factor: float = 2.0, weights: LossWeights = LossWeights(),
           bounds: Bounds = Bounds()) -> SearchResult:
    """The paper's rule: the whole stiffness DMP times ``factor`` (2), nothing tuned; ``rollouts = 0``
    (``var`` is only used to report the training loss and success)."""
    params = init_params(task, scale=factor, bounds=bounds)
    ev = evaluate(task, params, var, weights=weights, bounds=bounds)
    tr = Trace(np.array([0]), np.array([ev.loss.mean()]), np.array([ev.success.mean()]),
               np.array([ev.mean_stiffness.mean()]), np.array([ev.peak_force.mean()]))
    return SearchResult(params, constrain(params, task, bounds), float(ev.loss.mean()), float(ev.success.mean()), tr, 0)


def grid_search(task: BandTask, var: Variations, scales, *, weights: LossWeights = LossWeights(),
                bounds: Bounds = Bounds()) -> SearchResult:
    """One global stiffness scale (all axes, original shape and damping) over ``scales``, evaluated in the
    given order on the training batch; the best by loss. Uses ``len(scales) * B`` rollouts."""
    var = _check_variations(var)
    scales = np.atleast_1d(np.asarray(scales, float))
    if scales.ndim != 1 or scales.size < 1 or not np.all(np.isfinite(scales)):
        raise ValueError(f"scales must be a non-empty 1-D array of finite scales, got {scales!r}.")
    cands = [init_params(task, scale=float(s), bounds=bounds) for s in scales]
    loss, aux = _evaluate_many(_forward(task, weights, bounds), cands, var)
    tr = _trace_of(loss, aux)
    best = int(np.argmin(tr.loss))
    return SearchResult(cands[best], constrain(cands[best], task, bounds), float(tr.loss[best]),
                        float(tr.success[best]), tr, int(tr.rollouts[-1]))

