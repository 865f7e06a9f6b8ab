"""Zhang et al.'s elastic-band task on the UR5 under admittance control (section 3.2, Fig. 6, 9-11).

The band is a spatial tendon from the tool tip (site ``ee``) to an anchor low on the pole, a spring that
only pulls (MuJoCo's dead band ``springlength="0 L0"``). The robot must carry the band's free end from
its grip point up over the pole top and down on the far side. The reference passes the pole top with
``clearance``; under admittance control the tool deviates from it by about ``f / K_d``, so the task
succeeds when the tool still clears the pole top while the band pulls it down: the **margin** is the
tool's height above the pole top where it crosses the pole (a smooth, differentiable weighting by the
horizontal distance to the pole), success is ``margin > 0``.

The controller is Zhang et al. 2025 eq. 10 in discrete time, ``B_d (xdot - xdot_d) + K_d (x - x_d) = f_ext``,
with ``K_d(t)`` from the stiffness profile and ``B_d = 2 zeta sqrt(K_d m)`` from a damping ratio; its
output drives the inner position servo (:mod:`jaxskill.sim.servo`). ``f_ext`` is what the flange F/T
sensor reads of the band (the band's tension along the band).

A band is rated by the force that stretches it over the pole: a 10 lb band needs 44.5 N at the pole
top, a 20 lb band twice that (``band_stiffness``).

The skill on the task: :func:`learn_skill` turns a demonstration into one DMP of motion and stiffness,
:class:`BandRunner` rolls a skill out over many band variations at once (compiled once), and
:func:`band_generalization` compares the original, doubled (the paper's rule) and gradient-tuned
(:mod:`jaxskill.tune`) stiffness on a heavier band.
"""

from __future__ import annotations

import time
from typing import Any, NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float
from mujoco import mjx

from .. import control, dmp
from .._checks import as_float_array, check_finite, is_concrete
from ..paths import waypoint_path
from . import arms, engine, servo

LBF = 4.4482216  # N per pound-force
ROBOT_GAIN = 2.0  # the robot's stiffness is twice the human's (Zhang et al. 2025, section 3.2)


class BandGeometry(eqx.Module):
    """Where things are (m, UR5 base frame; the task lies in the plane ``y``)."""

    y: float = eqx.field(static=True, default=-0.11)
    pole_x: float = eqx.field(static=True, default=-0.45)
    pole_top: float = eqx.field(static=True, default=0.35)
    anchor_z: float = eqx.field(static=True, default=-0.14)
    start: tuple = eqx.field(static=True, default=(-0.36, 0.0))
    place: tuple = eqx.field(static=True, default=(-0.56, 0.28))
    clearance: float = eqx.field(static=True, default=0.076)
    rest_length: float = eqx.field(static=True, default=0.15)
    # timing (s): hold, carry to the pole top, carry down the far side, hold
    durations: tuple = eqx.field(static=True, default=(0.5, 2.5, 1.5, 0.5))

    @property
    def anchor(self):
        return np.array([self.pole_x, self.y, self.anchor_z])

    @property
    def waypoint(self):
        return np.array([self.pole_x, self.y, self.pole_top + self.clearance])


def band_stiffness(pounds, geometry: BandGeometry = BandGeometry()):
    """Band stiffness (N/m) such that stretching it to the pole-top waypoint takes ``pounds`` lbf."""
    stretch = np.linalg.norm(geometry.waypoint - geometry.anchor) - geometry.rest_length
    return jnp.asarray(pounds) * LBF / stretch


def build(geometry: BandGeometry = BandGeometry(), arm: str = "ur5") -> engine.Arm:
    """The arm with the pole, the anchor and the band (stiffness 1 N/m; set ``tendon_stiffness``, or
    use :func:`with_band`)."""
    g = geometry
    world = f"""
    <site name="anchor" pos="{g.pole_x} {g.y} {g.anchor_z}" size="0.01" rgba="0 0.6 0 1"/>
    <geom name="pole" type="cylinder" pos="{g.pole_x} {g.y + 0.03} {(g.pole_top + g.anchor_z - 0.06) / 2}"
          size="0.012 {(g.pole_top - g.anchor_z + 0.06) / 2}"
          rgba="0.4 0.4 0.45 1"/>"""
    sections = f"""
  <tendon>
    <spatial name="band" stiffness="1" springlength="0 {g.rest_length}" damping="0.5" width="0.004"
             rgba="0.9 0.2 0.2 1">
      <site site="ee"/>
      <site site="anchor"/>
    </spatial>
  </tendon>"""
    return engine.load(arms.scene_xml(arm, world=world, sections=sections))


def with_band(model: mjx.Model, stiffness) -> mjx.Model:
    """``model`` with the band's stiffness (N/m) set; vmap over ``stiffness`` for a batch of bands."""
    return model.replace(tendon_stiffness=jnp.reshape(jnp.asarray(stiffness, model.tendon_stiffness.dtype), (1,)))


def reference_path(geometry: BandGeometry = BandGeometry(), dt: float = 0.002) -> Float[Array, "T 3"]:
    """The demonstrated tool path (minimum jerk between grip point, pole-top waypoint and placement)."""
    g = geometry
    pts = np.array([[g.start[0], g.y, g.start[1]], [g.start[0], g.y, g.start[1]], g.waypoint,
                    [g.place[0], g.y, g.place[1]], [g.place[0], g.y, g.place[1]]])
    return waypoint_path(pts, g.durations, dt)


def band_force(arm: engine.Arm, model: mjx.Model, d: mjx.Data) -> Float[Array, "3"]:
    """Force of the band on the tool (N, world frame): tension beyond the rest length, towards the anchor."""
    p = d.site_xpos[arm.ee_site]
    a = d.site_xpos[arm.native.site("anchor").id]
    length = d.ten_length[0]
    tension = model.tendon_stiffness[0] * jnp.maximum(length - model.tendon_lengthspring[0, 1], 0.0)
    return tension * (a - p) / length


def clearance_margin(pos, geometry: BandGeometry, pole_top=None, width: float = 0.01):
    """Smooth signed height (m) of the tool above the pole top where it crosses the pole: the mean of
    ``z - pole_top`` weighted by ``exp(-(x - pole_x)^2 / (2 width^2))`` over the trajectory ``pos (T, 3)``."""
    pole_top = geometry.pole_top if pole_top is None else pole_top
    logw = -0.5 * ((pos[:, 0] - geometry.pole_x) / width) ** 2
    w = jax.nn.softmax(logw)
    return jnp.sum(w * (pos[:, 2] - pole_top))


class BandRollout(eqx.Module):
    """One reproduction: tool position ``pos``, admittance command ``cmd``, reference ``ref``, band force
    on the tool ``force`` (T, 3); the ``stiffness`` used (T, 3); ``error = |pos - ref|`` (T,);
    ``margin`` (m) and ``success``."""

    pos: Float[Array, "T 3"]
    cmd: Float[Array, "T 3"]
    ref: Float[Array, "T 3"]
    force: Float[Array, "T 3"]
    stiffness: Float[Array, "T 3"]
    error: Float[Array, " T"]
    margin: Float[Array, ""]
    success: Array


@eqx.filter_jit
def initial_state(arm: engine.Arm, path) -> mjx.Data:
    """The arm at rest with the tool on the first point of ``path`` (home orientation)."""
    ik = engine.inverse_kinematics(arm, path[0])
    qpos = jnp.asarray(arm.home, ik.q.dtype).at[: arm.n_arm].set(ik.q)
    d = engine.make_data(arm, qpos)
    return eqx.error_if(d, ~ik.converged, "the band task's start point is out of the arm's reach.")


def rollout(arm: engine.Arm, model: mjx.Model, d0: mjx.Data, path, stiffness, *, geometry=BandGeometry(),
            pole_top=None, damping_ratio: float | jax.Array = 1.0, mass: float = 5.0,
            gains: servo.ServoGains | None = None) -> BandRollout:
    """Reproduce the skill: admittance (Zhang et al. 2025 eq. 10) around ``path`` with stiffness ``K_d(t)``.

    Args:
        arm, model: the scene from :func:`build` (``model`` with the band stiffness set).
        d0: initial state (:func:`initial_state`).
        path: ``(T, 3)`` reference tool positions x_d at the model's time step (m).
        stiffness: ``(T, 3)`` (or ``(3,)``) admittance stiffness K_d per axis (N/m, >= 0).
        geometry: task geometry; ``pole_top`` overrides its pole height (a traced variation).
        damping_ratio, mass: ``B_d = 2 zeta sqrt(K_d m)`` (``m`` kg, the nominal mass the ratio refers to).
        gains: inner servo gains (default: the UR5's).

    Returns:
        :class:`BandRollout`.
    """
    path = as_float_array("path", path)
    if path.ndim != 2 or path.shape[1] != 3:
        raise ValueError(f"path must have shape (T, 3), got {path.shape}.")
    n = path.shape[0]
    stiffness = as_float_array("stiffness", stiffness)
    if stiffness.shape == (3,):
        stiffness = jnp.broadcast_to(stiffness, (n, 3))
    if stiffness.shape != (n, 3):
        raise ValueError(f"stiffness must have shape (3,) or ({n}, 3) to match path, got {stiffness.shape}.")
    stiffness = check_finite("stiffness", stiffness)
    if is_concrete(stiffness) and bool(jnp.any(stiffness < 0)):
        raise ValueError(f"stiffness must be >= 0 N/m everywhere, got a minimum of {float(jnp.min(stiffness))}.")
    gains = servo.gains_for("ur5") if gains is None else gains
    dt = float(arm.native.opt.timestep)
    vel = jnp.gradient(path, dt, axis=0)
    damping = jax.vmap(control.admittance_damping, (0, None, None))(stiffness, damping_ratio, mass)
    rot_des = engine.forward_kinematics(arm, d0.qpos[: arm.n_arm], model)[1]
    nv = arm.native.nv

    def policy(obs, d, carry, inp):
        x_cmd, q_ref = carry
        x_d, v_d, k, b = inp
        f = band_force(arm, model, d)
        x_next, v_cmd = control.admittance_step(x_cmd, x_d, v_d, f, k, b, dt)
        qd_ref = servo.reference_rate(obs, x_cmd, v_cmd, rot_des, gains)
        tau = servo.torque(obs, q_ref, qd_ref, gains)
        return tau, jnp.zeros(nv, tau.dtype), (x_next, q_ref + dt * qd_ref), (x_cmd, f)

    carry0 = (path[0], d0.qpos[: arm.n_arm])
    _, obs, (cmd, force) = engine.simulate(arm, model, d0, policy, carry0, (path, vel, stiffness, damping), n)
    margin = clearance_margin(obs.pos, geometry, pole_top)
    return BandRollout(pos=obs.pos, cmd=cmd, ref=path, force=force, stiffness=stiffness,
                       error=jnp.linalg.norm(obs.pos - path, axis=-1), margin=margin, success=margin > 0)


def smooth_demonstration(demo):
    """Zhang et al. 2025 smooths its signals before learning: the camera path by a cubic Savitzky-Golay fit over
    31 samples (0.31 s at 100 Hz), the sEMG stiffness by a zero-phase 2nd-order 1.5 Hz low-pass.
    Returns ``(position (T, 3), stiffness (T, 3))`` of the first demonstration."""
    from .. import signals

    pos = signals.savgol(demo.position[0], 31, 3)
    stiff = signals.sosfiltfilt(signals.butter(2, 1.5, 1.0 / demo.dt), demo.stiffness[0])
    return pos, stiff


# --------------------------------------------------------------------------- the learned skill on the task


class BandSkill(NamedTuple):
    """The learned band skill: the demonstration, the motion + stiffness DMP (6 channels: X, Y, Z
    position, X, Y, Z human stiffness), its rollout ``reference (T, 6)`` at the sim step ``dt``.
    ``demo`` is any demonstration with ``position`` and ``stiffness`` ``(1, T, 3)`` and ``dt`` (e.g.
    :func:`jaxskill.synth.band.demonstration`'s; this package does not import the synthetic world)."""

    demo: Any
    model: dmp.DMP
    reference: jax.Array
    dt: float

    @property
    def path(self):
        return self.reference[:, :3]


def learn_skill(demo, *, dt: float = 0.002, n_basis: int = 50) -> BandSkill:
    """A band demonstration (``position`` and ``stiffness`` ``(1, T, 3)`` sampled every ``demo.dt`` s, e.g.
    :func:`jaxskill.synth.band.demonstration`) -> smoothing (:func:`smooth_demonstration`) -> one DMP of
    motion and stiffness -> reference and human stiffness at the sim step ``dt``."""
    y = jnp.concatenate(smooth_demonstration(demo), axis=1)
    model = dmp.fit(y, demo.dt, n_basis=n_basis)
    n = (y.shape[0] - 1) * int(round(demo.dt / dt)) + 1
    x, _, _ = dmp.rollout(model, n, dt)
    return BandSkill(demo, model, x, dt)


def stiffness_trajectory(skill: BandSkill, gain: float):
    """The robot's stiffness ``(T, 3)``: the stiffness DMP scaled by ``gain`` (Zhang et al. 2025 doubles it) rolled
    out."""
    scaled = dmp.scale_channels(skill.model, gain, channels=[3, 4, 5])
    xs, _, _ = dmp.rollout(scaled, skill.reference.shape[0], skill.dt)
    return xs[:, 3:]


def position_rmse_mm(skill: BandSkill, geometry=None) -> float:
    """RMSE of the DMP's reference path against the true (noise-free) demonstrated path, mm."""
    geometry = BandGeometry() if geometry is None else geometry
    dt_demo = skill.demo.dt
    sub = skill.reference[:: int(round(dt_demo / skill.dt)), :3]
    return 1e3 * float(jnp.sqrt(jnp.mean((sub - reference_path(geometry, dt_demo)) ** 2)))


class BandRunner:
    """Batched (sharded over the devices) and nominal MJX band rollouts of a skill's path for any band
    rating, stiffness trajectory and damping ratio: compiled once, shared by every task."""

    def __init__(self, skill: BandSkill, geometry=None, arm=None):
        self.geometry = BandGeometry() if geometry is None else geometry
        self.arm = build(self.geometry) if arm is None else arm
        self.skill = skill
        path = skill.path
        d0 = initial_state(self.arm, path)
        geo, a = self.geometry, self.arm

        def one(pounds, stiffness, damping_ratio, bs, ss, pole_top):
            m = with_band(a.model, band_stiffness(pounds, geo) * bs)
            return rollout(a, m, d0, path, stiffness * ss, geometry=geo, pole_top=pole_top,
                                damping_ratio=damping_ratio)

        self._batched = engine.sharded_vmap(one, (None, None, None, 0, 0, 0))
        self._nominal = jax.jit(one)

    def run(self, pounds, stiffness, var, damping_ratio=1.0):
        """Roll out over the variations ``var`` (:class:`jaxskill.tune.Variations`) and once nominally.
        Returns ``(summary dict, nominal dict of pos, stiffness, error, force)``."""
        pounds, zeta = jnp.asarray(pounds, float), jnp.asarray(damping_ratio, float)
        r = self._batched(pounds, stiffness, zeta, var.band_scale, var.stiffness_scale, var.pole_top)
        nom = self._nominal(pounds, stiffness, zeta, 1.0, 1.0, self.geometry.pole_top)
        summary = {
            "band_lb": float(pounds), "variations": int(r.margin.shape[0]),
            "success_rate": float(jnp.mean(r.success)), "margin_mm_mean": 1e3 * float(jnp.mean(r.margin)),
            "margin_mm_min": 1e3 * float(jnp.min(r.margin)), "margin_mm_max": 1e3 * float(jnp.max(r.margin)),
            "max_tracking_error_mm": 1e3 * float(jnp.mean(jnp.max(r.error, axis=1))),
            "peak_band_force_N": float(jnp.mean(jnp.max(jnp.linalg.norm(r.force, axis=-1), axis=1))),
            "mean_stiffness_N_per_m": float(jnp.mean(r.stiffness)),
            "peak_stiffness_z_N_per_m": float(jnp.max(nom.stiffness[:, 2])),
            "damping_ratio": float(zeta), "nominal_success": bool(nom.success),
        }
        runs = {"pos": np.asarray(nom.pos), "stiffness": np.asarray(nom.stiffness), "error": np.asarray(nom.error),
                "force": np.asarray(nom.force)}
        return summary, runs


def band_generalization(runner: BandRunner, key, *, pounds: float = 20.0, n_train: int = 8, n_test: int = 32,
                        steps: int = 20, learning_rate: float = 0.1, progress: bool = True):
    """The heavier band with the original (x1), doubled (x2, the paper's rule) and tuned stiffness.

    The tuned profile (:func:`jaxskill.tune.tune`: per-axis scale, goal, forcing weights and damping
    ratio by Adam from the doubled one) is fitted on ``n_train`` variations; all three are rolled out on
    the same ``n_test`` held-out ones by the runner. Returns ``(rows, nominal runs, tuning info)``.
    """
    from .. import tune  # tune builds on this module

    skill, geometry = runner.skill, runner.geometry
    task = tune.make_task(skill.path, dmp.select_channels(skill.model, slice(3, 6)), pounds=pounds, geometry=geometry,
                          robot_gain=ROBOT_GAIN, arm=runner.arm)
    k_train, k_test = jax.random.split(key)
    train = tune.sample_variations(k_train, n_train, geometry)
    test = tune.sample_variations(k_test, n_test, geometry)
    t0 = time.perf_counter()
    res = tune.tune(task, train, steps=steps, learning_rate=learning_rate, init=tune.init_params(task, scale=2.0),
                    progress=progress)
    t_tune = time.perf_counter() - t0
    profiles = {"original (x1)": (stiffness_trajectory(skill, ROBOT_GAIN), 1.0),
                "doubled (x2, paper)": (stiffness_trajectory(skill, 2 * ROBOT_GAIN), 1.0),
                "tuned (Adam)": (tune.stiffness_profile(task, res.profile), res.profile.damping_ratio)}
    rows, runs = {}, {}
    for name, (k, zeta) in profiles.items():
        rows[name], runs[f"{name}, {pounds:g} lb"] = runner.run(pounds, k, test, zeta)
    rows["tuned (Adam)"].update({"scale_xyz": [round(float(v), 3) for v in res.profile.scale],
                                 "rollouts": int(res.rollouts)})
    info = {"train_variations": n_train, "held_out_variations": n_test, "steps": steps,
            "learning_rate": learning_rate, "rollouts": int(res.rollouts), "seconds": round(t_tune, 1),
            "loss_history": [float(v) for v in res.loss], "grad_all_finite": bool(np.all(res.grad_finite)),
            "train_success_rate": float(res.success_rate)}
    return rows, runs, info
