"""Robot-side control laws for variable-impedance skills: admittance, impedance, pose error and IK, in JAX.

Every function acts on ONE robot (vmap over robots, time steps or targets), is pure and jit-able, works
in float32 by default and keeps float64 under x64 (the output dtype follows the state arguments; gains
are cast to it).

* Admittance (Zhang et al. 2025 eq. 10): ``B_d (xdot - xdot_d) + K_d (x - x_d) = f_ext``, integrated by
  :func:`admittance_step` with explicit Euler; the resulting ``x`` is the commanded reference that an
  inner position servo tracks. :func:`admittance_damping` gives ``B_d`` for a damping ratio.
* Joint-space impedance (the multimodal HSMM paper eq. 14-19), :func:`joint_impedance_torque`:

      ``tau_cmd = K_j (q* - q) + D (qdot* - qdot) + J^T F* + tau_dyn``

  with ``qdot* = J^+ xdot*`` (eq. 15), ``J^+ = J^T (J J^T + 0.001 I)^-1`` (eq. 16, :func:`damped_pinv`),
  ``K_j = J^T diag(k) J`` (eq. 17) and damping gains ``d_i = sigma_i sqrt(k_i)`` (eq. 19). Eq. 18 writes
  ``D = diag(d_i)``, but ``k`` (hence ``d``) has one entry per task-space axis while ``D`` acts on the
  joints, so a diagonal joint matrix of task-space gains is dimensionally inconsistent unless ``J`` is
  square. Here the Cartesian damping is mapped to the joints exactly like the stiffness in eq. 17:
  ``D = J^T diag(sigma * sqrt(k)) J`` (:func:`joint_damping_matrix`).
* Cartesian impedance (Srivastava 2025 eq. 1) with a null-space posture task and gravity compensation,
  :func:`cartesian_impedance_torque`:

      ``tau = J^T (-K e - D xdot) + (I - J^T (J^+)^T) (-k_null (q - q_null) - d_null qdot) + g``.

* :func:`orientation_error` / :func:`pose_error`: the rotation-vector error ``log(R R_des^T)`` in the
  world frame (robust at 0 and pi, differentiable at 0), the ``e`` of the Cartesian law for a 6-D pose.
* :func:`ik_dls`: damped-least-squares inverse kinematics with a fixed iteration count.

Input checks follow :mod:`jaxskill._checks`: wrong shapes raise ``ValueError`` (naming the argument, the
expected and the received shape) at trace time; a negative gain raises ``ValueError`` when its value is
known and an ``eqx.error_if`` runtime error under jit/vmap.

Why written here: the rotation log map and damped least squares are a few lines each that must run inside
scans under jit, vmap and grad. jaxlie (JAX) does the SO(3) part, but brings tyro and typeguard for it;
scipy and pytransform3d (numpy) are the tests' references instead.
"""

from __future__ import annotations

from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float

from ._checks import as_float_array, is_concrete
from ._control_checks import (
    _check_sign,
    _diag_gain,
    _dtype,
    _gain,
    _host,
    _jacobian,
    _kernel,
    _precheck,
    _scalar,
    _shaped,
)

__all__ = ["damped_pinv", "admittance_damping", "admittance_step", "joint_stiffness_matrix",
           "joint_damping_matrix", "joint_impedance_torque", "cartesian_impedance_torque",
           "orientation_error", "pose_error", "IKResult", "ik_dls"]

# sin^2(theta) below which the log map uses its series (theta / sin theta = 1 + s^2/6 + 3 s^4/40 + ...,
# truncation error ~5 s^6 / 112 < 1e-13 here), so its gradient at the identity stays finite.
_SERIES_S2 = 1e-4
# cos(theta) below which the rotation axis is read from the symmetric part of R (near pi the
# antisymmetric part, ~sin(theta), has lost its relative precision).
_NEAR_PI_COS = -0.5


def _apply(gain: jax.Array, v: jax.Array) -> jax.Array:
    """``gain v`` for a scalar, diagonal (vector) or full-matrix gain."""
    return gain @ v if gain.ndim == 2 else gain * v


# ---------------------------------------------------------------------------------------------------
# kinematics helpers


def _gram_solve(jac: jax.Array, damping: jax.Array, rhs: jax.Array) -> jax.Array:
    """``(J J^T + damping I)^-1 rhs``; the matrix is symmetric positive (semi-)definite: Cholesky."""
    gram = jac @ jac.T + damping * jnp.eye(jac.shape[0], dtype=jac.dtype)
    return jax.scipy.linalg.solve(gram, rhs, assume_a="pos")


def damped_pinv(jac, damping=1e-3) -> Float[Array, "n m"]:
    """Damped pseudo-inverse ``J^+ = J^T (J J^T + damping I)^-1`` (the multimodal HSMM paper eq. 16, damping 0.001).

    Args:
        jac: ``(m, n)`` Jacobian (task rows, joint columns).
        damping: ``>= 0`` added to the diagonal of ``J J^T`` (not squared), in the units of ``J J^T``
            (m^2 / rad^2 for a position Jacobian). 0 gives the exact right pseudo-inverse of a full-row-
            rank ``J``; a positive value keeps it bounded near singularities.

    Returns:
        ``(n, m)`` matrix.
    """
    jac, damping = _host("jac", jac), _host("damping", damping)
    return _damped_pinv(jac, damping, checked=_precheck(damping=(damping, False)))


@_kernel()
def _damped_pinv(jac, damping, checked):
    jac = _jacobian(jac)
    damping = _scalar("damping", damping, jac.dtype, strict=False, checked=checked)
    # J^T A^-1 = (A^-1 J)^T because A = J J^T + damping I is symmetric
    return _gram_solve(jac, damping, jac).T


def _null_project(jac: jax.Array, damping: jax.Array, tau: jax.Array) -> jax.Array:
    """``(I - J^T (J^+)^T) tau`` with ``J^+ = damped_pinv(jac, damping)``, without forming n x n matrices."""
    return tau - jac.T @ _gram_solve(jac, damping, jac @ tau)


# ---------------------------------------------------------------------------------------------------
# admittance (Zhang et al. 2025 eq. 10)


def admittance_damping(stiffness, ratio, mass) -> Array:
    """Damping ``B_d = 2 ratio sqrt(stiffness mass)`` that gives damping ratio ``ratio``, elementwise.

    A damping ratio is only defined relative to a mass: ``mass`` is the nominal apparent (virtual) mass
    in kg of the mass-spring-damper ``M xdd + B xd + K x = f`` whose damping ratio is ``ratio``
    (1 = critical). The first-order admittance of :func:`admittance_step` has no mass term; there
    ``B_d`` sets the time constant ``B_d / K_d``.

    Args:
        stiffness: ``K_d`` in N/m (or N m/rad), ``>= 0``; scalar or vector of diagonal gains (for a full
            stiffness matrix the elementwise square root is not the damping of the coupled system).
        ratio: damping ratio, ``> 0``, broadcastable against ``stiffness``.
        mass: apparent mass in kg (or inertia in kg m^2), ``> 0``, broadcastable against ``stiffness``.

    Returns:
        ``B_d`` in N s/m (N m s/rad), of the broadcast shape.
    """
    stiffness, ratio, mass = _host("stiffness", stiffness), _host("ratio", ratio), _host("mass", mass)
    checked = _precheck(stiffness=(stiffness, False), ratio=(ratio, True), mass=(mass, True))
    return _admittance_damping(stiffness, ratio, mass, checked=checked)


@_kernel()
def _admittance_damping(stiffness, ratio, mass, checked):
    stiffness = as_float_array("stiffness", stiffness)
    ratio = as_float_array("ratio", ratio)
    mass = as_float_array("mass", mass)
    if stiffness.ndim > 1:
        raise ValueError(f"stiffness must be a scalar or a vector of diagonal gains (d,), got shape "
                         f"{stiffness.shape}.")
    for name, arr in (("ratio", ratio), ("mass", mass)):
        try:
            jnp.broadcast_shapes(stiffness.shape, arr.shape)
        except ValueError:
            raise ValueError(f"{name} must be a scalar or have shape {stiffness.shape} (the shape of "
                             f"stiffness), got {arr.shape}.") from None
    dtype = _dtype(stiffness, ratio, mass)
    stiffness = _check_sign("stiffness", stiffness.astype(dtype), strict=False, checked=checked)
    ratio = _check_sign("ratio", ratio.astype(dtype), strict=True, checked=checked)
    mass = _check_sign("mass", mass.astype(dtype), strict=True, checked=checked)
    return 2.0 * ratio * jnp.sqrt(stiffness * mass)


def admittance_step(x, x_des, xdot_des, f_ext, stiffness, damping, dt):
    """One explicit-Euler step of the admittance ``B (xdot - xdot_des) + K (x - x_des) = f_ext``.

    Zhang et al. 2025 eq. 10 solved for the velocity, ``xdot = xdot_des + B^-1 (f_ext - K (x - x_des))``, then
    ``x_next = x + dt xdot``. ``x`` is the commanded reference that an inner position servo tracks, so
    the measured external force ``f_ext`` shapes the motion. Explicit Euler is stable for
    ``dt < 2 B / K`` per axis (non-oscillatory below ``B / K``).

    Args:
        x: ``(d,)`` current commanded position (m, or rad for rotational axes).
        x_des: ``(d,)`` desired position.
        xdot_des: ``(d,)`` desired velocity (m/s).
        f_ext: ``(d,)`` external force on the robot (N, or N m).
        stiffness: ``K_d`` ``>= 0``: scalar, ``(d,)`` diagonal or ``(d, d)`` matrix (N/m).
        damping: ``B_d`` ``> 0``: scalar, ``(d,)`` diagonal or ``(d, d)`` matrix (N s/m; a matrix is
            solved, not inverted).
        dt: time step in s, ``> 0``.

    Returns:
        ``(x_next, xdot)``: the next commanded position ``(d,)`` and the velocity ``(d,)`` used.
    """
    args = [_host(n, v) for n, v in (("x", x), ("x_des", x_des), ("xdot_des", xdot_des), ("f_ext", f_ext),
                                     ("stiffness", stiffness), ("damping", damping), ("dt", dt))]
    checked = _precheck(stiffness=(args[4], False), damping=(args[5], True), dt=(args[6], True))
    return _admittance_step(*args, checked=checked)


@_kernel()
def _admittance_step(x, x_des, xdot_des, f_ext, stiffness, damping, dt, checked):
    x = as_float_array("x", x)
    if x.ndim != 1:
        raise ValueError(f"x must have shape (d,), got {x.shape}.")
    d = x.shape[0]
    x_des = as_float_array("x_des", x_des)
    xdot_des = as_float_array("xdot_des", xdot_des)
    f_ext = as_float_array("f_ext", f_ext)
    dtype = _dtype(x, x_des, xdot_des, f_ext)
    x = x.astype(dtype)
    x_des = _shaped("x_des", x_des, (d,), dtype)
    xdot_des = _shaped("xdot_des", xdot_des, (d,), dtype)
    f_ext = _shaped("f_ext", f_ext, (d,), dtype)
    k = _gain("stiffness", stiffness, d, dtype, checked=checked)
    b = _gain("damping", damping, d, dtype, strict=True, checked=checked)
    dt = _scalar("dt", dt, dtype, strict=True, checked=checked)
    rhs = f_ext - _apply(k, x - x_des)
    xdot = xdot_des + (jnp.linalg.solve(b, rhs) if b.ndim == 2 else rhs / b)
    return x + dt * xdot, xdot


# ---------------------------------------------------------------------------------------------------
# joint-space impedance (the multimodal HSMM paper eq. 14-19)


def joint_stiffness_matrix(jac, k) -> Float[Array, "n n"]:
    """Joint stiffness ``K_j = J^T diag(k) J`` (the multimodal HSMM paper eq. 17).

    Args:
        jac: ``(m, n)`` Jacobian.
        k: task-space stiffness ``>= 0``, scalar or ``(m,)`` (N/m, N m/rad).

    Returns:
        ``(n, n)`` joint stiffness (N m/rad).
    """
    jac, k = _host("jac", jac), _host("k", k)
    return _joint_stiffness_matrix(jac, k, checked=_precheck(k=(k, False)))


@_kernel()
def _joint_stiffness_matrix(jac, k, checked):
    jac = _jacobian(jac)
    k = _diag_gain("k", k, jac.shape[0], jac.dtype, checked=checked)
    return (jac.T * k) @ jac


def joint_damping_matrix(jac, k, sigma) -> Float[Array, "n n"]:
    """Joint damping ``D = J^T diag(sigma sqrt(k)) J`` (the multimodal HSMM paper eq. 18-19, mapped like eq. 17).

    The multimodal HSMM paper writes ``D = diag(d_i)`` with ``d_i = sigma_i sqrt(k_i)``; the ``d_i`` are
    task-space gains (one per entry of ``k``), so they are mapped to the joints through the Jacobian as the
    stiffness is.

    Args:
        jac: ``(m, n)`` Jacobian.
        k: task-space stiffness ``>= 0``, scalar or ``(m,)`` (N/m).
        sigma: damping factor ``>= 0``, scalar or ``(m,)``, in sqrt(kg): ``sigma = 2 zeta sqrt(M)`` gives
            damping ratio ``zeta`` for an apparent mass ``M``.

    Returns:
        ``(n, n)`` joint damping (N m s/rad). Its gradient w.r.t. ``k`` is infinite where ``k = 0`` and
        ``sigma > 0`` (square root), as for :func:`joint_impedance_torque`.
    """
    jac, k, sigma = _host("jac", jac), _host("k", k), _host("sigma", sigma)
    return _joint_damping_matrix(jac, k, sigma, checked=_precheck(k=(k, False), sigma=(sigma, False)))


@_kernel()
def _joint_damping_matrix(jac, k, sigma, checked):
    jac = _jacobian(jac)
    m = jac.shape[0]
    k = _diag_gain("k", k, m, jac.dtype, checked=checked)
    sigma = _diag_gain("sigma", sigma, m, jac.dtype, checked=checked)
    return (jac.T * (sigma * jnp.sqrt(k))) @ jac


def joint_impedance_torque(q, qdot, q_des, xdot_des, jac, k, sigma, f_ff=None, tau_dyn=None,
                           damping=1e-3) -> Float[Array, " n"]:
    """Joint-space impedance torque of the multimodal HSMM paper eq. 14-19.

    ``tau = K_j (q_des - q) + D (qdot* - qdot) + J^T f_ff + tau_dyn`` with ``qdot* = J^+ xdot_des``
    (eq. 15-16), ``K_j = J^T diag(k) J`` (eq. 17) and ``D = J^T diag(sigma sqrt(k)) J`` (eq. 18-19, see
    :func:`joint_damping_matrix`). Computed as ``J^T (k J dq + d J dqd + f_ff) + tau_dyn`` (no n x n
    matrices).

    Args:
        q, qdot: ``(n,)`` joint position (rad) and velocity (rad/s).
        q_des: ``(n,)`` desired joint position ``q*``.
        xdot_des: ``(m,)`` desired task velocity ``xdot*`` (m/s, rad/s).
        jac: ``(m, n)`` Jacobian at ``q``.
        k: task stiffness ``>= 0``, scalar or ``(m,)`` (N/m).
        sigma: damping factor ``>= 0``, scalar or ``(m,)`` (sqrt(kg)).
        f_ff: ``(m,)`` feed-forward task force ``F*`` (N); None: no feed-forward term (the multimodal HSMM paper's
            "condition 2").
        tau_dyn: ``(n,)`` dynamics compensation (gravity, Coriolis) in N m; None: zeros.
        damping: pseudo-inverse damping of eq. 16 (0.001).

    Returns:
        ``(n,)`` commanded joint torque (N m).
    """
    names = ("q", "qdot", "q_des", "xdot_des", "jac", "k", "sigma", "f_ff", "tau_dyn", "damping")
    args = [_host(nm, v) for nm, v in zip(names, (q, qdot, q_des, xdot_des, jac, k, sigma, f_ff, tau_dyn, damping))]
    checked = _precheck(k=(args[5], False), sigma=(args[6], False), damping=(args[9], False))
    return _joint_impedance_torque(*args, checked=checked)


@_kernel()
def _joint_impedance_torque(q, qdot, q_des, xdot_des, jac, k, sigma, f_ff, tau_dyn, damping, checked):
    jac = _jacobian(jac)
    m, n = jac.shape
    q = as_float_array("q", q)
    qdot = as_float_array("qdot", qdot)
    q_des = as_float_array("q_des", q_des)
    xdot_des = as_float_array("xdot_des", xdot_des)
    dtype = _dtype(q, qdot, q_des, xdot_des, jac)
    jac = jac.astype(dtype)
    q = _shaped("q", q, (n,), dtype)
    qdot = _shaped("qdot", qdot, (n,), dtype)
    q_des = _shaped("q_des", q_des, (n,), dtype)
    xdot_des = _shaped("xdot_des", xdot_des, (m,), dtype)
    k = _diag_gain("k", k, m, dtype, checked=checked)
    sigma = _diag_gain("sigma", sigma, m, dtype, checked=checked)
    lam = _scalar("damping", damping, dtype, strict=False, checked=checked)
    qdot_star = jac.T @ _gram_solve(jac, lam, xdot_des)  # eq. 15-16
    force = k * (jac @ (q_des - q)) + sigma * jnp.sqrt(k) * (jac @ (qdot_star - qdot))
    if f_ff is not None:
        force = force + _shaped("f_ff", f_ff, (m,), dtype)
    tau = jac.T @ force
    if tau_dyn is not None:
        tau = tau + _shaped("tau_dyn", tau_dyn, (n,), dtype)
    return tau


# ---------------------------------------------------------------------------------------------------
# Cartesian impedance (Srivastava 2025 eq. 1)


def _is_zero(x) -> bool:
    return is_concrete(x) and bool(np.all(np.asarray(x) == 0))


def cartesian_impedance_torque(jac, pos_err, xdot, stiffness, damping, q=None, q_null=None, k_null=0.0,
                               d_null=0.0, gravity=None, null_damping=1e-3, *, qdot=None) -> Float[Array, " n"]:
    """Cartesian impedance torque with null-space posture and gravity terms (Srivastava 2025 eq. 1).

    ``tau = J^T (-K e - D xdot) + (I - J^T (J^+)^T) (-k_null (q - q_null) - d_null qdot) + g``, with
    ``J^+ = damped_pinv(jac, null_damping)``. The projector removes the part of the posture torque that
    would act along the task directions (exactly so as ``null_damping -> 0``), leaving the redundant
    joints to hold ``q_null``.

    Args:
        jac: ``(m, n)`` Jacobian at the current configuration (m = 3 position only, 6 pose).
        pos_err: ``(m,)`` task error ``e = x - x_des`` (m; for a pose, :func:`pose_error`).
        xdot: ``(m,)`` task velocity (m/s, rad/s).
        stiffness: ``K`` ``>= 0``: scalar, ``(m,)`` or ``(m, m)`` (N/m).
        damping: ``D`` ``>= 0``: scalar, ``(m,)`` or ``(m, m)`` (N s/m).
        q, q_null: ``(n,)`` joint position and null-space posture (rad); needed when ``k_null != 0``.
        k_null: posture stiffness ``>= 0`` (N m/rad), scalar or ``(n,)``.
        d_null: posture damping ``>= 0`` (N m s/rad), scalar or ``(n,)``; needs ``qdot``.
        gravity: ``(n,)`` gravity torque ``g`` (N m); None: zeros.
        null_damping: damping of the pseudo-inverse in the projector.
        qdot: ``(n,)`` joint velocity (rad/s) for the ``d_null`` term (keyword only: the task velocity
            ``xdot`` cannot supply it, its pseudo-inverse image lies in the task directions that the
            projector removes).

    Returns:
        ``(n,)`` joint torque (N m).

    Raises:
        ValueError: a null-space gain that is not a known zero without the state it multiplies.
    """
    names = ("jac", "pos_err", "xdot", "stiffness", "damping", "q", "q_null", "k_null", "d_null", "gravity",
             "null_damping", "qdot")
    args = [_host(nm, v) for nm, v in zip(names, (jac, pos_err, xdot, stiffness, damping, q, q_null, k_null, d_null,
                                                  gravity, null_damping, qdot))]
    # whether the posture terms are known zeros is decided here, where the values are visible
    use_k, use_d = not _is_zero(args[7]), not _is_zero(args[8])
    checked = _precheck(stiffness=(args[3], False), damping=(args[4], False), k_null=(args[7], False),
                        d_null=(args[8], False), null_damping=(args[10], False))
    return _cartesian_impedance_torque(*args, use_k=use_k, use_d=use_d, checked=checked)


@_kernel("use_k", "use_d")
def _cartesian_impedance_torque(jac, pos_err, xdot, stiffness, damping, q, q_null, k_null, d_null, gravity,
                                null_damping, qdot, use_k, use_d, checked):
    jac = _jacobian(jac)
    m, n = jac.shape
    pos_err = as_float_array("pos_err", pos_err)
    xdot = as_float_array("xdot", xdot)
    dtype = _dtype(jac, pos_err, xdot)
    jac = jac.astype(dtype)
    pos_err = _shaped("pos_err", pos_err, (m,), dtype)
    xdot = _shaped("xdot", xdot, (m,), dtype)
    K = _gain("stiffness", stiffness, m, dtype, checked=checked)
    D = _gain("damping", damping, m, dtype, checked=checked)
    tau = jac.T @ (-_apply(K, pos_err) - _apply(D, xdot))
    if use_k and (q is None or q_null is None):
        missing = "q" if q is None else "q_null"
        raise ValueError(f"k_null is nonzero (or traced) but {missing} is None; pass q and q_null, or k_null=0.")
    if use_d and qdot is None:
        raise ValueError("d_null is nonzero (or traced) but qdot is None; pass the joint velocity qdot= "
                         "(keyword), or d_null=0.")
    if use_k or use_d:
        posture = jnp.zeros(n, dtype)
        if use_k:
            kn = _diag_gain("k_null", k_null, n, dtype, "joint", checked=checked)
            posture = posture - kn * (_shaped("q", q, (n,), dtype) - _shaped("q_null", q_null, (n,), dtype))
        if use_d:
            dn = _diag_gain("d_null", d_null, n, dtype, "joint", checked=checked)
            posture = posture - dn * _shaped("qdot", qdot, (n,), dtype)
        lam = _scalar("null_damping", null_damping, dtype, strict=False, checked=checked)
        tau = tau + _null_project(jac, lam, posture)
    else:  # still validate what was passed, so a wrong shape is not silently ignored
        for name, v in (("q", q), ("q_null", q_null), ("qdot", qdot)):
            if v is not None:
                _shaped(name, v, (n,), dtype)
        _diag_gain("k_null", k_null, n, dtype, "joint", checked=checked)
        _diag_gain("d_null", d_null, n, dtype, "joint", checked=checked)
    if gravity is not None:
        tau = tau + _shaped("gravity", gravity, (n,), dtype)
    return tau


# ---------------------------------------------------------------------------------------------------
# pose error


def _log_so3(r: jax.Array) -> Float[Array, " 3"]:
    """Rotation vector of the rotation matrix ``r`` (log map), robust at 0 and pi, smooth at 0."""
    eye = jnp.eye(3, dtype=r.dtype)
    v = 0.5 * jnp.stack([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])  # sin(theta) * axis
    c = 0.5 * (jnp.trace(r) - 1.0)  # cos(theta)
    s2 = v @ v
    small = (s2 < _SERIES_S2) & (c > 0)
    near_pi = c < _NEAR_PI_COS
    # theta / sin(theta) = asin(s) / s for theta < pi/2: a series in s^2, smooth at the identity
    series = (1.0 + s2 / 6.0 + 0.075 * s2 * s2) * v
    # generic: theta = atan2(s, c) in [0, pi]; s is bounded away from 0 where this branch is used, the
    # where() keeps the unused branch's sqrt(0) out of the gradient
    s_gen = jnp.sqrt(jnp.where(small | near_pi, 1.0, s2))
    generic = jnp.arctan2(s_gen, c) / s_gen * v
    # near pi: (R + R^T)/2 - c I = (1 - c) a a^T; its largest-diagonal column is parallel to the axis a
    # and the sign comes from v = sin(theta) a (either sign is right at exactly pi)
    sym = 0.5 * (r + r.T) - c * eye
    col = sym[:, jnp.argmax(jnp.diagonal(sym))]
    col = jnp.where(near_pi, col, eye[0])
    axis = col / jnp.linalg.norm(col)
    axis = jnp.where(axis @ v < 0, -axis, axis)
    tiny = jnp.finfo(r.dtype).eps ** 2
    theta_pi = jnp.arctan2(jnp.sqrt(jnp.maximum(s2, tiny)), c)
    return jnp.where(small, series, jnp.where(near_pi, theta_pi * axis, generic))


def orientation_error(R, R_des) -> Float[Array, " 3"]:
    """Rotation-vector error of ``R`` relative to ``R_des``, in the world frame: ``log(R R_des^T)``.

    ``R = exp([e]_x) R_des``: rotating ``R_des`` about the world axis ``e / |e|`` by ``|e|`` rad gives
    ``R``, so ``e`` pairs with world-frame angular velocities (the rotational rows of a geometric
    Jacobian) and ``-K e`` is a restoring torque. ``|e|`` lies in ``[0, pi]``. The log map uses a series
    near 0 (finite gradients at ``R = R_des``) and the symmetric part of ``R R_des^T`` near pi.

    Args:
        R: ``(3, 3)`` current rotation matrix.
        R_des: ``(3, 3)`` desired rotation matrix.

    Returns:
        ``(3,)`` rotation vector in rad.
    """
    return _orientation_error(_host("R", R), _host("R_des", R_des), checked=frozenset())


@_kernel()
def _orientation_error(R, R_des, checked):
    R = as_float_array("R", R)
    R_des = as_float_array("R_des", R_des)
    dtype = _dtype(R, R_des)
    R = _shaped("R", R, (3, 3), dtype)
    R_des = _shaped("R_des", R_des, (3, 3), dtype)
    return _log_so3(R @ R_des.T)


def pose_error(p, R, p_des, R_des) -> Float[Array, " 6"]:
    """Pose error ``(p - p_des, orientation_error(R, R_des))``, ``(6,)``: m then rad (world frame).

    Args:
        p, p_des: ``(3,)`` current and desired positions (m).
        R, R_des: ``(3, 3)`` current and desired rotation matrices.
    """
    args = [_host(nm, v) for nm, v in (("p", p), ("R", R), ("p_des", p_des), ("R_des", R_des))]
    return _pose_error(*args, checked=frozenset())


@_kernel()
def _pose_error(p, R, p_des, R_des, checked):
    p = as_float_array("p", p)
    p_des = as_float_array("p_des", p_des)
    rot = _orientation_error(R, R_des, checked=checked)
    dtype = _dtype(p, p_des, rot)
    p = _shaped("p", p, (3,), dtype)
    p_des = _shaped("p_des", p_des, (3,), dtype)
    return jnp.concatenate([p - p_des, rot.astype(dtype)])


# ---------------------------------------------------------------------------------------------------
# inverse kinematics


class IKResult(eqx.Module):
    """Result of :func:`ik_dls`.

    Attributes:
        q: ``(n,)`` best joint configuration found (rad).
        error: Euclidean norm of the task residual ``target - fk(q)`` at ``q`` (task units).
        converged: ``error <= tol`` (False for an unreachable target or one blocked by joint limits).
    """

    q: Float[Array, " n"]
    error: Float[Array, ""]
    converged: Bool[Array, ""]


def ik_dls(fk: Callable, q0, target, *, n_iter: int = 100, damping=1e-2, step=1.0, tol=1e-4, q_min=None,
           q_max=None) -> IKResult:
    """Damped-least-squares inverse kinematics with a fixed number of iterations.

    Each iteration ``q <- clip(q + step J^T (J J^T + damping I)^-1 (target - fk(q)), q_min, q_max)``
    with ``J = jacfwd(fk)(q)`` (``damping`` enters as in :func:`damped_pinv`). The loop is a
    ``lax.fori_loop`` of ``n_iter`` steps, so the call jits and vmaps over targets or initial guesses;
    the best iterate is returned. An unreachable target is not an exception: it comes back with
    ``converged = False`` and the remaining ``error``.

    Args:
        fk: ``fk(q) -> (m,)`` task vector (e.g. end-effector position), a JAX-differentiable function.
        q0: ``(n,)`` initial guess (rad), clipped to the limits.
        target: ``(m,)`` desired task vector.
        n_iter: number of iterations (static, >= 1).
        damping: ``>= 0``, added to ``J J^T``; bounds the step near singularities.
        step: step size ``> 0`` (1 = full Gauss-Newton-like step).
        tol: ``> 0``; ``converged`` is ``error <= tol``.
        q_min, q_max: joint limits, scalar or ``(n,)`` (None: unbounded); each iterate is clamped.

    Returns:
        :class:`IKResult`.
    """
    if not callable(fk):
        raise TypeError(f"fk must be callable, got {type(fk).__name__}.")
    if isinstance(n_iter, bool) or not isinstance(n_iter, (int, np.integer)) or n_iter < 1:
        raise ValueError(f"n_iter must be an integer >= 1, got {n_iter!r}.")
    names = ("q0", "target", "damping", "step", "tol", "q_min", "q_max")
    args = [_host(nm, v) for nm, v in zip(names, (q0, target, damping, step, tol, q_min, q_max))]
    checked = _precheck(damping=(args[2], False), step=(args[3], True), tol=(args[4], True))
    lo, hi = args[5], args[6]
    if lo is not None and hi is not None and is_concrete(lo) and is_concrete(hi):
        lo_a, hi_a = np.asarray(lo, np.float64), np.asarray(hi, np.float64)
        if lo_a.ndim <= 1 and hi_a.ndim <= 1:  # other shapes: the kernel names the argument
            if not np.all(lo_a <= hi_a):
                raise ValueError(f"q_min must be <= q_max, got q_min={lo_a}, q_max={hi_a}.")
            checked = checked | {"q_min"}
    try:
        hash(fk)
    except TypeError:  # e.g. a module holding arrays: it cannot be a static argument, so op by op as it is
        return _ik_dls_impl(fk, *args, n_iter=int(n_iter), checked=checked)
    # fk is static: the same function object reuses the compiled program
    return _ik_dls(fk, *args, n_iter=int(n_iter), checked=checked)


def _ik_dls_impl(fk, q0, target, damping, step, tol, q_min, q_max, n_iter, checked):
    q0 = as_float_array("q0", q0)
    if q0.ndim != 1:
        raise ValueError(f"q0 must have shape (n,), got {q0.shape}.")
    n = q0.shape[0]
    target = as_float_array("target", target)
    dtype = _dtype(q0, target)
    q0 = q0.astype(dtype)
    out = jax.eval_shape(fk, q0)
    if not hasattr(out, "shape") or len(out.shape) != 1:
        raise ValueError(f"fk must return a 1-D task vector (m,), got {getattr(out, 'shape', type(out))}.")
    target = _shaped("target", target, tuple(out.shape), dtype)
    lam = _scalar("damping", damping, dtype, strict=False, checked=checked)
    step = _scalar("step", step, dtype, strict=True, checked=checked)
    tol = _scalar("tol", tol, dtype, strict=True, checked=checked)
    lo = None if q_min is None else as_float_array("q_min", q_min).astype(dtype)
    hi = None if q_max is None else as_float_array("q_max", q_max).astype(dtype)
    for name, lim in (("q_min", lo), ("q_max", hi)):
        if lim is not None and lim.shape not in ((), (n,)):
            raise ValueError(f"{name} must have shape () or ({n},), got {lim.shape}.")
    if lo is not None and hi is not None and "q_min" not in checked:
        lo = eqx.error_if(lo, jnp.any(~(lo <= hi)), "q_min must be <= q_max.")

    def clamp(q):
        if lo is not None:
            q = jnp.maximum(q, lo)
        if hi is not None:
            q = jnp.minimum(q, hi)
        return q

    def fk_twice(q):
        y = jnp.asarray(fk(q), dtype)
        return y, y

    jac_and_value = jax.jacfwd(fk_twice, has_aux=True)

    def body(_, carry):
        q, best_q, best_err = carry
        jac, y = jac_and_value(q)
        r = target - y
        err = jnp.linalg.norm(r)
        better = err < best_err
        best_q = jnp.where(better, q, best_q)
        best_err = jnp.where(better, err, best_err)
        q = clamp(q + step * (jac.T @ _gram_solve(jac, lam, r)))
        return q, best_q, best_err

    q_start = clamp(q0)
    init = (q_start, q_start, jnp.asarray(jnp.inf, dtype))
    q, best_q, best_err = jax.lax.fori_loop(0, n_iter, body, init)
    err = jnp.linalg.norm(target - jnp.asarray(fk(q), dtype))
    better = err < best_err
    q = jnp.where(better, q, best_q)
    err = jnp.where(better, err, best_err)
    return IKResult(q, err, err <= tol)


_ik_dls = _kernel("fk", "n_iter")(_ik_dls_impl)
