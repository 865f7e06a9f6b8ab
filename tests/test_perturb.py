import jax
import numpy as np
import pytest

from jaxskill.synth import perturb as P


def test_sin2_schedule_follows_eq11():
    s = P.sin2_schedule(jax.random.PRNGKey(0), 12.0, 1000.0)
    sig = np.asarray(s.signal)
    assert sig.shape == (12000, 3) and s.onset.shape == (12,)
    axis, sign = np.asarray(s.axis), np.asarray(s.sign)
    # balanced: every direction twice in 12 cycles
    dirs = axis * 2 + (sign < 0)
    assert np.all(np.bincount(dirs, minlength=6) == 2)
    for k in range(12):
        seg = sig[k * 1000:(k + 1) * 1000, axis[k]] * sign[k]
        t = np.arange(1000) / 1000.0
        want = np.where(t <= 0.4, 0.01 * np.sin(np.pi * t / 0.4) ** 2, 0.0)
        np.testing.assert_allclose(seg, want, atol=1e-7)
        assert abs(seg[200] - 0.01) < 1e-7  # reversal at 0.2 s
        other = np.delete(sig[k * 1000:(k + 1) * 1000], axis[k], axis=1)
        assert np.all(other == 0)
    v = np.gradient(sig, 1e-3, axis=0)
    assert np.abs(v[0]).max() < 1e-3 and np.abs(v[400]).max() < 1e-3  # zero speed at both ends


def test_force_pulses_follow_the_thesis():
    s = P.force_pulse_schedule(jax.random.PRNGKey(1), 90.0, 1000.0)
    on = np.asarray(s.onset)[np.asarray(s.valid)]
    assert np.all(np.diff(on) >= 4000)
    sig, axis = np.asarray(s.signal), np.asarray(s.axis)
    for i, o in enumerate(on):
        pulse = sig[o:o + 80, axis[i]]
        np.testing.assert_allclose(np.abs(pulse), 8.0)
        assert np.all(sig[o + 80:o + 4000] == 0)


def test_force_pulses_count_and_axes_for_dynamic_trials():
    s = P.force_pulse_schedule(jax.random.PRNGKey(3), 90.0, 1000.0, lead_in=2.0, min_gap=4.0, jitter=0.9,
                               max_pulses=18, axes=(1, 2))
    assert s.onset.shape == (18,) and bool(np.all(np.asarray(s.valid)))
    axis, sign = np.asarray(s.axis), np.asarray(s.sign)
    assert set(axis) == {1, 2}
    counts = np.bincount((axis - 1) * 2 + (sign < 0), minlength=4)
    assert counts.min() >= 4 and counts.sum() == 18  # balanced over the four perpendicular directions
    assert np.all(np.asarray(s.signal)[:, 0] == 0)  # nothing along the motion axis
    with pytest.raises(ValueError, match="axes"):
        P.force_pulse_schedule(jax.random.PRNGKey(0), 10.0, axes=(0, 3))
    with pytest.raises(ValueError, match="max_pulses"):
        P.force_pulse_schedule(jax.random.PRNGKey(0), 10.0, max_pulses=0)


def test_schedules_vmap():
    keys = jax.random.split(jax.random.PRNGKey(2), 4)
    out = np.asarray(jax.vmap(lambda k: P.sin2_schedule(k, 6.0).signal)(keys))
    assert out.shape == (4, 6000, 3)
    assert not np.allclose(out[0], out[1])


@pytest.mark.parametrize("call", [
    lambda: P.sin2_schedule(jax.random.PRNGKey(0), 0.5),
    lambda: P.sin2_schedule(jax.random.PRNGKey(0), 5.0, active=2.0),
    lambda: P.force_pulse_schedule(jax.random.PRNGKey(0), 10.0, width=5.0),
    lambda: P.sin2_schedule(jax.random.PRNGKey(0), -1.0),
])
def test_bad_schedules(call):
    with pytest.raises(ValueError):
        call()
