"""The adaptive-skills paper's water-lifting task: carry a bottle over an obstacle to a goal under joint-space
impedance.

The bottle hangs ``hang`` m below the gripper; its weight and inertia act on the tool as an external
force, ``f = m_p (g - a_tool)``, which the controller's dynamic model does not know (it compensates the
arm, as the multimodal HSMM paper eq. 14 assumes), so the tool sags by about ``m_p g / k_z`` under the vertical
stiffness. Payloads: one third, half and a full bottle (0.5 L -> 0.17, 0.25, 0.5 kg of water plus the
bottle). The path rises over an obstacle of height ``obstacle_top`` between ``obstacle_x0`` and
``obstacle_x1`` with a planned clearance, and ends at the goal.

**Success** = the bottle's bottom clears the obstacle (smooth margin: a soft minimum of its height
above the obstacle over the samples above it) **and** the tool arrives within ``goal_tolerance`` of
the goal. The controller is :func:`jaxskill.control.joint_impedance_torque` (the multimodal HSMM paper eq. 14-19) with
``q*`` from :func:`jaxskill.sim.engine.ik_path`.

:func:`animate` draws a rollout (:mod:`jaxskill.render`) in :func:`render_scene`, the arm with the
obstacle, the table and the bottle hanging ``hang`` m under the tool drawn in: the bottle is only a force
in the rollout, so in the picture it rides on three slide joints set from the tool path.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float
from mujoco import mjx

from .. import control
from .._checks import as_float_array, check_finite
from ..paths import waypoint_path
from . import arms, engine

BOTTLE_MASS = 0.05  # kg, empty 0.5 L bottle
WATER = 0.5  # kg, a full bottle's water
PAYLOADS = {"third": BOTTLE_MASS + WATER / 3, "half": BOTTLE_MASS + WATER / 2, "full": BOTTLE_MASS + WATER}


class LiftGeometry(eqx.Module):
    """Task layout (m, UR5 base frame; the path lies in the plane ``y``) and timing (s)."""

    y: float = eqx.field(static=True, default=-0.11)
    start: tuple = eqx.field(static=True, default=(-0.30, 0.10))
    goal: tuple = eqx.field(static=True, default=(-0.62, 0.10))
    obstacle_x0: float = eqx.field(static=True, default=-0.50)
    obstacle_x1: float = eqx.field(static=True, default=-0.42)
    obstacle_top: float = eqx.field(static=True, default=0.12)
    hang: float = eqx.field(static=True, default=0.10)
    clearance: float = eqx.field(static=True, default=0.035)
    goal_tolerance: float = eqx.field(static=True, default=0.02)
    durations: tuple = eqx.field(static=True, default=(0.5, 1.5, 1.2, 1.5, 0.8))


def reference_path(geometry: LiftGeometry = LiftGeometry(), dt: float = 0.002) -> Float[Array, "T 3"]:
    """Tool path: hold, lift, carry over the obstacle (bottle bottom ``clearance`` above it), lower to the
    goal, hold (minimum-jerk segments)."""
    g = geometry
    over_z = g.obstacle_top + g.hang + g.clearance
    pts = np.array([[g.start[0], g.y, g.start[1]], [g.start[0], g.y, g.start[1]],
                    [g.obstacle_x1 + 0.04, g.y, over_z], [g.obstacle_x0 - 0.04, g.y, over_z],
                    [g.goal[0], g.y, g.goal[1]], [g.goal[0], g.y, g.goal[1]]])
    return waypoint_path(pts, g.durations, dt)


def build(arm: str = "ur5") -> engine.Arm:
    return engine.load(arm)


class LiftRollout(eqx.Module):
    """Tool position ``pos (T, 3)``, the bottle bottom's height ``bottom (T,)``, stiffness used ``k (T,)``;
    ``clearance`` (m, soft minimum over the obstacle), ``arrival`` error (m), margins ``(2,)``
    (clearance, tolerance - arrival) and ``success``."""

    pos: Float[Array, "T 3"]
    bottom: Float[Array, " T"]
    k: Float[Array, " T"]
    clearance: Float[Array, ""]
    arrival: Float[Array, ""]
    margins: Float[Array, "2"]
    success: Array


def obstacle_clearance(pos, geometry: LiftGeometry, width: float = 0.002, temperature: float = 0.002):
    """Soft minimum of the bottle bottom's height above the obstacle top (m) over the samples above the
    obstacle: ``-T log sum_t w_t exp(-h_t / T) + T log sum_t w_t`` with log-weights falling off
    quadratically (scale ``width``) outside the obstacle's x-extent, fast enough that the low parts of
    the path elsewhere never dominate, and smooth for gradients."""
    g = geometry
    x = pos[:, 0]
    logw = -(jax.nn.relu(g.obstacle_x0 - x) / width) ** 2 - (jax.nn.relu(x - g.obstacle_x1) / width) ** 2
    height = pos[:, 2] - g.hang - g.obstacle_top
    return -temperature * (jax.nn.logsumexp(logw - height / temperature) - jax.nn.logsumexp(logw))


def rollout(arm: engine.Arm, model: mjx.Model, path, stiffness, payload, *, geometry: LiftGeometry = LiftGeometry(),
            k_rest=(600.0, 600.0, 40.0, 40.0, 40.0), sigma=(3.0, 3.0, 3.0, 0.4, 0.4, 0.4), q_ref=None) -> LiftRollout:
    """Carry ``payload`` kg along ``path (T, 3)`` with vertical stiffness ``stiffness`` (``(T,)`` or
    scalar, N/m); the other axes keep ``k_rest`` (x, y: N/m; rotations: N·m/rad)."""
    path = as_float_array("path", path)
    if path.ndim != 2 or path.shape[1] != 3:
        raise ValueError(f"path must have shape (T, 3), got {path.shape}.")
    n = path.shape[0]
    k_z = jnp.broadcast_to(check_finite("stiffness", as_float_array("stiffness", stiffness)), (n,))
    dt = float(arm.native.opt.timestep)
    vel = jnp.gradient(path, dt, axis=0)
    if q_ref is None:
        q_ref, _ = engine.ik_path(arm, path)
    k_rest = jnp.asarray(k_rest, path.dtype)
    sigma = jnp.asarray(sigma, path.dtype)
    gravity = jnp.array([0.0, 0.0, -9.81], path.dtype)
    payload = jnp.asarray(payload, path.dtype)

    def policy(obs, d, carry, inp):
        q_star, v_star, k_vert = inp
        # Cartesian order (x, y, z, rotations): k = [x, y, z, rx, ry, rz].
        k = jnp.concatenate([k_rest[:2], k_vert[None], k_rest[2:]])
        xdot = jnp.concatenate([v_star, jnp.zeros(3, v_star.dtype)])
        tau = control.joint_impedance_torque(obs.q, obs.qdot, q_star, xdot, obs.jac, k, sigma, tau_dyn=obs.bias)
        acc = obs.jac[:3] @ d.qacc[: arm.n_arm]  # previous step's tool acceleration
        qfrc = engine.ee_force_to_joints(arm, model, d, payload * (gravity - acc))
        return tau, qfrc, carry, obs.pos[2] - geometry.hang

    qpos0 = jnp.asarray(arm.home, q_ref.dtype).at[: arm.n_arm].set(q_ref[0])
    d0 = engine.make_data(arm, qpos0)
    _, obs, bottom = engine.simulate(arm, model, d0, policy, (), (q_ref, vel, k_z), n)
    clearance = obstacle_clearance(obs.pos, geometry)
    arrival = jnp.linalg.norm(obs.pos[-1] - path[-1])
    margins = jnp.stack([clearance, geometry.goal_tolerance - arrival])
    return LiftRollout(pos=obs.pos, bottom=bottom, k=k_z, clearance=clearance, arrival=arrival, margins=margins,
                       success=jnp.all(margins > 0))


# The drawn bottle: a 0.5 L bottle's radius, its body shortened to fit under the tool with its string.
_BOTTLE_RADIUS = 0.032
_BOTTLE_HALF_HEIGHT = 0.035
# A view from the side of the path plane, a little from above and from the obstacle's side.
CAMERA = dict(azimuth=105.0, elevation=-18.0, distance=1.05)


def render_scene(geometry: LiftGeometry = LiftGeometry(), arm: str = "ur5") -> engine.Arm:
    """The arm of :func:`build` with the task drawn in, for pictures only: the obstacle, the table under
    the start and the goal (its top at the bottle bottom's start height), a goal marker and the bottle,
    a body on three slide joints (x, y, z: its position is the tool's) hanging ``hang`` m below the tool.
    Every added geom is visual (no contacts); the arm's joints come first, as in :func:`build`."""
    g = geometry
    top = g.start[1] - g.hang  # the bottle's bottom at the start
    ox, oz = 0.5 * (g.obstacle_x0 + g.obstacle_x1), 0.5 * (g.obstacle_top + top)
    x_lo, x_hi = min(g.start[0], g.goal[0]) - 0.08, max(g.start[0], g.goal[0]) + 0.08
    h = _BOTTLE_HALF_HEIGHT
    world = f"""
    <geom name="lift_table" type="box" contype="0" conaffinity="0" pos="{0.5 * (x_lo + x_hi)} {g.y} {top - 0.006}"
          size="{0.5 * (x_hi - x_lo)} 0.12 0.006" rgba="0.7 0.6 0.5 1"/>
    <geom name="obstacle" type="box" contype="0" conaffinity="0" pos="{ox} {g.y} {oz}"
          size="{0.5 * (g.obstacle_x1 - g.obstacle_x0)} 0.09 {0.5 * (g.obstacle_top - top)}" rgba="0.75 0.2 0.15 1"/>
    <geom name="goal" type="cylinder" contype="0" conaffinity="0" pos="{g.goal[0]} {g.y} {top + 0.001}"
          size="0.045 0.001" rgba="0.1 0.65 0.25 1"/>
    <body name="bottle">
      <joint name="bottle_x" type="slide" axis="1 0 0"/>
      <joint name="bottle_y" type="slide" axis="0 1 0"/>
      <joint name="bottle_z" type="slide" axis="0 0 1"/>
      <geom type="capsule" contype="0" conaffinity="0" fromto="0 0 0 0 0 {-(g.hang - 2 * h)}" size="0.003"
            mass="0.001" rgba="0.2 0.2 0.2 1"/>
      <geom type="cylinder" contype="0" conaffinity="0" pos="0 0 {-(g.hang - h)}" size="{_BOTTLE_RADIUS} {h}"
            mass="0.05" rgba="0.2 0.45 0.95 0.85"/>
    </body>"""
    return engine.load(arms.scene_xml(arm, world=world), n_arm=len(arms.ARMS[arm].d))


def animate(path, pos, *, geometry: LiftGeometry = LiftGeometry(), dt: float = 0.002, arm: str = "ur5",
            target=None, fps: float = 15.0, max_frames: int = 60, width: int = 320, height: int = 240,
            backend: str = "auto", camera=None):
    """Write an animation (``.gif`` / ``.mp4``; ``None``: draw only) of a lift from its tool path
    ``pos (T, 3)`` (m, e.g. ``LiftRollout.pos``, one sample every ``dt`` s) in :func:`render_scene`, the
    bottle hanging under the tool; ``target``: the planned path ``(T', 3)``, drawn as a dark line.
    ``camera``: a :class:`jaxskill.render.Camera` (default :data:`CAMERA`, looking at the path).
    Returns the :class:`jaxskill.render.PathAnimation` (frames, joint angles, IK residual)."""
    from .. import render

    pos = np.asarray(pos, dtype=float)
    if pos.ndim != 2 or pos.shape[1] != 3:
        raise ValueError(f"pos must have shape (T, 3), got {pos.shape}.")
    scene = render_scene(geometry, arm)
    if camera is None:
        g = geometry
        lookat = (0.5 * (g.start[0] + g.goal[0]), g.y, g.obstacle_top)
        camera = render.Camera(lookat=lookat, **CAMERA)
    return render.animate_tool_path(path, scene, pos, dt, extra=pos, fps=fps, max_frames=max_frames, width=width,
                                    height=height, backend=backend, camera=camera, target=target)
