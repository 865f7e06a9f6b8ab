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

__all__ = ["damped_pinv", "admittance_damping", "admittance_step", "joint_stiffness_matrix",
           "joint_damping_matrix", "joint_impedance_torque", "cartesian_impedance_torque",
           "orientation_error", "pose_error", "IKResult", "ik_dls"]

# sin^2(theta) below which the log map uses its series (theta / sin theta = 1 + s^2/6 + 3 s^4/40 + ...,
# truncation error ~5 s^6 / 112 < 1e-13 here), so its gradient at the identity stays finite.
_SERIES_S2 = 1e-4
# cos(theta) below which the rotation axis is read from the symmetric part of R (near pi the
# antisymmetric part, ~sin(theta), has lost its relative precision).
_NEAR_PI_COS = -0.5


# ---------------------------------------------------------------------------------------------------
# input checks


def _dtype(*arrays) -> jnp.dtype:
    return jnp.result_type(*arrays)


def _shaped(name: str, x, shape: tuple, dtype) -> jax.Array:
    """``x`` as a ``dtype`` array of exactly ``shape`` (ValueError naming both shapes otherwise)."""
    arr = as_float_array(name, x)
    if arr.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {arr.shape}.")
    return arr.astype(dtype)


def _jacobian(jac) -> jax.Array:
    jac = as_float_array("jac", jac)
    if jac.ndim != 2 or 0 in jac.shape:
        raise ValueError(f"jac must be a 2-D (m, n) matrix (task rows, joint columns), got shape {jac.shape}.")
    return jac


def _check_sign(name: str, g: jax.Array, *, strict: bool) -> jax.Array:
    """Non-negative (``strict``: positive) entries; a 2-D gain needs a PSD (PD) symmetric part.

    Concrete values raise ValueError. Traced ones go through ``eqx.error_if``; for a traced matrix only
    its diagonal is tested (a cheap necessary condition: no eigendecomposition in the control loop).
    """
    word = "positive" if strict else "non-negative"
    if is_concrete(g):
        a = np.asarray(g, np.float64)
        if a.ndim == 2:
            if not np.all(np.isfinite(a)):
                raise ValueError(f"{name} must be finite, got {a}.")
            eig = np.linalg.eigvalsh(0.5 * (a + a.T))
            # a PSD matrix built in floating point (e.g. J^T K J) may show eigenvalues of -eps * scale
            tol = 1e-6 * max(1.0, float(np.max(np.abs(eig))))
            ok = eig.min() > 0 if strict else eig.min() >= -tol
            if not ok:
                kind = "positive-definite" if strict else "positive semi-definite"
                raise ValueError(f"{name} must have a {kind} symmetric part, got eigenvalues {eig}.")
        elif not np.all(a > 0 if strict else a >= 0):  # also rejects NaN
            raise ValueError(f"{name} must be {word} and finite, got {a}.")
        return g
    entries = jnp.diagonal(g) if g.ndim == 2 else g
    bad = ~(entries > 0) if strict else ~(entries >= 0)
    return eqx.error_if(g, jnp.any(bad), f"{name} must be {word} (and finite).")


def _scalar(name: str, x, dtype, *, strict: bool) -> jax.Array:
    arr = as_float_array(name, x)
    if arr.ndim != 0:
        raise ValueError(f"{name} must be a scalar, got shape {arr.shape}.")
    return _check_sign(name, arr.astype(dtype), strict=strict)


def _gain(name: str, g, d: int, dtype, *, strict: bool = False) -> jax.Array:
    """A gain for a ``d``-vector: scalar (isotropic), ``(d,)`` (diagonal) or ``(d, d)`` (full matrix)."""
    arr = as_float_array(name, g)
    if arr.shape not in ((), (d,), (d, d)):
        raise ValueError(f"{name} must have shape (), ({d},) or ({d}, {d}), got {arr.shape}.")
    return _check_sign(name, arr.astype(dtype), strict=strict)


def _diag_gain(name: str, g, m: int, dtype, per: str = "task axis") -> jax.Array:
    """A diagonal gain: scalar or ``(m,)`` (one entry per ``per``), non-negative."""
    arr = as_float_array(name, g)
    if arr.shape not in ((), (m,)):
        raise ValueError(f"{name} must have shape () or ({m},) (one entry per {per}), got {arr.shape}.")
    return _check_sign(name, arr.astype(dtype), strict=False)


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
    jac = _jacobian(jac)
    damping = _scalar("damping", damping, jac.dtype, strict=False)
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
    stiffness = _check_sign("stiffness", stiffness.astype(dtype), strict=False)
    ratio = _check_sign("ratio", ratio.astype(dtype), strict=True)
    mass = _check_sign("mass", mass.astype(dtype), strict=True)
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
    k = _gain("stiffness", stiffness, d, dtype)
    b = _gain("damping", damping, d, dtype, strict=True)
    dt = _scalar("dt", dt, dtype, strict=True)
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
    jac = _jacobian(jac)
    k = _diag_gain("k", k, jac.shape[0], jac.dtype)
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
    jac = _jacobian(jac)
    m = jac.shape[0]
    k = _diag_gain("k", k, m, jac.dtype)
    sigma = _diag_gain("sigma", sigma, m, jac.dtype)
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
    k = _diag_gain("k", k, m, dtype)
    sigma = _diag_gain("sigma", sigma, m, dtype)
    lam = _scalar("damping", damping, dtype, strict=False)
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
    jac = _jacobian(jac)
    m, n = jac.shape
    pos_err = as_float_array("pos_err", pos_err)
    xdot = as_float_array("xdot", xdot)
    dtype = _dtype(jac, pos_err, xdot)
    jac = jac.astype(dtype)
    pos_err = _shaped("pos_err", pos_err, (m,), dtype)
    xdot = _shaped("xdot", xdot, (m,), dtype)
    K = _gain("stiffness", stiffness, m, dtype)
    D = _gain("damping", damping, m, dtype)
    tau = jac.T @ (-_apply(K, pos_err) - _apply(D, xdot))

    use_k, use_d = not _is_zero(k_null), not _is_zero(d_null)
    if use_k and (q is None or q_null is None):
        missing = "q" if q is None else "q_null"
        raise ValueError(f"k_null is nonzero (or traced) but {missing} is None; pass q and q_null, or k_null=0.")
    if use_d and qdot is None:
        raise ValueError("d_null is nonzero (or traced) but qdot is None; pass the joint velocity qdot= "
                         "(keyword), or d_null=0.")
    if use_k or use_d:
        posture = jnp.zeros(n, dtype)
        if use_k:
            kn = _diag_gain("k_null", k_null, n, dtype, "joint")
            posture = posture - kn * (_shaped("q", q, (n,), dtype) - _shaped("q_null", q_null, (n,), dtype))
        if use_d:
            dn = _diag_gain("d_null", d_null, n, dtype, "joint")
            posture = posture - dn * _shaped("qdot", qdot, (n,), dtype)
        lam = _scalar("null_damping", null_damping, dtype, strict=False)
        tau = tau + _null_project(jac, lam, posture)
    else:  # still validate what was passed, so a wrong shape is not silently ignored
        for name, v in (("q", q), ("q_null", q_null), ("qdot", qdot)):
            if v is not None:
                _shaped(name, v, (n,), dtype)
        _diag_gain("k_null", k_null, n, dtype, "joint")
        _diag_gain("d_null", d_null, n, dtype, "joint")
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
    p = as_float_array("p", p)
    p_des = as_float_array("p_des", p_des)
    rot = orientation_error(R, R_des)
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
    lam = _scalar("damping", damping, dtype, strict=False)
    step = _scalar("step", step, dtype, strict=True)
    tol = _scalar("tol", tol, dtype, strict=True)
    lo = None if q_min is None else as_float_array("q_min", q_min).astype(dtype)
    hi = None if q_max is None else as_float_array("q_max", q_max).astype(dtype)
    for name, lim in (("q_min", lo), ("q_max", hi)):
        if lim is not None and lim.shape not in ((), (n,)):
            raise ValueError(f"{name} must have shape () or ({n},), got {lim.shape}.")
    if lo is not None and hi is not None:
        if is_concrete(lo) and is_concrete(hi):
            if not np.all(np.asarray(lo) <= np.asarray(hi)):
                raise ValueError(f"q_min must be <= q_max, got q_min={np.asarray(lo)}, q_max={np.asarray(hi)}.")
        else:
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
