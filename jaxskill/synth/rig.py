"""The perturbation rig in MJX: a synthetic human's hand coupled to the arm's end-effector (Zhang et al. 2025,
Srivastava 2025).

The hand is a body on three world-aligned slide joints (its mass ``m_h``, gravity-compensated by the
subject) that feels the subject's endpoint stiffness and damping, ``f = -K (x_h - x_0) - B v_h``
(3x3, from :func:`jaxskill.synth.human.endpoint_impedance`); it is coupled to the tool tip by a stiff
spring-damper (the grip, ``grip_stiffness`` 1e5 N/m), whose force is what the flange F/T sensor reads.
Two protocols:

* ``"sin2"`` (Zhang et al. 2025, UR5 in position mode): the inner position servo (:mod:`jaxskill.sim.servo`)
  tracks the rest position plus the sin^2 displacement schedule; a stiff servo holds the off-axes, so a
  per-axis fit measures the diagonal of K, B.
* ``"pulses"`` (Srivastava 2025, iiwa 7 in Cartesian impedance, eq. 1): translational stiffness ~0 (10 N/m),
  damping ratio 0.9, orientation and null-space posture held, gravity compensated, plus the commanded
  8 N pulses; the hand moves freely off the pushed axis, so a per-axis fit measures
  ``1 / (X^-1)_ii`` (:func:`jaxskill.synth.human.directional_impedance`).

The returned :class:`jaxskill.io.Recording` (encoder-derived tool position, F/T force with sensor
noise) goes straight into :func:`jaxskill.identify.identify`. The hand's inertia is isotropic here
(MuJoCo slide joints carry one mass), so the rig's ground truth is ``M = m_h I`` with the subject's
``K, B``; tremor and voluntary corrections of the analytic trial are not modelled.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .. import control
from ..io import Recording
from ..sim import arms, engine, servo
from . import human, trials
from .perturb import Schedule


class RigParams(eqx.Module):
    """Grip coupling (N/m, N·s/m), the Cartesian-impedance settings of the force protocol (translational
    stiffness N/m, damping ratio, the apparent mass in kg it refers to, rotational stiffness N·m/rad and
    damping N·m·s/rad, null-space posture gains) and the sensor noise."""

    grip_stiffness: float = eqx.field(static=True, default=1.0e5)
    grip_damping: float = eqx.field(static=True, default=500.0)
    impedance_stiffness: float = eqx.field(static=True, default=10.0)
    damping_ratio: float = eqx.field(static=True, default=0.9)
    apparent_mass: float = eqx.field(static=True, default=3.0)
    rot_stiffness: float = eqx.field(static=True, default=150.0)
    rot_damping: float = eqx.field(static=True, default=10.0)
    null_stiffness: float = eqx.field(static=True, default=20.0)
    null_damping: float = eqx.field(static=True, default=2.0)
    noise: trials.SensorNoise = trials.SensorNoise()


ARM_FOR = {"sin2": "ur5", "pulses": "iiwa7"}


def build(protocol: str, hand_mass: float) -> engine.Arm:
    """The protocol's arm with the hand body at the tool tip's home position (``hand_mass`` kg)."""
    if protocol not in ARM_FOR:
        raise ValueError(f"protocol must be one of {sorted(ARM_FOR)}, got {protocol!r}.")
    name = ARM_FOR[protocol]
    base = engine.load(name)
    tip, _ = engine.forward_kinematics(base, jnp.asarray(base.home))
    tip = np.asarray(tip)
    joints = "\n".join(f'      <joint name="hand_{a}" type="slide" axis="{v}" damping="0"/>'
                       for a, v in zip("xyz", ("1 0 0", "0 1 0", "0 0 1")))
    world = f"""
    <body name="hand" pos="{tip[0]:.6f} {tip[1]:.6f} {tip[2]:.6f}" gravcomp="1">
{joints}
      <geom type="sphere" size="0.04" mass="{hand_mass:.6g}" rgba="0.95 0.8 0.7 1"/>
    </body>"""
    xml = arms.scene_xml(name, world=world).replace('timestep="0.002"', 'timestep="0.001"')
    return engine.load(xml, n_arm=len(arms.ARMS[name].d), home=arms.ARMS[name].home)


def simulate_trial(key, subject: human.HumanArm, q, cocontraction, schedule: Schedule, *,
                   params: RigParams = RigParams(), rig: engine.Arm | None = None) -> Recording:
    """One perturbation trial of ``subject`` (posture ``q (5,)`` rad, held ``cocontraction``) on the arm.

    ``schedule`` must be sampled at 1 kHz (the rig's time step); its kind selects the protocol.
    """
    protocol = "sin2" if schedule.kind == "position" else "pulses"
    if schedule.fs != 1000.0:
        raise ValueError(f"schedule.fs must be 1000.0 Hz (the rig's step), got {schedule.fs}.")
    imp = human.endpoint_impedance(subject, jnp.asarray(q), cocontraction)
    if rig is None:
        rig = build(protocol, float(np.mean(np.diag(np.asarray(imp.M)))))
    model = rig.model
    n_arm = rig.n_arm
    hand = slice(n_arm, n_arm + 3)
    dt = float(rig.native.opt.timestep)
    n = schedule.signal.shape[0]
    dtype = schedule.signal.dtype
    d0 = engine.make_data(rig)
    p0, rot0 = engine.forward_kinematics(rig, jnp.asarray(rig.home[:n_arm]))
    hand_home = jnp.asarray(rig.native.body("hand").pos, dtype)
    q_home = jnp.asarray(rig.home[:n_arm], dtype)
    gains = servo.gains_for(ARM_FOR[protocol])
    k_t = params.impedance_stiffness
    d_t = float(control.admittance_damping(k_t, params.damping_ratio, params.apparent_mass))
    stiff6 = jnp.array([k_t] * 3 + [params.rot_stiffness] * 3, dtype)
    damp6 = jnp.array([d_t] * 3 + [params.rot_damping] * 3, dtype)

    if protocol == "sin2":
        x_cmd = schedule.signal
        inputs = (x_cmd, jnp.gradient(x_cmd, dt, axis=0), jnp.zeros_like(x_cmd))
    else:
        zeros = jnp.zeros_like(schedule.signal)
        inputs = (zeros, zeros, schedule.signal)

    def policy(obs, d, q_ref, inp):
        x_c, v_c, f_c = inp
        if protocol == "sin2":
            qd_ref = servo.reference_rate(obs, p0 + x_c, v_c, rot0, gains)
            tau = servo.torque(obs, q_ref, qd_ref, gains)
            q_ref = q_ref + dt * qd_ref
        else:
            err = jnp.concatenate([obs.pos - p0, control.orientation_error(obs.rot, rot0)])
            wrench = jnp.concatenate([f_c, jnp.zeros(3, dtype)])
            tau = control.cartesian_impedance_torque(obs.jac, err, obs.vel, stiff6, damp6, q=obs.q, q_null=q_home,
                                                     k_null=params.null_stiffness, d_null=params.null_damping,
                                                     gravity=obs.bias, qdot=obs.qdot) + obs.jac.T @ wrench
        x_h, v_h = d.qpos[hand], d.qvel[hand]
        grip = params.grip_stiffness * (obs.pos - hand_home - x_h) + params.grip_damping * (obs.vel[:3] - v_h)
        f_h = -imp.K @ x_h - imp.B @ v_h
        qfrc = engine.ee_force_to_joints(rig, model, d, -grip).at[hand].add(grip + f_h)
        return tau, qfrc, q_ref, (obs.pos - p0, grip)

    _, obs, (pos, force) = engine.simulate(rig, model, d0, policy, q_home, inputs, n)
    k_n, k_x, k_o = jax.random.split(key, 3)
    noise = params.noise
    force = (force + noise.force_offset * jax.random.normal(k_o, (3,), dtype)
             + noise.force * jax.random.normal(k_n, force.shape, dtype))
    pos = pos + noise.position * jax.random.normal(k_x, pos.shape, dtype)
    m_rig = float(rig.native.body("hand").mass[0]) * jnp.eye(3, dtype=dtype)
    return Recording(time=jnp.arange(n, dtype=dtype) * dt, position=pos, force=force, fs=1.0 / dt,
                     command=schedule.signal, event_time=schedule.onset.astype(dtype) * dt,
                     event_axis=schedule.axis, event_sign=schedule.sign, joint_angles=obs.q,
                     truth_M=m_rig, truth_B=imp.B, truth_K=imp.K, protocol=protocol)


def expected_impedance(rec: Recording) -> tuple[Float[Array, "3"], Float[Array, "3"], Float[Array, "3"]]:
    """What a per-axis fit should find on the rig: the diagonal (position protocol) or the directional
    impedance (force protocol), each ``(3,)`` as ``(M, B, K)``."""
    if rec.truth_M is None or rec.truth_B is None or rec.truth_K is None:
        raise ValueError("rec has no true impedance (truth_M, truth_B, truth_K); expected_impedance needs a "
                         "recording of simulate_trial.")
    imp = human.Impedance(rec.truth_M, rec.truth_B, rec.truth_K)
    if rec.protocol == "sin2":
        return tuple(jnp.diagonal(x) for x in (imp.M, imp.B, imp.K))
    return human.directional_impedance(imp)
