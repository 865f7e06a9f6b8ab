"""Synthetic humans: a 5-DOF arm with posture- and co-contraction-dependent endpoint impedance.

The arm has three shoulder joints (flexion, abduction, internal rotation), the elbow (flexion) and the
forearm (pronation), as captured in Srivastava 2025 (section II-A.1). Its endpoint impedance is obtained from
joint-space quantities through the arm Jacobian ``J`` (3 x 5) at the grip point:

* stiffness by compliance mapping for the redundant arm, ``K_e = (J K_q^{-1} J^T)^{-1}``;
* damping the same way, ``B_e = (J B_q^{-1} J^T)^{-1}``;
* inertia as the operational-space inertia, ``M_e = (J M_q^{-1} J^T)^{-1}``, with ``M_q`` from the
  segment masses and inertias (Winter's anthropometric tables).

Joint stiffness and damping rise linearly with the co-contraction level ``c`` in [0, 1]:
``K_q(c) = K_rest + c K_gain`` (diagonal plus a shoulder-elbow term for the bi-articular muscles).
Defaults are calibrated so that the population-mean subject in the Zhang et al. 2025 posture reproduces the
magnitudes and trends of Zhang et al. 2025 Table 1 (X and Y above Z, K about linear over 10/30/50 %
activation), and its diagonal M, D, K over six static poses lie inside Srivastava 2025 Appendix B's ranges.

Coordinates: shoulder at the origin, x forward, y to the subject's left, z up; a right arm.

The public functions check their inputs on the host and run one jitted kernel (the :class:`HumanArm` fields,
postures, co-contraction levels and rates are traced, so a new subject or level does not recompile).
"""

from __future__ import annotations

import functools
from typing import cast

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import scipy.signal as sps
from jaxtyping import Array, Float

from .. import signals
from .._checks import as_float_array, to_device

__all__ = [
    "HumanArm",
    "Impedance",
    "default_subject",
    "sample_population",
    "forward_kinematics",
    "arm_jacobian",
    "joint_inertia",
    "joint_stiffness",
    "joint_damping",
    "endpoint_impedance",
    "directional_impedance",
    "impedance_slope",
    "synthesize_emg",
    "emg_stiffness_level",
    "POSTURE_ZHANG2025",
    "POSES_SRIVASTAVA2025",
]

# Posture of Zhang et al.'s impedance experiment (hand on the UR5 tool in front of the chest), rad:
# shoulder flexion, abduction, internal rotation, elbow flexion, pronation.
POSTURE_ZHANG2025 = np.array([0.717, 0.086, 0.505, 1.258, 0.106])

# Six static poses spanning the workspace, in the spirit of Srivastava 2025 Fig. 6 (the thesis gives photos,
# not angles): near/far, left/right, low/high hand positions.
POSES_SRIVASTAVA2025 = np.array([
    [0.60, 0.20, 0.40, 1.50, 0.0],
    [1.10, 0.10, 0.20, 0.80, 0.3],
    [0.40, 0.45, 0.90, 1.70, 0.0],
    [0.90, 0.60, 0.10, 1.20, -0.3],
    [0.30, 0.15, 0.70, 1.00, 0.5],
    [1.30, 0.30, 0.50, 1.40, 0.0],
])


class Impedance(eqx.Module):
    """Endpoint impedance matrices, each ``(..., 3, 3)``: M in kg, B in N s/m, K in N/m."""

    M: Float[Array, "... 3 3"]
    B: Float[Array, "... 3 3"]
    K: Float[Array, "... 3 3"]


class HumanArm(eqx.Module):
    """One synthetic subject (or a batch, with a leading axis on every field).

    Geometry and mass (SI): segment lengths, grip offset and segment masses.
    Joint impedance: ``k_rest``, ``k_gain`` (N m/rad), ``b_rest``, ``b_gain`` (N m s/rad) for the five
    joints; ``coupling`` is the shoulder-flexion/elbow correlation of the bi-articular muscles.
    sEMG: ``emg_mvic`` is each channel's RMS amplitude at maximum voluntary contraction (V),
    ``emg_share`` how strongly each channel follows the co-contraction, ``emg_noise`` the electrode
    noise RMS (V), ``mains_hum`` the 50 Hz pick-up amplitude (V).
    Behaviour: physiological tremor RMS force (N) and centre frequency (Hz); a voluntary correction
    that pushes back against the displacement after ``reflex_latency`` s with a gain ``reflex_gain``
    relative to the endpoint stiffness and a first-order rise of ``reflex_tau`` s; ``activation_jitter``
    is the relative fluctuation of the held co-contraction.
    """

    upper_arm_length: Float[Array, "..."]
    forearm_length: Float[Array, "..."]
    hand_length: Float[Array, "..."]
    grip_offset: Float[Array, "..."]
    upper_arm_mass: Float[Array, "..."]
    forearm_mass: Float[Array, "..."]
    hand_mass: Float[Array, "..."]
    k_rest: Float[Array, "... 5"]
    k_gain: Float[Array, "... 5"]
    b_rest: Float[Array, "... 5"]
    b_gain: Float[Array, "... 5"]
    coupling: Float[Array, "..."]
    emg_mvic: Float[Array, "... channels"]
    emg_share: Float[Array, "... channels"]
    emg_noise: Float[Array, "..."]
    mains_hum: Float[Array, "..."]
    tremor_force: Float[Array, "..."]
    tremor_frequency: Float[Array, "..."]
    reflex_latency: Float[Array, "..."]
    reflex_gain: Float[Array, "..."]
    reflex_tau: Float[Array, "..."]
    activation_jitter: Float[Array, "..."]

    @property
    def n_channels(self) -> int:
        return self.emg_mvic.shape[-1]


# Population means and relative spreads (one standard deviation) of the default population.
_HEIGHT = (1.75, 0.07)  # m
_MASS = (72.0, 10.0)  # kg
# Joint stiffness gain per unit co-contraction (N m/rad): shoulder flexion, abduction, internal rotation,
# elbow, pronation. Rest stiffness is a fixed fraction of the gain, so endpoint K is linear in c
# (Zhang et al. 2025 eq. 8); damping is stiffness times a time constant. Fitted once (least squares on log
# values) to Zhang et al. 2025 Table 1 at POSTURE_ZHANG2025, under Srivastava 2025 Appendix B's ranges at the six poses.
_K_GAIN = np.array([194.0, 225.0, 246.0, 43.3, 16.3])
_K_REST = 0.141 * _K_GAIN
_B_GAIN = 0.0534 * _K_GAIN
_B_REST = 0.309 * _B_GAIN
_COUPLING = 0.6
_N_CHANNELS = 8


def _subject(height, body_mass, k_scale, b_scale, coupling, emg_mvic, emg_share, emg_noise,
             mains_hum, tremor_force, tremor_frequency, reflex_latency, reflex_gain, reflex_tau,
             activation_jitter) -> HumanArm:
    # Segment lengths and masses as fractions of height and body mass (Winter 2009, table 4.1).
    return HumanArm(
        upper_arm_length=0.186 * height,
        forearm_length=0.146 * height,
        hand_length=0.108 * height,
        grip_offset=0.02 * height,
        upper_arm_mass=0.028 * body_mass,
        forearm_mass=0.016 * body_mass,
        hand_mass=0.006 * body_mass,
        # copies: sample_population traces this, and jit caches a module-level numpy constant by the object,
        # which after a switch of jax_enable_x64 would bring float32 values into a float64 program
        k_rest=jnp.asarray(_K_REST.copy()) * k_scale,
        k_gain=jnp.asarray(_K_GAIN.copy()) * k_scale,
        b_rest=jnp.asarray(_B_REST.copy()) * b_scale,
        b_gain=jnp.asarray(_B_GAIN.copy()) * b_scale,
        coupling=coupling,
        emg_mvic=emg_mvic,
        emg_share=emg_share,
        emg_noise=emg_noise,
        mains_hum=mains_hum,
        tremor_force=tremor_force,
        tremor_frequency=tremor_frequency,
        reflex_latency=reflex_latency,
        reflex_gain=reflex_gain,
        reflex_tau=reflex_tau,
        activation_jitter=activation_jitter,
    )


def default_subject(n_channels: int = _N_CHANNELS, dtype=None) -> HumanArm:
    """The built-in synthetic human: the population-mean subject."""
    dtype = dtype or jnp.result_type(float)
    f = lambda v: jnp.asarray(v, dtype)  # noqa: E731
    return _subject(
        f(_HEIGHT[0]), f(_MASS[0]), f(np.ones(5)), f(np.ones(5)), f(_COUPLING),
        emg_mvic=f(np.full(n_channels, 3.0e-4)), emg_share=f(np.ones(n_channels)),
        emg_noise=f(1e-6), mains_hum=f(1e-5), tremor_force=f(0.08), tremor_frequency=f(10.0),
        reflex_latency=f(0.12), reflex_gain=f(0.08), reflex_tau=f(0.05), activation_jitter=f(0.03),
    )


def sample_population(key, n: int, n_channels: int = _N_CHANNELS) -> HumanArm:
    """Draw ``n`` subjects; returns a :class:`HumanArm` whose fields have a leading axis ``n``.

    Anthropometry follows height ~ N(1.75, 0.07) m and body mass ~ N(72, 10) kg (clipped to plausible
    bounds); joint stiffness and damping scale per joint by a log-normal factor (sd 0.2); sEMG MVIC
    amplitudes are log-uniform in 0.2-0.6 mV per channel (electrode noise 0.5-1.5 uV); behaviour
    parameters vary uniformly.
    """
    if not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"n must be a positive integer, got {n!r}.")
    return _population_kernel(key, n=int(n), n_channels=int(n_channels))


@functools.partial(jax.jit, static_argnames=("n", "n_channels"))
def _population_kernel(key, *, n: int, n_channels: int) -> HumanArm:
    def one(k):
        ks = jax.random.split(k, 12)
        height = jnp.clip(_HEIGHT[0] + _HEIGHT[1] * jax.random.normal(ks[0]), 1.5, 2.0)
        mass = jnp.clip(_MASS[0] + _MASS[1] * jax.random.normal(ks[1]), 48.0, 110.0)
        k_scale = jnp.exp(0.2 * jax.random.normal(ks[2], (5,)))
        b_scale = jnp.exp(0.2 * jax.random.normal(ks[3], (5,)))
        coupling = jax.random.uniform(ks[4], minval=0.45, maxval=0.7)
        mvic = jnp.exp(jax.random.uniform(ks[5], (n_channels,), minval=np.log(2e-4),
                                          maxval=np.log(6e-4)))
        share = jax.random.uniform(ks[6], (n_channels,), minval=0.7, maxval=1.0)
        u = jax.random.uniform(ks[7], (6,))
        return _subject(
            height, mass, k_scale, b_scale, coupling, mvic, share,
            emg_noise=5e-7 + 1e-6 * u[0], mains_hum=5e-6 + 2e-5 * u[1],
            tremor_force=0.05 + 0.07 * u[2], tremor_frequency=8.0 + 4.0 * u[3],
            reflex_latency=0.10 + 0.04 * u[4], reflex_gain=0.04 + 0.08 * u[5],
            reflex_tau=jnp.asarray(0.05), activation_jitter=jnp.asarray(0.03),
        )

    return jax.vmap(one)(jax.random.split(key, n))


# --------------------------------------------------------------------------- kinematics


def _rot(axis: int, angle):
    """The elementary rotation about ``axis`` by ``angle`` (rad), written out so that it traces, vmaps over
    postures and differentiates (pytransform3d, the tests' reference for the kinematics, is numpy)."""
    c, s = jnp.cos(angle), jnp.sin(angle)
    one, zero = jnp.ones_like(c), jnp.zeros_like(c)
    if axis == 0:
        rows = [[one, zero, zero], [zero, c, -s], [zero, s, c]]
    elif axis == 1:
        rows = [[c, zero, s], [zero, one, zero], [-s, zero, c]]
    else:
        rows = [[c, -s, zero], [s, c, zero], [zero, zero, one]]
    return jnp.stack([jnp.stack(r) for r in rows])


def _frames(arm: HumanArm, q):
    """Segment orientations and the points needed for Jacobians and inertia."""
    r_sh = _rot(1, -q[0]) @ _rot(0, -q[1]) @ _rot(2, q[2])  # flexion, abduction, internal rotation
    elbow = r_sh @ jnp.array([0.0, 0.0, -1.0]) * arm.upper_arm_length
    r_el = r_sh @ _rot(1, -q[3])  # elbow flexion
    r_fa = r_el @ _rot(2, q[4])  # pronation about the forearm axis
    down = jnp.array([0.0, 0.0, -1.0])
    side = jnp.array([1.0, 0.0, 0.0])
    grip = elbow + r_fa @ (down * (arm.forearm_length + 0.5 * arm.hand_length) + side * arm.grip_offset)
    com_ua = r_sh @ down * (0.436 * arm.upper_arm_length)
    com_fa = elbow + r_fa @ down * (0.430 * arm.forearm_length)
    com_h = elbow + r_fa @ (down * (arm.forearm_length + 0.506 * arm.hand_length) + side * arm.grip_offset)
    return (r_sh, r_fa, r_fa), (com_ua, com_fa, com_h), grip


def forward_kinematics(arm: HumanArm, q) -> Float[Array, "3"]:
    """Grip-point position relative to the shoulder (m) for joint angles ``q`` ``(5,)`` (rad)."""
    return _forward_kinematics_kernel(arm, _posture(q))


def _posture(q):
    q = as_float_array("q", q)
    if q.shape != (5,):
        raise ValueError(f"q must have shape (5,), got {q.shape}.")
    return q


def _forward_kinematics(arm: HumanArm, q):
    return _frames(arm, q)[2]


_forward_kinematics_kernel = eqx.filter_jit(_forward_kinematics)


def arm_jacobian(arm: HumanArm, q) -> Float[Array, "3 5"]:
    """Translational Jacobian of the grip point, ``(3, 5)`` in m/rad."""
    return _arm_jacobian_kernel(arm, _posture(q))


def _arm_jacobian(arm: HumanArm, q):
    return jax.jacfwd(_forward_kinematics, argnums=1)(arm, q)


_arm_jacobian_kernel = eqx.filter_jit(_arm_jacobian)


def _angular_jacobian(rot_fn, q):
    """``(3, 5)`` map from joint rates to the angular velocity of the frame ``rot_fn(q)``."""
    r = rot_fn(q)
    dr = jax.jacfwd(rot_fn)(q)  # (3, 3, 5)
    w = jnp.einsum("ijk,lj->ilk", dr, r)  # dR/dq R^T, skew-symmetric per joint
    return jnp.stack([w[2, 1], w[0, 2], w[1, 0]])


def joint_inertia(arm: HumanArm, q) -> Float[Array, "5 5"]:
    """Joint-space inertia ``M_q = sum_i m_i Jv_i^T Jv_i + Jw_i^T R_i I_i R_i^T Jw_i`` (kg m^2)."""
    return _joint_inertia_kernel(arm, _posture(q))


def _joint_inertia(arm: HumanArm, q):
    masses = (arm.upper_arm_mass, arm.forearm_mass, arm.hand_mass)
    lengths = (arm.upper_arm_length, arm.forearm_length, arm.hand_length)
    gyration = (0.322, 0.303, 0.297)  # radius of gyration about the centre of mass / length (Winter)
    mq = jnp.zeros((5, 5), dtype=jnp.result_type(q))
    for i in range(3):
        jv = jax.jacfwd(lambda qq, i=i: _frames(arm, qq)[1][i])(q)
        jw = _angular_jacobian(lambda qq, i=i: _frames(arm, qq)[0][i], q)
        r = _frames(arm, q)[0][i]
        transverse = masses[i] * (gyration[i] * lengths[i]) ** 2
        axial = masses[i] * (0.1 * lengths[i]) ** 2
        inertia = r @ jnp.diag(jnp.stack([transverse, transverse, axial])) @ r.T
        mq = mq + masses[i] * jv.T @ jv + jw.T @ inertia @ jw
    return mq


_joint_inertia_kernel = eqx.filter_jit(_joint_inertia)


def _coupled(diag, coupling):
    """Diagonal joint matrix plus the shoulder-flexion/elbow term of the bi-articular muscles."""
    off = coupling * jnp.sqrt(diag[0] * diag[3])
    return jnp.diag(diag).at[0, 3].set(off).at[3, 0].set(off)


def joint_stiffness(arm: HumanArm, cocontraction) -> Float[Array, "5 5"]:
    """``K_q(c) = K_rest + c K_gain`` with the bi-articular coupling, N m/rad."""
    return _joint_stiffness_kernel(arm, as_float_array("cocontraction", cocontraction))


def joint_damping(arm: HumanArm, cocontraction) -> Float[Array, "5 5"]:
    """``B_q(c) = B_rest + c B_gain`` with the bi-articular coupling, N m s/rad."""
    return _joint_damping_kernel(arm, as_float_array("cocontraction", cocontraction))


def _joint_stiffness(arm: HumanArm, cocontraction):
    return _coupled(arm.k_rest + cocontraction * arm.k_gain, arm.coupling)


def _joint_damping(arm: HumanArm, cocontraction):
    return _coupled(arm.b_rest + cocontraction * arm.b_gain, arm.coupling)


_joint_stiffness_kernel = eqx.filter_jit(_joint_stiffness)
_joint_damping_kernel = eqx.filter_jit(_joint_damping)


def _map_to_endpoint(jac, joint_matrix):
    """``(J X^{-1} J^T)^{-1}``, symmetrized."""
    compliance = jac @ jnp.linalg.solve(joint_matrix, jac.T)
    out = jnp.linalg.inv(compliance)
    return 0.5 * (out + out.T)


def endpoint_impedance(arm: HumanArm, q, cocontraction) -> Impedance:
    """Endpoint M, B, K (3 x 3 each) of one subject at posture ``q`` (5,) and co-contraction ``c``.

    Args:
        arm: one :class:`HumanArm` (vmap for a population).
        q: joint angles ``(5,)`` in rad: shoulder flexion, abduction, internal rotation, elbow
            flexion, forearm pronation.
        cocontraction: scalar level in [0, 1] (fraction of MVIC, Srivastava 2025 eq. 3).

    Returns:
        :class:`Impedance` with ``M`` (kg), ``B`` (N s/m), ``K`` (N/m), each ``(3, 3)``.
    """
    q = _posture(q)
    if np.ndim(cocontraction) != 0:
        raise ValueError(f"cocontraction must be a scalar, got shape {np.shape(cocontraction)}.")
    if arm.k_rest.ndim != 1:
        raise ValueError(
            f"arm holds a batch (k_rest shape {arm.k_rest.shape}); vmap endpoint_impedance over it."
        )
    return _endpoint_impedance_kernel(arm, q, as_float_array("cocontraction", cocontraction))


def _endpoint_impedance(arm: HumanArm, q, cocontraction) -> Impedance:
    jac = _arm_jacobian(arm, q)
    return Impedance(
        M=_map_to_endpoint(jac, _joint_inertia(arm, q)),
        B=_map_to_endpoint(jac, _joint_damping(arm, cocontraction)),
        K=_map_to_endpoint(jac, _joint_stiffness(arm, cocontraction)),
    )


_endpoint_impedance_kernel = eqx.filter_jit(_endpoint_impedance)


def impedance_slope(arm: HumanArm, q, cocontraction) -> Impedance:
    """``d/dc`` of :func:`endpoint_impedance` (``M`` is 0), in closed form: for ``E = (J X^{-1} J^T)^{-1}``,
    ``dE/dc = E J X^{-1} (dX/dc) X^{-1} J^T E`` with ``dX/dc`` the co-contraction gain of ``K_q`` or ``B_q``.

    Used instead of ``jax.jacfwd`` of :func:`endpoint_impedance`: vmapped over thousands of postures, that
    derivative's batched LAPACK calls were seen to hang XLA:CPU (jaxlib 0.10.2) now and then.
    """
    return _impedance_slope_kernel(arm, _posture(q), as_float_array("cocontraction", cocontraction))


def _impedance_slope(arm: HumanArm, q, cocontraction) -> Impedance:
    jac = _arm_jacobian(arm, q)

    def slope(x_of_c):
        x = x_of_c(cocontraction)
        dx = x_of_c(1.0) - x_of_c(0.0)  # the joint matrices are linear in c
        e = _map_to_endpoint(jac, x)
        g = jac @ jnp.linalg.solve(x, dx @ jnp.linalg.solve(x, jac.T))
        d = e @ g @ e
        return 0.5 * (d + d.T)

    zero = jnp.zeros((3, 3), jac.dtype)
    return Impedance(M=zero, B=slope(lambda c: _joint_damping(arm, c)), K=slope(lambda c: _joint_stiffness(arm, c)))


_impedance_slope_kernel = eqx.filter_jit(_impedance_slope)


def directional_impedance(imp: Impedance):
    """Per-axis impedance seen when the hand is pushed along one axis and free in the others.

    A force perturbation through a compliant robot (Srivastava 2025) lets the hand move off the pushed axis,
    so a per-axis fit measures ``1 / (X^{-1})_ii`` rather than ``X_ii`` (exact for K in the quasi-static
    limit; the same mapping is applied to M and B). A stiff position perturbation (Zhang et al. 2025) holds the
    other axes, and the per-axis fit measures the diagonal ``X_ii``.

    Returns:
        ``(M, B, K)``, each ``(..., 3)``.
    """
    return _directional_kernel(imp)


@jax.jit
def _directional_kernel(imp: Impedance):
    inv_diag = lambda m: 1.0 / jnp.diagonal(jnp.linalg.inv(m), axis1=-2, axis2=-1)  # noqa: E731
    return inv_diag(imp.M), inv_diag(imp.B), inv_diag(imp.K)


# --------------------------------------------------------------------------- sEMG synthesis


@functools.lru_cache(maxsize=8)
def _unit_noise_filter(fs: float):
    """Band-pass shaping white noise into an sEMG-like spectrum, and its RMS gain for unit input."""
    sos = signals.butter(2, (20.0, min(450.0, 0.45 * fs)), fs, "bandpass")
    impulse = np.zeros(int(4 * fs))
    impulse[0] = 1.0
    gain = float(np.sqrt(np.sum(cast(np.ndarray, sps.sosfilt(sos, impulse)) ** 2)))  # no zi: one array
    return sos, gain


def synthesize_emg(key, arm: HumanArm, activation, fs: float, *, mains: float = 50.0):
    """Raw sEMG ``(T, C)`` in volts for an activation trace ``(T,)`` sampled at ``fs`` Hz.

    Each channel is band-limited Gaussian noise (20-450 Hz) whose RMS is
    ``emg_mvic[c] * emg_share[c] * activation(t)``, plus white electrode noise of RMS ``emg_noise`` and a
    ``mains`` Hz hum of amplitude ``mains_hum`` with a random phase per channel.
    """
    activation = as_float_array("activation", activation)
    if activation.ndim != 1:
        raise ValueError(f"activation must be 1-D (T,), got shape {activation.shape}.")
    sos, gain = _unit_noise_filter(fs)
    # 2 pi mains on the host (float64), as before the kernel; fs, gain and mains are traced
    # sos in the activation's dtype, as a device array (see jaxskill._checks.to_device)
    return _synthesize_emg_kernel(key, arm, activation, to_device(np.asarray(sos, activation.dtype)), gain, fs,
                                  2 * np.pi * mains)


@jax.jit  # (not filter_jit: fs, gain and omega are Python floats that must be traced, not static)
def _synthesize_emg_kernel(key, arm: HumanArm, activation, sos, gain, fs, omega):
    n, c = activation.shape[0], arm.n_channels
    k1, k2, k3 = jax.random.split(key, 3)
    white = jax.random.normal(k1, (n, c), activation.dtype)
    shaped = signals.sosfilt(sos, white) / gain
    amplitude = arm.emg_mvic * arm.emg_share
    signal = shaped * amplitude[None, :] * activation[:, None]
    sensor = arm.emg_noise * jax.random.normal(k2, (n, c), activation.dtype)
    phase = jax.random.uniform(k3, (c,), activation.dtype, 0.0, 2 * np.pi)
    t = jnp.arange(n, dtype=activation.dtype) / fs
    hum = arm.mains_hum * jnp.sin(omega * t[:, None] + phase[None, :])
    return signal + sensor + hum


@eqx.filter_jit
def emg_stiffness_level(key, arm: HumanArm, activation, emg_fs: float, rest_lvl, mvic_lvl):
    """What a demonstrator's sEMG says of an activation trace ``(T,)`` at ``emg_fs`` Hz: the trace smoothed
    (2 Hz low-pass, clipped to [0, 1]), its sEMG synthesized, and Zhang et al.'s normalized envelope ``S``
    ``(T,)`` between the ``rest_lvl`` and ``mvic_lvl`` envelope levels ``(C,)``. Returns ``(S, smoothed)``."""
    act = jnp.clip(signals.sosfiltfilt(signals.butter(2, 2.0, emg_fs), activation), 0.0, 1.0)
    emg = synthesize_emg(key, arm, act, emg_fs)
    return signals.emg_envelope(emg, emg_fs, pipeline="zhang2025", rest=rest_lvl, mvic=mvic_lvl), act
