"""The wrist tools of the wrist-stiffness paper ("Estimating Human Wrist Stiffness during a Tooling Task", MDPI):
:func:`wrist_angles` (eq. 1: ``q_RU = atan2(R13, R11)``, ``q_FE = arcsin(-R12)``, ``q_PS = atan2(-R32, R22)``),
:func:`wrench_to_wrist` (eq. 2-3: ``F_W = R R0 F_L``, ``T_W = R R0 ([delta x] F_L + T_L)``) and
:func:`fit_joint_impedance` (eq. 6-7: ``T_i = T_avg + k q_i (+ b qdot_i)`` by least squares, one mean torque
``T_avg`` per period of the movement; :class:`JointImpedanceFit`). Each checks its inputs on the host and runs
one jitted kernel.
"""

from __future__ import annotations

import functools
import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float

from .._checks import as_float_array
from .ols import fit_impedance

__all__ = ["wrist_angles", "wrench_to_wrist", "JointImpedanceFit", "fit_joint_impedance"]


def wrist_angles(R) -> Float[Array, "... 3"]:
    """Wrist angles ``[q_RU, q_FE, q_PS]`` (rad) from the hand rotation ``R`` ``(..., 3, 3)`` (the wrist-stiffness
    paper eq. 1).

    ``q_RU = atan2(R13, R11)``, ``q_FE = arcsin(-R12)``, ``q_PS = atan2(-R32, R22)``: the sequence
    ``R = R_x(-q_PS) R_z(q_FE) R_y(q_RU)`` (PS most proximal, RU most distal).
    """
    R = as_float_array("R", R, min_ndim=2)
    if R.shape[-2:] != (3, 3):
        raise ValueError(f"R must have shape (..., 3, 3), got {R.shape}.")
    return _wrist_angles_kernel(R)


@jax.jit
def _wrist_angles_kernel(R):
    ru = jnp.arctan2(R[..., 0, 2], R[..., 0, 0])
    fe = jnp.arcsin(jnp.clip(-R[..., 0, 1], -1.0, 1.0))
    ps = jnp.arctan2(-R[..., 2, 1], R[..., 1, 1])
    return jnp.stack([ru, fe, ps], axis=-1)


def _skew(v):
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    o = jnp.zeros_like(x)
    return jnp.stack([jnp.stack([o, -z, y], -1), jnp.stack([z, o, -x], -1), jnp.stack([-y, x, o], -1)], -2)


def wrench_to_wrist(wrench, R, R0, delta) -> Float[Array, "... 6"]:
    """Loadcell wrench ``[F, T]`` ``(..., 6)`` to wrist coordinates (the wrist-stiffness paper eq. 2).

    ``F_W = R R0 F_L`` and ``T_W = R R0 [delta x] F_L + R R0 T_L``, with ``R`` ``(..., 3, 3)`` the hand
    rotation, ``R0`` ``(3, 3)`` the loadcell-to-hand rotation and ``delta`` ``(3,)`` the loadcell-to-hand
    displacement (m). The anatomical joint torques ``[T_RU, T_FE, T_PS]`` are ``out[..., 3:]`` (eq. 3).
    """
    wrench = as_float_array("wrench", wrench, min_ndim=1)
    R = as_float_array("R", R, min_ndim=2)
    R0 = as_float_array("R0", R0, min_ndim=2)
    delta = as_float_array("delta", delta, min_ndim=1)
    if wrench.shape[-1] != 6:
        raise ValueError(f"wrench must have shape (..., 6), got {wrench.shape}.")
    if R.shape[-2:] != (3, 3) or R0.shape[-2:] != (3, 3):
        raise ValueError(f"R and R0 must end in (3, 3), got {R.shape} and {R0.shape}.")
    if delta.shape[-1] != 3:
        raise ValueError(f"delta must have shape (3,), got {delta.shape}.")
    return _wrench_kernel(wrench, R, R0, delta)


@jax.jit
def _wrench_kernel(wrench, R, R0, delta):
    rr0 = R @ R0
    f_l, t_l = wrench[..., :3], wrench[..., 3:]
    f_w = jnp.einsum("...ij,...j->...i", rr0, f_l)
    t_w = jnp.einsum("...ij,...j->...i", rr0, jnp.cross(jnp.broadcast_to(delta, f_l.shape), f_l) + t_l)
    return jnp.concatenate([f_w, t_w], axis=-1)


class JointImpedanceFit(eqx.Module):
    """The wrist-stiffness paper eq. 6 / 7 result: ``k`` (N m/rad), ``b`` (N m s/rad; 0 for eq. 7), ``t_avg`` ``(...,
    P)``
    the mean torque of each period (N m), ``r2`` and ``well_posed`` flags (batch shape ``(...)``)."""

    k: Float[Array, "..."]
    b: Float[Array, "..."]
    t_avg: Float[Array, "... periods"]
    r2: Float[Array, "..."]
    well_posed: Bool[Array, "..."]


def fit_joint_impedance(torque, q, qdot=None, *, period: int | None = None) -> JointImpedanceFit:
    """Joint stiffness (and damping) from torque and angle, the wrist-stiffness paper eq. 6 (with ``qdot``) or eq. 7.

    ``T_i = T_avg + k q_i (+ b qdot_i)``, where ``T_avg`` is the mean torque over one period of the
    movement (it absorbs the overlaid torque ``T_0`` and ``k q_0``). With ``period`` (samples), each
    period gets its own ``T_avg`` (signals are de-meaned within each period before the pooled fit),
    which also removes slow drifts of a human's overlaid torque; without, one ``T_avg`` for the trial.

    Args:
        torque: ``(..., T)`` joint torque, N m.
        q: ``(..., T)`` joint angle, rad.
        qdot: optional ``(..., T)`` angular velocity, rad/s (eq. 6); None for the elastic model (eq. 7).
        period: samples per period, or None.
    """
    torque = as_float_array("torque", torque, min_ndim=1)
    q = as_float_array("q", q, min_ndim=1)
    if q.shape != torque.shape:
        raise ValueError(f"q must have the shape of torque {torque.shape}, got {q.shape}.")
    if qdot is not None:
        qdot = as_float_array("qdot", qdot, min_ndim=1)
        if qdot.shape != torque.shape:
            raise ValueError(f"qdot must have the shape of torque {torque.shape}, got {qdot.shape}.")
    n = torque.shape[-1]
    if period is None:
        period = n
    if not isinstance(period, (int, np.integer)) or not 3 <= period <= n:
        raise ValueError(f"period must be an integer number of samples in [3, {n}], got {period!r}.")
    return _joint_fit_kernel(torque, q, qdot, period=int(period))


@functools.partial(jax.jit, static_argnames=("period",))
def _joint_fit_kernel(torque, q, qdot, *, period: int) -> JointImpedanceFit:
    n = torque.shape[-1]
    n_periods = math.ceil(n / period)
    seg = jnp.arange(n) // period
    counts = jnp.bincount(seg, length=n_periods).astype(torque.dtype)

    def period_mean(x):
        sums = jnp.einsum("...t,tp->...p", x, jax.nn.one_hot(seg, n_periods, dtype=x.dtype))
        return sums / counts

    def demean(x):
        return x - period_mean(x)[..., seg]

    disp = demean(q)
    vel = demean(qdot) if qdot is not None else jnp.zeros_like(disp)
    fit = fit_impedance(demean(torque), jnp.zeros_like(disp), vel, disp,
                        model="bk" if qdot is not None else "k")
    t_avg = period_mean(torque) - fit.K[..., None] * period_mean(q)
    if qdot is not None:
        t_avg = t_avg - fit.B[..., None] * period_mean(qdot)
    return JointImpedanceFit(k=fit.K, b=fit.B, t_avg=t_avg, r2=fit.r2, well_posed=fit.well_posed)
