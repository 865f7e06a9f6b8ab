"""Loading an arm on MJX, what a controller observes, and the controlled step as one ``lax.scan``.

A control step follows MuJoCo's ``mj_step1`` / ``mj_step2`` split: position- and velocity-dependent
quantities are computed at the current state (kinematics, site Jacobians, the bias force
``C(q, qdot) qdot + g(q)`` used for gravity and Coriolis compensation), the policy reads them and sets
the joint torques and the external forces on the tool, then actuation, acceleration and the
semi-implicit Euler update run. Native MuJoCo does exactly the same with ``mj_step1``, writing
``ctrl`` / ``qfrc_applied``, and ``mj_step2``; :func:`native_step` is that reference.
"""

from __future__ import annotations

import os
import pathlib
import warnings
from collections.abc import Callable
from typing import TypeAlias

import equinox as eqx
import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from jaxtyping import Array, Float
from mujoco import mjx

from .. import control
from ..platform import FAST_CPU_FLAG, fast_cpu_flag_supported
from . import arms

# mujoco's compiled bindings (MjModel, MjData, mj_*, the mjt* enums) ship no type stubs: pyright sees only the
# package's Python parts, hence the per-line `pyright: ignore[reportAttributeAccessIssue]` on them below.

REQUIRED_SITES = ("ee", "ft")
_warned_cpu_flag = False


def _warn_slow_cpu() -> None:
    """Warn once when MJX will run on XLA:CPU without the fast flag (deep chains run ~100x slower)."""
    global _warned_cpu_flag
    if _warned_cpu_flag or jax.default_backend() != "cpu" or not fast_cpu_flag_supported():
        return
    if FAST_CPU_FLAG not in os.environ.get("XLA_FLAGS", ""):
        _warned_cpu_flag = True
        warnings.warn("MJX is running on the CPU without XLA_FLAGS=" + FAST_CPU_FLAG + "; deep "
                      "kinematic chains then compile and step ~100x slower. Call "
                      "jaxskill.platform.use_fast_cpu_flags() before importing jax (or export the flag).",
                      RuntimeWarning, stacklevel=3)


class Arm(eqx.Module):
    """An arm scene loaded from MJCF: the native model (static), its MJX copy and the names that matter.

    ``model`` is the MJX :class:`mujoco.mjx.Model` (a pytree; batch its fields to vary a scene).
    ``n_arm`` is the number of arm joints (the first ``n_arm`` dofs); scene objects come after.
    """

    model: mjx.Model
    native: mujoco.MjModel = eqx.field(static=True)  # pyright: ignore[reportAttributeAccessIssue]
    n_arm: int = eqx.field(static=True)
    ee_site: int = eqx.field(static=True)
    ft_site: int = eqx.field(static=True)
    tool_body: int = eqx.field(static=True)
    home: tuple = eqx.field(static=True)


def load(source: str = "ur5", *, n_arm: int | None = None, home=None) -> Arm:
    """Load an arm: a shipped name (``'ur5'``, ``'iiwa7'``), a path to an MJCF file or an MJCF string.

    Args:
        source: arm name, file path or XML text.
        n_arm: number of arm joints; default: the number of motors.
        home: the arm's home joint angles ``(n_arm,)`` in rad; default: the shipped arm's home pose
            (when the model is named after one) or ``qpos0``.

    Raises:
        ValueError: the file is missing, the XML does not compile, or the ``ee`` / ``ft`` sites are absent.
    """
    _warn_slow_cpu()
    if source in arms.ARMS:
        native = mujoco.MjModel.from_xml_path(str(arms.xml_path(source)))  # pyright: ignore[reportAttributeAccessIssue]
    elif source.lstrip().startswith("<"):
        try:
            native = mujoco.MjModel.from_xml_string(source)  # pyright: ignore[reportAttributeAccessIssue]
        except ValueError as err:
            raise ValueError(f"source: the MJCF does not compile: {err}") from err
    else:
        path = pathlib.Path(source)
        if not path.is_file():
            raise ValueError(f"source must be one of {sorted(arms.ARMS)}, an MJCF file or MJCF text; "
                             f"no file at {str(path)!r}.")
        native = mujoco.MjModel.from_xml_path(str(path))  # pyright: ignore[reportAttributeAccessIssue]
    for site in REQUIRED_SITES:
        if mujoco.mj_name2id(native, mujoco.mjtObj.mjOBJ_SITE, site) < 0:  # pyright: ignore[reportAttributeAccessIssue]
            raise ValueError(f"source: the MJCF has no site named {site!r}; an arm needs an end-effector "
                             f"site 'ee' and a force/torque-sensor site 'ft'.")
    n_arm = int(native.nu) if n_arm is None else int(n_arm)
    if not 0 < n_arm <= native.nv:
        raise ValueError(f"n_arm must be in [1, {native.nv}], got {n_arm}.")
    if jax.default_backend() == "cpu":
        # MJX's sparse mass-matrix path is an unrolled elimination over the tree, elementwise over the
        # batch; the dense one calls LAPACK per 6x6 matrix. Same physics, 1.1-1.3x the steps/s on XLA:CPU
        # (measured on 2 cores). On a GPU MJX's default (dense for small trees) is kept.
        native.opt.jacobian = mujoco.mjtJacobian.mjJAC_SPARSE  # pyright: ignore[reportAttributeAccessIssue]
    ee = int(mujoco.mj_name2id(native, mujoco.mjtObj.mjOBJ_SITE, "ee"))  # pyright: ignore[reportAttributeAccessIssue]
    ft = int(mujoco.mj_name2id(native, mujoco.mjtObj.mjOBJ_SITE, "ft"))  # pyright: ignore[reportAttributeAccessIssue]
    qpos = np.array(native.qpos0, dtype=float)
    model_name = bytes(native.names).split(b"\x00", 1)[0].decode()  # the model's name comes first
    if home is None and model_name in arms.ARMS:
        home = arms.ARMS[model_name].home
    if home is not None:
        home = np.asarray(home, dtype=float)
        if home.shape != (n_arm,):
            raise ValueError(f"home must have shape ({n_arm},), got {home.shape}.")
        qpos[:n_arm] = home
    return Arm(model=mjx.put_model(native), native=native, n_arm=n_arm, ee_site=ee, ft_site=ft,
               tool_body=int(native.site_bodyid[ee]), home=tuple(float(x) for x in qpos))


def make_data(arm: Arm, qpos=None, qvel=None) -> mjx.Data:
    """An MJX state at ``qpos`` (default ``arm.home``) and ``qvel`` (default zero)."""
    d = mjx.make_data(arm.native)
    qpos = np.asarray(arm.home) if qpos is None else qpos
    qpos = jnp.asarray(qpos, d.qpos.dtype)
    if qpos.shape != d.qpos.shape:
        raise ValueError(f"qpos must have shape {d.qpos.shape}, got {qpos.shape}.")
    d = d.replace(qpos=qpos)
    if qvel is not None:
        d = d.replace(qvel=jnp.asarray(qvel, d.qvel.dtype))
    return d


class Observation(eqx.Module):
    """What a controller sees at one instant (after the position/velocity stage of the step).

    Shapes: ``q, qdot (n_arm,)`` rad, rad/s; ``pos (3,)`` m and ``rot (3, 3)`` of the ``ee`` site;
    ``vel (6,)`` its linear (m/s) and angular (rad/s) velocity in the world frame; ``jac (6, n_arm)``;
    ``bias (n_arm,)`` = C(q, qdot) qdot + g(q) in N·m; ``time`` s.
    """

    q: Float[Array, " n"]
    qdot: Float[Array, " n"]
    pos: Float[Array, "3"]
    rot: Float[Array, "3 3"]
    vel: Float[Array, "6"]
    jac: Float[Array, "6 n"]
    bias: Float[Array, " n"]
    time: Float[Array, ""]


def site_jacobian(arm: Arm, model: mjx.Model, d: mjx.Data, site: int) -> Float[Array, "6 nv"]:
    """Linear (rows 0-2) and angular (rows 3-5) Jacobian of a site (needs the position stage)."""
    jacp, jacr = mjx.jac(model, d, d.site_xpos[site], arm.native.site_bodyid[site])
    return jnp.concatenate([jacp.T, jacr.T], axis=0)


def observe(arm: Arm, model: mjx.Model, d: mjx.Data) -> Observation:
    """The :class:`Observation` of state ``d`` (after ``fwd_position`` and ``fwd_velocity``)."""
    n = arm.n_arm
    jac = site_jacobian(arm, model, d, arm.ee_site)
    return Observation(q=d.qpos[:n], qdot=d.qvel[:n], pos=d.site_xpos[arm.ee_site],
                       rot=d.site_xmat[arm.ee_site].reshape(3, 3), vel=jac @ d.qvel, jac=jac[:, :n],
                       bias=d.qfrc_bias[:n], time=d.time)


def ee_force_to_joints(arm: Arm, model: mjx.Model, d: mjx.Data, force, point=None, body=None):
    """Generalized force (nv,) of a world-frame force (3,) applied at ``point`` on ``body``
    (default: the ``ee`` site on the tool)."""
    point = d.site_xpos[arm.ee_site] if point is None else point
    body = arm.tool_body if body is None else body
    # body: a Python int (the tool body) or an index array; mjx.apply_ft annotates body_id as jax.Array only
    return mjx.apply_ft(model, d, force, jnp.zeros(3, force.dtype), point, body)  # pyright: ignore[reportArgumentType]


# A policy maps (observation, MJX state, its own carry, this step's input) to
# (joint torques (n_arm,), extra generalized force (nv,), new carry, per-step output pytree).
Policy: TypeAlias = Callable


def controlled_step(arm: Arm, model: mjx.Model, d: mjx.Data, policy: Policy, carry, inp):
    """One control step: position and velocity stage, the policy, then actuation and Euler.

    The motors clamp the torques to their ``ctrlrange`` (the published limits), as MuJoCo does.
    """
    d = mjx.fwd_position(model, d)
    d = mjx.fwd_velocity(model, d)
    obs = observe(arm, model, d)
    tau, qfrc, carry, out = policy(obs, d, carry, inp)
    d = d.replace(ctrl=tau.astype(d.ctrl.dtype), qfrc_applied=qfrc.astype(d.qfrc_applied.dtype))
    d = mjx.fwd_actuation(model, d)
    d = mjx.fwd_acceleration(model, d)
    # No constraint rows: the smooth acceleration is the acceleration. (d._impl is MJX's JAX implementation's
    # data, mjx.make_data's default, which has efc_J; pyright sees the union with the C and Warp ones.)
    if d._impl.efc_J.size == 0:  # pyright: ignore[reportAttributeAccessIssue]
        d = d.replace(qacc=d.qacc_smooth)
    else:
        d = mjx.solve(model, d)
    d = mjx.euler(model, d)
    return d, carry, obs, out


def simulate(arm: Arm, model: mjx.Model, d: mjx.Data, policy: Policy, carry, inputs, n_steps: int):
    """Run ``n_steps`` control steps as one ``lax.scan``.

    Args:
        arm, model: the scene (``model`` may differ from ``arm.model`` in batched fields).
        d: initial MJX state.
        policy: see :data:`Policy`.
        carry: the policy's initial carry (e.g. the admittance reference).
        inputs: pytree with leading axis ``n_steps`` (reference samples), or None.
        n_steps: number of steps (``model.opt.timestep`` s each).

    Returns:
        ``(final state, observations, outputs)`` with a leading time axis on the last two.
    """
    def body(state, inp):
        d, c = state
        new, c, obs, out = controlled_step(arm, model, d, policy, c, inp)
        # MJX recomputes some integer tendon fields as int64 under x64; keep the carry's types fixed.
        new = jax.tree.map(lambda a, b: a.astype(b.dtype), new, d)
        return (new, c), (obs, out)

    (d, carry), (obs, out) = jax.lax.scan(body, (d, carry), inputs, length=n_steps)
    return d, obs, out


def native_step(native: mujoco.MjModel, data: mujoco.MjData, policy_np) -> None:  # pyright: ignore[reportAttributeAccessIssue]
    """The native MuJoCo counterpart of :func:`controlled_step` (the test reference).

    ``policy_np(data) -> (ctrl, qfrc_applied)`` reads ``data`` after ``mj_step1``.
    """
    mujoco.mj_step1(native, data)  # pyright: ignore[reportAttributeAccessIssue]
    ctrl, qfrc = policy_np(data)
    data.ctrl[:] = ctrl
    data.qfrc_applied[:] = qfrc
    mujoco.mj_step2(native, data)  # pyright: ignore[reportAttributeAccessIssue]


@eqx.filter_jit
def forward_kinematics(arm: Arm, q, model: mjx.Model | None = None):
    """Position (3,) and rotation (3, 3) of the ``ee`` site at arm joint angles ``q (n_arm,)``."""
    model = arm.model if model is None else model
    d = mjx.make_data(arm.native)
    qpos = jnp.asarray(arm.home, d.qpos.dtype).at[: arm.n_arm].set(q)
    d = mjx.kinematics(model, d.replace(qpos=qpos))
    return d.site_xpos[arm.ee_site], d.site_xmat[arm.ee_site].reshape(3, 3)


@eqx.filter_jit
def inverse_kinematics(arm: Arm, pos, rot=None, q0=None, *, n_iter: int = 60, tol: float = 1e-4,
                       damping: float = 1e-4, model: mjx.Model | None = None) -> control.IKResult:
    """Joint angles that put the ``ee`` site at ``pos (3,)`` with orientation ``rot (3, 3)`` (default:
    the home orientation), by damped least squares from ``q0`` (default: home): ``n_iter`` steps
    ``q += J^T (J J^T + damping I)^-1 e`` with MJX's analytic site Jacobian (cheaper to compile than
    differentiating the kinematics). An unreachable target comes back with ``converged = False`` and
    the remaining pose error (m and rad together) in ``error``; check it."""
    model = arm.model if model is None else model
    n = arm.n_arm
    q0 = jnp.asarray(arm.home[:n]) if q0 is None else jnp.asarray(q0)
    if q0.shape != (n,):
        raise ValueError(f"q0 must have shape ({n},), got {q0.shape}.")
    pos = jnp.asarray(pos, q0.dtype)
    if pos.shape != (3,):
        raise ValueError(f"pos must have shape (3,), got {pos.shape}.")
    if rot is None:
        rot = forward_kinematics(arm, jnp.asarray(arm.home[:n], q0.dtype), model)[1]
    d0 = mjx.make_data(arm.native)
    qpos0 = jnp.asarray(arm.home, d0.qpos.dtype)

    def residual(q):
        d = d0.replace(qpos=qpos0.at[:n].set(q.astype(qpos0.dtype)))
        d = mjx.com_pos(model, mjx.kinematics(model, d))
        r = d.site_xmat[arm.ee_site].reshape(3, 3)
        e = jnp.concatenate([pos - d.site_xpos[arm.ee_site], -control.orientation_error(r, rot)])
        return e.astype(q.dtype), site_jacobian(arm, model, d, arm.ee_site)[:, :n].astype(q.dtype)

    def step(_, q):
        e, jac = residual(q)
        return q + control.damped_pinv(jac, damping) @ e

    q = jax.lax.fori_loop(0, n_iter, step, q0)
    err = jnp.linalg.norm(residual(q)[0])
    return control.IKResult(q=q, error=err, converged=err <= tol)


@eqx.filter_jit
def ik_path(arm: Arm, path, rot=None, *, every: int = 5, model: mjx.Model | None = None):
    """Joint angles ``(T, n_arm)`` along a tool path ``(T, 3)`` (orientation ``rot``, default home) by
    warm-started IK on every ``every``-th sample, linearly interpolated between; also returns whether
    every solve converged (an unreachable stretch of the path is flagged, not hidden)."""
    idx = np.unique(np.append(np.arange(0, path.shape[0], every), path.shape[0] - 1))
    coarse = path[idx]
    if rot is None:
        rot = forward_kinematics(arm, jnp.asarray(arm.home[: arm.n_arm]), model)[1]

    def solve(q_prev, p):
        res = inverse_kinematics(arm, p, rot, q_prev, n_iter=20, model=model)
        return res.q, (res.q, res.converged)

    # The first point is solved from home by repeating it, so one compiled solve serves the whole path.
    n_lead = 3
    q0 = jnp.asarray(arm.home[: arm.n_arm], path.dtype)
    _, (qs, ok) = jax.lax.scan(solve, q0, jnp.concatenate([jnp.repeat(coarse[:1], n_lead, 0), coarse]))
    qs, ok = qs[n_lead:], ok[n_lead:]
    t = jnp.arange(path.shape[0], dtype=qs.dtype)
    q = jax.vmap(lambda col: jnp.interp(t, jnp.asarray(idx, qs.dtype), col), in_axes=1, out_axes=1)(qs)
    return q, jnp.all(ok)


def batched_model(model: mjx.Model, **fields):
    """A model with some fields batched, and the ``in_axes`` pytree that vmaps over exactly those.

    ``fields`` maps MJX model field names to arrays with a leading batch axis (e.g.
    ``tendon_stiffness=(B, ntendon)``, ``body_mass=(B, nbody)``), as mujoco_playground's domain
    randomization does. Use as ``jax.vmap(f, in_axes=(axes, ...))(batched, ...)``.
    """
    if not fields:
        raise ValueError("batched_model needs at least one field to batch.")
    sizes = set()
    for name, value in fields.items():
        if not hasattr(model, name):
            raise ValueError(f"model has no field {name!r}.")
        ref = jnp.shape(getattr(model, name))
        value = jnp.asarray(value)
        if value.shape[1:] != ref:
            raise ValueError(f"{name} must have shape (B,) + {ref}, got {value.shape}.")
        sizes.add(value.shape[0])
    if len(sizes) != 1:
        raise ValueError(f"all batched fields need the same batch size, got {sorted(sizes)}.")
    axes = jax.tree.map(lambda _: None, model)
    axes = axes.tree_replace({name: 0 for name in fields})
    batched = model.tree_replace({name: jnp.asarray(v, getattr(model, name).dtype) for name, v in fields.items()})
    return batched, axes


def sharded_vmap(fn, in_axes):
    """``jit(vmap(fn, in_axes))`` with the batch split over every device JAX sees: :func:`jaxskill.scale.sharded`
    (a 1-D ``"batch"`` mesh, the batch padded to a multiple of the device count and the padding cut off).
    ``in_axes`` has one entry per positional argument: 0 (the whole pytree is batched on its leading axis)
    or None (replicated).

    On XLA:CPU one device spreads the tiny ops of an MJX step badly over its threads; declaring one host
    device per core (``use_fast_cpu_flags(host_devices=...)``) and sharding the batch runs ~2x faster on
    2 cores. On GPUs the same call spreads the batch over the cards.
    """
    from .. import scale

    in_axes = tuple(in_axes)
    if any(ax not in (0, None) for ax in in_axes):
        raise ValueError(f"in_axes entries must be 0 or None, got {in_axes}.")
    return scale.sharded(fn, in_axes)
