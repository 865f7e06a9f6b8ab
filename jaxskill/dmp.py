"""Discrete dynamic movement primitives for motion and stiffness, in JAX.

All three formulations share the canonical system ``s(t) = exp(-alpha_z t / tau)`` (Zhang et al. 2025 eq. 2,
the adaptive-skills paper eq. 12; ``s(tau) = 0.01``) and a critically damped transformation system written for the
position ``x`` of each channel as

    ``tau^2 xdd = K (g - x) - D tau xd + A(s)``,  with ``D = 2 sqrt(K)``,

where the forcing acceleration ``A`` differs:

* ``"park"`` (Zhang et al. 2025 eq. 1, Park et al. 2008): ``A = -K (g - x0) s + K f(s)``;
* ``"ijspeert"`` (the adaptive-skills paper eq. 10): ``A = (g - x0) f(s)``; the forcing term vanishes when the start
  equals the goal;
* ``"movement_primitives"``: the ``DMP`` class of the movement_primitives package: ``K = 156.25``
  (alpha_y = 25, beta_y = 6.25), ``A = f(s)``, derivatives by ``numpy.gradient`` with zero final velocity
  and acceleration, one ridge solve through a pseudo-inverse, and its Euler (1 ms sub-steps) and RK4
  integrators, so trajectories match that package.

``f(s) = s sum_i w_i psi_i(s) / sum_i psi_i(s)`` (the adaptive-skills paper eq. 13-14; Zhang et al. 2025
eq. 3 with the phase factor that makes the forcing term vanish at the goal),
``psi_i(s) = exp(-h_i (s - c_i)^2)``, centres at equally spaced times, widths so that neighbouring
kernels overlap at 0.8. Zhang et al.'s eq. 4 divides the target by ``(g - x0)``, which belongs to the
Ijspeert form; for the Park form the consistent target is
``f = (tau^2 xdd + D tau xd - K (g - x)) / K + (g - x0) s``, used here.

A demonstration of motion and stiffness is one multi-channel DMP (the adaptive-skills paper eq. 18-20):
channels share the phase, so they stay synchronized under any change of duration.

Written here rather than taken from a DMP package: movement_primitives and pydmps are numpy (no ``jit``,
``vmap`` over demonstrations or gradients through a rollout, which the tuning needs), and neither has
the Park form; the movement_primitives formulation is reproduced and tested against that package.
"""

from __future__ import annotations

import functools
import math
import warnings
from typing import cast

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ._checks import as_float_array, check_choice, check_finite, check_positive, is_concrete

__all__ = ["DMP", "fit", "rollout", "basis", "phase", "scale_channels", "select_channels", "save", "load",
           "FORMULATIONS"]

FORMULATIONS = ("park", "ijspeert", "movement_primitives")
_ALPHA_Z = -math.log(0.01)
_OVERLAP = 0.8
_MP_K = 25.0 * 6.25


class DMP(eqx.Module):
    """A fitted DMP.

    Attributes:
        weights: ``(..., D, N)`` forcing-term weights (leading axes: a batch of demonstrations).
        start: ``(..., D)`` start position.
        goal: ``(..., D)`` goal position.
        tau: duration in s (a scalar, shared by a batch fitted at once, or one per item).
        stiffness: ``(..., D)`` transformation-system stiffness ``K`` (damping is ``2 sqrt(K)``).
        formulation: ``"park"``, ``"ijspeert"`` or ``"movement_primitives"`` (static).
        overlap: value of a kernel at its neighbours' centres (static; sets the widths).
    """

    weights: Float[Array, "*batch D N"]
    start: Float[Array, "*batch D"]
    goal: Float[Array, "*batch D"]
    tau: Float[Array, "*#batch"]
    stiffness: Float[Array, "*batch D"]
    formulation: str = eqx.field(static=True)
    overlap: float = eqx.field(static=True, default=0.8)

    @property
    def n_basis(self) -> int:
        return self.weights.shape[-1]


@jax.jit
def phase(t, tau):
    """Canonical system ``s(t) = exp(-alpha_z t / tau)`` with ``s(tau) = 0.01``."""
    return jnp.exp(-_ALPHA_Z * jnp.asarray(t) / tau)


def _centres_widths(n_basis: int, overlap: float = _OVERLAP):
    """Kernel centres in phase at equally spaced times in [0, tau], and widths (independent of tau)."""
    c = np.exp(-_ALPHA_Z * np.linspace(0.0, 1.0, n_basis))
    h = np.empty(n_basis)
    h[:-1] = -math.log(overlap) / np.diff(c) ** 2
    h[-1] = h[-2]
    return c, h


@functools.partial(jax.jit, static_argnames=("n_basis", "overlap"))
def basis(s, n_basis: int, overlap: float = _OVERLAP):
    """Phase-weighted normalized kernels ``s psi_i(s) / sum_j psi_j(s)``, shape ``s.shape + (N,)``."""
    c, h = _centres_widths(n_basis, overlap)
    s = jnp.asarray(s)
    psi = jnp.exp(-jnp.asarray(h, s.dtype) * (s[..., None] - jnp.asarray(c, s.dtype)) ** 2)
    return s[..., None] * psi / jnp.sum(psi, axis=-1, keepdims=True)


@functools.lru_cache(maxsize=64)
def _ridge_projection(n: int, dt: float, n_basis: int, overlap: float, reg: float, pinv: bool) -> np.ndarray:
    """``P`` ``(N, T)`` with ridge weights ``w = P F`` for the ``T`` samples of a demonstration, float64.

    ``pinv``: movement_primitives' ``pinv(X^T X + reg I) X^T``; otherwise ``(X^T X + (reg + 1e-10) I)^-1 X^T``.
    """
    tau = (n - 1) * dt
    s = np.exp(-_ALPHA_Z * np.arange(n) * dt / tau)
    c, h = _centres_widths(n_basis, overlap)
    psi = np.exp(-h * (s[:, None] - c) ** 2)
    x = s[:, None] * psi / psi.sum(axis=1, keepdims=True)  # basis(s), (T, N)
    gram = x.T @ x
    if pinv:
        return np.linalg.pinv(gram + reg * np.eye(n_basis)) @ x.T
    return np.linalg.solve(gram + (reg + 1e-10) * np.eye(n_basis), x.T)


def _forcing_amplitude(formulation, k, start, goal):
    """``A(s) = scale * (s Phi w) + offset * s`` per channel: returns (scale, offset)."""
    if formulation == "park":
        return k, -k * (goal - start)
    if formulation == "ijspeert":
        return goal - start, jnp.zeros_like(goal)
    return jnp.ones_like(goal), jnp.zeros_like(goal)


def fit(y, dt: float, *, n_basis: int = 50, formulation: str = "park", reg: float = 0.0,
        method: str = "ridge", stiffness: float | None = None, overlap: float | None = None) -> DMP:
    """Fit a DMP to one demonstration ``y`` ``(T, D)`` sampled every ``dt`` seconds.

    Args:
        y: demonstration ``(T, D)`` (or ``(T,)``), or a batch ``(..., T, D)`` of equally long ones, which
            share the design matrix and are fitted in one matmul (the DMP then has batch axes).
        dt: sample period, s.
        n_basis: number of kernels N.
        formulation: ``"park"``, ``"ijspeert"`` or ``"movement_primitives"``.
        reg: ridge regularization (>= 0).
        method: ``"ridge"`` (one regularized least-squares solve for all kernels) or ``"lwr"``
            (locally weighted regression, Zhang et al. 2025: each weight fitted independently with its kernel as
            the weighting).
        stiffness: transformation-system ``K`` (default 156.25, movement_primitives' alpha_y * beta_y;
            ignored for that formulation).
        overlap: kernel value at the neighbouring centres (default 0.8 for ridge, as movement_primitives;
            0.1 for LWR, whose independent local fits need narrow kernels).

    Returns:
        A :class:`DMP` with ``tau = (T - 1) dt``.
    """
    # Checks on the host (shapes, options, and values where y is concrete), then one compiled program per
    # shape and options (_fit_kernel); run op by op, a fit compiled hundreds of small programs.
    check_choice("formulation", formulation, set(FORMULATIONS))
    check_choice("method", method, {"ridge", "lwr"})
    check_positive("dt", dt)
    if not (math.isfinite(reg) and reg >= 0):  # written so that NaN fails too
        raise ValueError(f"reg must be a finite number >= 0, got {reg}.")
    if not isinstance(n_basis, (int, np.integer)) or n_basis < 2:
        raise ValueError(f"n_basis must be an integer >= 2, got {n_basis!r}.")
    y = as_float_array("y", y, min_ndim=1)
    # A batch (..., T, D) of equally long demonstrations shares the phase and the design matrix: every
    # step of the kernel broadcasts over the leading axes, and one matmul fits them all.
    shape = y.shape + (1,) if y.ndim == 1 else y.shape
    n, n_ch = shape[-2:]
    if n < max(n_basis, 3):
        raise ValueError(f"y has {n} samples, fewer than n_basis = {n_basis} (and at least 3 are needed).")
    concrete = is_concrete(y)
    if concrete:
        check_finite("y", y)  # traced: checked inside the kernel
    if formulation == "movement_primitives" and method != "ridge":
        raise ValueError("formulation 'movement_primitives' uses one ridge solve; pass method='ridge'.")
    if formulation == "ijspeert" and concrete:
        y_np = np.asarray(y).reshape(shape)
        start, goal = y_np[..., 0, :], y_np[..., -1, :]
        same = np.isclose(goal, start, rtol=0, atol=1e-9 * (1 + np.abs(goal)))
        if np.any(same):
            channels = np.flatnonzero(same.reshape(-1, n_ch).any(axis=0)).tolist()
            warnings.warn(
                f"ijspeert DMP: start equals goal on channel(s) {channels}; the forcing term (g - x0) f(s) "
                "vanishes there, so the shape cannot be learned (its weights are set to 0 and the channel rolls "
                "out as a constant). Use formulation='park' or 'movement_primitives' for such channels.",
                stacklevel=2)
    if overlap is None:
        overlap = _OVERLAP if method == "ridge" else 0.1
    if formulation == "movement_primitives" and overlap != _OVERLAP:
        raise ValueError(f"formulation 'movement_primitives' uses overlap {_OVERLAP}, got {overlap}.")
    if not 0 < overlap < 1:
        raise ValueError(f"overlap must lie in (0, 1), got {overlap}.")
    k = _MP_K if (stiffness is None or formulation == "movement_primitives") else float(stiffness)
    return _fit_kernel(y, dt=float(dt), n_basis=int(n_basis), formulation=formulation,
                       reg=float(reg), method=method, stiffness=k, overlap=float(overlap), check=not concrete)


@functools.partial(jax.jit, static_argnames=("dt", "n_basis", "formulation", "reg", "method", "stiffness",
                                             "overlap", "check"))
def _fit_kernel(y, *, dt: float, n_basis: int, formulation: str, reg: float, method: str, stiffness: float,
                overlap: float, check: bool) -> DMP:
    """:func:`fit`'s computation on checked options, ``y`` ``(..., T, D)`` or ``(T,)``; ``check``: y is
    traced (its values are checked here)."""
    if check:
        y = check_finite("y", y)
    if y.ndim == 1:
        y = y[:, None]
    n, n_ch = y.shape[-2:]
    k = jnp.full(y.shape[:-2] + (n_ch,), stiffness, y.dtype)
    tau = jnp.asarray((n - 1) * dt, y.dtype)
    start, goal = y[..., 0, :], y[..., -1, :]
    # numpy.gradient's estimate, as movement_primitives: central inside, one-sided at the ends
    yd = cast(jax.Array, jnp.gradient(y, dt, axis=-2)).at[..., -1, :].set(0.0)  # one axis: one array
    ydd = cast(jax.Array, jnp.gradient(yd, dt, axis=-2)).at[..., -1, :].set(0.0)
    d = 2.0 * jnp.sqrt(k)
    row = lambda a: a[..., None, :]  # noqa: E731  (..., D) -> (..., 1, D), against (..., T, D)
    force = tau**2 * ydd - row(k) * (row(goal) - y) + row(d) * tau * yd  # = A(s), (..., T, D)
    s = phase(jnp.arange(n, dtype=y.dtype) * dt, tau)
    scale, offset = _forcing_amplitude(formulation, k, start, goal)
    target = force - row(offset) * s[:, None]
    if method == "ridge":
        # The design matrix depends only on (T, dt, N, overlap): its regularized pseudo-inverse is computed
        # once in float64 and the fit is one matmul. Solving X^T X w = X^T F in float32 instead lost up to
        # 4 % of the rolled-out values to rounding (cond(X^T X) ~ 1e8 with kernels overlapping at 0.8),
        # and how much depended on the batch shape XLA compiled for.
        proj = _ridge_projection(n, dt, n_basis, overlap, reg, formulation == "movement_primitives")
        w = jnp.einsum("nt,...td->...dn", jnp.asarray(proj, y.dtype), target)
    else:
        # LWR: w_i = sum_t psi_i s a F / sum_t psi_i (s a)^2 with the unnormalized kernel as the weighting
        c, h = _centres_widths(n_basis, overlap)
        psi = jnp.exp(-jnp.asarray(h, y.dtype) * (s[:, None] - jnp.asarray(c, y.dtype)) ** 2)  # (T, N)
        w = jnp.einsum("tn,t,...td->...dn", psi, s, target) / (jnp.einsum("tn,t->n", psi, s * s) + reg)
    # a forcing scale that is zero up to rounding (ijspeert with start == goal) would blow the weights up
    usable = jnp.abs(scale) > 1e-6 * (jnp.max(jnp.abs(y), axis=-2) + jnp.ptp(y, axis=-2))
    w = jnp.where(usable[..., None], w / jnp.where(usable, scale, 1.0)[..., None], 0.0)
    return DMP(w, start, goal, tau, k, formulation, overlap)


def scale_channels(dmp: DMP, factor, channels=None) -> DMP:
    """Scale channels (e.g. the stiffness channels) by ``factor``: start, goal and shape together.

    The rolled-out channel becomes ``factor`` times the original (the transformation system is linear),
    Zhang et al.'s generalization by a stiffness scale.
    """
    if channels is not None and is_concrete(channels):
        channels = np.asarray(channels, dtype=np.int32)  # int32: the index dtype with and without x64
    return _scale_channels(dmp, factor, channels)


@jax.jit
def _scale_channels(dmp: DMP, factor, channels) -> DMP:
    factor = jnp.asarray(factor, dmp.goal.dtype)
    mask = jnp.ones(dmp.goal.shape, bool) if channels is None else jnp.zeros(dmp.goal.shape, bool).at[
        channels].set(True)
    f = jnp.where(mask, factor, 1.0)
    w_scale = f if dmp.formulation != "ijspeert" else jnp.ones_like(f)
    return eqx.tree_at(lambda m: (m.weights, m.start, m.goal), dmp,
                       (dmp.weights * w_scale[:, None], dmp.start * f, dmp.goal * f))


def select_channels(dmp: DMP, channels) -> DMP:
    """The DMP of some of a DMP's channels (e.g. the stiffness channels 3:6 of a motion + stiffness DMP):
    ``channels`` a slice or a sequence of indices. The channels keep their phase (``tau``)."""
    if isinstance(channels, slice):
        idx = tuple(range(dmp.goal.shape[0]))[channels]
    else:
        idx = tuple(int(i) for i in np.asarray(channels, dtype=int).reshape(-1))
    return _select_channels(dmp, idx)


@functools.partial(jax.jit, static_argnames=("idx",))
def _select_channels(dmp: DMP, idx: tuple) -> DMP:
    """``idx``: the channels as a tuple of ints (static: a slice is not hashable before Python 3.12)."""
    i = np.asarray(idx, dtype=int)
    return DMP(dmp.weights[i], dmp.start[i], dmp.goal[i], dmp.tau, dmp.stiffness[i], dmp.formulation,
               dmp.overlap)


def _forcing(dmp: DMP, s):
    """``s Phi(s) w`` for phases ``s`` ``(...)``: shape ``s.shape + batch + (D,)``."""
    phi = basis(s, dmp.n_basis, dmp.overlap)  # s.shape + (N,)
    return jnp.tensordot(phi, dmp.weights, axes=((-1,), (-1,)))


def rollout(dmp: DMP, n_steps: int, dt: float, *, start=None, goal=None, tau=None, method: str = "rk4",
            int_dt: float = 0.001):
    """Integrate a DMP from rest at ``start`` for ``n_steps`` samples ``dt`` apart (``lax.scan``).

    Args:
        dmp: fitted :class:`DMP` (with batch axes, all demonstrations are integrated together).
        n_steps: number of output samples (the first is the start state).
        dt: output sample period, s.
        start, goal: new start / goal (generalization), shaped like ``dmp.goal``; default the demo's.
        tau: new duration in s (time scaling; all channels stay in phase), default the demonstration's.
        method: ``"rk4"`` or ``"euler"`` (Euler with ``int_dt`` sub-steps, as movement_primitives).

    Returns:
        ``(x, xd, xdd)``, each ``(n_steps,) + dmp.goal.shape``: position, velocity (per s), acceleration.

    Differentiable w.r.t. the weights, start, goal and tau. The forcing term depends on time only, so it
    is evaluated for every step and stage up front and the scan integrates the linear system.
    """
    # checks on the host, then one compiled program per shapes and options (_rollout_kernel)
    check_choice("method", method, {"rk4", "euler"})
    check_positive("dt", dt)
    if not isinstance(n_steps, (int, np.integer)) or n_steps < 2:
        raise ValueError(f"n_steps must be an integer >= 2, got {n_steps!r}.")
    for name, v in (("start", start), ("goal", goal)):
        if v is not None and jnp.shape(v) != dmp.goal.shape:
            raise ValueError(f"{name} must have shape {dmp.goal.shape}, got {jnp.shape(v)}.")
    tau_ = dmp.tau if tau is None else tau
    if jnp.ndim(tau_) != 0:
        raise ValueError(f"tau must be a scalar (vmap over DMPs of different durations), got shape {jnp.shape(tau_)}.")
    if is_concrete(tau_) and not float(tau_) > 0:
        raise ValueError(f"tau must be positive, got {float(tau_)}.")
    return _rollout_kernel(dmp, start, goal, tau, n_steps=int(n_steps), dt=float(dt), method=method,
                           int_dt=float(int_dt))


@functools.partial(jax.jit, static_argnames=("n_steps", "dt", "method", "int_dt"))
def _rollout_kernel(dmp: DMP, start, goal, tau, *, n_steps: int, dt: float, method: str, int_dt: float):
    """:func:`rollout`'s computation; ``start``, ``goal``, ``tau`` ``None`` for the demonstration's."""
    dtype = dmp.goal.dtype
    start = dmp.start if start is None else jnp.asarray(start, dtype)
    goal = dmp.goal if goal is None else jnp.asarray(goal, dtype)
    tau = dmp.tau if tau is None else jnp.asarray(tau, dtype)
    k = dmp.stiffness
    scale, offset = _forcing_amplitude(dmp.formulation, k, start, goal)
    damping = 2.0 * jnp.sqrt(k)

    def acc(x, xd, s, f):
        return (k * (goal - x) - damping * tau * xd + scale * f + offset * s) / tau**2

    t_prev = jnp.arange(n_steps - 1, dtype=dtype) * dt
    if method == "rk4":
        # movement_primitives evaluates the phase of an RK4 step at (t_end, t_end + dt/2, t_end + dt);
        # reproduce that for its formulation, the textbook (t, t + dt/2, t + dt) otherwise.
        lag = dt if dmp.formulation == "movement_primitives" else 0.0
        t_stage = t_prev[:, None] + lag + jnp.asarray([0.0, 0.5 * dt, dt], dtype)[None, :]
    else:
        n_sub = max(1, int(round(dt / int_dt)))
        t_stage = t_prev[:, None] + (jnp.arange(1, n_sub + 1, dtype=dtype) * (dt / n_sub))[None, :]
    s_stage = phase(t_stage, tau)
    f_stage = _forcing(dmp, s_stage)  # (n - 1, stages) + shape

    def rk4(carry, inp):
        x, xd = carry
        s3, f3 = inp
        k0 = acc(x, xd, s3[0], f3[0])
        c1 = xd + 0.5 * dt * k0
        k1 = acc(x + 0.5 * dt * xd, c1, s3[1], f3[1])
        c2 = xd + 0.5 * dt * k1
        k2 = acc(x + 0.5 * dt * c1, c2, s3[1], f3[1])
        c3 = xd + dt * k2
        k3 = acc(x + dt * c2, c3, s3[2], f3[2])
        new = (x + dt * (xd + dt / 6.0 * (k0 + k1 + k2)), xd + dt / 6.0 * (k0 + 2 * k1 + 2 * k2 + k3))
        return new, new

    def euler(carry, inp):
        s_sub, f_sub = inp
        h = dt / s_sub.shape[0]

        def sub(c, sf):
            x, xd = c
            xd = xd + h * acc(x, xd, sf[0], sf[1])
            return (x + h * xd, xd), None

        new, _ = jax.lax.scan(sub, carry, (s_sub, f_sub))
        return new, new

    init = (start, jnp.zeros_like(start))
    _, (xs, xds) = jax.lax.scan(rk4 if method == "rk4" else euler, init, (s_stage, f_stage))
    x = jnp.concatenate([start[None], xs], axis=0)
    xd = jnp.concatenate([jnp.zeros_like(start)[None], xds], axis=0)
    s_out = phase(jnp.arange(n_steps, dtype=dtype) * dt, tau)
    f_out = _forcing(dmp, s_out)
    s_b = s_out.reshape((-1,) + (1,) * start.ndim)
    xdd = acc(x, xd, s_b, f_out)
    return x, xd, xdd


def save(dmp: DMP, path, **extra) -> None:
    """Write a DMP (unbatched or batched) to ``path`` (.npz, atomically); ``extra`` arrays or strings
    (e.g. ``channels``, ``dt``) are stored beside it. :func:`load` reads it back."""
    import os

    from .io import atomic_write

    arrays = {"weights": np.asarray(dmp.weights), "start": np.asarray(dmp.start), "goal": np.asarray(dmp.goal),
              "tau": np.asarray(dmp.tau), "stiffness": np.asarray(dmp.stiffness),
              "formulation": np.asarray(dmp.formulation), "overlap": np.asarray(float(dmp.overlap))}
    clash = set(extra) & set(arrays)
    if clash:
        raise ValueError(f"extra entries {sorted(clash)} would overwrite the DMP's own fields.")
    # numpy.savez(file, *args, allow_pickle=True, **kwds) takes these names as its own arguments: an entry
    # called allow_pickle would be dropped without a word, one called file would fail inside numpy
    reserved = set(extra) & {"file", "allow_pickle"}
    if reserved:
        raise ValueError(f"extra entries cannot be named {sorted(reserved)} (numpy.savez's own arguments).")
    arrays.update({k: np.asarray(v) for k, v in extra.items()})

    def write(tmp):
        with open(tmp, "wb") as fh:
            # no key is allow_pickle (checked above); numpy's stub matches **arrays against it
            np.savez(fh, **arrays)  # pyright: ignore[reportArgumentType]
        os.chmod(tmp, 0o644)

    atomic_write(path, write)


def load(path):
    """Read a DMP written by :func:`save`. Returns ``(dmp, extra)`` with ``extra`` the other entries.

    Raises:
        FileNotFoundError: no such file.
        ValueError: not a saved DMP (a field missing or an unknown formulation).
    """
    from pathlib import Path

    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"DMP file not found: {path}")
    try:
        data = dict(np.load(path, allow_pickle=False))
    except Exception as err:
        raise ValueError(f"{path}: not a readable .npz file ({err}).") from err
    need = ("weights", "start", "goal", "tau", "stiffness", "formulation", "overlap")
    missing = [k for k in need if k not in data]
    if missing:
        raise ValueError(f"{path}: not a saved DMP, missing {missing}.")
    formulation = str(data.pop("formulation"))
    check_choice("formulation", formulation, set(FORMULATIONS))
    model = DMP(jnp.asarray(data.pop("weights")), jnp.asarray(data.pop("start")), jnp.asarray(data.pop("goal")),
                jnp.asarray(data.pop("tau")), jnp.asarray(data.pop("stiffness")), formulation,
                float(data.pop("overlap")))
    return model, data
