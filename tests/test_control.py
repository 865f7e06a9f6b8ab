"""Control laws of jaxskill.control against independent float64 numpy references."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import assert_close
from scipy.spatial.transform import Rotation

from jaxskill import control as C

# ---------------------------------------------------------------------------------------------------
# numpy references (written from the equations, not from the module)


def np_pinv(J, lam):
    return J.T @ np.linalg.inv(J @ J.T + lam * np.eye(J.shape[0]))


def np_gain(g, d):
    g = np.asarray(g, float)
    return g if g.ndim == 2 else np.diag(np.broadcast_to(g, (d,)))


def np_admittance(x, xd, xdotd, f, K, B, dt):
    K, B = np_gain(K, len(x)), np_gain(B, len(x))
    xdot = xdotd + np.linalg.solve(B, f - K @ (x - xd))
    return x + dt * xdot, xdot


def np_joint_impedance(q, qdot, qd, xdotd, J, k, sigma, f_ff, tau_dyn, lam):
    Kj = J.T @ np.diag(k) @ J
    D = J.T @ np.diag(sigma * np.sqrt(k)) @ J
    qdot_star = np_pinv(J, lam) @ xdotd
    return Kj @ (qd - q) + D @ (qdot_star - qdot) + J.T @ f_ff + tau_dyn


def np_cartesian(J, e, xdot, K, D, q, qn, kn, dn, qdot, g, lam):
    m, n = J.shape
    K, D = np_gain(K, m), np_gain(D, m)
    N = np.eye(n) - J.T @ np_pinv(J, lam).T
    return J.T @ (-K @ e - D @ xdot) + N @ (-kn * (q - qn) - dn * qdot) + g


def random_spd(rng, d, scale):
    A = rng.normal(size=(d, d))
    return scale * (A @ A.T / d + np.eye(d))


LINKS = np.array([1.0, 0.8, 0.6])


def planar_fk(q):
    """End-effector position of a planar 3-link arm (link lengths LINKS)."""
    a, links = jnp.cumsum(q), jnp.asarray(LINKS, q.dtype)
    return jnp.stack([jnp.sum(links * jnp.cos(a)), jnp.sum(links * jnp.sin(a))])


# ---------------------------------------------------------------------------------------------------
# equations vs numpy


def test_damped_pinv(x64):
    rng = np.random.default_rng(0)
    J = rng.normal(size=(6, 7))
    for lam in (1e-3, 0.5):
        assert_close(C.damped_pinv(J, lam), np_pinv(J, lam), rtol=1e-10, atol=1e-12)
    assert C.damped_pinv(J).shape == (7, 6)
    Js = rng.normal(size=(3, 3)) + 3 * np.eye(3)
    assert_close(C.damped_pinv(Js, 0.0), np.linalg.inv(Js), rtol=1e-10, atol=1e-12)


def test_admittance_damping(x64):
    k = np.array([100.0, 400.0, 900.0])
    assert_close(C.admittance_damping(k, 1.0, 2.0), 2 * np.sqrt(2 * k), rtol=1e-12)
    ratio, mass = np.array([0.5, 1.0, 2.0]), np.array([1.0, 3.0, 0.5])
    assert_close(C.admittance_damping(k, ratio, mass), 2 * ratio * np.sqrt(k * mass), rtol=1e-12)
    assert float(C.admittance_damping(0.0, 0.7, 1.0)) == 0.0


@pytest.mark.parametrize("full", [False, True])
def test_admittance_step_matches_numpy(x64, full):
    rng = np.random.default_rng(1)
    d = 6
    x, xd, xdotd, f = (rng.normal(size=d) for _ in range(4))
    K = random_spd(rng, d, 300.0) if full else rng.uniform(50, 500, d)
    B = random_spd(rng, d, 30.0) if full else rng.uniform(5, 50, d)
    x_next, xdot = C.admittance_step(x, xd, xdotd, f, K, B, 0.002)
    rx, rv = np_admittance(x, xd, xdotd, f, K, B, 0.002)
    assert_close(x_next, rx, rtol=1e-12, atol=1e-12)
    assert_close(xdot, rv, rtol=1e-12, atol=1e-12)
    # mixed: diagonal stiffness with a full damping matrix, and scalar gains
    x_next, _ = C.admittance_step(x, xd, xdotd, f, np.diag(K) if full else K, B if full else 20.0, 0.002)
    assert_close(x_next, np_admittance(x, xd, xdotd, f, np.diag(K) if full else K, B if full else 20.0, 0.002)[0],
                 rtol=1e-12, atol=1e-12)


def test_admittance_first_order_response(x64):
    """Constant force from rest: x - x_des = f/K (1 - exp(-t K/B)), time constant B/K."""
    K, B, f, dt = 200.0, 20.0, 3.0, 1e-4  # tau = 0.1 s
    tau, n = B / K, 20000  # 2 s = 20 tau

    def step(x, _):
        x_next, _ = C.admittance_step(x, jnp.zeros(1), jnp.zeros(1), jnp.array([f]), jnp.array([K]),
                                      jnp.array([B]), dt)
        return x_next, x_next[0]

    _, xs = jax.lax.scan(step, jnp.zeros(1), None, length=n)
    xs = np.asarray(xs)
    t = dt * np.arange(1, n + 1)
    assert_close(xs[-1], f / K, rtol=1e-8)  # steady state
    assert_close(xs, f / K * (1 - np.exp(-t / tau)), rtol=0, atol=2e-3 * f / K)
    t63 = t[np.searchsorted(xs, (1 - np.exp(-1)) * f / K)]
    assert abs(t63 - tau) < 0.01 * tau


def test_joint_impedance_matches_numpy(x64):
    rng = np.random.default_rng(2)
    m, n = 6, 7
    J = rng.normal(size=(m, n))
    q, qdot, qd = (rng.normal(size=n) for _ in range(3))
    xdotd, f_ff = rng.normal(size=m), rng.normal(size=m)
    tau_dyn = rng.normal(size=n)
    k, sigma = rng.uniform(100, 1000, m), rng.uniform(0.5, 2.0, m)
    tau = C.joint_impedance_torque(q, qdot, qd, xdotd, J, k, sigma, f_ff, tau_dyn)
    assert_close(tau, np_joint_impedance(q, qdot, qd, xdotd, J, k, sigma, f_ff, tau_dyn, 1e-3), rtol=1e-10)
    # condition 2 (no feed-forward), no dynamics term
    tau2 = C.joint_impedance_torque(q, qdot, qd, xdotd, J, k, sigma)
    assert_close(tau2, np_joint_impedance(q, qdot, qd, xdotd, J, k, sigma, 0 * f_ff, 0 * tau_dyn, 1e-3),
                 rtol=1e-10)
    assert_close(C.joint_stiffness_matrix(J, k), J.T @ np.diag(k) @ J, rtol=1e-12)
    assert_close(C.joint_damping_matrix(J, k, sigma), J.T @ np.diag(sigma * np.sqrt(k)) @ J, rtol=1e-12)


def test_joint_impedance_isotropic_square(x64):
    """k all equal, J invertible: tau = kappa J^T J dq + d J^T xdot*, i.e. a task force kappa J dq + d xdot*."""
    rng = np.random.default_rng(3)
    J = rng.normal(size=(3, 3)) + 2 * np.eye(3)
    kappa, sig = 400.0, 1.5
    dq, xdotd = 0.01 * rng.normal(size=3), rng.normal(size=3)
    q = rng.normal(size=3)
    tau = np.asarray(C.joint_impedance_torque(q, np.zeros(3), q + dq, xdotd, J, np.full(3, kappa), sig,
                                              damping=1e-12))
    assert_close(tau, kappa * J.T @ J @ dq + sig * np.sqrt(kappa) * J.T @ xdotd, rtol=1e-8)
    assert_close(np.linalg.solve(J.T, tau), kappa * J @ dq + sig * np.sqrt(kappa) * xdotd, rtol=1e-8)


@pytest.mark.parametrize("m, full", [(6, True), (6, False), (3, False)])
def test_cartesian_impedance_matches_numpy(x64, m, full):
    rng = np.random.default_rng(4)
    n = 7
    J = rng.normal(size=(m, n))
    e, xdot = rng.normal(size=m), rng.normal(size=m)
    K = random_spd(rng, m, 500.0) if full else rng.uniform(100, 1000, m)
    D = random_spd(rng, m, 40.0) if full else rng.uniform(10, 60, m)
    q, qn, qdot, g = (rng.normal(size=n) for _ in range(4))
    kn, dn = rng.uniform(1, 10, n), 0.5
    tau = C.cartesian_impedance_torque(J, e, xdot, K, D, q, qn, kn, dn, g, 1e-3, qdot=qdot)
    assert_close(tau, np_cartesian(J, e, xdot, K, D, q, qn, kn, dn, qdot, g, 1e-3), rtol=1e-10, atol=1e-10)
    # without null-space or gravity terms: the plain Srivastava 2025 eq. 1
    tau0 = C.cartesian_impedance_torque(J, e, xdot, K, D)
    assert_close(tau0, J.T @ (-np_gain(K, m) @ e - np_gain(D, m) @ xdot), rtol=1e-10, atol=1e-10)


def test_cartesian_null_space_makes_no_task_force(x64):
    """(J^+)^T tau_null = lam (J J^T + lam)^-2 J tau0: zero up to the pseudo-inverse damping."""
    rng = np.random.default_rng(5)
    J = rng.normal(size=(6, 7))
    q, qn, qdot = (rng.normal(size=7) for _ in range(3))
    zeros = np.zeros(6)
    for lam in (1e-3, 1e-9):
        tau_null = np.asarray(C.cartesian_impedance_torque(J, zeros, zeros, 500.0, 40.0, q, qn, 20.0, 2.0,
                                                           null_damping=lam, qdot=qdot))
        tau0 = -20.0 * (q - qn) - 2.0 * qdot
        A = np.linalg.inv(J @ J.T + lam * np.eye(6))
        task = np_pinv(J, lam).T @ tau_null
        assert_close(task, lam * A @ A @ J @ tau0, rtol=1e-6, atol=1e-12)
        bound = lam * np.linalg.norm(A, 2) ** 2 * np.linalg.norm(J, 2) * np.linalg.norm(tau0)
        assert np.linalg.norm(task) <= bound
        assert np.linalg.norm(J @ tau_null) <= lam * np.linalg.norm(A, 2) * np.linalg.norm(J @ tau0) * (1 + 1e-9)
    assert np.linalg.norm(task) < 1e-7 * np.linalg.norm(tau0)  # lam = 1e-9
    assert np.linalg.norm(tau_null) > 0.1 * np.linalg.norm(tau0)  # the posture task itself is not removed


# ---------------------------------------------------------------------------------------------------
# orientation


ANGLES = [0.0, 1e-9, 1e-6, 1e-3, 0.3, 1.5, 2.0, 2.5, np.pi - 1e-2, np.pi - 1e-4, np.pi - 1e-6]


def test_orientation_error_vs_scipy(x64):
    rng = np.random.default_rng(6)
    R_des = Rotation.random(random_state=7)
    for angle in ANGLES:
        for _ in range(3):
            axis = rng.normal(size=3)
            axis /= np.linalg.norm(axis)
            R = Rotation.from_rotvec(angle * axis) * R_des
            ref = (R * R_des.inv()).as_rotvec()
            got = np.asarray(C.orientation_error(R.as_matrix(), R_des.as_matrix()))
            assert_close(got, ref, rtol=1e-7, atol=1e-12)
            assert_close(got, angle * axis, rtol=1e-7, atol=1e-12)
    for _ in range(20):  # random pairs
        R, Rd = Rotation.random(random_state=rng), Rotation.random(random_state=rng)
        ref = (R * Rd.inv()).as_rotvec()
        assert_close(C.orientation_error(R.as_matrix(), Rd.as_matrix()), ref, rtol=1e-9, atol=1e-12)


def test_orientation_error_at_pi(x64):
    """At exactly pi both signs are right: check |e| = pi and exp(e) R_des = R."""
    for axis in (np.array([1.0, 0, 0]), np.array([0, 0, 1.0]), np.array([1.0, -2.0, 0.5]) / np.sqrt(5.25)):
        R = Rotation.from_rotvec(np.pi * axis).as_matrix()
        got = np.array(C.orientation_error(R, np.eye(3)))
        assert_close(np.linalg.norm(got), np.pi, rtol=1e-12)
        assert_close(Rotation.from_rotvec(got).as_matrix(), R, rtol=0, atol=1e-12)


def test_orientation_error_float32():
    rng = np.random.default_rng(8)
    for angle in ANGLES:
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        R = Rotation.from_rotvec(angle * axis).as_matrix()
        got = jax.jit(C.orientation_error)(R.astype(np.float32), np.eye(3, dtype=np.float32))
        assert got.dtype == jnp.float32
        assert_close(got, angle * axis, rtol=0, atol=2e-6)


def skew(w):
    return jnp.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


@pytest.mark.parametrize("use_x64", [False, True])
def test_orientation_error_grad(use_x64, request):
    if use_x64:
        request.getfixturevalue("x64")
    dtype = jnp.result_type(float)  # moved in JAX's dtype, inputs made in NumPy: no conversion programs
    R_des = jnp.asarray(Rotation.random(random_state=9).as_matrix().astype(dtype), dtype)
    err = lambda w: C.orientation_error(jax.scipy.linalg.expm(skew(w)) @ R_des, R_des)
    jac_err = jax.jit(jax.jacfwd(err))
    jac0 = jac_err(np.zeros(3, dtype))  # d log(exp(w)) / dw = I at the identity
    assert_close(jac0, np.eye(3), rtol=0, atol=1e-6)
    g = jax.jit(jax.grad(lambda R: jnp.sum(C.orientation_error(R, R_des) * np.array([1.0, -2.0, 0.5]))))(R_des)
    assert np.all(np.isfinite(np.asarray(g)))
    # and away from the identity, including close to pi
    for angle in (0.5, 3.0):
        w = (angle * np.array([0.6, 0.0, 0.8])).astype(dtype)
        jac = np.asarray(jac_err(w))
        assert np.all(np.isfinite(jac))
        assert_close(jac @ w, w, rtol=1e-4, atol=1e-6)  # the log map is radially the identity


def test_pose_error(x64):
    rng = np.random.default_rng(10)
    p, pd = rng.normal(size=3), rng.normal(size=3)
    R, Rd = Rotation.random(random_state=11), Rotation.random(random_state=12)
    e = C.pose_error(p, R.as_matrix(), pd, Rd.as_matrix())
    assert e.shape == (6,)
    assert_close(e, np.concatenate([p - pd, (R * Rd.inv()).as_rotvec()]), rtol=1e-10, atol=1e-12)


# ---------------------------------------------------------------------------------------------------
# inverse kinematics


def test_ik_reaches_targets_vmap():
    rng = np.random.default_rng(13)
    r = rng.uniform(0.5, 2.2, 8)
    phi = rng.uniform(-np.pi, np.pi, 8)
    targets = jnp.asarray(np.stack([r * np.cos(phi), r * np.sin(phi)], axis=1), jnp.float32)
    q0 = jnp.array([0.3, 0.5, 0.4])
    solve = jax.jit(jax.vmap(lambda t: C.ik_dls(planar_fk, q0, t)))
    res = solve(targets)
    assert res.q.shape == (8, 3) and res.q.dtype == jnp.float32
    assert np.all(np.asarray(res.converged))
    assert np.all(np.asarray(res.error) < 1e-4)
    reached = np.asarray(jax.vmap(planar_fk)(res.q))
    assert_close(reached, targets, rtol=0, atol=1e-4)


def test_ik_flags_unreachable():
    res = C.ik_dls(planar_fk, jnp.array([0.3, 0.5, 0.4]), jnp.array([3.0, 0.0]))
    assert not bool(res.converged)
    # it stretches towards the target (slowly: the stretched arm is singular, where DLS crawls)
    assert 3.0 - LINKS.sum() - 1e-5 <= float(res.error) < 3.0 - LINKS.sum() + 0.05


def test_ik_joint_limits():
    lo, hi = np.array([-0.5, 0.0, 0.0], np.float32), np.array([0.5, 1.0, 1.0], np.float32)
    q0 = np.array([0.1, 0.5, 0.5], np.float32)
    fk = jax.jit(planar_fk)  # the targets in one program (op by op: 5 per call)
    ok = C.ik_dls(planar_fk, q0, fk(np.array([0.2, 0.6, 0.4], np.float32)), q_min=lo, q_max=hi)
    assert bool(ok.converged)
    blocked = C.ik_dls(planar_fk, q0, fk(np.array([2.0, 0.3, 0.3], np.float32)), q_min=lo, q_max=hi)
    assert not bool(blocked.converged)
    for res in (ok, blocked):
        q = np.asarray(res.q)
        assert np.all(q >= np.asarray(lo)) and np.all(q <= np.asarray(hi))


# ---------------------------------------------------------------------------------------------------
# jit / vmap / grad / dtype


def test_jit_vmap_batches():
    rng = np.random.default_rng(14)
    B = 8
    # float32 NumPy inputs: the per-row references index on the host (JAX indexing compiles a program each)
    x = rng.normal(size=(B, 3)).astype(np.float32)
    f = rng.normal(size=(B, 3)).astype(np.float32)
    K = rng.uniform(100, 500, (B, 3)).astype(np.float32)
    z3 = np.zeros(3, np.float32)
    adm = jax.jit(jax.vmap(lambda x, f, k: C.admittance_step(x, z3, z3, f, k, 20.0, 1e-3)))
    xs, _ = adm(x, f, K)
    ref = np.stack([np.asarray(C.admittance_step(x[i], z3, z3, f[i], K[i], 20.0, 1e-3)[0]) for i in range(B)])
    assert_close(xs, ref, rtol=1e-5, atol=1e-6)

    J = rng.normal(size=(B, 6, 7)).astype(np.float32)
    q, qd = (rng.normal(size=(B, 7)).astype(np.float32) for _ in range(2))
    k = rng.uniform(100, 500, (B, 6)).astype(np.float32)
    z7, o6 = np.zeros(7, np.float32), np.ones(6, np.float32)
    imp = jax.jit(jax.vmap(lambda q, qd, J, k: C.joint_impedance_torque(q, z7, qd, o6, J, k, 1.0)))
    tau = imp(q, qd, J, k)
    ref = np.stack([np.asarray(C.joint_impedance_torque(q[i], z7, qd[i], o6, J[i], k[i], 1.0)) for i in range(B)])
    assert tau.shape == (B, 7)
    assert_close(tau, ref, rtol=1e-4, atol=1e-3)

    cart = jax.jit(jax.vmap(lambda J, e, q: C.cartesian_impedance_torque(J, e, jnp.zeros(6), k[0], 10.0, q,
                                                                        jnp.zeros(7), 5.0)))
    e = jnp.asarray(rng.normal(size=(B, 6)), jnp.float32)
    tau = cart(J, e, q)
    ref = np.stack([np.asarray(C.cartesian_impedance_torque(J[i], e[i], jnp.zeros(6), k[0], 10.0, q[i],
                                                            jnp.zeros(7), 5.0)) for i in range(B)])
    assert_close(tau, ref, rtol=1e-4, atol=1e-3)


def central_fd(f, x, h=1e-6):
    x = np.asarray(x, float)
    g = np.zeros_like(x)
    for i in np.ndindex(x.shape):
        e = np.zeros_like(x)
        e[i] = h
        g[i] = (f(x + e) - f(x - e)) / (2 * h)
    return g


@pytest.mark.parametrize("full", [False, True])
def test_grad_admittance_stiffness(x64, full):
    rng = np.random.default_rng(15)
    d = 3
    x, xd, f = (rng.normal(size=d) for _ in range(3))
    K = random_spd(rng, d, 100.0) if full else rng.uniform(50, 200, d)
    B = random_spd(rng, d, 10.0) if full else rng.uniform(5, 20, d)
    w = rng.normal(size=d)
    loss = lambda k: jnp.sum(w * C.admittance_step(x, xd, np.zeros(d), f, k, B, 0.01)[0])
    g = jax.jit(jax.grad(loss))(jnp.asarray(K))
    assert_close(g, central_fd(lambda k, f=jax.jit(loss): float(f(k)), K), rtol=1e-6, atol=1e-10)


def test_grad_joint_impedance_stiffness(x64):
    rng = np.random.default_rng(16)
    J = rng.normal(size=(6, 7))
    q, qdot, qd = (rng.normal(size=7) for _ in range(3))
    xdotd, k = rng.normal(size=6), rng.uniform(100, 500, 6)
    w = rng.normal(size=7)
    loss = lambda k: jnp.sum(w * C.joint_impedance_torque(q, qdot, qd, xdotd, J, k, 1.2))
    g = jax.jit(jax.grad(loss))(jnp.asarray(k))
    assert_close(g, central_fd(lambda k, f=jax.jit(loss): float(f(k)), k), rtol=1e-5, atol=1e-6)


def test_dtypes(x64):
    f32 = lambda *s: jnp.asarray(np.ones(s, np.float32), jnp.float32)  # moved, not computed: no program
    assert C.admittance_step(f32(3), f32(3), f32(3), f32(3), 100.0, 10.0, 0.01)[0].dtype == jnp.float32
    assert C.joint_impedance_torque(f32(7), f32(7), f32(7), f32(6), f32(6, 7), 100.0, 1.0).dtype == jnp.float32
    assert C.cartesian_impedance_torque(f32(6, 7), f32(6), f32(6), 100.0, 1.0).dtype == jnp.float32
    assert C.orientation_error(np.eye(3), np.eye(3)).dtype == jnp.float64
    assert C.damped_pinv(np.ones((2, 3))).dtype == jnp.float64
    assert C.ik_dls(planar_fk, np.zeros(3), np.array([1.0, 1.0])).q.dtype == jnp.float64


# ---------------------------------------------------------------------------------------------------
# bad inputs


J67 = np.ones((6, 7))
Z3, Z6, Z7 = np.zeros(3), np.zeros(6), np.zeros(7)

BAD_SHAPES = [
    (lambda: C.damped_pinv(np.ones(3)), "jac must be a 2-D"),
    (lambda: C.damped_pinv(J67, np.ones(2)), "damping must be a scalar"),
    (lambda: C.admittance_step(np.zeros((3, 1)), Z3, Z3, Z3, 1.0, 1.0, 0.1), r"x must have shape \(d,\)"),
    (lambda: C.admittance_step(Z3, Z6, Z3, Z3, 1.0, 1.0, 0.1), r"x_des must have shape \(3,\), got \(6,\)"),
    (lambda: C.admittance_step(Z3, Z3, Z6, Z3, 1.0, 1.0, 0.1), "xdot_des must have shape"),
    (lambda: C.admittance_step(Z3, Z3, Z3, Z6, 1.0, 1.0, 0.1), "f_ext must have shape"),
    (lambda: C.admittance_step(Z3, Z3, Z3, Z3, np.ones(4), 1.0, 0.1), r"stiffness must have shape .*got \(4,\)"),
    (lambda: C.admittance_step(Z3, Z3, Z3, Z3, 1.0, np.eye(4), 0.1), r"damping must have shape .*got \(4, 4\)"),
    (lambda: C.admittance_step(Z3, Z3, Z3, Z3, 1.0, 1.0, np.ones(2)), "dt must be a scalar"),
    (lambda: C.admittance_damping(np.ones((2, 2)), 1.0, 1.0), "stiffness must be a scalar or a vector"),
    (lambda: C.admittance_damping(np.ones(3), np.ones(2), 1.0), r"ratio must .*got \(2,\)"),
    (lambda: C.admittance_damping(np.ones(3), 1.0, np.ones(4)), r"mass must .*got \(4,\)"),
    (lambda: C.joint_stiffness_matrix(J67, np.ones(7)), r"k must have shape \(\) or \(6,\)"),
    (lambda: C.joint_damping_matrix(J67, 1.0, np.ones(3)), "sigma must have shape"),
    (lambda: C.joint_impedance_torque(Z6, Z7, Z7, Z6, J67, 1.0, 1.0), r"q must have shape \(7,\), got \(6,\)"),
    (lambda: C.joint_impedance_torque(Z7, Z6, Z7, Z6, J67, 1.0, 1.0), "qdot must have shape"),
    (lambda: C.joint_impedance_torque(Z7, Z7, Z6, Z6, J67, 1.0, 1.0), "q_des must have shape"),
    (lambda: C.joint_impedance_torque(Z7, Z7, Z7, Z7, J67, 1.0, 1.0), r"xdot_des must have shape \(6,\)"),
    (lambda: C.joint_impedance_torque(Z7, Z7, Z7, Z6, np.ones(7), 1.0, 1.0), "jac must be a 2-D"),
    (lambda: C.joint_impedance_torque(Z7, Z7, Z7, Z6, J67, np.ones(4), 1.0), r"k must have shape .*got \(4,\)"),
    (lambda: C.joint_impedance_torque(Z7, Z7, Z7, Z6, J67, 1.0, 1.0, f_ff=Z7), "f_ff must have shape"),
    (lambda: C.joint_impedance_torque(Z7, Z7, Z7, Z6, J67, 1.0, 1.0, tau_dyn=Z6), "tau_dyn must have shape"),
    (lambda: C.cartesian_impedance_torque(J67, Z3, Z6, 1.0, 1.0), r"pos_err must have shape \(6,\), got \(3,\)"),
    (lambda: C.cartesian_impedance_torque(J67, Z6, Z3, 1.0, 1.0), "xdot must have shape"),
    (lambda: C.cartesian_impedance_torque(J67, Z6, Z6, np.ones(4), 1.0), r"stiffness must have shape .*\(4,\)"),
    (lambda: C.cartesian_impedance_torque(J67, Z6, Z6, 1.0, np.ones((3, 3))), "damping must have shape"),
    (lambda: C.cartesian_impedance_torque(J67, Z6, Z6, 1.0, 1.0, Z6, Z7, 1.0), "q must have shape"),
    (lambda: C.cartesian_impedance_torque(J67, Z6, Z6, 1.0, 1.0, Z7, Z7, np.ones(3)), "k_null must have shape"),
    (lambda: C.cartesian_impedance_torque(J67, Z6, Z6, 1.0, 1.0, Z6), "q must have shape"),
    (lambda: C.cartesian_impedance_torque(J67, Z6, Z6, 1.0, 1.0, gravity=Z6), "gravity must have shape"),
    (lambda: C.cartesian_impedance_torque(J67, Z6, Z6, 1.0, 1.0, k_null=1.0), "q is None"),
    (lambda: C.cartesian_impedance_torque(J67, Z6, Z6, 1.0, 1.0, Z7, k_null=1.0), "q_null is None"),
    (lambda: C.cartesian_impedance_torque(J67, Z6, Z6, 1.0, 1.0, d_null=1.0), "qdot is None"),
    (lambda: C.orientation_error(np.eye(4), np.eye(3)), r"R must have shape \(3, 3\), got \(4, 4\)"),
    (lambda: C.orientation_error(np.eye(3), np.eye(3)[:2]), "R_des must have shape"),
    (lambda: C.pose_error(Z6, np.eye(3), Z3, np.eye(3)), r"p must have shape \(3,\)"),
    (lambda: C.ik_dls(planar_fk, np.zeros((3, 1)), Z3[:2]), "q0 must have shape"),
    (lambda: C.ik_dls(planar_fk, Z3, Z3), r"target must have shape \(2,\), got \(3,\)"),
    (lambda: C.ik_dls(lambda q: jnp.sum(q), Z3, 1.0), "fk must return a 1-D"),
    (lambda: C.ik_dls(planar_fk, Z3, Z3[:2], n_iter=0), "n_iter must be an integer"),
    (lambda: C.ik_dls(planar_fk, Z3, Z3[:2], q_min=np.zeros(2)), "q_min must have shape"),
]

BAD_VALUES = [
    (lambda: C.damped_pinv(J67, -1e-3), "damping must be non-negative"),
    (lambda: C.admittance_step(Z3, Z3, Z3, Z3, -np.ones(3), 1.0, 0.1), "stiffness must be non-negative"),
    (lambda: C.admittance_step(Z3, Z3, Z3, Z3, np.diag([1.0, -1.0, 1.0]), 1.0, 0.1), "stiffness must have"),
    (lambda: C.admittance_step(Z3, Z3, Z3, Z3, 1.0, 0.0, 0.1), "damping must be positive"),
    (lambda: C.admittance_step(Z3, Z3, Z3, Z3, 1.0, [1.0, np.nan, 1.0], 0.1), "damping must be positive"),
    (lambda: C.admittance_step(Z3, Z3, Z3, Z3, 1.0, [[1.0, 3.0, 0], [3.0, 1.0, 0], [0, 0, 1.0]], 0.1),
     "damping must have a positive-definite"),
    (lambda: C.admittance_step(Z3, Z3, Z3, Z3, 1.0, 1.0, 0.0), "dt must be positive"),
    (lambda: C.admittance_step(Z3, Z3, Z3, Z3, 1.0, 1.0, -0.01), "dt must be positive"),
    (lambda: C.admittance_damping(-1.0, 1.0, 1.0), "stiffness must be non-negative"),
    (lambda: C.admittance_damping(1.0, 0.0, 1.0), "ratio must be positive"),
    (lambda: C.admittance_damping(1.0, 1.0, -2.0), "mass must be positive"),
    (lambda: C.joint_impedance_torque(Z7, Z7, Z7, Z6, J67, -1.0, 1.0), "k must be non-negative"),
    (lambda: C.joint_impedance_torque(Z7, Z7, Z7, Z6, J67, 1.0, -np.ones(6)), "sigma must be non-negative"),
    (lambda: C.joint_impedance_torque(Z7, Z7, Z7, Z6, J67, 1.0, 1.0, damping=-1.0), "damping must be"),
    (lambda: C.cartesian_impedance_torque(J67, Z6, Z6, -np.ones(6), 1.0), "stiffness must be non-negative"),
    (lambda: C.cartesian_impedance_torque(J67, Z6, Z6, 1.0, -1.0), "damping must be non-negative"),
    (lambda: C.cartesian_impedance_torque(J67, Z6, Z6, 1.0, 1.0, Z7, Z7, -1.0), "k_null must be non-negative"),
    (lambda: C.cartesian_impedance_torque(J67, Z6, Z6, 1.0, 1.0, qdot=Z7, d_null=-1.0), "d_null must be"),
    (lambda: C.cartesian_impedance_torque(J67, Z6, Z6, 1.0, 1.0, Z7, Z7, 1.0, null_damping=-1.0), "null_damping"),
    (lambda: C.ik_dls(planar_fk, Z3, Z3[:2], damping=-1.0), "damping must be non-negative"),
    (lambda: C.ik_dls(planar_fk, Z3, Z3[:2], step=0.0), "step must be positive"),
    (lambda: C.ik_dls(planar_fk, Z3, Z3[:2], tol=-1.0), "tol must be positive"),
    (lambda: C.ik_dls(planar_fk, Z3, Z3[:2], q_min=1.0, q_max=0.0), "q_min must be <= q_max"),
]


@pytest.mark.parametrize("call, match", BAD_SHAPES + BAD_VALUES)
def test_bad_inputs_raise(call, match):
    with pytest.raises(ValueError, match=match):
        call()


def test_bad_types_raise():
    with pytest.raises(TypeError, match="x must be"):
        C.admittance_step(None, Z3, Z3, Z3, 1.0, 1.0, 0.1)
    # the library's own check; under the tests' run-time type checking its annotation speaks first
    with pytest.raises(TypeError, match="fk must be callable|parameter 'fk'"):
        C.ik_dls(None, Z3, Z3[:2])


TRACED = [
    (lambda k: C.admittance_step(Z3, Z3, Z3, Z3, k, 1.0, 0.1)[0], "stiffness must be non-negative"),
    (lambda b: C.admittance_step(Z3, Z3, Z3, Z3, 1.0, b, 0.1)[0], "damping must be positive"),
    (lambda b: C.admittance_step(Z3, Z3, Z3, Z3, 1.0, b * np.eye(3), 0.1)[0], "damping must be positive"),
    (lambda dt: C.admittance_step(Z3, Z3, Z3, Z3, 1.0, 1.0, dt)[0], "dt must be positive"),
    (lambda r: C.admittance_damping(1.0, r, 1.0), "ratio must be positive"),
    (lambda k: C.joint_impedance_torque(Z7, Z7, Z7, Z6, J67, k, 1.0), "k must be non-negative"),
    (lambda s: C.joint_impedance_torque(Z7, Z7, Z7, Z6, J67, 1.0, s), "sigma must be non-negative"),
    (lambda k: C.cartesian_impedance_torque(J67, Z6, Z6, k, 1.0), "stiffness must be non-negative"),
    (lambda k: C.cartesian_impedance_torque(J67, Z6, Z6, 1.0, 1.0, Z7, Z7, k), "k_null must be non-negative"),
    (lambda lam: C.damped_pinv(J67, lam), "damping must be non-negative"),
    (lambda lo: C.ik_dls(planar_fk, Z3, Z3[:2], q_min=-lo, q_max=0.0).q, "q_min must be <= q_max"),
]


@pytest.mark.parametrize("fn, match", TRACED)
def test_traced_bad_values_error_at_runtime(fn, match):
    f = jax.jit(fn)
    f(jnp.float32(1.0))  # fine
    with pytest.raises(Exception, match=match):
        jax.block_until_ready(f(jnp.float32(-1.0)))


def test_traced_nonzero_null_gain_needs_state():
    with pytest.raises(ValueError, match="q is None"):
        jax.jit(lambda k: C.cartesian_impedance_torque(J67, Z6, Z6, 1.0, 1.0, k_null=k))(1.0)
