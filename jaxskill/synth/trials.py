"""Perturbation trials of a synthetic human holding a robot handle, with the ground truth recorded.

:func:`simulate_perturbation_trial` integrates the hand as a 3-D mass-spring-damper with the subject's
endpoint impedance (:mod:`jaxskill.synth.human`) under either protocol: the random sin^2 position
perturbations of Zhang, Peng and Cai 2025 (a stiff position servo) or the 8 N / 80 ms force pulses of
Srivastava 2025 (a compliant Cartesian-impedance robot), with tremor, a voluntary correction, slow
co-contraction drift, sensor noise and, for dynamic trials, a movement along a path
(:func:`path_impedance`). The result is a :class:`jaxskill.io.Recording` carrying the true ``M, B, K``.
"""

from __future__ import annotations

import functools
from typing import cast

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .. import signals
from .._checks import as_float_array, is_concrete
from ..io import Recording
from .human import (
    HumanArm,
    _arm_jacobian,
    _endpoint_impedance,
    _forward_kinematics,
    _impedance_slope,
    synthesize_emg,
)

__all__ = ["RobotRig", "SensorNoise", "track_path", "PathImpedance", "path_impedance", "simulate_perturbation_trial"]


class RobotRig(eqx.Module):
    """The robot side of a perturbation experiment (static configuration).

    Position protocol (Zhang et al. 2025, UR5 in position mode): a stiff servo (``servo_stiffness`` N/m,
    ``servo_damping_ratio``) with acceleration feed-forward tracks the commanded displacement.
    Force protocol (Srivastava 2025, iiwa in Cartesian impedance): translational stiffness ``~0``
    (``impedance_stiffness`` N/m) and ``damping_ratio`` 0.9, plus the commanded force pulses.
    ``mass`` is the robot's apparent mass at the handle (kg), after its inertia compensation.
    """

    mass: float = eqx.field(static=True, default=2.0)
    servo_stiffness: float = eqx.field(static=True, default=3.0e4)
    servo_damping_ratio: float = eqx.field(static=True, default=0.8)
    impedance_stiffness: float = eqx.field(static=True, default=10.0)
    damping_ratio: float = eqx.field(static=True, default=0.9)


class SensorNoise(eqx.Module):
    """Measurement noise: white force noise (N RMS, an FT-300-class sensor) and a constant force
    offset (N, per axis, drawn per trial); white position noise (m RMS; the endpoint comes from the
    robot's joint encoders, Zhang et al. 2025 section 3.1)."""

    force: float = eqx.field(static=True, default=0.1)
    force_offset: float = eqx.field(static=True, default=0.2)
    position: float = eqx.field(static=True, default=2.0e-6)


_MAX_DELAY_S = 0.2  # length of the delay line that carries the voluntary correction


_PATH_RATE = 20.0  # Hz: posture and impedance along a movement path are computed at this rate, then interpolated


def _inv3(a):
    """Inverse of a 3 x 3 matrix by its adjugate. Used inside scans instead of a LAPACK call: a LAPACK
    solve in a long XLA:CPU loop was seen to hang the process (no CPU use, never returning)."""
    c0, c1, c2 = jnp.cross(a[1], a[2]), jnp.cross(a[2], a[0]), jnp.cross(a[0], a[1])
    return jnp.stack([c0, c1, c2], axis=1) / jnp.dot(a[0], c0)


def track_path(arm: HumanArm, q0, path, iterations: int = 3) -> Float[Array, "T 5"]:
    """Joint angles ``(T, 5)`` that move the grip point along ``path`` ``(T, 3)`` (m, relative to the grip
    point at ``q0``): damped Gauss-Newton steps from the previous sample's solution (the minimum-norm
    joint motion of the redundant arm)."""
    path = as_float_array("path", path)
    if path.ndim != 2 or path.shape[1] != 3:
        raise ValueError(f"path must have shape (T, 3), got {path.shape}.")
    return _track_path_kernel(arm, as_float_array("q0", q0), path, iterations=int(iterations))


@functools.partial(jax.jit, static_argnames=("iterations",))
def _track_path_kernel(arm: HumanArm, q0, path, *, iterations: int):
    return _track_path(arm, q0, path, iterations)


def _track_path(arm: HumanArm, q0, path, iterations: int):
    x0 = _forward_kinematics(arm, q0)

    def step(q, target):
        for _ in range(iterations):
            jac = _arm_jacobian(arm, q)
            err = x0 + target - _forward_kinematics(arm, q)
            q = q + jac.T @ (_inv3(jac @ jac.T + 1e-6 * jnp.eye(3, dtype=jac.dtype)) @ err)
        return q, q

    return jax.lax.scan(step, jnp.asarray(q0), path)[1]


class PathImpedance(eqx.Module):
    """Posture and impedance along a movement path, per sample ``(T, ...)``: joint angles ``q`` (rad), the
    inverse of the hand-plus-handle mass ``m_inv`` (1/kg), ``B``, ``K`` and their slopes ``dB``, ``dK`` in the
    co-contraction level (all 3 x 3)."""

    q: Float[Array, "T 5"]
    m_inv: Float[Array, "T 3 3"]
    B: Float[Array, "T 3 3"]
    K: Float[Array, "T 3 3"]
    dB: Float[Array, "T 3 3"]
    dK: Float[Array, "T 3 3"]


def path_impedance(arm: HumanArm, q0, path, cocontraction, fs: float, rig: RobotRig = RobotRig()) -> PathImpedance:
    """:class:`PathImpedance` of the grip point moving along ``path`` ``(T, 3)`` (m, from the grip point at
    ``q0``, sampled at ``fs``): posture by :func:`track_path` and impedance at 20 Hz, linearly interpolated."""
    path = as_float_array("path", path)
    if path.ndim != 2 or path.shape[1] != 3:
        raise ValueError(f"path must have shape (T, 3), got {path.shape}.")
    return _path_impedance_kernel(arm, as_float_array("q0", q0), path, as_float_array("cocontraction", cocontraction),
                                  float(fs), rig)


def _path_impedance(arm: HumanArm, q0, path, cocontraction, fs: float, rig: RobotRig) -> PathImpedance:
    n, dtype = path.shape[0], path.dtype
    dec = max(1, int(round(fs / _PATH_RATE)))
    q_grid = _track_path(arm, q0, path[::dec], 3)
    c0 = jnp.asarray(cocontraction, dtype)
    # one posture at a time (lax.map): vmapped over thousands of postures, the batched LAPACK calls were
    # seen to hang XLA:CPU (jaxlib 0.10.2) now and then
    imp_g, d_imp_g = jax.lax.map(lambda qq: (_endpoint_impedance(arm, qq, c0), _impedance_slope(arm, qq, c0)), q_grid)
    m_inv = jnp.linalg.inv(imp_g.M + rig.mass * jnp.eye(3, dtype=dtype))
    n_grid = q_grid.shape[0]
    i_all = jnp.arange(n)
    lo = jnp.minimum(i_all // dec, n_grid - 1)
    hi = jnp.minimum(lo + 1, n_grid - 1)
    frac = ((i_all % dec) / dec).astype(dtype)
    lerp = lambda g: g[lo] * (1 - frac.reshape((-1,) + (1,) * (g.ndim - 1))) + g[hi] * frac.reshape(  # noqa: E731
        (-1,) + (1,) * (g.ndim - 1))
    return PathImpedance(lerp(q_grid), lerp(m_inv), lerp(imp_g.B), lerp(imp_g.K), lerp(d_imp_g.B), lerp(d_imp_g.K))


# fs (sets the grid) and rig (static fields) are static; the subject, posture, path and level traced
_path_impedance_kernel = eqx.filter_jit(_path_impedance)


def simulate_perturbation_trial(key, arm: HumanArm, q, cocontraction, schedule, *,
                                emg_fs: float | None = None, rig: RobotRig = RobotRig(),
                                noise: SensorNoise = SensorNoise(), path=None, along_path: PathImpedance | None = None):
    """Simulate one perturbation trial of a subject holding the robot handle.

    The hand is a 3-D mass-spring-damper with the subject's endpoint ``M, B, K`` at posture ``q`` and
    co-contraction ``cocontraction``, coupled rigidly to the robot handle. The held co-contraction
    fluctuates slowly by ``activation_jitter`` (relative), which moves ``B`` and ``K`` with it
    (first order in the fluctuation). The subject adds physiological tremor (band-limited force
    around ``tremor_frequency``) and a voluntary correction: after ``reflex_latency`` s the muscles push
    back against the displacement with ``reflex_gain * diag(K)`` through a first-order lag
    ``reflex_tau``. Dynamics are integrated with RK4 at the schedule's rate (1 kHz by default).

    Args:
        key: PRNG key.
        arm: one subject.
        q: posture ``(5,)`` in rad.
        cocontraction: held level in [0, 1].
        schedule: a :class:`jaxskill.synth.perturb.Schedule` (position or force).
        emg_fs: sEMG rate in Hz (default: the schedule's rate).
        rig: robot configuration.
        noise: sensor noise.
        path: for a dynamic trial (Srivastava's movement trials), the hand's reference path ``(T, 3)`` in m
            relative to the start, on the schedule's clock. The subject's feed-forward makes the
            unperturbed hand follow it exactly (it supplies the mass times the path's acceleration and
            cancels the robot's spring and damper along it), so the perturbed motion is the path plus the
            deviation of a mass-spring-damper whose ``M, B, K`` follow the posture along the path
            (:func:`path_impedance`, evaluated at 20 Hz and interpolated). The ground-truth fields then hold
            the impedance at the start posture.
        along_path: :func:`path_impedance` of ``path``, if already computed; otherwise it is computed here in
            its own jitted call, apart from the simulation's (compiled together, XLA:CPU of jaxlib 0.10.2 was
            seen to hang; under the caller's own jit they are compiled together anyway: pass it then).

    Steps (one jitted program per schedule shape/kind, rig, noise and ``emg_fs``; the subject, posture and
    level are traced): :func:`_hand_impedance`, :func:`_activation_drift`, :func:`_bandlimited_tremor`,
    :func:`_robot_command`, :func:`_integrate` (the RK4 scan), :func:`_measure`.

    Returns:
        A :class:`jaxskill.io.Recording` (position relative to the rest posture's grip point, force
        measured by the handle's F/T sensor, sEMG, joint angles, command, events and ground truth at
        the held level).
    """
    if schedule.kind not in ("position", "force"):
        raise ValueError(f"schedule.kind must be 'position' or 'force', got {schedule.kind!r}.")
    n = schedule.signal.shape[0]
    q = as_float_array("q", q)
    cocontraction = as_float_array("cocontraction", cocontraction)  # an array, so filter_jit traces it
    if path is not None:
        path = as_float_array("path", path)
        if path.shape != (n, 3):
            raise ValueError(f"path must have shape ({n}, 3) (the schedule's samples, xyz), got {path.shape}.")
        if along_path is None:  # its own jitted call (see along_path above)
            dtype = schedule.signal.dtype
            if path.dtype != dtype:  # on the host when concrete (astype would compile a program)
                path = jax.device_put(np.asarray(path, dtype)) if is_concrete(path) else path.astype(dtype)
            along_path = _path_impedance_kernel(arm, q, path, cocontraction, schedule.fs, rig)
    emg_rate = None if emg_fs is None else float(emg_fs)
    return _simulate_kernel(key, arm, q, cocontraction, schedule, emg_rate, rig, noise, path, along_path)


@eqx.filter_jit
def _simulate_kernel(key, arm: HumanArm, q, cocontraction, schedule, emg_fs, rig: RobotRig, noise: SensorNoise,
                     path, along: PathImpedance | None):
    """The jitted body of :func:`simulate_perturbation_trial` (inputs checked)."""
    fs = schedule.fs
    dt = 1.0 / fs
    n = schedule.signal.shape[0]
    dtype = schedule.signal.dtype
    k_act, k_trem, k_emg, k_fn, k_xn, k_off = jax.random.split(key, 6)
    path = None if path is None else path.astype(dtype)
    imp, constant, per_step = _hand_impedance(arm, q, cocontraction, rig, along, dtype)
    activation, delta_c = _activation_drift(k_act, arm, cocontraction, n, fs, dtype)
    trem = _bandlimited_tremor(k_trem, n, fs, arm.tremor_frequency, dtype) * arm.tremor_force
    u, k_s, d_s = _robot_command(schedule, rig, trem, dt)
    pos, force = _integrate(arm, rig, u, delta_c, constant, per_step, k_s, d_s, fs)
    return _measure(k_emg, k_fn, k_xn, k_off, arm, q, schedule, rig, noise, imp, pos, force, activation, k_s, d_s,
                    path, None if along is None else along.q, emg_fs)


def _hand_impedance(arm: HumanArm, q, cocontraction, rig: RobotRig, along: PathImpedance | None, dtype):
    """The true impedance at ``q`` and what the integrator needs: ``constant`` ``(M^-1, B, K, dB, dK)`` for a
    static posture (``per_step`` None), or ``per_step`` the same per sample along a path (``constant`` None)."""
    imp = _endpoint_impedance(arm, q, cocontraction)
    if along is not None:
        return imp, None, (along.m_inv, along.B, along.K, along.dB, along.dK)
    d_imp = _impedance_slope(arm, q, jnp.asarray(cocontraction, dtype))
    m_inv = jnp.linalg.inv(imp.M + rig.mass * jnp.eye(3, dtype=dtype))
    return imp, (m_inv, imp.B, imp.K, d_imp.B, d_imp.K), None


def _activation_drift(key, arm: HumanArm, cocontraction, n: int, fs: float, dtype):
    """Slow fluctuation of the held co-contraction (below 1 Hz), unit RMS, times the jitter: the activation
    ``(n,)`` and its deviation from the held level."""
    drift = signals.sosfiltfilt(signals.butter(2, 1.0, fs), jax.random.normal(key, (n,), dtype))
    drift = drift / jnp.sqrt(jnp.mean(drift**2))
    activation = cocontraction * (1.0 + arm.activation_jitter * drift)
    return activation, activation - cocontraction


def _robot_command(schedule, rig: RobotRig, trem, dt: float):
    """Inputs per sample ``u`` ``(n, 5, 3)`` (commanded position, velocity, acceleration, force; tremor) and the
    robot's spring ``k_s`` and damper ``d_s`` for the schedule's protocol."""
    if schedule.kind == "position":
        x_cmd = schedule.signal
        v_cmd = cast(jax.Array, jnp.gradient(x_cmd, dt, axis=0))  # one axis: one array
        a_cmd = cast(jax.Array, jnp.gradient(v_cmd, dt, axis=0))
        k_s = rig.servo_stiffness
        d_s = 2 * rig.servo_damping_ratio * np.sqrt(k_s * rig.mass)
        f_cmd = jnp.zeros_like(x_cmd)
    else:  # "force" (checked by the caller)
        x_cmd = v_cmd = a_cmd = jnp.zeros_like(schedule.signal)
        k_s = rig.impedance_stiffness
        d_s = 2 * rig.damping_ratio * np.sqrt(k_s * rig.mass)
        f_cmd = schedule.signal
    return jnp.stack([x_cmd, v_cmd, a_cmd, f_cmd, trem], axis=1), k_s, d_s


def _integrate(arm: HumanArm, rig: RobotRig, u, delta_c, constant, per_step, k_s: float, d_s: float, fs: float):
    """RK4 at ``fs`` of the hand coupled to the handle, with the delayed voluntary correction: position and
    measured force ``(n, 3)``."""
    dt = 1.0 / fs
    dtype = u.dtype
    n_delay_max = int(round(_MAX_DELAY_S * fs))
    delay = jnp.clip(jnp.round(arm.reflex_latency * fs).astype(jnp.int32), 1, n_delay_max - 1)

    def robot_force(x, v, u):
        xc, vc, ac, fc = u[0], u[1], u[2], u[3]
        return k_s * (xc - x) + d_s * (vc - v) + rig.mass * ac + fc

    def deriv(state, u, m_inv, kmat, bmat, reflex, e_delayed):
        x, v, r = state
        f_robot = robot_force(x, v, u)
        f_act = -reflex * r + u[4]
        acc = m_inv @ (f_robot + f_act - bmat @ v - kmat @ x)
        return (v, acc, (e_delayed - r) / arm.reflex_tau), acc, f_robot

    def step(carry, inp):
        x, v, r, buf, i = carry
        u0, u1, dc, mats = inp
        m_inv, b0, k0, db, dk = constant if mats is None else mats
        kmat = k0 + dc * dk
        bmat = b0 + dc * db
        reflex = arm.reflex_gain * jnp.diag(k0)
        e_delayed = buf[(i - delay) % n_delay_max]
        deriv_at = lambda s_, u_: deriv(s_, u_, m_inv, kmat, bmat, reflex, e_delayed)  # noqa: E731
        # Inputs are held first-order (linear) within the step: with a zero-order hold the stiff servo
        # would make the acceleration jump at every sample and the force/kinematics relation break.
        um = 0.5 * (u0 + u1)
        s0 = (x, v, r)
        k1, acc, f_robot = deriv_at(s0, u0)
        s1 = jax.tree.map(lambda s, d: s + 0.5 * dt * d, s0, k1)
        k2, _, _ = deriv_at(s1, um)
        s2 = jax.tree.map(lambda s, d: s + 0.5 * dt * d, s0, k2)
        k3, _, _ = deriv_at(s2, um)
        s3 = jax.tree.map(lambda s, d: s + dt * d, s0, k3)
        k4, _, _ = deriv_at(s3, u1)
        new = jax.tree.map(lambda s, a, b, c, d: s + dt / 6 * (a + 2 * b + 2 * c + d), s0, k1, k2, k3, k4)
        # Force on the hand measured at the handle: what the robot applies minus what accelerates it.
        f_meas = f_robot - rig.mass * acc
        buf = buf.at[i % n_delay_max].set(x)
        return (new[0], new[1], new[2], buf, i + 1), (x, f_meas)

    zeros = jnp.zeros(3, dtype)
    carry0 = (zeros, zeros, zeros, jnp.zeros((n_delay_max, 3), dtype), jnp.asarray(0, jnp.int32))
    u_next = jnp.concatenate([u[1:], u[-1:]], axis=0)
    _, (pos, force) = jax.lax.scan(step, carry0, (u, u_next, delta_c, per_step))
    return pos, force


def _measure(k_emg, k_fn, k_xn, k_off, arm: HumanArm, q, schedule, rig: RobotRig, noise: SensorNoise, imp, pos,
             force, activation, k_s: float, d_s: float, path, q_path, emg_fs: float | None):
    """Joint angles, the path's own terms, sensor noise and the sEMG: the :class:`Recording`."""
    fs = schedule.fs
    dt = 1.0 / fs
    n = schedule.signal.shape[0]
    dtype = schedule.signal.dtype
    jac = _arm_jacobian(arm, q)
    joint_angles = q[None, :] + pos @ jnp.linalg.pinv(jac).T
    if path is not None:
        # the path's own terms: the robot's spring and damper along it and the handle's inertia
        v_path = cast(jax.Array, jnp.gradient(path, dt, axis=0))  # one axis: one array
        a_path = cast(jax.Array, jnp.gradient(v_path, dt, axis=0))
        force = force - k_s * path - d_s * v_path - rig.mass * a_path
        joint_angles = joint_angles - q[None, :] + q_path
        pos = pos + path

    offset = noise.force_offset * jax.random.normal(k_off, (3,), dtype)
    force_meas = force + offset + noise.force * jax.random.normal(k_fn, force.shape, dtype)
    pos_meas = pos + noise.position * jax.random.normal(k_xn, pos.shape, dtype)
    emg_rate = fs if emg_fs is None else float(emg_fs)
    if emg_rate == fs:
        emg_act, emg_time = activation, None
    else:
        emg_act = signals.resample(activation, fs, emg_rate, antialias=False)
        emg_time = jnp.arange(emg_act.shape[0], dtype=dtype) / emg_rate
    emg = synthesize_emg(k_emg, arm, emg_act, emg_rate)
    time = jnp.arange(n, dtype=dtype) / fs
    return Recording(
        time=time, position=pos_meas, force=force_meas, fs=float(fs), emg=emg, emg_time=emg_time,
        emg_fs=None if emg_time is None else emg_rate,
        joint_angles=joint_angles, command=schedule.signal, activation=activation,
        event_time=schedule.onset.astype(dtype) / fs, event_axis=schedule.axis, event_sign=schedule.sign,
        truth_M=imp.M, truth_B=imp.B, truth_K=imp.K,
        protocol="sin2" if schedule.kind == "position" else "pulses",
    )


def _bandlimited_tremor(key, n: int, fs: float, f0, dtype):
    """Unit-RMS tremor force ``(n, 3)``: white noise through a resonance at ``f0`` Hz (Q ~ 3).

    A second-order resonator whose frequency is traced (per subject), run as a scan so it vmaps.
    """
    w0 = 2 * np.pi * f0
    zeta = 1.0 / 6.0
    dt = 1.0 / fs
    white = jax.random.normal(key, (n, 3), dtype)

    def step(s, w):
        y, dy = s
        ddy = -2 * zeta * w0 * dy - w0**2 * y + w0**2 * w
        dy = dy + dt * ddy
        y = y + dt * dy
        return (y, dy), y

    _, y = jax.lax.scan(step, (jnp.zeros(3, dtype), jnp.zeros(3, dtype)), white)
    return y / jnp.sqrt(jnp.mean(y**2, axis=0, keepdims=True))
