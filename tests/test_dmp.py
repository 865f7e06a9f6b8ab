import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxskill import dmp

DT = 0.01


def _demo(T=201, D=3, seed=0):
    """A smooth point-to-point demonstration starting and ending at rest (minimum jerk plus a bump)."""
    t = np.linspace(0, 1, T)
    rng = np.random.default_rng(seed)
    mj = 10 * t**3 - 15 * t**4 + 6 * t**5
    bump = np.sin(np.pi * t) ** 2
    cols = [rng.normal() * 0.1 + (k + 1) * 0.5 * mj + (0.3 + 0.1 * k) * bump * np.sin(2 * np.pi * (k + 1) * t)
            for k in range(D)]
    return np.column_stack(cols)


@pytest.mark.parametrize("D", [1, 3, 7])
@pytest.mark.parametrize("n_basis", [10, 30])
def test_movement_primitives_equivalence(x64, D, n_basis):
    mp = pytest.importorskip("movement_primitives.dmp")
    T = np.arange(0, 1.0 + 1e-9, DT)
    Y = _demo(len(T), D)
    ref = mp.DMP(n_dims=D, execution_time=T[-1], dt=DT, n_weights_per_dim=n_basis)
    ref.imitate(T, Y)
    ours = dmp.fit(Y, DT, n_basis=n_basis, formulation="movement_primitives")
    w_ref = ref.forcing_term.weights_
    assert np.max(np.abs(np.asarray(ours.weights) - w_ref)) <= 1e-5 * np.max(np.abs(w_ref))
    for method in ("rk4", "euler"):
        t_ref, y_ref = ref.open_loop(step_function=method)
        x, _, _ = dmp.rollout(ours, len(t_ref), DT, method=method)
        assert np.max(np.abs(np.asarray(x) - y_ref)) <= 1e-5 * np.max(np.abs(y_ref))


@pytest.mark.parametrize("formulation", ["park", "ijspeert", "movement_primitives"])
@pytest.mark.parametrize("method", ["ridge", "lwr"])
def test_reproduction_rmse_below_1_percent(x64, formulation, method):
    if formulation == "movement_primitives" and method == "lwr":
        pytest.skip("movement_primitives uses one ridge solve")
    y = _demo(301, 3)
    m = dmp.fit(y, DT, n_basis=50, formulation=formulation, method=method)
    x, _, _ = dmp.rollout(m, 301, DT)
    rmse = np.sqrt(np.mean((np.asarray(x) - y) ** 2, axis=0))
    assert np.all(rmse < 0.01 * np.ptp(y, axis=0)), rmse / np.ptp(y, axis=0)


def test_goal_and_duration_generalization_keep_the_shape(x64):
    y = _demo(301, 2)
    m = dmp.fit(y, DT, n_basis=50, formulation="ijspeert")
    # a goal that doubles the displacement: the demonstration scaled about its start
    g2 = y[0] + 2 * (y[-1] - y[0])
    x, _, _ = dmp.rollout(m, 301, DT, goal=g2)
    scaled = y[0] + 2 * (y - y[0])
    assert np.max(np.abs(np.asarray(x) - scaled)) < 0.02 * np.ptp(scaled)
    # twice the duration: the same path in time-warped form, channels still in phase
    x2, _, _ = dmp.rollout(m, 601, DT, tau=2 * float(m.tau))
    assert np.max(np.abs(np.asarray(x2)[::2] - y)) < 0.01 * np.ptp(y)


def test_stiffness_scale_doubles_a_channel(x64):
    y = _demo(201, 2)
    for formulation in dmp.FORMULATIONS:
        m = dmp.fit(y, DT, n_basis=40, formulation=formulation)
        base, _, _ = dmp.rollout(m, 201, DT)
        doubled, _, _ = dmp.rollout(dmp.scale_channels(m, 2.0, channels=[1]), 201, DT)
        doubled, base = np.asarray(doubled), np.asarray(base)  # (indexing JAX arrays compiles programs)
        np.testing.assert_allclose(doubled[:, 1], 2 * base[:, 1], rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(doubled[:, 0], base[:, 0], rtol=1e-12)


def test_vmap_jit_and_grad(x64):
    # reference math in numpy: eager jnp operations would each compile a program
    ys = np.stack([_demo(101, 3, seed=s) for s in range(4)])
    fit_many = jax.jit(jax.vmap(lambda y: dmp.fit(y, DT, n_basis=20, formulation="park")))
    ms = fit_many(ys)
    xs = jax.vmap(lambda m: dmp.rollout(m, 101, DT)[0])(ms)
    one = dmp.rollout(dmp.fit(ys[2], DT, n_basis=20, formulation="park"), 101, DT)[0]
    np.testing.assert_allclose(np.asarray(xs)[2], one, rtol=1e-10)
    m = jax.tree.map(lambda a: jnp.asarray(np.asarray(a)[0]), ms)

    def loss(w, g, tau):
        mm = dmp.DMP(w, m.start, g, tau, m.stiffness, m.formulation, m.overlap)
        return jnp.sum(dmp.rollout(mm, 101, DT)[0][-30:] ** 2)

    grads = jax.grad(loss, argnums=(0, 1, 2))(m.weights, m.goal, m.tau)
    eps = 1e-6
    loss_jit = jax.jit(loss)  # the finite differences: one program for all six evaluations
    args = [np.asarray(a) for a in (m.weights, m.goal, m.tau)]
    for i, (arg, g) in enumerate(zip(args, grads)):
        direction = np.ones_like(arg)
        args_p = list(args)
        args_m = list(args)
        args_p[i] = arg + eps * direction
        args_m[i] = arg - eps * direction
        fd = (float(loss_jit(*args_p)) - float(loss_jit(*args_m))) / (2 * eps)
        np.testing.assert_allclose(np.sum(np.asarray(g) * direction), fd, rtol=1e-5)


def test_bad_input():
    with pytest.raises(ValueError, match="fewer than n_basis"):
        dmp.fit(np.zeros((10, 2)), DT, n_basis=20)
    with pytest.raises(ValueError, match="formulation"):
        dmp.fit(np.zeros((100, 2)), DT, formulation="nope")
    y = _demo(100, 2)
    y[5, 1] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        dmp.fit(y, DT)
    flat = np.column_stack([np.sin(np.linspace(0, np.pi, 100)), np.linspace(0, 1, 100)])
    with pytest.warns(UserWarning, match="start equals goal"):
        m = dmp.fit(flat, DT, n_basis=20, formulation="ijspeert")
    assert np.all(np.asarray(m.weights)[0] == 0)
    m = dmp.fit(_demo(100, 2), DT, n_basis=20)
    with pytest.raises(ValueError, match="goal must have shape"):
        dmp.rollout(m, 100, DT, goal=np.zeros(3))
    with pytest.raises(ValueError, match="tau must be positive"):
        dmp.rollout(m, 100, DT, tau=-1.0)


def test_batched_fit_equals_one_by_one(x64):
    ys = np.stack([_demo(151, 3, seed=s) for s in range(5)])
    batch = dmp.fit(ys, DT, n_basis=30, formulation="ijspeert")
    assert batch.weights.shape == (5, 3, 30)
    xs = np.asarray(dmp.rollout(batch, 151, DT)[0])
    weights = np.asarray(batch.weights)
    for i in (0, 4):
        one = dmp.fit(ys[i], DT, n_basis=30, formulation="ijspeert")
        np.testing.assert_allclose(weights[i], one.weights, rtol=1e-8, atol=1e-8)
        np.testing.assert_allclose(xs[:, i], dmp.rollout(one, 151, DT)[0], rtol=1e-9, atol=1e-12)


def test_save_keeps_extra_entries_and_refuses_numpys_argument_names(tmp_path):
    """``numpy.savez(file, *args, allow_pickle=..., **kwds)``: an extra entry called ``allow_pickle`` was
    dropped without a word, one called ``file`` failed inside numpy; both are refused by name now."""
    model = dmp.fit(jnp.asarray(_demo(T=51, D=2)), DT, n_basis=10)
    dmp.save(model, tmp_path / "m.npz", channels=np.array(["x", "y"]), dt=DT)
    back, extra = dmp.load(tmp_path / "m.npz")
    assert sorted(extra) == ["channels", "dt"] and list(extra["channels"]) == ["x", "y"]
    np.testing.assert_array_equal(back.weights, model.weights)
    for name in ("allow_pickle", "file"):
        with pytest.raises(ValueError, match=f"cannot be named \\['{name}'\\]"):
            dmp.save(model, tmp_path / f"{name}.npz", **{name: np.ones(2)})
        assert not (tmp_path / f"{name}.npz").exists()
