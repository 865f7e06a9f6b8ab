"""jit / vmap / grad over the public kernels not covered by their module tests."""

import jax
import jax.numpy as jnp
import numpy as np

from jaxskill import identify as I
from jaxskill.synth import human as H
from jaxskill.synth import protocols


def _rotations(n):
    keys = jax.random.split(jax.random.PRNGKey(0), n)
    angles = jax.vmap(lambda k: jax.random.uniform(k, (3,), minval=-0.5, maxval=0.5))(keys)

    def rot(a):
        ru, fe, ps = a
        rx = jnp.array([[1, 0, 0], [0, jnp.cos(-ps), -jnp.sin(-ps)], [0, jnp.sin(-ps), jnp.cos(-ps)]])
        rz = jnp.array([[jnp.cos(fe), -jnp.sin(fe), 0], [jnp.sin(fe), jnp.cos(fe), 0], [0, 0, 1]])
        ry = jnp.array([[jnp.cos(ru), 0, jnp.sin(ru)], [0, 1, 0], [-jnp.sin(ru), 0, jnp.cos(ru)]])
        return rx @ rz @ ry

    return angles, jax.vmap(rot)(angles)


def test_wrist_tools_jit_vmap_grad():
    angles, R = _rotations(6)
    np.testing.assert_allclose(jax.jit(I.wrist_angles)(R), angles, atol=1e-5)
    np.testing.assert_allclose(jax.vmap(I.wrist_angles)(R), angles, atol=1e-5)
    w = jnp.ones((6, 6))
    out = jax.jit(I.wrench_to_wrist)(w, R, jnp.eye(3), jnp.array([0.0, 0.0, 0.05]))
    assert out.shape == (6, 6)
    # d(RU angle)/d(R13) through atan2 is finite
    g = jax.grad(lambda r: I.wrist_angles(r)[0])(R[0])
    assert np.all(np.isfinite(g))


def test_joint_and_emg_fits_jit_vmap():
    t = jnp.arange(600) / 100.0
    q = 0.1 * jnp.sin(3 * t)[None] * jnp.array([[1.0], [2.0]]) + 0.02 * jnp.sin(11 * t)
    qd = jnp.gradient(q, 0.01, axis=-1)
    tau = 0.5 + 9.0 * q + 1.7 * qd
    fit = jax.jit(lambda a, b, c: I.fit_joint_impedance(a, b, c, period=200))(tau, q, qd)
    np.testing.assert_allclose(fit.k, [9.0, 9.0], rtol=1e-3)
    fit_v = jax.vmap(lambda a, b, c: I.fit_joint_impedance(a, b, c, period=200))(tau, q, qd)
    np.testing.assert_allclose(fit_v.b, fit.b, rtol=1e-4)
    S = jnp.linspace(0.1, 0.5, 9)
    K = jnp.stack([1000 * S + 100, 800 * S + 50, 500 * S + 20], -1)
    m = jax.jit(I.fit_emg_stiffness)(S, K)
    np.testing.assert_allclose(m.T_K, [1000, 800, 500], rtol=1e-3)
    mv = jax.vmap(I.fit_emg_stiffness)(jnp.stack([S, S]), jnp.stack([K, 2 * K]))
    np.testing.assert_allclose(mv.T_K[1], 2 * np.asarray(m.T_K), rtol=1e-3)


def test_endpoint_impedance_jit_and_grad_wrt_posture():
    arm = H.default_subject()
    q = jnp.asarray(H.POSTURE_ZHANG2025)
    f = jax.jit(lambda q: H.endpoint_impedance(arm, q, 0.3).K)
    np.testing.assert_allclose(f(q), H.endpoint_impedance(arm, q, 0.3).K, rtol=1e-5)
    g = jax.grad(lambda q: jnp.trace(H.endpoint_impedance(arm, q, 0.3).K))(q)
    eps = 1e-3
    fd = (jnp.trace(f(q.at[3].add(eps))) - jnp.trace(f(q.at[3].add(-eps)))) / (2 * eps)
    np.testing.assert_allclose(g[3], fd, rtol=2e-2)
    m_dir, b_dir, k_dir = H.directional_impedance(H.endpoint_impedance(arm, q, 0.3))
    assert np.all(np.asarray(k_dir) < np.diag(np.asarray(f(q))))  # free axes soften the response


def test_true_emg_map_is_the_linear_model():
    arm = H.default_subject()
    q = jnp.asarray(H.POSTURE_ZHANG2025)
    t_k, k0 = protocols.true_emg_stiffness_map(arm, q)
    k_half = jnp.diag(H.endpoint_impedance(arm, q, 0.5).K)
    np.testing.assert_allclose(t_k * 0.5 + k0, k_half, rtol=1e-4)
