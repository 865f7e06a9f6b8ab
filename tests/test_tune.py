"""jaxskill.tune: gradient tuning of the band task's stiffness profile through MJX, and its baselines.

The test problem is the band task on a fast (1 s) path with a synthetic stiffness DMP, so one rollout
is 501 steps; the experiment (experiments/elastic_band.py) runs the full one.
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import raises_naming

from jaxskill import dmp, tune
from jaxskill.sim import band

FAST = band.BandGeometry(durations=(0.1, 0.5, 0.3, 0.1))


def _stiffness_dmp(dtype):
    """A 3-channel human stiffness profile (N/m): a baseline that rises while the band is stretched."""
    t = np.linspace(0.0, 1.0, 101)  # in NumPy, moved in the dtype asked for: no small programs to compile
    bump = np.exp(-0.5 * ((t - 0.55) / 0.15) ** 2)[:, None]
    k = (np.array([250.0, 280.0, 150.0]) + np.array([200.0, 100.0, 350.0]) * bump).astype(dtype)
    return dmp.fit(jnp.asarray(k, k.dtype), 0.01, n_basis=12)


def _task(dtype, pounds=20.0):
    path = jnp.asarray(band.reference_path(FAST, 0.002), dtype)
    return tune.make_task(path, _stiffness_dmp(dtype), pounds=pounds, geometry=FAST)


@pytest.fixture(scope="module")
def task32():
    return _task(jnp.float32)


def _offline_task(dtype=jnp.float32):
    """A task without the scene, for what needs only the DMP (reparameterization)."""
    path = jnp.asarray(band.reference_path(FAST, 0.002), dtype)
    base = dmp.scale_channels(_stiffness_dmp(dtype), 2.0)
    return tune.BandTask(arm=None, d0=None, path=path, base=base, geometry=FAST, pounds=20.0, dt=0.002,
                         k_ref=600.0, f_ref=89.0)


def test_reparameterization_respects_bounds():
    task = _offline_task()
    bounds = tune.Bounds(scale_min=0.2, stiffness_min=80.0, damping_ratio=(0.6, 1.8))
    rng = np.random.default_rng(0)
    shapes = tune.init_params(task, bounds=bounds)
    for spread in (1.0, 30.0, 1e3):
        # raw parameters drawn on the host (NumPy), checked there: no per-shape programs for the draws
        leaves, tree = jax.tree.flatten(shapes)
        raw = jax.tree.unflatten(tree, [jnp.asarray((spread * rng.standard_normal(leaf.shape)).astype(leaf.dtype),
                                                    leaf.dtype) for leaf in leaves])
        prof = tune.constrain(raw, task, bounds)
        goal = np.asarray(task.base.goal)
        assert np.all(np.asarray(prof.scale) >= 0.2) and np.all(np.asarray(prof.goal) >= 0.2 * goal - 1e-3)
        assert 0.6 - 1e-6 <= float(prof.damping_ratio) <= 1.8 + 1e-6  # float32 rounding at saturation
        k = np.asarray(tune.stiffness_profile(task, prof, bounds))
        assert k.shape == (task.path.shape[0], 3)
        assert np.all(np.isfinite(k)) and float(np.min(k)) >= 80.0
    # init -> constrain is the identity on the profile it was given
    p = tune.init_params(task, scale=jnp.array([1.5, 0.5, 2.0]), damping_ratio=1.3, bounds=bounds)
    prof = tune.constrain(p, task, bounds)
    np.testing.assert_allclose(prof.scale, [1.5, 0.5, 2.0], rtol=1e-5)
    np.testing.assert_allclose(prof.goal, task.base.goal, rtol=1e-5)  # the applied goal is scale * goal
    goal = np.asarray(task.base.goal)
    p = tune.init_params(task, scale=1.5, goal=jnp.asarray(goal * np.array([1.5, 3.0, 0.6], np.float32), goal.dtype),
                         bounds=bounds)
    np.testing.assert_allclose(tune.constrain(p, task, bounds).goal, goal * np.array([1.0, 2.0, 0.4]), rtol=1e-5)
    p = tune.init_params(task, scale=jnp.array([1.5, 0.5, 2.0]), damping_ratio=1.3, bounds=bounds)
    prof = tune.constrain(p, task, bounds)
    np.testing.assert_allclose(prof.weights, task.base.weights, rtol=1e-6)
    np.testing.assert_allclose(float(prof.damping_ratio), 1.3, rtol=1e-5)
    # the floor leaves a profile well above it unchanged: scale 2 is the paper's doubled DMP
    k2 = tune.stiffness_profile(task, tune.constrain(tune.init_params(task, scale=2.0), task))
    ref, _, _ = dmp.rollout(dmp.scale_channels(task.base, 2.0), task.path.shape[0], 0.002)
    np.testing.assert_allclose(k2, ref, rtol=1e-5)
    # and the same map is vmappable (a population of candidates)
    batch = jax.tree.map(lambda a: jnp.asarray(np.stack([np.asarray(a), np.asarray(a) + 1]), a.dtype), p)
    assert jax.vmap(lambda q: tune.constrain(q, task, bounds).scale)(batch).shape == (2, 3)


def test_bad_input_raises_naming_the_argument(task32):
    task = _offline_task()
    with pytest.raises(ValueError, match="stiffness_min"):
        tune.Bounds(stiffness_min=-10.0)
    with pytest.raises(ValueError, match="stiffness_min"):
        tune.Bounds(stiffness_min=0.0)
    with pytest.raises(ValueError, match="scale_min"):
        tune.Bounds(scale_min=-0.1)
    with pytest.raises(ValueError, match="damping_ratio"):
        tune.Bounds(damping_ratio=(1.2, 2.0))
    with pytest.raises(ValueError, match="LossWeights.force"):
        tune.LossWeights(force=-1.0)
    with pytest.raises(ValueError, match="goal"):
        tune.init_params(task, goal=jnp.array([np.nan, 500.0, 500.0]))
    with pytest.raises(ValueError, match="goal"):
        tune.init_params(task, goal=jnp.array([-100.0, 500.0, 500.0]))
    with pytest.raises(ValueError, match="scale"):
        tune.init_params(task, scale=0.05)
    with pytest.raises(ValueError, match="damping_ratio"):
        tune.init_params(task, damping_ratio=5.0)
    var = tune.Variations(jnp.ones(2), jnp.ones(2), jnp.full(2, FAST.pole_top))
    for steps in (0, -3, 2.5):
        with raises_naming("steps", "steps"):
            tune.tune(task, var, steps=steps)
    with pytest.raises(ValueError, match="train"):
        tune.tune(task, var, steps=1, train=("stiffness",))
    with pytest.raises(ValueError, match="budget"):
        tune.cma_search(task, var, budget=0)
    with pytest.raises(ValueError, match="budget"):
        tune.cma_search(task, var, budget=4)
    with pytest.raises(ValueError, match="variations"):
        tune.tune(task, tune.Variations(jnp.ones(2), jnp.ones(3), jnp.ones(2)), steps=1)
    with pytest.raises(ValueError, match="n must be"):
        tune.sample_variations(jax.random.PRNGKey(0), 0)
    # an unreachable goal of the path (its start out of the arm's reach) and a NaN path
    # (on the module's scene: its inverse kinematics is compiled once)
    path = task.path + jnp.asarray([3.0, 0.0, 0.0], task.path.dtype)
    with pytest.raises(ValueError, match="path"):
        tune.make_task(path, _stiffness_dmp(jnp.float32), geometry=FAST, arm=task32.arm)
    with pytest.raises(ValueError, match="path"):
        tune.make_task(task.path.at[5, 2].set(np.nan), _stiffness_dmp(jnp.float32), geometry=FAST, arm=task32.arm)
    with pytest.raises(ValueError, match="stiffness_dmp"):
        tune.make_task(task.path[:-50], _stiffness_dmp(jnp.float32), geometry=FAST, arm=task32.arm)


@pytest.mark.slow  # ~1-2 min, nearly all of it compiling the float64 gradient through the rollout; the fast
# suite keeps the MJX gradient check of tests/test_sim.py::test_band_gradients_match_finite_differences
def test_objective_gradient_matches_central_differences(x64):
    """d(batch-mean objective)/d params through the MJX rollout vs central differences, in float64."""
    task = _task(jnp.float64)
    assert task.path.dtype == jnp.float64
    var = tune.Variations(jnp.array([0.95, 1.05]), jnp.array([1.03, 0.97]), FAST.pole_top + jnp.array([0.002, -0.001]))
    # the hinge set where this problem's margins lie (~2 cm), so that every term shapes the gradient
    weights = tune.LossWeights(smooth=1e-2, margin_target=0.02, margin_temperature=0.005)

    def mean_loss(p):
        loss, aux = jax.vmap(lambda v: tune.objective(p, task, v, weights))(var)
        return jnp.mean(loss), aux

    p0 = tune.init_params(task, scale=jnp.array([1.6, 1.2, 1.8]), damping_ratio=1.2)
    vg = jax.jit(jax.value_and_grad(mean_loss, has_aux=True))
    (value, aux), grad = vg(p0)
    leaves = jax.tree.leaves(grad)
    assert all(bool(jnp.all(jnp.isfinite(g))) for g in leaves)
    assert bool(jnp.all(jnp.abs(aux["margin"] - 0.02) < 0.015)), aux["margin"]  # the hinge is active
    f = lambda p: vg(p)[0][0]  # noqa: E731  (the same compiled function: one compilation)
    rng = np.random.default_rng(0)
    directions = {
        "scale z": eqx.tree_at(lambda q: q.scale, jax.tree.map(jnp.zeros_like, p0), jnp.array([0.0, 0.0, 1.0])),
        "damping": eqx.tree_at(lambda q: q.damping, jax.tree.map(jnp.zeros_like, p0), jnp.array(1.0)),
        "random": jax.tree.map(lambda a: jnp.asarray(rng.standard_normal(a.shape)), p0),
    }
    h = 1e-3
    for name, d in directions.items():
        plus = jax.tree.map(lambda a, b: a + h * b, p0, d)
        minus = jax.tree.map(lambda a, b: a - h * b, p0, d)
        fd = float(f(plus) - f(minus)) / (2 * h)
        ad = float(sum(jnp.sum(g * b) for g, b in zip(leaves, jax.tree.leaves(d))))
        assert abs(ad - fd) <= 0.05 * abs(fd), (name, ad, fd)


@pytest.mark.slow
def test_tiny_tuning_run_lowers_the_loss(task32):
    var = tune.sample_variations(jax.random.PRNGKey(1), 2, FAST)
    init = tune.init_params(task32, scale=2.0)
    res = tune.tune(task32, var, steps=4, learning_rate=0.1, init=init, progress=True)
    assert res.loss.shape == res.grad_norm.shape == res.grad_finite.shape == (4,)
    assert bool(np.all(res.grad_finite)) and bool(np.all(res.grad_norm > 0))
    assert res.loss[-1] < res.loss[0] and res.trace.loss[-1] < res.loss[0]
    assert res.rollouts == 5 * 2 and list(res.trace.rollouts) == [2, 4, 6, 8, 10]
    assert 0.0 <= res.success_rate <= 1.0
    # the profile stays in its bounds
    assert bool(jnp.all(res.profile.scale > 0.1))


@pytest.mark.slow
def test_train_mask_and_baselines_count_rollouts(task32):
    var = tune.sample_variations(jax.random.PRNGKey(1), 2, FAST)
    init = tune.init_params(task32, scale=2.0)
    only = tune.tune(task32, var, steps=1, init=init, train=("scale",))  # the untrained fields stay put
    np.testing.assert_array_equal(only.params.weights, init.weights)
    np.testing.assert_array_equal(only.params.damping, init.damping)
    # baselines: the paper's rule costs no rollouts, the grid len(scales) x B, CMA-ES whole generations
    man = tune.manual(task32, var)
    assert man.rollouts == 0 and float(man.profile.scale[0]) == pytest.approx(2.0)
    grid = tune.grid_search(task32, var, [1.0, 1.5, 2.0])
    assert grid.rollouts == 6 and list(grid.trace.rollouts) == [2, 4, 6]
    assert grid.loss == pytest.approx(float(np.min(grid.trace.loss)))
    cma = tune.cma_search(task32, var, budget=20, popsize=4, init=init)
    assert cma.rollouts == 16 and cma.trace.loss.shape == (8,)
    assert cma.loss == pytest.approx(float(np.min(cma.trace.loss)))
    assert tune.rollouts_to_reach(grid.trace, loss=grid.loss) <= 6
    assert tune.rollouts_to_reach(grid.trace, loss=-1.0) is None


def test_cma_es_is_evosax_and_reaches_a_quadratic_optimum(monkeypatch):
    """The CMA-ES baseline's optimizer (tune.cmaes.minimize) runs evosax's CMA_ES: on a cheap quadratic
    over a pytree like the tuner's (a vector and a scalar) it reaches the known optimum within its budget."""
    from evosax.algorithms import CMA_ES

    calls = {"ask": 0, "tell": 0}
    for name in calls:
        orig = getattr(CMA_ES, name)

        def spy(self, *a, _orig=orig, _name=name, **k):
            calls[_name] += 1
            return _orig(self, *a, **k)

        monkeypatch.setattr(CMA_ES, name, spy)
    centre = (np.array([1.0, -2.0, 0.5], np.float32), np.float32(3.0))
    scales = np.array([1.0, 10.0, 0.3], np.float32)

    def f(pop):  # ((P, 3), (P,)) -> (P,)
        x, d = (np.asarray(a) for a in pop)
        return np.sum(scales * (x - centre[0]) ** 2, axis=1) + (d - centre[1]) ** 2

    x0 = (jnp.zeros(3, jnp.float32), jnp.zeros((), jnp.float32))
    res = tune.cmaes.minimize(f, x0, generations=60, popsize=8, sigma=0.5, seed=0)
    assert calls == {"ask": 60, "tell": 60} and res.evaluations == 480
    assert res.x[0].shape == (3,) and res.x[1].shape == () and res.x[0].dtype == jnp.float32
    np.testing.assert_allclose(res.x[0], centre[0], atol=1e-2)
    np.testing.assert_allclose(res.x[1], centre[1], atol=1e-2)
    assert res.loss < 1e-4
    # the same seed gives the same search; a failed (NaN) evaluation is never the best
    again = tune.cmaes.minimize(f, x0, generations=60, popsize=8, sigma=0.5, seed=0)
    assert again.loss == res.loss
    nan_first = tune.cmaes.minimize(lambda p: np.where(np.arange(8) == 0, np.nan, f(p)), x0, generations=5,
                                    popsize=8, sigma=0.5, seed=1)
    assert np.isfinite(nan_first.loss)
    with pytest.raises(ValueError, match="popsize"):
        tune.cmaes.minimize(f, x0, generations=1, popsize=1, sigma=0.5)
