"""The inner position loop of a position-commanded arm (a UR5 takes joint position commands).

A Cartesian command ``(x_cmd, v_cmd)`` and a fixed tool orientation become a joint reference by
closed-loop inverse kinematics, ``qdot_ref = J^+ [v_cmd + k (x_cmd - x); -k e_R]`` integrated each step
(the integration gives the loop integral action, so the tool reaches ``x_cmd`` under a steady load the
way a stiff industrial servo does), and a joint PD with gravity and Coriolis compensation tracks it:
``tau = K_p (q_ref - q) + K_v (qdot_ref - qdot) + C(q, qdot) qdot + g(q)``.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float

from .. import control
from .engine import Observation


class ServoGains(eqx.Module):
    """Joint PD gains ``kp (n,)`` N·m/rad, ``kv (n,)`` N·m·s/rad; ``clik`` 1/s (task-space error gain);
    ``damping`` of the pseudo-inverse (the multimodal HSMM paper eq. 16 uses 0.001)."""

    kp: Float[Array, " n"]
    kv: Float[Array, " n"]
    clik: float = eqx.field(static=True, default=30.0)
    damping: float = eqx.field(static=True, default=1e-3)


# (kp, kv) per shipped arm: stiff enough that the position error under a 100 N load stays sub-millimetre;
# stable at 2 ms. Plain tuples: a JAX array made at import would start JAX's backend before the caller's
# XLA flags are set.
GAINS = {"ur5": ((4000.0, 4000.0, 3000.0, 400.0, 400.0, 150.0), (120.0, 120.0, 90.0, 12.0, 12.0, 4.0)),
         "iiwa7": ((3000.0, 3000.0, 2000.0, 2000.0, 500.0, 300.0, 150.0), (90.0, 90.0, 60.0, 60.0, 15.0, 9.0, 4.0))}


def reference_rate(obs: Observation, x_cmd, v_cmd, rot_des, gains: ServoGains) -> Float[Array, " n"]:
    """Joint reference velocity (rad/s) that drives the tool to ``x_cmd`` (m) at ``v_cmd`` (m/s) while
    holding orientation ``rot_des`` (3x3)."""
    e_rot = control.orientation_error(obs.rot, rot_des)
    twist = jnp.concatenate([v_cmd + gains.clik * (x_cmd - obs.pos), -gains.clik * e_rot])
    return control.damped_pinv(obs.jac, gains.damping) @ twist


def torque(obs: Observation, q_ref, qd_ref, gains: ServoGains) -> Float[Array, " n"]:
    """Joint PD on the reference plus bias (gravity and Coriolis) compensation, N·m."""
    return gains.kp * (q_ref - obs.q) + gains.kv * (qd_ref - obs.qdot) + obs.bias


def gains_for(arm_name: str) -> ServoGains:
    """The servo gains of a shipped arm (``"ur5"``, ``"iiwa7"``)."""
    if arm_name not in GAINS:
        raise ValueError(f"arm_name must be one of {sorted(GAINS)}, got {arm_name!r}.")
    kp, kv = GAINS[arm_name]
    return ServoGains(kp=jnp.array(kp), kv=jnp.array(kv))


__all__ = ["ServoGains", "GAINS", "reference_rate", "torque", "gains_for"]
