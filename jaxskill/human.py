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
"""

from __future__ import annotations

import functools

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import scipy.signal as sps
from jaxtyping import Array, Float

from . import signals
from .io import Recording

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
    "simulate_perturbation_trial",
    "track_path",
    "path_impedance",
    "PathImpedance",
    "RobotRig",
    "SensorNoise",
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
        k_rest=jnp.asarray(_K_REST) * k_scale,
        k_gain=jnp.asarray(_K_GAIN) * k_scale,
        b_rest=jnp.asarray(_B_REST) * b_scale,
        b_gain=jnp.asarray(_B_GAIN) * b_scale,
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
    return _frames(arm, q)[2]


def arm_jacobian(arm: HumanArm, q) -> Float[Array, "3 5"]:
    """Translational Jacobian of the grip point, ``(3, 5)`` in m/rad."""
    return jax.jacfwd(forward_kinematics, argnums=1)(arm, q)


def _angular_jacobian(rot_fn, q):
    """``(3, 5)`` map from joint rates to the angular velocity of the frame ``rot_fn(q)``."""
    r = rot_fn(q)
    dr = jax.jacfwd(rot_fn)(q)  # (3, 3, 5)
    w = jnp.einsum("ijk,lj->ilk", dr, r)  # dR/dq R^T, skew-symmetric per joint
    return jnp.stack([w[2, 1], w[0, 2], w[1, 0]])


def joint_inertia(arm: HumanArm, q) -> Float[Array, "5 5"]:
    """Joint-space inertia ``M_q = sum_i m_i Jv_i^T Jv_i + Jw_i^T R_i I_i R_i^T Jw_i`` (kg m^2)."""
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


def _coupled(diag, coupling):
    """Diagonal joint matrix plus the shoulder-flexion/elbow term of the bi-articular muscles."""
    off = coupling * jnp.sqrt(diag[0] * diag[3])
    return jnp.diag(diag).at[0, 3].set(off).at[3, 0].set(off)


def joint_stiffness(arm: HumanArm, cocontraction) -> Float[Array, "5 5"]:
    """``K_q(c) = K_rest + c K_gain`` with the bi-articular coupling, N m/rad."""
    return _coupled(arm.k_rest + cocontraction * arm.k_gain, arm.coupling)


def joint_damping(arm: HumanArm, cocontraction) -> Float[Array, "5 5"]:
    """``B_q(c) = B_rest + c B_gain`` with the bi-articular coupling, N m s/rad."""
    return _coupled(arm.b_rest + cocontraction * arm.b_gain, arm.coupling)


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
    q = jnp.asarray(q)
    if q.shape != (5,):
        raise ValueError(f"q must have shape (5,), got {q.shape}.")
    if jnp.ndim(cocontraction) != 0:
        raise ValueError(f"cocontraction must be a scalar, got shape {jnp.shape(cocontraction)}.")
    if arm.k_rest.ndim != 1:
        raise ValueError(
            f"arm holds a batch (k_rest shape {arm.k_rest.shape}); vmap endpoint_impedance over it."
        )
    jac = arm_jacobian(arm, q)
    return Impedance(
        M=_map_to_endpoint(jac, joint_inertia(arm, q)),
        B=_map_to_endpoint(jac, joint_damping(arm, cocontraction)),
        K=_map_to_endpoint(jac, joint_stiffness(arm, cocontraction)),
    )


def impedance_slope(arm: HumanArm, q, cocontraction) -> Impedance:
    """``d/dc`` of :func:`endpoint_impedance` (``M`` is 0), in closed form: for ``E = (J X^{-1} J^T)^{-1}``,
    ``dE/dc = E J X^{-1} (dX/dc) X^{-1} J^T E`` with ``dX/dc`` the co-contraction gain of ``K_q`` or ``B_q``.

    Used instead of ``jax.jacfwd`` of :func:`endpoint_impedance`: vmapped over thousands of postures, that
    derivative's batched LAPACK calls were seen to hang XLA:CPU (jaxlib 0.10.2) now and then.
    """
    q = jnp.asarray(q)
    jac = arm_jacobian(arm, q)

    def slope(x_of_c):
        x = x_of_c(cocontraction)
        dx = x_of_c(1.0) - x_of_c(0.0)  # the joint matrices are linear in c
        e = _map_to_endpoint(jac, x)
        g = jac @ jnp.linalg.solve(x, dx @ jnp.linalg.solve(x, jac.T))
        d = e @ g @ e
        return 0.5 * (d + d.T)

    zero = jnp.zeros((3, 3), jac.dtype)
    return Impedance(M=zero, B=slope(lambda c: joint_damping(arm, c)), K=slope(lambda c: joint_stiffness(arm, c)))


def directional_impedance(imp: Impedance):
    """Per-axis impedance seen when the hand is pushed along one axis and free in the others.

    A force perturbation through a compliant robot (Srivastava 2025) lets the hand move off the pushed axis,
    so a per-axis fit measures ``1 / (X^{-1})_ii`` rather than ``X_ii`` (exact for K in the quasi-static
    limit; the same mapping is applied to M and B). A stiff position perturbation (Zhang et al. 2025) holds the
    other axes, and the per-axis fit measures the diagonal ``X_ii``.

    Returns:
        ``(M, B, K)``, each ``(..., 3)``.
    """
    inv_diag = lambda m: 1.0 / jnp.diagonal(jnp.linalg.inv(m), axis1=-2, axis2=-1)  # noqa: E731
    return inv_diag(imp.M), inv_diag(imp.B), inv_diag(imp.K)


# --------------------------------------------------------------------------- sEMG synthesis


@functools.lru_cache(maxsize=8)
def _unit_noise_filter(fs: float):
    """Band-pass shaping white noise into an sEMG-like spectrum, and its RMS gain for unit input."""
    sos = signals.butter(2, (20.0, min(450.0, 0.45 * fs)), fs, "bandpass")
    impulse = np.zeros(int(4 * fs))
    impulse[0] = 1.0
    gain = float(np.sqrt(np.sum(sps.sosfilt(sos, impulse) ** 2)))
    return sos, gain


def synthesize_emg(key, arm: HumanArm, activation, fs: float, *, mains: float = 50.0):
    """Raw sEMG ``(T, C)`` in volts for an activation trace ``(T,)`` sampled at ``fs`` Hz.

    Each channel is band-limited Gaussian noise (20-450 Hz) whose RMS is
    ``emg_mvic[c] * emg_share[c] * activation(t)``, plus white electrode noise of RMS ``emg_noise`` and a
    ``mains`` Hz hum of amplitude ``mains_hum`` with a random phase per channel.
    """
    activation = jnp.asarray(activation)
    if activation.ndim != 1:
        raise ValueError(f"activation must be 1-D (T,), got shape {activation.shape}.")
    n, c = activation.shape[0], arm.n_channels
    sos, gain = _unit_noise_filter(fs)
    k1, k2, k3 = jax.random.split(key, 3)
    white = jax.random.normal(k1, (n, c), activation.dtype)
    shaped = signals.sosfilt(sos, white) / gain
    amplitude = arm.emg_mvic * arm.emg_share
    signal = shaped * amplitude[None, :] * activation[:, None]
    sensor = arm.emg_noise * jax.random.normal(k2, (n, c), activation.dtype)
    phase = jax.random.uniform(k3, (c,), activation.dtype, 0.0, 2 * np.pi)
    t = jnp.arange(n, dtype=activation.dtype) / fs
    hum = arm.mains_hum * jnp.sin(2 * np.pi * mains * t[:, None] + phase[None, :])
    return signal + sensor + hum


# --------------------------------------------------------------------------- perturbation trials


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

    x0 = forward_kinematics(arm, q0)

    def step(q, target):
        for _ in range(iterations):
            jac = arm_jacobian(arm, q)
            err = x0 + target - forward_kinematics(arm, q)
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
    path = jnp.asarray(path)
    n, dtype = path.shape[0], path.dtype
    dec = max(1, int(round(fs / _PATH_RATE)))
    q_grid = track_path(arm, q0, path[::dec])
    c0 = jnp.asarray(cocontraction, dtype)
    # one posture at a time (lax.map): vmapped over thousands of postures, the batched LAPACK calls were
    # seen to hang XLA:CPU (jaxlib 0.10.2) now and then
    imp_g, d_imp_g = jax.lax.map(lambda qq: (endpoint_impedance(arm, qq, c0), impedance_slope(arm, qq, c0)), q_grid)
    m_inv = jnp.linalg.inv(imp_g.M + rig.mass * jnp.eye(3, dtype=dtype))
    n_grid = q_grid.shape[0]
    i_all = jnp.arange(n)
    lo = jnp.minimum(i_all // dec, n_grid - 1)
    hi = jnp.minimum(lo + 1, n_grid - 1)
    frac = ((i_all % dec) / dec).astype(dtype)
    lerp = lambda g: g[lo] * (1 - frac.reshape((-1,) + (1,) * (g.ndim - 1))) + g[hi] * frac.reshape(  # noqa: E731
        (-1,) + (1,) * (g.ndim - 1))
    return PathImpedance(lerp(q_grid), lerp(m_inv), lerp(imp_g.B), lerp(imp_g.K), lerp(d_imp_g.B), lerp(d_imp_g.K))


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
        schedule: a :class:`jaxskill.perturb.Schedule` (position or force).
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
        along_path: :func:`path_impedance` of ``path``, if already computed (compute it in its own jitted
            call: compiled together with the simulation, XLA:CPU of jaxlib 0.10.2 was seen to hang).

    Returns:
        A :class:`jaxskill.io.Recording` (position relative to the rest posture's grip point, force
        measured by the handle's F/T sensor, sEMG, joint angles, command, events and ground truth at
        the held level).
    """
    q = jnp.asarray(q)
    fs = schedule.fs
    dt = 1.0 / fs
    n = schedule.signal.shape[0]
    dtype = schedule.signal.dtype
    k_act, k_trem, k_emg, k_fn, k_xn, k_off = jax.random.split(key, 6)

    imp = endpoint_impedance(arm, q, cocontraction)
    if path is None:
        d_imp = impedance_slope(arm, q, jnp.asarray(cocontraction, dtype))
        m_inv = jnp.linalg.inv(imp.M + rig.mass * jnp.eye(3, dtype=dtype))

        per_step = None  # static posture: constant M^-1, B, K and their slopes in the co-contraction
        constant = (m_inv, imp.B, imp.K, d_imp.B, d_imp.K)
    else:
        path = jnp.asarray(path, dtype)
        if path.shape != (n, 3):
            raise ValueError(f"path must have shape ({n}, 3) (the schedule's samples, xyz), got {path.shape}.")
        along = path_impedance(arm, q, path, cocontraction, fs, rig) if along_path is None else along_path
        q_path, per_step = along.q, (along.m_inv, along.B, along.K, along.dB, along.dK)

    # Slow fluctuation of the held co-contraction (below 1 Hz), unit RMS, times the jitter.
    drift = signals.sosfiltfilt(signals.butter(2, 1.0, fs), jax.random.normal(k_act, (n,), dtype))
    drift = drift / jnp.sqrt(jnp.mean(drift**2))
    activation = cocontraction * (1.0 + arm.activation_jitter * drift)
    delta_c = activation - cocontraction

    f0 = arm.tremor_frequency
    trem = _bandlimited_tremor(k_trem, n, fs, f0, dtype) * arm.tremor_force

    n_delay_max = int(round(_MAX_DELAY_S * fs))
    delay = jnp.clip(jnp.round(arm.reflex_latency * fs).astype(jnp.int32), 1, n_delay_max - 1)

    if schedule.kind == "position":
        x_cmd = schedule.signal
        v_cmd = jnp.gradient(x_cmd, dt, axis=0)
        a_cmd = jnp.gradient(v_cmd, dt, axis=0)
        k_s = rig.servo_stiffness
        d_s = 2 * rig.servo_damping_ratio * np.sqrt(k_s * rig.mass)
        f_cmd = jnp.zeros_like(x_cmd)
    elif schedule.kind == "force":
        x_cmd = v_cmd = a_cmd = jnp.zeros_like(schedule.signal)
        k_s = rig.impedance_stiffness
        d_s = 2 * rig.damping_ratio * np.sqrt(k_s * rig.mass)
        f_cmd = schedule.signal
    else:
        raise ValueError(f"schedule.kind must be 'position' or 'force', got {schedule.kind!r}.")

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
    u = jnp.stack([x_cmd, v_cmd, a_cmd, f_cmd, trem], axis=1)
    u_next = jnp.concatenate([u[1:], u[-1:]], axis=0)
    _, (pos, force) = jax.lax.scan(step, carry0, (u, u_next, delta_c, per_step))

    jac = arm_jacobian(arm, q)
    joint_angles = q[None, :] + pos @ jnp.linalg.pinv(jac).T
    if path is not None:
        # the path's own terms: the robot's spring and damper along it and the handle's inertia
        v_path = jnp.gradient(path, dt, axis=0)
        a_path = jnp.gradient(v_path, dt, axis=0)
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
