"""The objective (module docstring of :mod:`jaxskill.tune`) and its batched, compiled forward evaluation."""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._checks import check_positive
from .problem import (
    BandTask,
    Bounds,
    Params,
    Profile,
    Variations,
    _check_variations,
    _unconstrain,
    constrain,
    stiffness_profile,
)
from .results import Evaluation


class LossWeights(eqx.Module):
    """Weights and scales of the objective's terms (see the module docstring).

    ``margin_target`` (m) is the clearance the hinge asks for, ``margin_temperature`` (m) its smoothness;
    ``force_temperature`` (N) that of the smooth max over time. The force term weighs 5: the band's
    peak force changes by only ~0.2 N per mm of height at the pole top, so with weight 1 it barely
    moves against the stiffness term.
    """

    margin: float = eqx.field(static=True, default=1.0)
    force: float = eqx.field(static=True, default=5.0)
    stiffness: float = eqx.field(static=True, default=1.0)
    smooth: float = eqx.field(static=True, default=1e-3)
    margin_target: float = eqx.field(static=True, default=0.003)
    margin_temperature: float = eqx.field(static=True, default=0.001)
    force_temperature: float = eqx.field(static=True, default=1.0)

    def __check_init__(self):
        for name in ("margin", "force", "stiffness", "smooth"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"LossWeights.{name} must be a finite weight >= 0, got {v!r}.")
        for name in ("margin_temperature", "force_temperature"):
            check_positive(f"LossWeights.{name}", getattr(self, name))
        if not np.isfinite(self.margin_target):
            raise ValueError(f"LossWeights.margin_target must be finite (m), got {self.margin_target!r}.")



def rollout(task: BandTask, profile: Profile, var: Variations, bounds: Bounds = Bounds()):
    """One MJX rollout (:func:`jaxskill.sim.band.rollout`) of a profile under one variation (scalars)."""
    from ..sim import band

    k = stiffness_profile(task, profile, bounds) * var.stiffness_scale
    model = band.with_band(task.arm.model, band.band_stiffness(task.pounds, task.geometry) * var.band_scale)
    return band.rollout(task.arm, model, task.d0, task.path, k, geometry=task.geometry, pole_top=var.pole_top,
                        damping_ratio=profile.damping_ratio)


def objective(params: Params, task: BandTask, var: Variations, weights: LossWeights = LossWeights(),
              bounds: Bounds = Bounds()):
    """The tuning loss of one variation (scalars in ``var``; vmap for a batch): returns
    ``(loss, aux)`` with ``aux`` a dict of the margin (m), success, hard peak force (N) and mean
    stiffness (N/m). Differentiable in ``params``."""
    r = rollout(task, constrain(params, task, bounds), var, bounds)
    tm, tf = weights.margin_temperature, weights.force_temperature
    hinge = jax.nn.softplus((weights.margin_target - r.margin) / tm)
    # the band is slack at the start: keep the norm's gradient finite at zero force
    fmag = jnp.sqrt(jnp.sum(r.force**2, axis=-1) + 1e-12)
    smax = tf * jax.nn.logsumexp(fmag / tf)
    k = r.stiffness
    duration = (task.path.shape[0] - 1) * task.dt
    rate = jnp.diff(k, axis=0) / task.dt * duration / task.k_ref
    loss = (weights.margin * hinge + weights.force * smax / task.f_ref
            + weights.stiffness * jnp.mean(k) / task.k_ref + weights.smooth * jnp.mean(rate**2))
    return loss, {"margin": r.margin, "success": r.success, "peak_force": jnp.max(fmag), "mean_stiffness": jnp.mean(k)}


_COMPILED: dict = {}


def _forward(task, weights, bounds):
    """Jitted, sharded loss + aux over flat (candidate, variation) pairs; one per (task, weights, bounds)
    so that repeated evaluations reuse the compiled rollout (the cache holds the task, so ids stay valid)."""
    from ..sim import engine

    key = (id(task), weights, bounds)
    if key not in _COMPILED:
        if len(_COMPILED) > 8:
            _COMPILED.clear()
        _COMPILED[key] = (task, engine.sharded_vmap(lambda p, v: objective(p, task, v, weights, bounds), (0, 0)))
    return _COMPILED[key][1]


def _replicated(tree):
    """Place a pytree replicated on every device, as the sharded step returns it (so the second step
    does not recompile for a new input sharding)."""
    devices = jax.devices()
    if len(devices) == 1:
        return tree
    mesh = jax.sharding.Mesh(np.asarray(devices), ("batch",))
    return jax.device_put(tree, jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec()))


def _evaluate_many(fwd, candidates, var: Variations, chunk: int = 256):
    """Loss ``(n, B)`` and aux (dict of ``(n, B)`` numpy arrays) of ``n`` candidates over the whole batch.

    ``candidates``: a list of :class:`Params`, or one :class:`Params` whose leaves have a leading
    candidate axis ``n`` (a CMA-ES population). The ``n * B`` (candidate, variation) pairs go through the
    sharded vmap in fixed-size chunks (one compiled size)."""
    b = var.band_scale.shape[0]
    if isinstance(candidates, (list, tuple)):
        candidates = jax.tree.map(lambda *a: jnp.stack(a), *candidates)
    stacked = candidates
    n = jax.tree.leaves(stacked)[0].shape[0]
    pairs_p = jax.tree.map(lambda a: jnp.repeat(a, b, axis=0), stacked)
    pairs_v = Variations(*(jnp.tile(v, n) for v in var))
    total = n * b
    per = min(total, max(b, (chunk // b) * b))
    pad = -total % per  # pad the last chunk (repeating the last pair): one compiled size
    if pad:
        ext = lambda a: jnp.concatenate([a, jnp.repeat(a[-1:], pad, axis=0)])  # noqa: E731
        pairs_p, pairs_v = jax.tree.map(ext, pairs_p), Variations(*map(ext, pairs_v))
    outs = []
    for i in range(0, total + pad, per):
        chunk_p = jax.tree.map(lambda a, i=i: a[i:i + per], pairs_p)
        chunk_v = Variations(*(v[i:i + per] for v in pairs_v))
        outs.append(jax.device_get(fwd(chunk_p, chunk_v)))
    loss = np.concatenate([o[0] for o in outs])[:total].reshape(n, b)
    aux = {k: np.concatenate([o[1][k] for o in outs])[:total].reshape(n, b) for k in outs[0][1]}
    return loss, aux


def evaluate(task: BandTask, profile_or_params, var: Variations, *, weights: LossWeights = LossWeights(),
             bounds: Bounds = Bounds()) -> Evaluation:
    """Roll a profile (or unconstrained :class:`Params`) out over a batch of variations (forward only)."""
    var = _check_variations(var)
    params = profile_or_params
    if isinstance(params, Profile):
        params = _unconstrain(params, task, bounds)
    loss, aux = _evaluate_many(_forward(task, weights, bounds), [params], var)
    return Evaluation(aux["margin"][0], aux["success"][0].astype(bool), aux["peak_force"][0],
                      aux["mean_stiffness"][0], loss[0])

