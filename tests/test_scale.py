"""jaxskill.scale: every batched entry point gives the same answer split over 4 emulated CPU devices as
unsplit, for batches that divide the device count (8) and that do not (6, 5), and the work really is
spread over the 4 devices.

XLA reads ``--xla_force_host_platform_device_count`` when its backend starts, and the pytest process has
already started JAX with one device, so the checks run in one child process (this file run as a script,
``python tests/test_scale.py CHECK ...``), which prints one JSON line per check; the tests read them.
The reference is the same kernel under plain ``jit(vmap(...))`` on one device. Items of a vmapped batch
are independent, so the unsplit answer for the first 5 or 6 items is the first rows of the 8-item one.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from functools import partial
from pathlib import Path

import pytest
from conftest import float64, raises_naming

N_DEV = 4
FAST = ("identify", "dmp", "dmp_batched", "gmm", "hsmm", "errors")
SLOW = ("population", "mjx", "tune", "pinn")  # minutes of XLA:CPU compilation on 2 cores


def _run_child(checks, timeout):
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}  # the child sets its own flags
    env["PYTHONPATH"] = str(Path(__file__).resolve().parents[1]) + os.pathsep + env.get("PYTHONPATH", "")
    out = subprocess.run([sys.executable, __file__, *checks], capture_output=True, text=True, env=env,
                         timeout=timeout)
    results = {}
    for line in out.stdout.splitlines():
        if line.startswith("{"):
            row = json.loads(line)
            results[row["check"]] = row
    return results, out


@pytest.fixture(scope="module")
def fast_results():
    return _run_child(FAST, 300)


@pytest.fixture(scope="module")
def slow_results():
    return _run_child(SLOW, 900)


def _assert_ok(results, name):
    res, proc = results
    assert name in res, f"check {name} printed nothing; child rc {proc.returncode}:\n{proc.stderr[-3000:]}"
    assert res[name]["ok"], res[name].get("error")


@pytest.mark.parametrize("name", FAST)
def test_sharded_matches_unsharded(fast_results, name):
    _assert_ok(fast_results, name)


@pytest.mark.slow
@pytest.mark.parametrize("name", SLOW)
def test_sharded_matches_unsharded_slow(slow_results, name):
    _assert_ok(slow_results, name)


def test_input_errors_in_process():
    """Argument checks that need no second device (this process has one)."""
    import jax.numpy as jnp

    from jaxskill import scale

    mesh = scale.batch_mesh()
    with pytest.raises(ValueError, match="0 or None"):
        scale.sharded(lambda x: x, (1,))
    with pytest.raises(ValueError, match="different batch sizes"):
        scale.map(lambda a, b: a + b, jnp.ones(3), jnp.ones(4))
    with pytest.raises(ValueError, match="no argument as batched"):
        scale.map(lambda a: a, jnp.ones(3), in_axes=(None,))
    with raises_naming("mesh", "mesh must be a jax.sharding.Mesh", TypeError):
        scale.shard(jnp.ones(3), mesh="gpu")
    with pytest.raises(TypeError, match="argument 0: every leaf must be an array"):
        scale.map(lambda a: a, ["text"])
    with pytest.raises(ValueError, match="leading batch axis"):
        scale.pad(jnp.ones(()), 4)
    padded, n = scale.pad({"a": jnp.arange(5.0), "b": jnp.ones((5, 2))}, 4)
    assert n == 5 and padded["a"].tolist() == [0, 1, 2, 3, 4, 4, 4, 4]
    assert mesh.shape == {"batch": 1}


# --------------------------------------------------------------------------------------------------
# The child: run with 4 XLA:CPU devices


def _compare(name, sharded_fn, reference, *batched, rtol=1e-5, atol=1e-6, sizes=(8, 6, 5)):
    """``sharded_fn(*args)`` against ``reference(*args)`` for the first ``size`` items of every batched
    argument; also checks the 8-item output and the padded 6-item output are split over the 4 devices."""
    import jax
    import numpy as np

    from jaxskill import scale

    full = jax.tree.map(np.asarray, reference(*batched))
    for size in sizes:
        args = [jax.tree.map(lambda x, s=size: x[:s], a) for a in batched]
        got = sharded_fn(*args)
        want = jax.tree.map(lambda x, s=size: x[:s], full)
        for g, w in zip(jax.tree.leaves(got), jax.tree.leaves(want)):
            assert g.shape == w.shape, f"{name}, batch {size}: shape {g.shape} != {w.shape}"
            np.testing.assert_allclose(np.asarray(g), w, rtol=rtol, atol=atol, err_msg=f"{name}, batch {size}")
        if size % N_DEV == 0:
            leaves = jax.tree.leaves(got)
        else:
            padded, n = sharded_fn.padded(*args)
            assert n == size and jax.tree.leaves(padded)[0].shape[0] == 8, (name, n)
            leaves = jax.tree.leaves(padded)
        for leaf in leaves:
            assert leaf.sharding.spec[0] == scale.AXIS and len(leaf.sharding.device_set) == N_DEV, \
                f"{name}, batch {size}: output sharding {leaf.sharding}"
            assert len({s.device for s in leaf.addressable_shards}) == N_DEV


def _Case(fn, in_axes=0, batched=False):
    """The sharded callable under test (its ``.padded`` gives the padded results for the sharding check)."""
    from jaxskill import scale

    return scale.sharded(fn, in_axes, batched=batched)


def _check_population():
    import jax
    import jax.numpy as jnp

    from jaxskill import identify
    from jaxskill.synth import human, perturb, trials

    q = jnp.asarray(human.POSTURE_ZHANG2025)

    def trial(key, arm):
        k_s, k_t = jax.random.split(key)
        rec = trials.simulate_perturbation_trial(k_t, arm, q, 0.3, perturb.sin2_schedule(k_s, 3.0))
        fit = identify.identify(rec, discard=0.5)
        return fit.M, fit.B, fit.K, fit.count

    arms = human.sample_population(jax.random.PRNGKey(0), 8)
    keys = jax.random.split(jax.random.PRNGKey(1), 8)
    case = _Case(trial)
    _compare("population", case, jax.jit(jax.vmap(trial)), keys, arms, rtol=2e-4, atol=1e-4)


def _check_identify():
    """The batched identification of a population without the trial simulation: each subject's true
    endpoint impedance at the protocol posture, windows synthesized from it, fitted by least squares."""
    import jax
    import jax.numpy as jnp

    from jaxskill import identify
    from jaxskill.synth import human

    q = jnp.asarray(human.POSTURE_ZHANG2025)
    t = jnp.arange(52) / 200.0

    def subject(key, arm):
        imp = human.endpoint_impedance(arm, q, 0.3)
        m, b, kk = imp.M[0, 0], imp.B[0, 0], imp.K[0, 0]
        f0 = jax.random.uniform(key, (20, 1), minval=1.5, maxval=3.0)
        e = 0.005 * (jnp.sin(2 * jnp.pi * f0 * t) + 0.5 * jnp.sin(2 * jnp.pi * 7 * t))
        v = jnp.gradient(e, 1 / 200, axis=1)
        a = jnp.gradient(v, 1 / 200, axis=1)
        fit = identify.fit_impedance(m * a + b * v + kk * e, a, v, e)
        return fit.M, fit.B, fit.K, jnp.stack([m, b, kk])

    arms = human.sample_population(jax.random.PRNGKey(0), 8)
    keys = jax.random.split(jax.random.PRNGKey(1), 8)
    case = _Case(subject)
    _compare("identify", case, jax.jit(jax.vmap(subject)), keys, arms, rtol=2e-4, atol=1e-4)
    M, B, K, truth = case(keys, arms)  # and the fit recovers each subject's truth
    assert float(jnp.max(jnp.abs(K / truth[:, 2:3] - 1))) < 1e-2, (K, truth)


def _demos(n, T=200, D=3):
    import jax.numpy as jnp
    import numpy as np

    rng = np.random.default_rng(0)
    t = np.linspace(0, 1, T)
    mj = 10 * t**3 - 15 * t**4 + 6 * t**5
    y = mj[None, :, None] * rng.uniform(0.5, 1.5, (n, 1, D)) + 0.1 * np.sin(np.pi * t)[None, :, None] ** 2
    return jnp.asarray(y, jnp.float32)


def _check_dmp():
    import jax

    from jaxskill import dmp

    def fit_rollout(y):
        m = dmp.fit(y, 0.005, n_basis=20)
        return m, dmp.rollout(m, 200, 0.005)[0]

    case = _Case(fit_rollout)
    _compare("dmp", case, jax.jit(jax.vmap(fit_rollout)), _demos(8), rtol=1e-4, atol=1e-5)


def _check_dmp_batched():
    import jax
    import jax.numpy as jnp

    from jaxskill import dmp

    def fit_rollout(y):  # (B, T, D): one least-squares solve for the device's whole slice
        m = dmp.fit(y, 0.005, n_basis=20)
        return jnp.moveaxis(dmp.rollout(m, 200, 0.005)[0], 0, 1)

    case = _Case(fit_rollout, batched=True)
    _compare("dmp_batched", case, jax.jit(fit_rollout), _demos(8), rtol=1e-4, atol=1e-5)


def _check_gmm():
    """In float64: EM iterates amplify the float32 rounding of a different vectorization (2e-3 after 15
    iterations), which would hide a real difference."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    from jaxskill import gmm

    with float64():
        rng = np.random.default_rng(1)
        centres = rng.normal(scale=3, size=(8, 3, 2))
        labels = rng.integers(0, 3, (8, 150))
        x = jnp.asarray(np.take_along_axis(centres, labels[..., None], 1) + rng.normal(size=(8, 150, 2)))
        keys = jax.random.split(jax.random.PRNGKey(2), 8)
        fn = partial(gmm.fit_gmm, n_components=3, n_iter=15, tol=0.0)
        case = _Case(fn)
        _compare("gmm", case, jax.jit(jax.vmap(fn)), keys, x, rtol=1e-9, atol=1e-10)


def _check_hsmm():
    import jax
    import jax.numpy as jnp

    from jaxskill import hsmm

    k = 3  # a left-to-right model of 2-D data, built directly (fitting is not what is compared)
    model = hsmm.HSMM(init=jnp.asarray([0.98, 0.01, 0.01]), trans=jnp.asarray([[0, 0.9, 0.1], [0.1, 0, 0.9],
                                                                              [0.5, 0.5, 0]]),
                      dur_mean=jnp.asarray([15.0, 20.0, 25.0]), dur_std=jnp.asarray([4.0, 5.0, 6.0]),
                      means=jnp.asarray([[0.1, 0.0], [0.5, 0.3], [0.9, 0.1]]),
                      covariances=jnp.broadcast_to(0.05 * jnp.eye(2), (k, 2, 2)), t_max=40)
    xs = _demos(8, T=60, D=2)[..., :1] + 0.01 * jax.random.normal(jax.random.PRNGKey(3), (8, 60, 1))
    fn = partial(hsmm.forward, in_idx=[0])
    case = _Case(fn, (None, 0))
    ref = jax.jit(jax.vmap(fn, in_axes=(None, 0)))
    _compare("hsmm", _Bound(case, model), lambda x: ref(model, x), xs, rtol=1e-4, atol=1e-3)


class _Bound:
    def __init__(self, case, *shared):
        self.case, self.shared = case, shared

    def __call__(self, *args):
        return self.case(*self.shared, *args)

    def padded(self, *args):
        return self.case.padded(*self.shared, *args)


def _check_errors():
    import jax.numpy as jnp

    from jaxskill import scale

    step = scale.data_parallel(lambda b: b.sum(), (0,))
    try:
        step(jnp.ones(6))
    except ValueError as err:
        assert "does not divide" in str(err), err
    else:
        raise AssertionError("a batch of 6 over 4 devices was accepted by data_parallel")
    placed, n = scale.shard(jnp.arange(6.0))
    assert n == 6 and placed.shape == (8,) and len(placed.sharding.device_set) == N_DEV
    assert placed.tolist() == [0, 1, 2, 3, 4, 5, 5, 5]


def _check_mjx():
    import jax
    import jax.numpy as jnp
    import numpy as np

    from jaxskill.sim import engine

    arm = engine.load("ur5")
    kp, kd = jnp.asarray([400.0, 400, 300, 40, 40, 20]), jnp.asarray([40.0, 40, 30, 4, 4, 2])
    home = jnp.asarray(arm.home[: arm.n_arm])

    def policy(obs, d, carry, offset):
        return kp * (home + offset - obs.q) - kd * obs.qdot + obs.bias, jnp.zeros_like(d.qfrc_applied), carry, None

    def run(qpos0, offsets):
        d = engine.make_data(arm, qpos0)
        return engine.simulate(arm, arm.model, d, policy, None, offsets, offsets.shape[0])[1].q

    rng = np.random.default_rng(0)
    qpos0 = jnp.asarray(np.asarray(arm.home) + 0.05 * rng.standard_normal((8, 6)), jnp.float32)
    offsets = jnp.asarray(0.1 * np.sin(np.linspace(0, 3, 30))[None, :, None] * rng.uniform(0.5, 1, (8, 1, 6)),
                          jnp.float32)
    case = _Case(run)
    _compare("mjx", case, jax.jit(jax.vmap(run)), qpos0, offsets, rtol=1e-4, atol=1e-5)


def _check_tune():
    import jax
    import jax.numpy as jnp

    from jaxskill import dmp, tune
    from jaxskill.sim import band

    geometry = band.BandGeometry(durations=(0.05, 0.15, 0.1, 0.05))
    path = jnp.asarray(band.reference_path(geometry, 0.002), jnp.float32)
    n = path.shape[0]
    t = jnp.linspace(0.0, 1.0, n)
    k = jnp.asarray([250.0, 280.0, 150.0]) + jnp.asarray([200.0, 100.0, 350.0]) * jnp.exp(
        -0.5 * ((t - 0.55) / 0.15) ** 2)[:, None]
    task = tune.make_task(path, dmp.fit(k, 0.002, n_basis=8), geometry=geometry)
    params = tune.init_params(task)
    var = tune.sample_variations(jax.random.PRNGKey(0), 8, geometry)
    fn = lambda p, v: tune.objective(p, task, v)  # noqa: E731  (loss and aux; its gradient compiles for minutes)
    case = _Bound(_Case(fn, (None, 0)), params)
    ref = jax.jit(jax.vmap(fn, in_axes=(None, 0)))
    _compare("tune", case, lambda v: ref(params, v), var, rtol=1e-3, atol=1e-5)


def _check_pinn():
    import equinox as eqx
    import jax
    import jax.numpy as jnp
    import numpy as np
    import optax

    from jaxskill import scale
    from jaxskill.pinn import dataset, models, training

    channels = dataset.channel_indices(dataset.PINN_GROUPS)
    c = len(channels)
    norm = training.Normalization(jnp.zeros(c), jnp.ones(c), jnp.ones(3), jnp.ones(()), tuple(channels))
    rng = np.random.default_rng(0)
    f = lambda *s: jnp.asarray(rng.normal(size=s), jnp.float32)  # noqa: E731
    batch = training.Batch(f(8, models.WINDOW, 37), jnp.abs(f(8, 3)) + 0.5, f(8, models.WINDOW),
                           f(8, models.WINDOW), f(8, models.WINDOW), f(8, models.WINDOW))
    model = models.TCNPINN(jax.random.PRNGKey(0), n_channels=c)
    opt = optax.sgd(0.1)  # the update is the averaged gradient itself (Adam's first step is ~lr * sign)
    opt_state = opt.init(eqx.filter(model, eqx.is_array))
    step = training.make_train_step(opt, lam_max=0.4, warmup_steps=10)
    args = (model, None, opt_state, norm, batch, jnp.int32(3), jax.random.PRNGKey(1))
    want = step(*args)
    got = scale.data_parallel(step, (4,))(*args)
    for g, w in zip(jax.tree.leaves(eqx.filter(got, eqx.is_array)), jax.tree.leaves(eqx.filter(want, eqx.is_array))):
        np.testing.assert_allclose(np.asarray(g), np.asarray(w), rtol=1e-4, atol=1e-5)
    # parameters come back replicated on all 4 devices (the gradient was averaged across them)
    for leaf in jax.tree.leaves(eqx.filter(got[0], eqx.is_array)):
        assert len(leaf.sharding.device_set) == N_DEV and leaf.sharding.is_fully_replicated, leaf.sharding
    loss_devices = {s.device for s in got[3][0].addressable_shards}
    assert len(loss_devices) == N_DEV


def _child(checks):
    from jaxskill.platform import use_fast_cpu_flags

    use_fast_cpu_flags(host_devices=N_DEV)
    import time
    import traceback

    import jax

    assert len(jax.devices()) == N_DEV, jax.devices()
    for name in checks:
        t0 = time.perf_counter()
        try:
            globals()[f"_check_{name}"]()
            row = {"check": name, "ok": True}
        except Exception as err:  # reported to the parent test, which fails with it
            row = {"check": name, "ok": False,
                   "error": f"{type(err).__name__}: {err}\n{traceback.format_exc()[-2000:]}"}
        row["seconds"] = round(time.perf_counter() - t0, 2)
        print(json.dumps(row), flush=True)


if __name__ == "__main__":
    _child(sys.argv[1:])
