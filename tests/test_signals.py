import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.signal as sps

from jaxskill import signals as S

FS = 1000.0
DESIGNS = [(o, bt, c) for o in (2, 4, 6, 8)
           for bt, c in (("lowpass", 40.0), ("highpass", 25.0), ("bandpass", (20.0, 200.0)))]


def _rel(a, b):
    return np.max(np.abs(np.asarray(a) - b)) / np.max(np.abs(b))


@pytest.mark.parametrize("order,btype,cutoff", DESIGNS)
def test_sosfilt_and_filtfilt_match_scipy(x64, order, btype, cutoff):
    x = np.random.default_rng(order).standard_normal((400, 3))
    sos = S.butter(order, cutoff, FS, btype)
    assert _rel(S.sosfilt(sos, x), sps.sosfilt(sos, x, axis=0)) < 1e-6
    assert _rel(S.sosfiltfilt(sos, x), sps.sosfiltfilt(sos, x, axis=0)) < 1e-6
    assert _rel(S.sosfilt_zi(sos), sps.sosfilt_zi(sos)) < 1e-6


@pytest.mark.parametrize("deriv", [0, 1, 2])
@pytest.mark.parametrize("window,order", [(11, 2), (21, 3), (15, 4)])
def test_savgol_matches_scipy(x64, deriv, window, order):
    x = np.random.default_rng(0).standard_normal((200, 2))
    got = S.savgol(x, window, order, deriv, 0.001)
    want = sps.savgol_filter(x, window, order, deriv, 0.001, axis=0)
    assert _rel(got, want) < 1e-6


def test_filters_jit_vmap_grad():
    sos = S.butter(4, 30.0, FS)
    x = np.random.default_rng(0).standard_normal((5, 300, 2)).astype(np.float32)
    f = jax.jit(jax.vmap(lambda s: S.sosfiltfilt(sos, s)))
    y = np.asarray(f(x))
    assert y.shape == x.shape
    np.testing.assert_allclose(y[2], S.sosfiltfilt(sos, x[2]), rtol=1e-5, atol=1e-6)
    # the filter is linear: its gradient w.r.t. the input is the adjoint filter, finite and nonzero
    # (gradients under jit: one program each, not the backward pass op by op)
    g = np.asarray(jax.jit(jax.grad(lambda s: jnp.sum(S.sosfilt(sos, s) ** 2)))(x[0]))
    assert np.all(np.isfinite(g)) and np.abs(g).max() > 0
    gs = jax.jit(jax.grad(lambda s: jnp.sum(S.savgol(s, 11, 3, 2, 1e-3))))(x[0])
    assert np.all(np.isfinite(gs))


def test_moving_average_and_rms_against_numpy(x64):
    x = np.random.default_rng(1).standard_normal(101)
    w = 9
    got = np.asarray(S.moving_average(x, w))
    want = np.array([x[max(0, i - 4): i + 5].mean() for i in range(101)])
    np.testing.assert_allclose(got, want, rtol=1e-12)
    np.testing.assert_allclose(S.moving_rms(x, w), np.sqrt([np.mean(x[max(0, i - 4): i + 5] ** 2)
                                                            for i in range(101)]), rtol=1e-12)


def test_cocontraction_and_normalization():
    p_b = np.array([0.1, 0.5, 0.3], np.float32)
    p_t = np.array([0.2, 0.4, 0.3], np.float32)
    np.testing.assert_allclose(S.cocontraction(p_b, p_t), [0.1, 0.4, 0.3])
    np.testing.assert_allclose(S.mvic_normalize(np.array([[1.0, 2.0]]), np.array([2.0, 4.0])), [[0.5, 0.5]])
    np.testing.assert_allclose(S.minmax_normalize(np.array([2.0, 4.0, 6.0])), [0.0, 0.5, 1.0])


def test_resample_recovers_a_slow_sine(x64):
    t = np.arange(2000) / 1000.0
    x = np.sin(2 * np.pi * 3 * t)
    y = np.asarray(S.resample(x, 1000.0, 200.0))
    ty = np.arange(y.size) / 200.0
    inner = slice(10, -10)
    np.testing.assert_allclose(y[inner], np.sin(2 * np.pi * 3 * ty)[inner], atol=2e-3)


def test_emg_envelopes_scale_with_activation():
    from jaxskill.synth import human

    arm = human.default_subject()
    key = jax.random.PRNGKey(0)
    fs = 1000.0
    levels = []
    for a in (0.0, 0.2, 0.4, 1.0):  # one length throughout: one compile per kernel
        emg = human.synthesize_emg(key, arm, np.full(5000, a, np.float32), fs)
        levels.append(float(S.emg_envelope_levels(emg, fs)))
    rest, l2, l4, mvic = levels
    s2, s4 = (l2 - rest) / (mvic - rest), (l4 - rest) / (mvic - rest)
    assert abs(s2 - 0.2) < 0.02 and abs(s4 - 0.4) < 0.03
    emg = human.synthesize_emg(key, arm, np.full(5000, 0.5, np.float32), fs)
    env = np.asarray(S.emg_envelope(emg, fs, pipeline="srivastava2025", mvic=arm.emg_mvic))
    # RMS envelope over MVIC RMS amplitude = activation (the band-pass keeps nearly all of 20-450 Hz)
    assert env.shape == emg.shape
    assert abs(float(np.median(env[500:-500])) - 0.5) < 0.05


@pytest.mark.parametrize("call,match", [
    (lambda: S.butter(4, 600.0, 1000.0), "cutoff"),
    (lambda: S.butter(4, (50.0,), 1000.0, "bandpass"), "2 frequency"),
    (lambda: S.sosfiltfilt(S.butter(4, 10.0, 100.0), np.ones(10)), "longer than padlen"),
    (lambda: S.savgol(np.ones(5), 7, 2), "fewer than window_length"),
    (lambda: S.savgol(np.ones(50), 8, 2), "odd"),
    (lambda: S.emg_envelope(np.ones((100, 2)), 1000.0, pipeline="nope"), "pipeline"),
    (lambda: S.mvic_normalize(np.ones((10, 2)), np.array([1.0, 0.0])), "mvic"),
    (lambda: S.interpolate(np.arange(3.0), np.array([0.0, 1.0, 1.0]), np.ones(3)), "strictly increasing"),
    (lambda: S.cocontraction(np.ones(3), np.ones(4)), "same shape"),
])
def test_bad_input_errors(call, match):
    with pytest.raises(ValueError, match=match):
        call()
