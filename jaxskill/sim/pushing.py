"""The multimodal HSMM paper's push-push task on the arm under joint-space impedance control (eq. 14-19, Table 1, Fig.
8).

The scene matches :func:`jaxskill.synth.pushing.pushing_demonstrations`: in the table plane (demonstration
coordinates ``(u, v)``: ``u`` along the push, ``v`` sideways) a spring-loaded button fixed to the table
(contact plane ``u = 0.20`` m, 400 N/m, 3 N preload) and a free bottle (``u = 0.35`` m, 0.6 kg, 2.5 N of
sliding friction) are pushed in turn, 25 mm and 60 mm.

Contacts are **smooth penalty forces** computed from the tool tip and applied through MJX as
generalized forces, not MuJoCo contacts: MJX reverse-mode gradients are wrong when constraint rows are
active, and a contact-free step is several times cheaper on the CPU. The button's plunger is
massless (its force is a function of the tip's depth); the bottle is a body on a slide joint along the
push with smooth Coulomb friction, so it moves only while it is pushed harder than its friction.

The controller is eq. 14: ``tau = K_j (q* - q) + D (qdot* - qdot) + J^T F* + tau_dyn`` with
``K_j = J^T diag(k) J`` (eq. 17), ``d_i = sigma_i sqrt(k_i)`` (eq. 19), ``qdot* = J^+ xdot*`` (eq. 15-16)
and ``q*`` from inverse kinematics of the reference path; ``tau_dyn`` is MJX's gravity and Coriolis
bias. Conditions (Table 1): 1 learned stiffness and force; 2 learned stiffness, no force term;
3 force term with a constant stiffness along the push.

:func:`animate` draws one reproduction (:mod:`jaxskill.render`): joint angles from the tip path by IK,
the bottle on its slide where the rollout left it.
"""

from __future__ import annotations

from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float
from mujoco import mjx

from .. import control
from .._checks import as_float_array, check_finite
from . import arms, engine

# Demonstration plane -> UR5 base frame: world = ORIGIN + u * PUSH + v * SIDE.
ORIGIN = np.array([-0.25, -0.05, 0.05])
PUSH = np.array([-1.0, 0.0, 0.0])
SIDE = np.array([0.0, -1.0, 0.0])


class PushScene(eqx.Module):
    """Object parameters (SI; positions along the push in demonstration coordinates). Fields may be
    traced (batched over variations); ``contact_stiffness`` sets the penalty spring of the tip."""

    button_contact: Float[Array, ""] = eqx.field(converter=jnp.asarray, default=0.20)
    button_stiffness: Float[Array, ""] = eqx.field(converter=jnp.asarray, default=400.0)
    button_preload: Float[Array, ""] = eqx.field(converter=jnp.asarray, default=3.0)
    button_side: Float[Array, ""] = eqx.field(converter=jnp.asarray, default=0.0)
    bottle_contact: Float[Array, ""] = eqx.field(converter=jnp.asarray, default=0.35)
    bottle_side: Float[Array, ""] = eqx.field(converter=jnp.asarray, default=0.15)
    bottle_friction: Float[Array, ""] = eqx.field(converter=jnp.asarray, default=2.5)
    contact_stiffness: Float[Array, ""] = eqx.field(converter=jnp.asarray, default=5000.0)
    contact_damping: Float[Array, ""] = eqx.field(converter=jnp.asarray, default=30.0)
    radius: float = eqx.field(static=True, default=0.04)


BUTTON_DEPTH = 0.025  # demonstrated push depths (m)
BOTTLE_TRAVEL = 0.06


def to_world(uv) -> Float[Array, "... 3"]:
    """Demonstration-plane coordinates ``(..., 2)`` to world positions ``(..., 3)``."""
    uv = jnp.asarray(uv)
    return jnp.asarray(ORIGIN) + uv[..., :1] * jnp.asarray(PUSH) + uv[..., 1:2] * jnp.asarray(SIDE)


def to_plane(p) -> Float[Array, "... 2"]:
    d = jnp.asarray(p) - jnp.asarray(ORIGIN)
    return jnp.stack([d @ jnp.asarray(PUSH), d @ jnp.asarray(SIDE)], axis=-1)


def build(arm: str = "ur5") -> engine.Arm:
    """The arm and the bottle (a 0.6 kg body on a slide joint along the push, at its rest position)."""
    p = ORIGIN + 0.35 * PUSH + 0.15 * SIDE
    world = f"""
    <geom name="table" type="box" pos="{ORIGIN[0] - 0.2} {ORIGIN[1] - 0.12} {ORIGIN[2] - 0.06}" size="0.3 0.25 0.01"
          rgba="0.7 0.6 0.5 1"/>
    <geom name="button" type="cylinder" pos="{ORIGIN[0] - 0.21} {ORIGIN[1]} {ORIGIN[2]}" size="0.015 0.04"
          quat="0.7071 0 0.7071 0" rgba="0.8 0.1 0.1 1"/>
    <body name="bottle" pos="{p[0] - 0.04} {p[1]} {p[2] - 0.01}">
      <joint name="bottle_slide" type="slide" axis="{PUSH[0]} {PUSH[1]} {PUSH[2]}" damping="0"/>
      <geom type="cylinder" size="0.035 0.06" mass="0.6" rgba="0.2 0.4 0.9 0.8"/>
    </body>"""
    return engine.load(arms.scene_xml(arm, world=world), n_arm=len(arms.ARMS[arm].d))


def _softplus(x, width):
    return width * jax.nn.softplus(x / width)


def contact_forces(scene: PushScene, tip_uv, tip_vel_u, bottle_u, bottle_vel):
    """Penalty forces along the push (N): on the tip from the button and from the bottle, and on the
    bottle from the tip and from its friction. Positive = along the push direction."""
    w = 1e-3  # smoothing length of the contact onset (m)
    near = lambda side: jax.nn.sigmoid((scene.radius - jnp.abs(tip_uv[1] - side)) / 0.005)  # noqa: E731
    depth_b = _softplus(tip_uv[0] - scene.button_contact, w)
    engaged = jax.nn.sigmoid((tip_uv[0] - scene.button_contact) / w)
    f_button = near(scene.button_side) * (scene.button_preload * engaged + scene.button_stiffness * depth_b)
    pen = _softplus(tip_uv[0] - (scene.bottle_contact + bottle_u), w)
    rate = (tip_vel_u - bottle_vel) * jax.nn.sigmoid((tip_uv[0] - scene.bottle_contact - bottle_u) / w)
    f_bottle = near(scene.bottle_side) * jnp.maximum(scene.contact_stiffness * pen + scene.contact_damping * rate, 0.0)
    friction = scene.bottle_friction * jnp.tanh(bottle_vel / 0.01)
    return -(f_button + f_bottle), f_bottle - friction


class PushRollout(eqx.Module):
    """One reproduction: tip position in the plane ``uv (T, 2)``, force the tip applies along the push
    ``force (T,)`` (N), bottle displacement ``bottle (T,)``, button depth ``depth (T,)`` (m), the
    stiffness and feed-forward used ``k, f_ff (T,)``; per-object ``pushed`` flags ``(2,)`` (button,
    bottle) and smooth ``margins (2,)`` (m, achieved minus 80 % of the demonstrated travel)."""

    uv: Float[Array, "T 2"]
    force: Float[Array, " T"]
    bottle: Float[Array, " T"]
    depth: Float[Array, " T"]
    k: Float[Array, " T"]
    f_ff: Float[Array, " T"]
    margins: Float[Array, "2"]
    pushed: Array


class PushGains(eqx.Module):
    """Constant gains of the other task axes: stiffness ``k_rest (5,)`` (side, vertical: N/m; three
    rotations: N·m/rad) and the eq. 19 coefficients ``sigma (6,)`` (push axis first)."""

    k_rest: Float[Array, "5"] = eqx.field(converter=jnp.asarray,
                                          default=(800.0, 1500.0, 60.0, 60.0, 60.0))
    sigma: Float[Array, "6"] = eqx.field(converter=jnp.asarray, default=(3.0, 3.0, 3.0, 0.4, 0.4, 0.4))


def rollout(arm: engine.Arm, model: mjx.Model, path_uv, stiffness, force, *, scene: PushScene = PushScene(),
            gains: PushGains = PushGains(), use_force: bool | Float[Array, ""] = True, q_ref=None) -> PushRollout:
    """Reproduce the pushes under eq. 14-19.

    Args:
        arm, model: from :func:`build`.
        path_uv: ``(T, 2)`` reference tip path in the plane at the model's time step (m).
        stiffness: ``(T,)`` or scalar stiffness along the push, N/m (>= 0).
        force: ``(T,)`` desired force along the push F* (N; the force the tip applies).
        scene: object parameters (a variation).
        gains: the other axes' stiffness and the damping coefficients.
        use_force: include the feed-forward ``J^T F*`` (False = condition 2); a traced 0/1 flag lets the
            conditions share one compilation.
        q_ref: precomputed ``q*`` (:func:`jaxskill.sim.engine.ik_path`); computed when None.
    """
    path_uv = as_float_array("path_uv", path_uv)
    if path_uv.ndim != 2 or path_uv.shape[1] != 2:
        raise ValueError(f"path_uv must have shape (T, 2), got {path_uv.shape}.")
    n = path_uv.shape[0]
    stiffness = jnp.broadcast_to(check_finite("stiffness", as_float_array("stiffness", stiffness)), (n,))
    force = as_float_array("force", force)
    if force.shape != (n,):
        raise ValueError(f"force must have shape ({n},) to match path_uv, got {force.shape}.")
    dt = float(arm.native.opt.timestep)
    world = to_world(path_uv)
    vel = jnp.gradient(world, dt, axis=0)
    if q_ref is None:
        q_ref, _ = engine.ik_path(arm, world)
    n_arm = arm.n_arm
    ff_on = jnp.asarray(use_force, world.dtype)  # a traced flag too: the conditions share one compilation
    # The task axes of k: push, side, vertical (world), then the three rotations.
    axes = jnp.stack([jnp.asarray(PUSH), jnp.asarray(SIDE), jnp.array([0.0, 0.0, 1.0])])

    def policy(obs, d, carry, inp):
        q_star, v_star, k_push, f_star = inp
        # Express the translational Jacobian in the (push, side, vertical) axes so k is per axis.
        jac = jnp.concatenate([axes @ obs.jac[:3], obs.jac[3:]], axis=0)
        k = jnp.concatenate([k_push[None], gains.k_rest])
        xdot = jnp.concatenate([axes @ v_star, jnp.zeros(3, v_star.dtype)])
        f_task = ff_on * f_star * jnp.concatenate([jnp.ones(1), jnp.zeros(5)])
        tau = control.joint_impedance_torque(obs.q, obs.qdot, q_star, xdot, jac, k, gains.sigma,
                                             f_ff=f_task, tau_dyn=obs.bias)
        tip_uv = to_plane(obs.pos)
        tip_vel = obs.vel[:3] @ jnp.asarray(PUSH, obs.vel.dtype)
        bottle_u, bottle_v = d.qpos[n_arm], d.qvel[n_arm]
        f_tip, f_bot = contact_forces(scene, tip_uv, tip_vel, bottle_u, bottle_v)
        qfrc = engine.ee_force_to_joints(arm, model, d, f_tip * jnp.asarray(PUSH, world.dtype))
        qfrc = qfrc.at[n_arm].add(f_bot)
        depth = jnp.maximum(tip_uv[0] - scene.button_contact, 0.0) * (jnp.abs(tip_uv[1] - scene.button_side)
                                                                     < scene.radius)
        return tau, qfrc, carry, (tip_uv, -f_tip, bottle_u, depth)

    d0 = engine.make_data(arm, jnp.asarray(arm.home, q_ref.dtype).at[:n_arm].set(q_ref[0]))
    _, _, (uv, f, bottle, depth) = engine.simulate(arm, model, d0, policy, (), (q_ref, vel, stiffness, force), n)
    soft_max = lambda x: jax.nn.logsumexp(x / 1e-3) * 1e-3  # noqa: E731  (smooth maximum, 1 mm scale)
    margins = jnp.stack([soft_max(depth) - 0.8 * BUTTON_DEPTH, soft_max(bottle) - 0.8 * BOTTLE_TRAVEL])
    return PushRollout(uv=uv, force=f, bottle=bottle, depth=depth, k=stiffness, f_ff=force * ff_on,
                       margins=margins, pushed=margins > 0)


# A view over the table from the arm's side, looking at the button and the bottle.
CAMERA: dict[str, Any] = dict(azimuth=75.0, elevation=-35.0, distance=1.15, lookat=(-0.40, -0.08, 0.08))


def animate(path, rollout: PushRollout, *, arm: engine.Arm | None = None, reference_uv=None, fps: float = 15.0,
            max_frames: int = 60, width: int = 320, height: int = 240, backend: str = "auto", camera=None):
    """Write an animation (``.gif`` / ``.mp4``; ``None``: draw only) of one unbatched reproduction: the
    tip on ``rollout.uv`` (at the table height of :data:`ORIGIN`), the bottle slid by ``rollout.bottle``.

    Args:
        path: the file, or None.
        rollout: one :class:`PushRollout` (``uv (T, 2)``), sampled at the model's time step.
        arm: the scene of :func:`build` (built when None).
        reference_uv: the reference tip path ``(T', 2)``, drawn as a dark line.
        fps, max_frames, width, height, backend: see :func:`jaxskill.render.animate_tool_path`.
        camera: a :class:`jaxskill.render.Camera` (default :data:`CAMERA`).

    Returns:
        :class:`jaxskill.render.PathAnimation` (frames, joint angles, IK residual).
    """
    from .. import render

    uv, bottle = np.asarray(rollout.uv, dtype=float), np.asarray(rollout.bottle, dtype=float)
    if uv.ndim != 2 or uv.shape[1] != 2 or bottle.shape != uv.shape[:1]:
        raise ValueError(f"rollout must be one reproduction (uv (T, 2), bottle (T,)), got uv {uv.shape} and bottle "
                         f"{bottle.shape}; index a batched rollout first.")
    arm = build() if arm is None else arm
    if arm.native.nq != arm.n_arm + 1:
        raise ValueError(f"arm must be the pushing scene of build() (arm joints + the bottle slide), got nq = "
                         f"{arm.native.nq} with n_arm = {arm.n_arm}.")
    target = None if reference_uv is None else np.asarray(to_world(np.asarray(reference_uv, dtype=float)))
    camera = render.Camera(**CAMERA) if camera is None else camera
    return render.animate_tool_path(path, arm, np.asarray(to_world(uv)), float(arm.native.opt.timestep),
                                    extra=bottle, fps=fps, max_frames=max_frames, width=width, height=height,
                                    backend=backend, camera=camera, target=target)
