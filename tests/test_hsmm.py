import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import float64
from scipy.stats import multivariate_normal

from jaxskill import hsmm as S


def _tiny(k, t_max, seed=0):
    rng = np.random.default_rng(seed)
    trans = rng.uniform(0.2, 1.0, (k, k)) * (1 - np.eye(k))
    trans /= trans.sum(1, keepdims=True)
    init = rng.dirichlet(np.ones(k))
    means = rng.normal(size=(k, 2))
    covs = np.stack([np.eye(2) * rng.uniform(0.5, 1.5) for _ in range(k)])
    return S.HSMM(jnp.asarray(init), jnp.asarray(trans), jnp.asarray(rng.uniform(1, 3, k)),
                  jnp.asarray(rng.uniform(0.5, 1.5, k)), jnp.asarray(means), jnp.asarray(covs), t_max)


def _brute_alpha(model, x):
    k, tm = model.n_states, model.t_max
    pd = np.exp(np.asarray(S.duration_logpmf(model)))  # (tm, K)
    means, covs = np.asarray(model.means), np.asarray(model.covariances)  # (indexing JAX arrays compiles)
    b = np.stack([multivariate_normal(means[i], covs[i]).pdf(x) for i in range(k)], axis=1)  # (T, K)
    init, trans = np.asarray(model.init), np.asarray(model.trans)
    n = len(x)
    alpha = np.zeros((n, k))
    for t in range(1, n + 1):
        for n_seg in range(1, t + 1):
            for durs in itertools.product(range(1, tm + 1), repeat=n_seg):
                if sum(durs) != t:
                    continue
                for states in itertools.product(range(k), repeat=n_seg):
                    p = init[states[0]]
                    pos = 0
                    for j, (s, d) in enumerate(zip(states, durs)):
                        if j > 0:
                            p *= trans[states[j - 1], s]
                        p *= pd[d - 1, s] * np.prod(b[pos:pos + d, s])
                        pos += d
                    alpha[t - 1, states[-1]] += p
    return alpha


@pytest.mark.parametrize("k,t_max,n", [(2, 3, 6), (3, 2, 5), (3, 4, 6)])
def test_forward_equals_brute_force(x64, k, t_max, n):
    model = _tiny(k, t_max, seed=k + n)
    x = np.random.default_rng(1).normal(size=(n, 2))
    log_alpha, h = S.forward(model, x)
    want = _brute_alpha(model, x)
    np.testing.assert_allclose(np.exp(np.asarray(log_alpha)), want, rtol=1e-10, atol=1e-300)
    np.testing.assert_allclose(h, want / want.sum(1, keepdims=True), rtol=1e-10)


@pytest.fixture(scope="module")
def pushing():
    """15 pushing demonstrations, simulated once for the module (seconds of compiling and running each time)."""
    from jaxskill.synth.pushing import pushing_demonstrations

    with float64():
        return pushing_demonstrations(jax.random.PRNGKey(0), 15)


def test_em_is_monotone_and_hsmm_gmr_reproduces_pushing(x64, pushing):
    """P([x, xd], k, F): conditioning on the reference position and velocity (both known along the path)
    resolves where a push ends; the forward variable alone, on position, lags the release."""
    demos = pushing
    # the data in numpy: eager jnp operations (and indexing) would each compile a program
    position, velocity, stiffness, force, true_stiffness, mask = (
        np.asarray(a) for a in (demos.position, demos.velocity, demos.stiffness, demos.force,
                                demos.true_stiffness, demos.mask))
    data = np.concatenate([position, velocity, stiffness, force], axis=-1)
    model, info = S.fit_hsmm(jax.random.PRNGKey(0), data, 8, mask=mask, n_iter=40)
    ll = np.asarray(info.log_likelihood)
    assert np.all(np.diff(ll) >= -1e-9 * np.abs(ll[1:])), np.diff(ll).min()
    # every padded demonstration in one vmapped call (the padding repeats the last sample)
    refs = np.concatenate([position, velocity], axis=-1)
    means = np.asarray(jax.jit(jax.vmap(lambda r: S.hsmm_gmr(model, r, [0, 1, 2, 3], [4, 5])[0]))(refs))
    def nrmse(j, targets):
        out = []
        for m in range(data.shape[0]):
            length = int(mask[m].sum())
            pred, target = means[m, :length, j], targets[m, :length, 0]
            out.append(float(np.sqrt(np.mean((pred - target) ** 2)) / np.ptp(target)))
        return np.asarray(out)

    force = nrmse(1, force)
    recorded_k = nrmse(0, stiffness)  # includes the sEMG estimation noise of each demo
    true_k = nrmse(0, true_stiffness)  # the demonstrator's stiffness behind it
    assert np.max(force) < 0.10, force
    assert np.mean(recorded_k) < 0.10, recorded_k
    assert np.mean(true_k) < 0.10 and np.max(true_k) < 0.15, true_k


def test_modalities_one_call_and_duration_only_forward(x64, pushing):
    # six of the module's demonstrations, cut in numpy to their longest (no second simulation)
    mask = np.asarray(pushing.mask)[:6]
    n = int(mask.sum(1).max())
    position, velocity, stiffness, force = (np.asarray(a)[:6, :n] for a in (
        pushing.position, pushing.velocity, pushing.stiffness, pushing.force))
    models = S.fit_modalities(jax.random.PRNGKey(0), position,
                              {"velocity": velocity, "stiffness": stiffness, "force": force},
                              6, mask=mask[:, :n], n_iter=20)
    out = S.reproduce_modalities(models, position[0])
    assert set(out) == {"velocity", "stiffness", "force"}
    _, h = S.forward(models["stiffness"], None, n_steps=50)
    h = np.asarray(h)
    assert h.shape == (50, 6) and np.allclose(h.sum(1), 1.0)
    assert int(np.argmax(h[0])) == int(np.argmax(np.asarray(models["stiffness"].init)))


def test_jit_vmap():
    model = _tiny(3, 4)
    xs = np.random.default_rng(0).normal(size=(5, 20, 2)).astype(np.float32)  # numpy: no program to compile
    la = jax.jit(jax.vmap(lambda x: S.forward(model, x)[0]))(xs)
    np.testing.assert_allclose(np.asarray(la)[3], S.forward(model, xs[3])[0], rtol=1e-5)
    # grad inside jit: eagerly, each operation after forward's kernel would compile its own program
    g = jax.jit(jax.grad(lambda mu: jax.nn.logsumexp(S.forward(eqx_replace(model, mu), xs[0])[0][-1])))(
        model.means)
    assert np.all(np.isfinite(g))


def eqx_replace(model, means):
    import equinox as eqx

    return eqx.tree_at(lambda m: m.means, model, means)


def test_bad_input():
    model = _tiny(2, 3)
    with pytest.raises(ValueError, match="shape"):
        S.forward(model, np.zeros((5, 3)))
    with pytest.raises(ValueError, match="n_steps"):
        S.forward(model, None)
    with pytest.raises(ValueError, match="non-finite"):
        S.forward(model, np.full((4, 2), np.nan))
    with pytest.raises(ValueError, match="at least n_states"):
        S.fit_hsmm(jax.random.PRNGKey(0), np.zeros((2, 3, 1)), 5)
