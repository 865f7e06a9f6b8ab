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
"""

from __future__ import annotations

import math
from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax
from jax.flatten_util import ravel_pytree
from jaxtyping import Array, Float

from . import dmp as dmp_
from ._checks import as_float_array, check_positive

__all__ = ["Bounds", "LossWeights", "BandTask", "Variations", "Params", "Profile", "Trace", "TuneResult",
           "SearchResult", "Evaluation", "make_task", "sample_variations", "init_params", "constrain",
           "stiffness_profile", "rollout", "objective", "evaluate", "tune", "manual", "grid_search",
           "cma_search", "rollouts_to_reach", "FIELDS"]

FIELDS = ("scale", "goal", "weights", "damping")


class Bounds(eqx.Module):
    """Bounds enforced by reparameterization.

    Attributes:
        scale_min: lower bound of the per-axis stiffness scale and of the goal ratio, in ``[0, 1)``.
        stiffness_min: floor of the admittance stiffness ``K_d`` in N/m, ``> 0`` (``B_d`` must stay > 0).
        damping_ratio: ``(lo, hi)`` range of the damping ratio, ``0 < lo < 1 < hi`` (1, the default of
            :func:`jaxskill.sim.band.rollout`, must be reachable).
    """

    scale_min: float = eqx.field(static=True, default=0.1)
    stiffness_min: float = eqx.field(static=True, default=50.0)
    damping_ratio: tuple = eqx.field(static=True, default=(0.5, 2.0))

    def __check_init__(self):
        if not (np.isfinite(self.scale_min) and 0.0 <= self.scale_min < 1.0):
            raise ValueError(f"scale_min must lie in [0, 1) (a scale is >= 0), got {self.scale_min!r}.")
        if not (np.isfinite(self.stiffness_min) and self.stiffness_min > 0.0):
            raise ValueError(f"stiffness_min must be a positive finite stiffness in N/m, got {self.stiffness_min!r}.")
        rng = tuple(self.damping_ratio) if isinstance(self.damping_ratio, (tuple, list)) else ()
        if len(rng) != 2 or not (np.isfinite(rng[0]) and np.isfinite(rng[1]) and 0.0 < rng[0] < 1.0 < rng[1]):
            raise ValueError(f"damping_ratio must be a range (lo, hi) with 0 < lo < 1 < hi, "
                             f"got {self.damping_ratio!r}.")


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


class BandTask(eqx.Module):
    """The tuning problem: the scene, the reference path and the original stiffness DMP.

    ``base`` is the 3-channel stiffness DMP with the robot gain applied (the paper's original profile);
    ``pounds`` the band rating; ``k_ref`` (N/m) the mean of ``base``'s rollout, ``f_ref`` (N) the band's
    rated force; ``dt`` the sim step (s).
    """

    arm: object
    d0: object
    path: Float[Array, "T 3"]
    base: dmp_.DMP
    geometry: object = eqx.field(static=True)
    pounds: float = eqx.field(static=True)
    dt: float = eqx.field(static=True)
    k_ref: float = eqx.field(static=True)
    f_ref: float = eqx.field(static=True)


class Variations(NamedTuple):
    """A batch of task variations, each ``(B,)``: band-stiffness factor, stiffness-estimate factor (the
    applied ``K_d`` is multiplied by it) and pole-top height (m)."""

    band_scale: Array
    stiffness_scale: Array
    pole_top: Array


class Params(eqx.Module):
    """Unconstrained parameters: ``scale (3,)``, ``goal (3,)``, ``weights (3, N)``, ``damping ()``."""

    scale: Float[Array, "3"]
    goal: Float[Array, "3"]
    weights: Float[Array, "3 N"]
    damping: Float[Array, ""]


class Profile(eqx.Module):
    """Constrained parameters: per-axis stiffness ``scale (3,)`` (1 = original, 2 = the paper's rule),
    ``goal (3,)`` and forcing ``weights (3, N)`` of the stiffness DMP before that scale (N/m, robot gain
    applied; the applied goal is ``scale * goal``), and the admittance ``damping_ratio``."""

    scale: Float[Array, "3"]
    goal: Float[Array, "3"]
    weights: Float[Array, "3 N"]
    damping_ratio: Float[Array, ""]


class Trace(NamedTuple):
    """What a search evaluated, one row per candidate in order (numpy): cumulative ``rollouts`` after it,
    training ``loss``, ``success`` rate, ``mean_stiffness`` (N/m) and ``peak_force`` (N)."""

    rollouts: np.ndarray
    loss: np.ndarray
    success: np.ndarray
    mean_stiffness: np.ndarray
    peak_force: np.ndarray


class TuneResult(NamedTuple):
    """:func:`tune`'s result: final ``params`` and ``profile``; per step ``loss``, ``grad_norm`` and
    ``grad_finite`` (non-finite steps are not applied); ``trace``; ``rollouts`` used (value-and-gradient
    rollouts, the final evaluation included); ``success_rate`` on the training batch at the final params."""

    params: Params
    profile: Profile
    loss: np.ndarray
    grad_norm: np.ndarray
    grad_finite: np.ndarray
    trace: Trace
    rollouts: int
    success_rate: float


class SearchResult(NamedTuple):
    """A baseline's result: the best ``params`` / ``profile`` (by training loss), its ``loss`` and
    ``success_rate`` on the training batch, the ``trace`` and the ``rollouts`` used."""

    params: Params
    profile: Profile
    loss: float
    success_rate: float
    trace: Trace
    rollouts: int


class Evaluation(NamedTuple):
    """Per-variation results ``(B,)``: ``margin`` (m), ``success``, ``peak_force`` (N, max over time of
    the band force's norm), ``mean_stiffness`` (N/m, over time and axes), ``loss``."""

    margin: np.ndarray
    success: np.ndarray
    peak_force: np.ndarray
    mean_stiffness: np.ndarray
    loss: np.ndarray

    def summary(self) -> dict:
        return {"success_rate": float(np.mean(self.success)),
                "mean_stiffness_N_per_m": float(np.mean(self.mean_stiffness)),
                "peak_force_N": float(np.mean(self.peak_force)), "peak_force_N_max": float(np.max(self.peak_force)),
                "margin_mm_min": 1e3 * float(np.min(self.margin)), "margin_mm_mean": 1e3 * float(np.mean(self.margin)),
                "variations": int(self.margin.shape[0])}


# --------------------------------------------------------------------------- the problem


def make_task(path, stiffness_dmp: dmp_.DMP, *, pounds: float = 20.0, geometry=None, robot_gain: float = 2.0,
              arm=None) -> BandTask:
    """Build the tuning problem.

    Args:
        path: ``(T, 3)`` reference tool path at the scene's time step (m).
        stiffness_dmp: 3-channel DMP of the demonstrated (human) stiffness, N/m, of duration ``(T - 1) dt``.
        pounds: band rating (lbf), ``> 0``.
        geometry: :class:`jaxskill.sim.band.BandGeometry` (default one).
        robot_gain: the robot's stiffness relative to the human's (Zhang et al. 2025 section 3.2 sets 2).
        arm: the scene from :func:`jaxskill.sim.band.build` (built from ``geometry`` if None).

    Raises:
        ValueError: bad shapes or values, a duration mismatch, or a path whose start is out of reach.
    """
    from .sim import band, engine

    geometry = band.BandGeometry() if geometry is None else geometry
    check_positive("pounds", pounds)
    check_positive("robot_gain", robot_gain)
    path = as_float_array("path", path)
    if path.ndim != 2 or path.shape[1] != 3 or path.shape[0] < 3:
        raise ValueError(f"path must have shape (T, 3) with T >= 3, got {path.shape}.")
    if not bool(jnp.all(jnp.isfinite(path))):
        raise ValueError("path contains non-finite values (NaN or inf).")
    if stiffness_dmp.goal.shape != (3,):
        raise ValueError(f"stiffness_dmp must have 3 channels (X, Y, Z stiffness), got goal shape "
                         f"{stiffness_dmp.goal.shape}; slice a motion+stiffness DMP with its channels 3:6.")
    arm = band.build(geometry) if arm is None else arm
    dt = float(arm.native.opt.timestep)
    duration = (path.shape[0] - 1) * dt
    if abs(float(stiffness_dmp.tau) - duration) > 0.5 * dt:
        raise ValueError(f"stiffness_dmp lasts {float(stiffness_dmp.tau):.4f} s but path {duration:.4f} s "
                         f"({path.shape[0]} samples every {dt} s).")
    ik = jax.jit(lambda p: engine.inverse_kinematics(arm, p))(path[0])  # jitted: 3x faster than eager here
    if not bool(ik.converged):
        raise ValueError(f"path starts at {np.asarray(path[0]).tolist()}, out of the arm's reach "
                         f"(IK error {float(ik.error):.3g}).")
    d0 = engine.make_data(arm, jnp.asarray(arm.home, ik.q.dtype).at[: arm.n_arm].set(ik.q))  # band.initial_state
    base = dmp_.scale_channels(stiffness_dmp, robot_gain)
    k0, _, _ = dmp_.rollout(base, path.shape[0], dt)
    if not bool(jnp.all(jnp.isfinite(k0))) or float(jnp.min(k0)) < 0:
        raise ValueError("stiffness_dmp rolls out to a negative or non-finite stiffness.")
    return BandTask(arm=arm, d0=d0, path=path, base=base, geometry=geometry,
                    pounds=float(pounds), dt=dt, k_ref=float(jnp.mean(k0)),
                    f_ref=float(pounds) * band.LBF)


def sample_variations(key, n: int, geometry=None, *, band_range: float = 0.08, stiffness_range: float = 0.08,
                      pole_range: float = 0.003) -> Variations:
    """``n`` variations drawn uniformly: band stiffness and stiffness estimate within ``1 +- range``, pole
    top within ``+- pole_range`` m of the geometry's (the ranges of ``experiments/elastic_band.py``)."""
    from .sim import band

    if not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"n must be a positive integer, got {n!r}.")
    for name, v in (("band_range", band_range), ("stiffness_range", stiffness_range)):
        if not 0 <= v < 1:
            raise ValueError(f"{name} must lie in [0, 1), got {v!r}.")
    geometry = band.BandGeometry() if geometry is None else geometry
    ku, kk, kp = jax.random.split(key, 3)
    return Variations(jax.random.uniform(ku, (n,), minval=1 - band_range, maxval=1 + band_range),
                      jax.random.uniform(kk, (n,), minval=1 - stiffness_range, maxval=1 + stiffness_range),
                      geometry.pole_top + jax.random.uniform(kp, (n,), minval=-pole_range, maxval=pole_range))


def _inv_softplus(y):
    return y + jnp.log(-jnp.expm1(-y))


def init_params(task: BandTask, *, scale=1.0, goal=None, damping_ratio: float = 1.0,
                bounds: Bounds = Bounds()) -> Params:
    """Unconstrained parameters of a profile: ``scale`` (scalar or ``(3,)``) times the original, with
    stiffness ``goal (3,)`` (N/m, robot gain applied; default the original's times ``scale``), the
    original forcing weights and ``damping_ratio``.

    Raises:
        ValueError: ``scale`` below the bound, a non-finite or out-of-bounds ``goal`` or ``damping_ratio``.
    """
    dtype = task.base.goal.dtype
    scale = jnp.broadcast_to(as_float_array("scale", scale).astype(dtype), (3,))
    if not bool(jnp.all(jnp.isfinite(scale))) or float(jnp.min(scale)) <= bounds.scale_min:
        raise ValueError(f"scale must be finite and > scale_min = {bounds.scale_min}, "
                         f"got {np.asarray(scale).tolist()}.")
    g0 = task.base.goal
    goal = g0 * scale if goal is None else as_float_array("goal", goal).astype(dtype)
    if goal.shape != (3,):
        raise ValueError(f"goal must have shape (3,) (N/m per axis), got {goal.shape}.")
    ratio = goal / (g0 * scale)
    if not bool(jnp.all(jnp.isfinite(goal))) or float(jnp.min(ratio)) <= bounds.scale_min:
        raise ValueError(f"goal must be finite and above {bounds.scale_min} x the scaled original goal "
                         f"({np.asarray(g0 * scale).round(1).tolist()} N/m), got {np.asarray(goal).tolist()}.")
    lo, hi = bounds.damping_ratio
    if not (np.isfinite(damping_ratio) and lo < damping_ratio < hi):
        raise ValueError(f"damping_ratio must lie in the open range ({lo}, {hi}), got {damping_ratio!r}.")
    p = (damping_ratio - lo) / (hi - lo)
    return Params(scale=_inv_softplus(scale - bounds.scale_min), goal=_inv_softplus(ratio - bounds.scale_min),
                  weights=jnp.zeros(task.base.weights.shape, dtype),
                  damping=jnp.asarray(math.log(p / (1 - p)), dtype))


def constrain(params: Params, task: BandTask, bounds: Bounds = Bounds()) -> Profile:
    """Map unconstrained :class:`Params` into their bounds (module docstring)."""
    lo, hi = bounds.damping_ratio
    g0 = task.base.goal
    return Profile(scale=bounds.scale_min + jax.nn.softplus(params.scale),
                   goal=g0 * (bounds.scale_min + jax.nn.softplus(params.goal)),
                   weights=task.base.weights + g0[:, None] * params.weights,
                   damping_ratio=lo + (hi - lo) * jax.nn.sigmoid(params.damping))


def stiffness_profile(task: BandTask, profile: Profile, bounds: Bounds = Bounds()) -> Float[Array, "T 3"]:
    """The admittance stiffness ``K_d(t)`` ``(T, 3)`` (N/m) of a profile: the stiffness DMP with the
    profile's goal and weights, scaled per axis (Zhang et al.'s generalization, eq. 1-4), through the floor."""
    m = eqx.tree_at(lambda d: (d.goal, d.weights), task.base, (profile.goal, profile.weights))
    m = dmp_.scale_channels(m, profile.scale)
    k, _, _ = dmp_.rollout(m, task.path.shape[0], task.dt)
    k_min = bounds.stiffness_min
    soft = 0.1 * k_min
    return k_min + soft * jax.nn.softplus((k - k_min) / soft)


def rollout(task: BandTask, profile: Profile, var: Variations, bounds: Bounds = Bounds()):
    """One MJX rollout (:func:`jaxskill.sim.band.rollout`) of a profile under one variation (scalars)."""
    from .sim import band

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


# --------------------------------------------------------------------------- evaluation


def _check_variations(var: Variations) -> Variations:
    var = Variations(*(as_float_array(n, v) for n, v in zip(Variations._fields, var)))
    shapes = {v.shape for v in var}
    if len(shapes) != 1 or len(next(iter(shapes))) != 1:
        raise ValueError(f"variations must be three (B,) arrays, got shapes {[v.shape for v in var]}.")
    return var


_COMPILED: dict = {}


def _forward(task, weights, bounds):
    """Jitted, sharded loss + aux over flat (candidate, variation) pairs; one per (task, weights, bounds)
    so that repeated evaluations reuse the compiled rollout (the cache holds the task, so ids stay valid)."""
    from .sim import engine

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


def _evaluate_many(fwd, params_list, var: Variations, chunk: int = 256):
    """Loss and aux of each candidate over the whole batch: lists of per-candidate numpy arrays (B,)."""
    b = var.band_scale.shape[0]
    stacked = jax.tree.map(lambda *a: jnp.stack(a), *params_list)
    n = len(params_list)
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


def _unconstrain(profile: Profile, task: BandTask, bounds: Bounds) -> Params:
    lo, hi = bounds.damping_ratio
    p = (profile.damping_ratio - lo) / (hi - lo)
    g0 = task.base.goal
    return Params(scale=_inv_softplus(profile.scale - bounds.scale_min),
                  goal=_inv_softplus(profile.goal / g0 - bounds.scale_min),
                  weights=(profile.weights - task.base.weights) / g0[:, None], damping=jnp.log(p / (1 - p)))


def _check_fields(train):
    train = tuple(train)
    bad = [f for f in train if f not in FIELDS]
    if bad or not train:
        raise ValueError(f"train must be a non-empty subset of {FIELDS}, got {train!r}.")
    return train


def _mask(tree: Params, train) -> Params:
    return Params(*(getattr(tree, f) if f in train else jnp.zeros_like(getattr(tree, f)) for f in FIELDS))


def _check_count(name, n):
    if not isinstance(n, (int, np.integer)) or isinstance(n, bool) or n < 1:
        raise ValueError(f"{name} must be a positive integer, got {n!r}.")


# --------------------------------------------------------------------------- gradient tuning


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
    from .sim import engine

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


# --------------------------------------------------------------------------- baselines


def _trace_of(loss, aux, start=0):
    b = loss.shape[1]
    n = loss.shape[0]
    return Trace(start + b * np.arange(1, n + 1), loss.mean(1), aux["success"].astype(float).mean(1),
                 aux["mean_stiffness"].mean(1), aux["peak_force"].mean(1))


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


def cma_search(task: BandTask, var: Variations, *, budget: int, init: Params | None = None, train=FIELDS,
               sigma: float = 0.3, popsize: int | None = None, seed: int = 0,
               weights: LossWeights = LossWeights(), bounds: Bounds = Bounds(), progress: bool = False) -> SearchResult:
    """Gradient-free baseline: CMA-ES (Hansen's (mu/mu_w, lambda) with rank-one and rank-mu updates and
    cumulative step-size adaptation) over the same unconstrained parameters as :func:`tune`.

    Args:
        budget: rollouts allowed (each candidate costs ``B``); generations run while one more fits.
        init: the starting mean (default: the original profile); sigma: initial step size.
        popsize: candidates per generation (default ``4 + floor(3 ln n)``).
        seed: numpy seed of the sampler.
    """
    _check_count("budget", budget)
    check_positive("sigma", sigma)
    train = _check_fields(train)
    var = _check_variations(var)
    b = var.band_scale.shape[0]
    init = init_params(task, bounds=bounds) if init is None else init
    sub0 = tuple(getattr(init, f) for f in train)
    flat0, unravel = ravel_pytree(sub0)
    n = flat0.shape[0]
    lam = popsize or 4 + int(3 * math.log(n))
    _check_count("popsize", lam)
    if lam * b > budget:
        raise ValueError(f"budget = {budget} rollouts does not cover one generation of {lam} candidates x "
                         f"{b} variations.")
    mu = lam // 2
    w = np.log(mu + 0.5) - np.log(np.arange(1, mu + 1))
    w /= w.sum()
    mueff = 1.0 / np.sum(w**2)
    cc = (4 + mueff / n) / (n + 4 + 2 * mueff / n)
    cs = (mueff + 2) / (n + mueff + 5)
    c1 = 2 / ((n + 1.3) ** 2 + mueff)
    cmu = min(1 - c1, 2 * (mueff - 2 + 1 / mueff) / ((n + 2) ** 2 + mueff))
    damps = 1 + 2 * max(0.0, math.sqrt((mueff - 1) / (n + 1)) - 1) + cs
    chin = math.sqrt(n) * (1 - 1 / (4 * n) + 1 / (21 * n * n))
    rng = np.random.default_rng(seed)
    mean = np.asarray(flat0, float)
    pc, ps, cov = np.zeros(n), np.zeros(n), np.eye(n)
    fwd = _forward(task, weights, bounds)
    dtype = flat0.dtype

    def to_params(x):
        parts = unravel(jnp.asarray(x, dtype))
        return eqx.tree_at(lambda p: tuple(getattr(p, f) for f in train), init, tuple(parts))

    rows, best = [], (np.inf, None, 0.0)
    used, gen = 0, 0
    from tqdm import tqdm

    bar = tqdm(total=budget // (lam * b), desc="CMA-ES", unit="gen", disable=not progress)
    while used + lam * b <= budget:
        vals, vecs = np.linalg.eigh((cov + cov.T) / 2)
        sq = vecs * np.sqrt(np.maximum(vals, 1e-20))
        z = rng.standard_normal((lam, n))
        y = z @ sq.T
        xs = mean + sigma * y
        loss, aux = _evaluate_many(fwd, [to_params(x) for x in xs], var)
        tr = _trace_of(loss, aux, used)
        used += lam * b
        rows.append(tr)
        f = np.where(np.isfinite(tr.loss), tr.loss, np.inf)
        order = np.argsort(f)
        if f[order[0]] < best[0]:
            best = (float(f[order[0]]), xs[order[0]], float(tr.success[order[0]]))
        y_w = w @ y[order[:mu]]
        mean = mean + sigma * y_w
        inv_sqrt = vecs @ np.diag(1 / np.sqrt(np.maximum(vals, 1e-20))) @ vecs.T
        ps = (1 - cs) * ps + math.sqrt(cs * (2 - cs) * mueff) * (inv_sqrt @ y_w)
        gen += 1
        hsig = np.linalg.norm(ps) / math.sqrt(1 - (1 - cs) ** (2 * gen)) / chin < 1.4 + 2 / (n + 1)
        pc = (1 - cc) * pc + hsig * math.sqrt(cc * (2 - cc) * mueff) * y_w
        ymu = y[order[:mu]]
        cov = ((1 - c1 - cmu) * cov + c1 * (np.outer(pc, pc) + (1 - hsig) * cc * (2 - cc) * cov)
               + cmu * (ymu.T * w) @ ymu)
        sigma *= math.exp((cs / damps) * (np.linalg.norm(ps) / chin - 1))
        bar.update(1)
        bar.set_postfix(best=f"{best[0]:.4f}")
    bar.close()
    trace = Trace(*(np.concatenate(c) for c in zip(*rows)))
    params = to_params(best[1])
    return SearchResult(params, constrain(params, task, bounds), best[0], best[2], trace, used)


def rollouts_to_reach(trace: Trace, *, loss: float | None = None, success: float | None = None,
                      mean_stiffness: float | None = None):
    """Rollouts after the first evaluated candidate that meets every given criterion (training loss <=
    ``loss``, success rate >= ``success``, mean stiffness <= ``mean_stiffness`` N/m); None if none does."""
    ok = np.ones(trace.loss.shape, bool)
    if loss is not None:
        ok &= trace.loss <= loss
    if success is not None:
        ok &= trace.success >= success
    if mean_stiffness is not None:
        ok &= trace.mean_stiffness <= mean_stiffness
    idx = np.flatnonzero(ok)
    return int(trace.rollouts[idx[0]]) if idx.size else None
