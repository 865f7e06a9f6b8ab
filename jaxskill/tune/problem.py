"""The tuning problem: the band task, its variations, the parameters and their reparameterization.

:class:`Params` are unconstrained (what the optimizers move); :func:`constrain` maps them into their
:class:`Bounds` as a :class:`Profile` (see :mod:`jaxskill.tune` for the maps), and
:func:`stiffness_profile` rolls a profile's stiffness DMP out to ``K_d(t)``.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .. import dmp as dmp_
from .._checks import as_float_array, check_positive

if TYPE_CHECKING:  # the simulator (mujoco/MJX) is imported lazily, where it is used
    from mujoco import mjx

    from ..sim.band import BandGeometry
    from ..sim.engine import Arm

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



class BandTask(eqx.Module):
    """The tuning problem: the scene, the reference path and the original stiffness DMP.

    ``base`` is the 3-channel stiffness DMP with the robot gain applied (the paper's original profile);
    ``pounds`` the band rating; ``k_ref`` (N/m) the mean of ``base``'s rollout, ``f_ref`` (N) the band's
    rated force; ``dt`` the sim step (s).
    """

    arm: Arm
    d0: mjx.Data
    path: Float[Array, "T 3"]
    base: dmp_.DMP
    geometry: BandGeometry = eqx.field(static=True)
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
    """Unconstrained parameters: ``scale (3,)``, ``goal (3,)``, ``weights (3, N)``, ``damping ()``; a
    population (the CMA-ES and grid baselines) stacks them along leading axes ``*pop``."""

    scale: Float[Array, "*pop 3"]
    goal: Float[Array, "*pop 3"]
    weights: Float[Array, "*pop 3 N"]
    damping: Float[Array, "*pop"]


class Profile(eqx.Module):
    """Constrained parameters: per-axis stiffness ``scale (3,)`` (1 = original, 2 = the paper's rule),
    ``goal (3,)`` and forcing ``weights (3, N)`` of the stiffness DMP before that scale (N/m, robot gain
    applied; the applied goal is ``scale * goal``), and the admittance ``damping_ratio``; a population
    stacks them along leading axes ``*pop``."""

    scale: Float[Array, "*pop 3"]
    goal: Float[Array, "*pop 3"]
    weights: Float[Array, "*pop 3 N"]
    damping_ratio: Float[Array, "*pop"]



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
    from ..sim import band, engine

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
    ik = engine.inverse_kinematics(arm, path[0])  # compiled once per scene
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
    from ..sim import band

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



def _check_variations(var: Variations) -> Variations:
    var = Variations(*(as_float_array(n, v) for n, v in zip(Variations._fields, var)))
    shapes = {v.shape for v in var}
    if len(shapes) != 1 or len(next(iter(shapes))) != 1:
        raise ValueError(f"variations must be three (B,) arrays, got shapes {[v.shape for v in var]}.")
    return var
