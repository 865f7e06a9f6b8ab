"""Gradient-tuned stiffness generalization for Zhang et al.'s elastic-band task (sections 3.2, 4.2.2).

Zhang et al. 2025 generalizes its skill to a 20 lb band by doubling the stiffness DMP by hand (Fig. 11b). Here
the stiffness DMP and the admittance gains are tuned instead by gradient (optax Adam) through batched
MJX rollouts (:func:`jaxskill.sim.band.rollout`) over a batch of task variations.

**Parameters** (:class:`Params`, unconstrained; :func:`constrain` maps them into their bounds):

* a per-axis scale ``s (3,)`` of the stiffness DMP, i.e. of the admittance stiffness ``K_d`` (the scale
  the paper sets to 2), ``s = s_min + softplus(u)``;
* the stiffness DMP's goal ``g (3,)`` as a ratio to the demonstrated one, ``g = g_0 (s_min + softplus(u))``;
* additive forcing weights ``w = w_0 + g_0 dw`` (``(3, N)``, Zhang et al. 2025 eq. 1-3), which reshape ``K_d(t)``;
* the admittance damping ratio ``zeta`` of ``B_d = 2 zeta sqrt(K_d m)`` (Zhang et al. 2025 eq. 10),
  ``zeta = lo + (hi - lo) sigmoid(u)``.

The rolled-out stiffness goes through a smooth floor ``K = k_min + d softplus((K_raw - k_min) / d)``
(``d = k_min / 10``), so ``K_d >= k_min > 0`` whatever the weights (and ``B_d > 0``).

**Objective**, per variation, averaged over the batch (:func:`objective`):

    ``L = a_m softplus((m* - m) / t_m) + a_F smax_t |f| / F_ref + a_K mean(K) / K_ref
         + a_s mean((dK/dt T / K_ref)^2)``

with ``m`` the smooth clearance margin of the tool over the pole top (:func:`band.clearance_margin`),
``m*`` a safety target, ``smax`` a log-sum-exp smooth maximum (temperature ``t_F`` N), ``K_ref`` the
mean of the original (robot gain 2) profile, ``F_ref`` the band's rated force, ``T`` the duration.

Baselines on the same rollout count: the paper's manual rule (:func:`manual`, x2), a grid over one
global scale (:func:`grid_search`) and CMA-ES over the same parameters (:func:`cma_search`, gradient
free). Every search returns a :class:`Trace` of what it evaluated, so rollouts-to-reach can be compared.

Maintained libraries do the generic parts: the CMA-ES is evosax's (:mod:`jaxskill.tune.cmaes`; Lange 2023,
"evosax: JAX-based Evolution Strategies"), Adam optax's, the rollout MuJoCo MJX's; written here are only
the problem (parameterization, objective) and the rollout bookkeeping. Modules: :mod:`~jaxskill.tune.problem`
(task, variations, parameters and their bounds), :mod:`~jaxskill.tune.loss` (objective and batched
evaluation), :mod:`~jaxskill.tune.gradient` (:func:`tune`), :mod:`~jaxskill.tune.search` (manual rule and
grid), :mod:`~jaxskill.tune.cmaes` (CMA-ES) and :mod:`~jaxskill.tune.results`.
"""

from __future__ import annotations

from .cmaes import cma_search
from .gradient import tune
from .loss import LossWeights, evaluate, objective, rollout
from .problem import (
    FIELDS,
    BandTask,
    Bounds,
    Params,
    Profile,
    Variations,
    constrain,
    init_params,
    make_task,
    sample_variations,
    stiffness_profile,
)
from .results import Evaluation, SearchResult, Trace, TuneResult, rollouts_to_reach
from .search import grid_search, manual

__all__ = ["Bounds", "LossWeights", "BandTask", "Variations", "Params", "Profile", "Trace", "TuneResult",
           "SearchResult", "Evaluation", "make_task", "sample_variations", "init_params", "constrain",
           "stiffness_profile", "rollout", "objective", "evaluate", "tune", "manual", "grid_search",
           "cma_search", "rollouts_to_reach", "FIELDS"]
