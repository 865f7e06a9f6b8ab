import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxskill.synth import human as H
from jaxskill.synth import trials

Q = np.asarray(H.POSTURE_ZHANG2025, np.float32)
APPENDIX_B = {"M": (0.092, 1.082), "B": (3.46, 57.0), "K": (97.29, 1282.18)}


def test_endpoint_matrices_are_spd_and_match_numpy_mapping(x64):
    arm = H.default_subject()
    q = np.asarray(H.POSTURE_ZHANG2025, np.float64)
    imp = H.endpoint_impedance(arm, q, 0.3)
    J = np.asarray(H.arm_jacobian(arm, q))
    Kq = np.asarray(H.joint_stiffness(arm, 0.3))
    np.testing.assert_allclose(imp.K, np.linalg.inv(J @ np.linalg.inv(Kq) @ J.T), rtol=1e-8)
    for m in (imp.M, imp.B, imp.K):
        assert np.all(np.linalg.eigvalsh(np.asarray(m)) > 0)
    # Jacobian against central finite differences of the forward kinematics
    eps = 1e-6
    step = np.eye(5) * eps
    fk = lambda qq: np.asarray(H.forward_kinematics(arm, qq))  # noqa: E731  (one compile for all 10 postures)
    fd = np.stack([(fk(q + step[j]) - fk(q - step[j])) / (2 * eps) for j in range(5)], axis=1)
    np.testing.assert_allclose(J, fd, rtol=1e-6, atol=1e-9)


def test_defaults_reproduce_table1_trends():
    arm = H.default_subject()
    K = np.array([np.diag(H.endpoint_impedance(arm, Q, c).K) for c in (0.1, 0.3, 0.5)])
    table1 = np.array([[214.07, 210.51, 92.59], [429.63, 507.04, 228.04], [649.51, 662.91, 395.34]])
    assert np.all(K[:, :2].min(axis=1) > K[:, 2])  # X and Y above Z
    assert np.all(np.diff(K, axis=0) > 0)
    np.testing.assert_allclose(K[1] - K[0], K[2] - K[1], rtol=1e-4)  # linear in activation
    assert np.all(np.abs(K / table1 - 1) < 0.45)  # magnitudes (Table 1 within 45 %, most within 15 %)
    assert np.median(np.abs(K / table1 - 1)) < 0.15


def test_six_poses_fall_in_appendix_b_ranges():
    """K and D inside the thesis' ranges (10 % slack at the edges); M is reported in the notes."""
    arm = H.default_subject()
    for q in H.POSES_SRIVASTAVA2025:
        for c in (0.05, 0.25):
            imp = H.endpoint_impedance(arm, jnp.asarray(q), c)
            for name in ("K", "B"):
                lo, hi = APPENDIX_B["K" if name == "K" else "B"]
                d = np.diag(np.asarray(getattr(imp, name)))
                assert np.all(d > 0.9 * lo) and np.all(d < 1.1 * hi), (name, q, c, d)
            assert np.all(np.diag(np.asarray(imp.M)) < 2.5)


def test_population_vmaps_and_varies():
    arms = H.sample_population(jax.random.PRNGKey(0), 16)
    assert arms.k_gain.shape == (16, 5) and arms.emg_mvic.shape == (16, 8)
    K = np.asarray(jax.jit(jax.vmap(lambda a: jnp.diag(H.endpoint_impedance(a, Q, 0.3).K)))(arms))
    assert K.shape == (16, 3) and np.all(np.isfinite(K))
    assert np.std(K[:, 0]) / np.mean(K[:, 0]) > 0.05


def test_impedance_grad_wrt_cocontraction_matches_fd():
    arm = H.default_subject()
    f = lambda c: jnp.trace(H.endpoint_impedance(arm, Q, c).K)  # noqa: E731
    f = jax.jit(f)  # one program for f and one for its gradient, not op by op
    g = jax.jit(jax.grad(f))(0.3)
    fd = (f(0.31) - f(0.29)) / 0.02
    np.testing.assert_allclose(g, fd, rtol=1e-3)


def test_trial_simulation_force_satisfies_hand_dynamics(x64):
    """Noise-free, no tremor/correction: the measured force is M a + B v + K e of the true matrices."""
    from conftest import quiet_subject

    from jaxskill.synth import perturb

    arm = quiet_subject()
    sched = perturb.sin2_schedule(jax.random.PRNGKey(0), 3.0)
    q = np.asarray(H.POSTURE_ZHANG2025, np.float64)
    rec = trials.simulate_perturbation_trial(jax.random.PRNGKey(1), arm, q, 0.3, sched,
                                        noise=trials.SensorNoise(force=0.0, force_offset=0.0, position=0.0))
    x, f = np.asarray(rec.position), np.asarray(rec.force)
    v = np.gradient(x, 1e-3, axis=0)
    a = np.gradient(v, 1e-3, axis=0)
    pred = (np.asarray(rec.truth_M) @ a.T + np.asarray(rec.truth_B) @ v.T + np.asarray(rec.truth_K) @ x.T).T
    inner = slice(5, -5)
    assert np.max(np.abs(f - pred)[inner]) < 0.02 * np.max(np.abs(f))
    assert rec.emg is not None and rec.joint_angles is not None
    assert rec.emg.shape == (3000, 8) and rec.joint_angles.shape == (3000, 5)


def test_endpoint_impedance_bad_input():
    arm = H.default_subject()
    with pytest.raises(ValueError, match="q must have shape"):
        H.endpoint_impedance(arm, jnp.zeros(4), 0.3)
    with pytest.raises(ValueError, match="batch"):
        H.endpoint_impedance(H.sample_population(jax.random.PRNGKey(0), 2), Q, 0.3)
    with pytest.raises(ValueError, match="positive integer"):
        H.sample_population(jax.random.PRNGKey(0), 0)
