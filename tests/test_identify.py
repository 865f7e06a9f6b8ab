import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxskill import identify as I
from jaxskill.synth import human as H
from jaxskill.synth import perturb, protocols, trials


def _windows(key, n, T=52, M=0.8, B=20.0, K=400.0, noise=0.05):
    t = np.arange(T) / 200.0
    rng = np.random.default_rng(key)
    # two frequencies, so that acceleration is not proportional to displacement (M and K separable)
    e = 0.005 * (np.sin(2 * np.pi * rng.uniform(1.5, 3.0, (n, 1)) * t + rng.uniform(0, 1, (n, 1)))
                 + 0.6 * np.sin(2 * np.pi * rng.uniform(6.0, 9.0, (n, 1)) * t))
    v = np.gradient(e, 1 / 200.0, axis=1)
    a = np.gradient(v, 1 / 200.0, axis=1)
    f = M * a + B * v + K * e + noise * rng.standard_normal((n, T))
    return f, a, v, e


def test_fit_impedance_matches_numpy_lstsq(x64):
    f, a, v, e = _windows(0, 20)
    fit = I.fit_impedance(f, a, v, e)
    M, B, K = np.asarray(fit.M), np.asarray(fit.B), np.asarray(fit.K)
    for i in range(20):
        want = np.linalg.lstsq(np.column_stack([a[i], v[i], e[i]]), f[i], rcond=None)[0]
        np.testing.assert_allclose([M[i], B[i], K[i]], want, rtol=1e-8)
    fit_bk = I.fit_impedance(f, a, v, e, model="bk", fit_offset=True)
    want = np.linalg.lstsq(np.column_stack([v[0], e[0], np.ones(52)]), f[0], rcond=None)[0]
    np.testing.assert_allclose([fit_bk.B[0], fit_bk.K[0], fit_bk.offset[0]], want, rtol=1e-8)
    assert np.all(fit_bk.M == 0)
    assert np.all(fit.r2 > 0.99) and np.all(fit.well_posed)


def test_fit_impedance_mask_equals_truncation(x64):
    f, a, v, e = _windows(1, 4)
    mask = np.arange(52) < 40
    masked = I.fit_impedance(f, a, v, e, mask=np.broadcast_to(mask, f.shape))
    cut = I.fit_impedance(f[:, :40], a[:, :40], v[:, :40], e[:, :40])
    np.testing.assert_allclose(masked.K, cut.K, rtol=1e-10)


def test_fit_impedance_jit_vmap_grad():
    f, a, v, e = (x.astype(np.float32) for x in _windows(2, 8))
    fit = jax.jit(lambda *x: I.fit_impedance(*x))(f, a, v, e)
    fit_v = jax.vmap(lambda *x: I.fit_impedance(*x))(f[:, None], a[:, None], v[:, None], e[:, None])
    np.testing.assert_allclose(fit.K, np.asarray(fit_v.K)[:, 0], rtol=2e-3)
    np.testing.assert_allclose(fit.K, 400.0, rtol=0.05)
    # dK/df is a fixed linear functional of the force: d(sum K)/d(scale) = sum K at scale 1 (under jit: one
    # program, not the backward pass op by op)
    g = jax.jit(jax.grad(lambda s: jnp.sum(I.fit_impedance(s * f, a, v, e).K)))(1.0)
    np.testing.assert_allclose(g, np.sum(np.asarray(fit.K)), rtol=1e-3)
    # under the caller's jit a NaN still stops the fit (the check travels with the data the kernel reads)
    bad = f.copy()
    bad[1, 3] = np.nan
    with pytest.raises(Exception, match="non-finite"):
        jax.block_until_ready(jax.jit(lambda *x: I.fit_impedance(*x).K)(bad, a, v, e))


def test_singular_windows_are_flagged_not_crashing():
    f, a, v, e = _windows(3, 3)
    e = e.copy()
    e[1] = 0.0  # no displacement: K not identifiable
    v[2] = e[2]  # collinear columns
    fit = I.fit_impedance(f, a, v, e)
    assert bool(fit.well_posed[0]) and not bool(fit.well_posed[1]) and not bool(fit.well_posed[2])
    assert np.all(np.isfinite(fit.K))
    qc = I.qc_gates(fit, f, e)
    assert not bool(qc[1])


def test_qc_gates():
    f, a, v, e = _windows(4, 3)
    fit = I.fit_impedance(f, a, v, e)
    ok = I.qc_gates(fit, f, e)
    assert np.all(ok)
    assert not bool(I.qc_gates(fit, 0.1 * f, e)[0])  # peak force below 0.8 N
    assert not bool(I.qc_gates(fit, f, 0.1 * e)[0])  # displacement below 2 mm


@pytest.mark.parametrize("call,match", [
    (lambda f, a, v, e: I.fit_impedance(f, a, v[:, :10], e), "vel must have the shape"),
    (lambda f, a, v, e: I.fit_impedance(f, a, v, e, model="spring"), "model"),
    (lambda f, a, v, e: I.fit_impedance(f[:, :2], a[:, :2], v[:, :2], e[:, :2]), "fewer than the 3"),
    (lambda f, a, v, e: I.fit_impedance(np.where(np.arange(52) == 5, np.nan, f), a, v, e), "force contains"),
    (lambda f, a, v, e: I.fit_impedance(f, a, v, e, mask=np.ones((3, 2), bool)), "mask must have"),
])
def test_fit_impedance_bad_input(call, match):
    with pytest.raises(ValueError, match=match):
        call(*_windows(5, 3))


def test_nan_where_masked_out_is_allowed():
    f, a, v, e = _windows(6, 2)
    f = f.copy()
    f[:, -1] = np.nan
    fit = I.fit_impedance(f, a, v, e, mask=np.arange(52) < 51)
    assert np.all(np.isfinite(fit.K))


def test_detect_onsets_finds_pulses():
    s = perturb.force_pulse_schedule(jax.random.PRNGKey(0), 40.0, 1000.0)
    onset, valid = I.detect_onsets(s.signal, 1000.0, threshold=4.0, min_gap=1.0, max_events=12)
    want = np.asarray(s.onset)[np.asarray(s.valid)]
    got = np.asarray(onset)[np.asarray(valid)]
    np.testing.assert_array_equal(got, want)


def test_extract_windows_flags_out_of_range():
    x = np.arange(100.0, dtype=np.float32)
    w, inside = I.extract_windows(x, np.array([10, 95]), 0, 10)
    w, inside = np.asarray(w), np.asarray(inside)
    np.testing.assert_allclose(w[0], np.arange(10, 20))
    assert bool(inside[0]) and not bool(inside[1])


def test_pulse_protocol_measures_directional_stiffness():
    """Force pulses through a compliant robot: per-axis K = 1 / (K^-1)_ii (the hand moves off-axis)."""
    from conftest import quiet_subject

    arm = quiet_subject()
    q = np.asarray(H.POSTURE_ZHANG2025, np.float32)
    sched = perturb.force_pulse_schedule(jax.random.PRNGKey(0), 60.0)
    quiet = trials.SensorNoise(force=0.0, force_offset=0.0, position=0.0)
    rec = jax.jit(lambda k: trials.simulate_perturbation_trial(k, arm, q, 0.3, sched, noise=quiet))(
        jax.random.PRNGKey(1))
    _, _, k_dir = H.directional_impedance(H.Impedance(rec.truth_M, rec.truth_B, rec.truth_K))
    res = I.identify(rec, rate=None, lowpass=None, savgol=0.015)
    assert np.all(np.asarray(res.count) >= 3)
    np.testing.assert_allclose(res.K, k_dir, rtol=0.03)
    assert np.all(np.asarray(res.K) < 0.9 * np.diag(np.asarray(rec.truth_K)))


def test_identify_coupled_recovers_full_matrices():
    """All pulse windows pooled: the full 3x3 K and B of a quiet subject, off-diagonal terms included."""
    from conftest import quiet_subject

    arm = quiet_subject()
    q = np.asarray(H.POSTURE_ZHANG2025, np.float32)
    sched = perturb.force_pulse_schedule(jax.random.PRNGKey(0), 120.0)
    rec = jax.jit(lambda k: trials.simulate_perturbation_trial(k, arm, q, 0.3, sched))(jax.random.PRNGKey(1))
    full = I.identify_coupled(rec, rate=None, lowpass=None, savgol=0.015)
    k_true, b_true = np.asarray(rec.truth_K), np.asarray(rec.truth_B)
    assert int(full.n_windows) >= 20 and np.all(np.asarray(full.r2) > 0.95)
    np.testing.assert_allclose(np.diag(np.asarray(full.K)), np.diag(k_true), rtol=0.04)
    np.testing.assert_allclose(np.diag(np.asarray(full.B)), np.diag(b_true), rtol=0.02)
    np.testing.assert_allclose(full.K[0, 1], k_true[0, 1], rtol=0.05)
    np.testing.assert_allclose(full.K, full.K.T, atol=0.05 * k_true.max())  # stiffness comes out symmetric


@pytest.mark.slow  # ~75 s on 2 cores; the quick check beside the 100-subject one
def test_sin2_protocol_recovers_ground_truth_small_population():
    """Reduced-size version of the must-reach check (100 subjects: tests/test_identify_population.py)."""
    n = 4
    arms = H.sample_population(jax.random.PRNGKey(10), n)
    run = jax.jit(jax.vmap(lambda k, a: protocols.zhang2025_protocol(k, a, n_trials=2, duration=20.0)))
    r = run(jax.random.split(jax.random.PRNGKey(11), n), arms)
    rel = lambda est, tru: np.abs(np.asarray(est) / np.asarray(tru) - 1)  # noqa: E731
    assert np.median(rel(r.K.mean(2), r.true_K)) < 0.02
    assert np.median(rel(r.B.mean(2), r.true_B)) < 0.05
    assert np.median(rel(r.M.mean(2), r.true_M)) < 0.15
    assert np.median(rel(r.emg_map.T_K, r.true_T_K)) < 0.05
    assert np.median(rel(r.emg_map.K0, r.true_K0)) < 0.10


def test_fit_emg_stiffness_recovers_line(x64):
    S = np.linspace(0.05, 0.6, 9)
    K = np.stack([1000 * S + 120, 900 * S + 80, 600 * S + 20], axis=1)
    m = I.fit_emg_stiffness(S, K + np.random.default_rng(0).normal(0, 1.0, K.shape))
    np.testing.assert_allclose(m.T_K, [1000, 900, 600], rtol=0.01)
    np.testing.assert_allclose(m.K0, [120, 80, 20], atol=2.0)
    np.testing.assert_allclose(m(0.5), 0.5 * np.asarray(m.T_K) + np.asarray(m.K0))
    with pytest.raises(ValueError, match="K must have shape"):
        I.fit_emg_stiffness(S, K[:, :2])


def test_wrist_angles_and_wrench(x64):
    from conftest import load_experiment

    wrist = load_experiment("wrist_tooling")
    angles = np.array([0.2, -0.4, 0.3])
    R = wrist.rotation(*angles)
    np.testing.assert_allclose(I.wrist_angles(R), angles, rtol=1e-12)
    # eq. 2 against a direct numpy construction of the 6x6 transform
    R0 = wrist.rotation(0.1, 0.2, -0.3)
    delta = np.array([0.01, -0.02, 0.05])
    w = np.array([1.0, -2.0, 0.5, 0.1, 0.2, -0.3])
    rr0 = np.asarray(R) @ np.asarray(R0)
    skew = np.array([[0, -delta[2], delta[1]], [delta[2], 0, -delta[0]], [-delta[1], delta[0], 0]])
    T = np.block([[rr0, np.zeros((3, 3))], [rr0 @ skew, rr0]])
    np.testing.assert_allclose(I.wrench_to_wrist(w, R, R0, delta), T @ w, rtol=1e-12)


def test_wrist_experiment_within_2_percent():
    from conftest import load_experiment

    wrist = load_experiment("wrist_tooling")
    for seed in range(4):
        R, W, R0, delta = wrist.simulate_wrist(jax.random.PRNGKey(seed), k=10.0, b=1.9, t0=0.5)
        k, b, k_el = wrist.estimate(R, W, R0, delta, 100.0)
        assert abs(k / 10 - 1) < 0.02 and abs(b / 1.9 - 1) < 0.02 and abs(k_el / 10 - 1) < 0.02, seed


def test_fit_joint_impedance_per_period_offsets(x64):
    t = np.arange(2000) / 100.0
    q = 0.1 * np.sin(3 * t) + 0.02 * np.sin(11 * t)
    qd = np.gradient(q, 0.01)
    drift = 0.5 + 0.2 * (np.arange(2000) >= 1000)  # the overlaid torque steps between periods
    tau = drift + 8.0 * q + 1.5 * qd
    fit = I.fit_joint_impedance(tau, q, qd, period=200)
    np.testing.assert_allclose([fit.k, fit.b], [8.0, 1.5], rtol=1e-3)
    np.testing.assert_allclose(fit.t_avg, np.where(np.arange(10) < 5, 0.5, 0.7), atol=1e-3)
    with pytest.raises(ValueError, match="period"):
        I.fit_joint_impedance(tau, q, qd, period=1)
