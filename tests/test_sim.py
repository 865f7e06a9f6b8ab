"""The MJX arms, the controlled step against native MuJoCo, and the four tasks."""

import equinox as eqx
import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco import mjx

from jaxskill import dmp, identify, signals
from jaxskill.io import Recording
from jaxskill.sim import arms, band, engine, lifting, pushing
from jaxskill.synth import band as band_demo
from jaxskill.synth import human, perturb, rig


@pytest.mark.parametrize("name", sorted(arms.ARMS))
def test_mjcf_kinematics_equal_the_dh_table(name):
    spec = arms.ARMS[name]
    m = mujoco.MjModel.from_xml_path(str(arms.xml_path(name)))
    d = mujoco.MjData(m)
    rng = np.random.default_rng(0)
    for _ in range(10):
        q = rng.uniform(-np.pi, np.pi, m.nq)
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        pose = arms.dh_forward_kinematics(spec, q)
        np.testing.assert_allclose(d.site_xpos[m.site("ft").id], pose[:3, 3], atol=1e-12)
        np.testing.assert_allclose(d.site_xmat[m.site("ft").id].reshape(3, 3), pose[:3, :3], atol=1e-12)
    np.testing.assert_allclose(m.body_mass[1: 1 + len(spec.mass)], spec.mass)
    np.testing.assert_allclose(m.actuator_ctrlrange[:, 1], spec.torque_limit)
    assert arms.xml_path(name).read_text() == arms.arm_xml(spec)  # shipped file = the tables


def test_load_rejects_bad_models(tmp_path):
    xml = arms.xml_path("ur5").read_text().replace('<site name="ee"', '<site name="tip"')
    with pytest.raises(ValueError, match="site named 'ee'"):
        engine.load(xml)
    with pytest.raises(ValueError, match="no file"):
        engine.load(str(tmp_path / "missing.xml"))
    with pytest.raises(ValueError, match="n_arm"):
        engine.load("ur5", n_arm=9)
    with pytest.raises(ValueError, match="home"):
        engine.load("ur5", home=np.zeros(4))


def _pd_policy_pair(arm, q_target):
    kp, kv = np.array([600.0] * 3 + [80.0] * (arm.n_arm - 3)), np.full(arm.n_arm, 20.0)

    def policy(obs, d, carry, inp):
        tau = kp * (q_target - obs.q) - kv * obs.qdot + obs.bias
        return tau, jnp.zeros(arm.native.nv, tau.dtype), carry, ()

    def policy_np(data):
        n = arm.n_arm
        tau = kp * (q_target - data.qpos[:n]) - kv * data.qvel[:n] + data.qfrc_bias[:n]
        return tau, np.zeros(arm.native.nv)

    return policy, policy_np


# one scene in the fast suite: each is a float64 MJX program of its own (~12 s to compile on 2 cores)
@pytest.mark.parametrize("scene", ["ur5", pytest.param("iiwa7", marks=pytest.mark.slow),
                                   pytest.param("band", marks=pytest.mark.slow)])
def test_mjx_step_matches_native(x64, scene):
    """The same controlled step from the same state: qpos, qvel within 1e-5 after 100 steps."""
    arm = band.build() if scene == "band" else engine.load(scene)
    if scene == "band":
        arm = eqx.tree_at(lambda a: a.model, arm, band.with_band(arm.model, 300.0))
        arm.native.tendon_stiffness[0] = 300.0
    q0 = np.asarray(arm.home)
    q_target = q0[: arm.n_arm] + 0.3
    policy, policy_np = _pd_policy_pair(arm, q_target)
    d0 = engine.make_data(arm)
    final, obs, _ = jax.jit(lambda d: engine.simulate(arm, arm.model, d, policy, (), None, 100))(d0)
    data = mujoco.MjData(arm.native)
    data.qpos[:] = q0
    for _ in range(100):
        engine.native_step(arm.native, data, policy_np)
    assert np.abs(data.qpos - q0).max() > 0.05  # it moved
    np.testing.assert_allclose(np.asarray(final.qpos), data.qpos, atol=1e-5)
    np.testing.assert_allclose(np.asarray(final.qvel), data.qvel, atol=1e-5)


def test_band_force_is_the_tendon_force(x64):
    arm = band.build()
    model = band.with_band(arm.model, 250.0)
    d = engine.make_data(arm, np.r_[0.2, -1.2, 1.5, -1.8, -1.571, 0.0])
    d = jax.jit(lambda d: mjx.fwd_velocity(model, mjx.fwd_position(model, d)))(d)
    f = band.band_force(arm, model, d)
    jac = engine.site_jacobian(arm, model, d, arm.ee_site)[:3]
    spring = d.qfrc_passive + np.asarray(model.dof_damping) * np.asarray(d.qvel)
    np.testing.assert_allclose(np.asarray(jac.T @ f), np.asarray(spring), atol=1e-9)
    assert float(jnp.linalg.norm(f)) > 1.0


def test_inverse_kinematics_reaches_and_flags():
    arm = engine.load("ur5")
    p, _ = engine.forward_kinematics(arm, jnp.asarray(arm.home))
    targets = p + jnp.array([[-0.1, 0.0, 0.1], [0.05, -0.1, 0.0], [2.0, 0.0, 0.3]])
    res = jax.jit(jax.vmap(lambda t: engine.inverse_kinematics(arm, t)))(targets)
    assert list(np.asarray(res.converged)) == [True, True, False]
    data = mujoco.MjData(arm.native)
    for q, target in zip(np.asarray(res.q[:2]), np.asarray(targets[:2])):
        data.qpos[:] = q
        mujoco.mj_kinematics(arm.native, data)
        np.testing.assert_allclose(data.site_xpos[arm.ee_site], target, atol=2e-4)
    with pytest.raises(Exception, match="out of the arm's reach"):
        jax.block_until_ready(jax.jit(lambda p: band.initial_state(arm, p))(targets[2:]))


# --------------------------------------------------------------------------- elastic band (Zhang et al. 2025)


@pytest.fixture(scope="module")
def band_skill():
    """The demonstration's DMP (motion + stiffness) and the scene."""
    g = band.BandGeometry()
    demo = band_demo.demonstration(jax.random.PRNGKey(0), g)
    y = jnp.concatenate(band.smooth_demonstration(demo), axis=1)
    model = dmp.fit(y, 0.01, n_basis=30)
    x, _, _ = dmp.rollout(model, (y.shape[0] - 1) * 5 + 1, 0.002)
    arm = band.build(g)
    return g, model, x[:, :3], arm, band.initial_state(arm, x[:, :3])


def _band_run(band_skill, pounds, gain, bs, ss, pole_top):
    g, model, path, arm, d0 = band_skill
    scaled = dmp.scale_channels(model, 2.0 * gain * ss, channels=[3, 4, 5])
    xs, _, _ = dmp.rollout(scaled, path.shape[0], 0.002)
    m = band.with_band(arm.model, band.band_stiffness(pounds, g) * bs)
    return band.rollout(arm, m, d0, path, xs[:, 3:], geometry=g, pole_top=pole_top)


def test_band_reproduces_zhang2025_pattern_over_band_variations(band_skill):
    """10 lb succeeds, 20 lb fails, doubled stiffness succeeds with 20 lb (Zhang et al. 2025 Fig. 9)."""
    g = band_skill[0]
    keys = jax.random.split(jax.random.PRNGKey(3), 3)
    b = 16  # band and stiffness +-8 %, pole top +-3 mm: the pattern holds on each one
    bs = jax.random.uniform(keys[0], (b,), minval=0.92, maxval=1.08)
    ss = jax.random.uniform(keys[1], (b,), minval=0.92, maxval=1.08)
    pole = g.pole_top + jax.random.uniform(keys[2], (b,), minval=-0.003, maxval=0.003)
    run = jax.jit(jax.vmap(lambda lb, gain, a, s, p: _band_run(band_skill, lb, gain, a, s, p),
                           in_axes=(None, None, 0, 0, 0)))
    ok10 = run(10.0, 1.0, bs, ss, pole)
    ok20 = run(20.0, 1.0, bs, ss, pole)
    ok20x2 = run(20.0, 2.0, bs, ss, pole)
    assert bool(jnp.all(ok10.success)), ok10.margin
    assert not bool(jnp.any(ok20.success)), ok20.margin
    assert bool(jnp.all(ok20x2.success)), ok20x2.margin
    # admittance: the tracking error under the band grows with the band and shrinks with stiffness
    e = [float(jnp.mean(jnp.max(r.error, axis=1))) for r in (ok10, ok20, ok20x2)]
    assert e[1] > 1.5 * e[0] and e[2] < 0.7 * e[1]


@pytest.mark.slow  # ~90 s on 2 cores, 51 s of it compiling the gradient of the 2501-step MJX rollout
def test_band_gradients_match_finite_differences(band_skill):
    """d margin / d stiffness scale and d margin / d DMP stiffness weights vs central differences."""
    g, model, path, arm, d0 = band_skill
    m20 = band.with_band(arm.model, band.band_stiffness(20.0, g))

    def margin(scale, w):
        mod = eqx.tree_at(lambda m: m.weights, model, model.weights.at[3:].set(w))
        xs, _, _ = dmp.rollout(dmp.scale_channels(mod, 2.0 * scale, channels=[3, 4, 5]), path.shape[0], 0.002)
        return band.rollout(arm, m20, d0, path, xs[:, 3:], geometry=g).margin

    s0, w0 = 1.3, model.weights[3:]
    g_s, g_w = jax.jit(jax.grad(margin, argnums=(0, 1)))(s0, w0)
    assert np.isfinite(float(g_s)) and np.all(np.isfinite(np.asarray(g_w)))
    value = jax.jit(margin)
    h = 0.02
    fd_s = float(value(s0 + h, w0) - value(s0 - h, w0)) / (2 * h)
    assert abs(float(g_s) - fd_s) < 0.05 * abs(fd_s), (float(g_s), fd_s)
    direction = jax.random.normal(jax.random.PRNGKey(0), w0.shape)
    direction = direction / jnp.linalg.norm(direction) * 200.0  # weights are on the N/m scale
    fd_w = float(value(s0, w0 + 0.05 * direction) - value(s0, w0 - 0.05 * direction)) / 0.1
    assert abs(float(jnp.sum(g_w * direction)) - fd_w) < 0.05 * abs(fd_w), (float(jnp.sum(g_w * direction)), fd_w)


def test_band_bad_input(band_skill):
    g, model, path, arm, d0 = band_skill
    with pytest.raises(ValueError, match="stiffness must have shape"):
        band.rollout(arm, arm.model, d0, path, jnp.ones((path.shape[0], 2)), geometry=g)
    with pytest.raises(ValueError, match="stiffness"):
        band.rollout(arm, arm.model, d0, path, -jnp.ones(3) * 100.0, geometry=g)
    with pytest.raises(ValueError, match="path must have shape"):
        band.rollout(arm, arm.model, d0, path[:, :2], jnp.ones(3), geometry=g)


# --------------------------------------------------------------------------- pushing (the multimodal HSMM paper)


# the multimodal HSMM paper's Table 1 end to end (~50 s): slow suite; the pushing scene itself is built in test_render
@pytest.mark.slow
def test_pushing_conditions():
    """Condition 1 pushes both objects, condition 2 fails the button, condition 3 pushes with more force
    variance across scene variations (the multimodal HSMM paper Table 1, Fig. 8), using a demonstration's k and F."""
    from jaxskill.synth.pushing import pushing_demonstrations

    dm = pushing_demonstrations(jax.random.PRNGKey(0), 1)
    n = int(dm.mask[0].sum())
    up = lambda x: signals.resample(x, 100.0, 500.0, axis=0)  # noqa: E731  (demo rate -> the 2 ms step)
    path, k, f = up(dm.position[0, :n]), up(dm.stiffness[0, :n])[:, 0], up(dm.force[0, :n])[:, 0]
    arm = pushing.build()
    q_ref, ok = jax.jit(lambda p: engine.ik_path(arm, pushing.to_world(p)))(path)
    assert bool(ok)
    b = 8
    scenes = pushing.PushScene(button_contact=0.20 + jnp.linspace(-0.005, 0.005, b),
                               bottle_contact=0.35 + jnp.linspace(0.005, -0.005, b))
    scenes = jax.tree.map(lambda x: jnp.broadcast_to(x, (b,)), scenes)
    run = jax.jit(jax.vmap(lambda kk, use, sc: pushing.rollout(arm, arm.model, path, kk, f, scene=sc, use_force=use,
                                                               q_ref=q_ref), in_axes=(None, None, 0)))
    c1, c2, c3 = run(k, 1.0, scenes), run(k, 0.0, scenes), run(jnp.full_like(k, 2 * k.max()), 1.0, scenes)
    assert bool(jnp.all(c1.pushed)), c1.margins
    assert not bool(jnp.any(c2.pushed[:, 0])), c2.margins
    assert bool(jnp.all(c3.pushed)), c3.margins
    spread = lambda r: float(jnp.mean(jnp.std(r.force, axis=0)))  # noqa: E731
    assert spread(c3) > 1.2 * spread(c1), (spread(c1), spread(c3))


# --------------------------------------------------------------------------- water lifting (the adaptive-skills paper)


@pytest.mark.slow  # the lifting task end to end (IK path + a vmapped rollout: ~40 s of compiling)
def test_lifting_payloads_and_stiffness():
    arm = lifting.build()
    g = lifting.LiftGeometry()
    path = lifting.reference_path(g)
    q_ref, ok = jax.jit(lambda p: engine.ik_path(arm, p))(path)
    assert bool(ok)
    run = jax.jit(jax.vmap(lambda k, m: lifting.rollout(arm, arm.model, path, k, m, geometry=g, q_ref=q_ref)))
    p = lifting.PAYLOADS
    r = run(jnp.array([150.0, 150.0, 150.0, 600.0]), jnp.array([p["third"], p["half"], p["full"], p["full"]]))
    assert list(np.asarray(r.success)) == [True, True, False, True], r.margins
    # the sag grows with the payload and shrinks with the stiffness
    c = np.asarray(r.clearance)
    assert c[0] > c[1] > c[2] and c[3] > c[2]


# --------------------------------------------------------------------------- perturbation rig (Zhang et al. 2025,
# Srivastava 2025)


@pytest.fixture(scope="module")
def subject():
    return human.default_subject(), jnp.asarray(human.POSTURE_ZHANG2025)


@pytest.mark.slow  # a 20 s trial through the rig end to end; its parts have fast tests
def test_rig_position_protocol_identifies_the_coupled_human(subject):
    """sin^2 perturbations through the UR5's position servo: K within 5 %, B within 10 %."""
    arm, q = subject
    sched = perturb.sin2_schedule(jax.random.PRNGKey(0), 20.0)
    rec = rig.simulate_trial(jax.random.PRNGKey(1), arm, q, 0.3, sched)
    res = identify.identify(rec, discard=2.0)
    _, b_true, k_true = rig.expected_impedance(rec)
    assert np.all(np.asarray(res.count) >= 4)
    np.testing.assert_allclose(res.K, k_true, rtol=0.05)
    np.testing.assert_allclose(res.B, b_true, rtol=0.10)


def test_rig_expected_impedance_needs_the_true_impedance():
    """A recording without truth_M/B/K (a real one) is a clear error, not a failure inside jnp.diagonal."""
    t = jnp.arange(10) * 1e-3
    rec = Recording(time=t, position=jnp.zeros((10, 3)), force=jnp.zeros((10, 3)), fs=1000.0, protocol="sin2")
    with pytest.raises(ValueError, match="no true impedance"):
        rig.expected_impedance(rec)


# ~50 s: slow suite; identify_coupled is checked in test_identify, the rig by the position protocol above
@pytest.mark.slow
def test_rig_force_protocol_identifies_the_coupled_human(subject):
    """8 N pulses through the iiwa's near-zero Cartesian impedance. The hand moves off the pushed axis,
    so the per-axis K lands between 1 / (K^-1)_ii (free off-axes) and K_ii (the arm's inertia partly
    holds them); the coupled fit over all windows recovers the 3x3 K within 5 % and B within 12 %
    (measured: K +3.6 / +1.4 / -2.1 %, B +9.8 / +3.2 / +6.6 %)."""
    arm, q = subject
    sched = perturb.force_pulse_schedule(jax.random.PRNGKey(0), 60.0)
    rec = rig.simulate_trial(jax.random.PRNGKey(1), arm, q, 0.3, sched)
    light = dict(rate=None, lowpass=None, savgol=0.015)
    res = identify.identify(rec, **light)
    _, _, k_dir = rig.expected_impedance(rec)
    k_diag = np.diag(np.asarray(rec.truth_K))
    assert np.all(np.asarray(res.count) >= 2)
    assert np.all(np.asarray(res.K) > 0.97 * np.asarray(k_dir)) and np.all(np.asarray(res.K) < 1.03 * k_diag)
    full = identify.identify_coupled(rec, **light)
    np.testing.assert_allclose(np.diag(np.asarray(full.K)), k_diag, rtol=0.05)
    np.testing.assert_allclose(np.diag(np.asarray(full.B)), np.diag(np.asarray(rec.truth_B)), rtol=0.12)
    np.testing.assert_allclose(full.K[0, 1], rec.truth_K[0, 1], rtol=0.05)  # the largest coupling term
    with pytest.raises(ValueError, match="schedule.fs"):
        rig.simulate_trial(jax.random.PRNGKey(1), arm, q, 0.3, perturb.sin2_schedule(jax.random.PRNGKey(0), 2.0, 500.0))


@pytest.mark.slow  # three band-rollout programs (~25 s of compiling)
def test_batched_model_fields_vmap_like_per_item_models(band_skill):
    """Model fields batched with in_axes (mujoco_playground style) = one model per variation."""
    g, _, path, arm, d0 = band_skill
    short = path[:400]
    ks = band.band_stiffness(jnp.array([10.0, 20.0]), g)
    batched, axes = engine.batched_model(arm.model, tendon_stiffness=ks[:, None])
    run = lambda m: band.rollout(arm, m, d0, short, jnp.array([900.0, 400.0, 700.0]), geometry=g).force  # noqa: E731
    via_axes = jax.jit(jax.vmap(run, in_axes=(axes,)))(batched)
    per_item = jnp.stack([jax.jit(run)(band.with_band(arm.model, k)) for k in ks])
    # float32 contact solves over 400 steps: batched and single programs round differently (4e-5 N seen)
    np.testing.assert_allclose(via_axes, per_item, rtol=1e-4, atol=1e-4)
    assert np.max(np.abs(per_item[0] - per_item[1])) > 100 * 1e-4  # the two stiffnesses give other forces
    with pytest.raises(ValueError, match="tendon_stiffness must have shape"):
        engine.batched_model(arm.model, tendon_stiffness=ks)
    with pytest.raises(ValueError, match="no field"):
        engine.batched_model(arm.model, stiffness_of_band=ks[:, None])


def test_sharded_vmap_matches_vmap_on_two_host_devices():
    """The batch split over two XLA:CPU devices gives vmap's answer; an odd batch falls back."""
    import os
    import subprocess
    import sys

    code = """
from jaxskill.platform import use_fast_cpu_flags
use_fast_cpu_flags(host_devices=2)
import jax, jax.numpy as jnp, numpy as np
from jaxskill.sim import engine
assert len(jax.devices()) == 2, jax.devices()
f = lambda a, x: jnp.sin(x) * a + jnp.cumsum(x)
xs = jnp.arange(12.0).reshape(4, 3)
for batch in (xs, xs[:3]):
    np.testing.assert_allclose(engine.sharded_vmap(f, (None, 0))(2.0, batch), jax.vmap(f, (None, 0))(2.0, batch),
                               rtol=1e-6)
print("ok")
"""
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}  # the child sets its own flags
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120)
    assert out.returncode == 0 and out.stdout.strip().endswith("ok"), out.stderr[-2000:]
    with pytest.raises(ValueError, match="0 or None"):
        engine.sharded_vmap(lambda x: x, (1,))
