import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxskill import gmm as G


def _mixture(n=3000, seed=0):
    rng = np.random.default_rng(seed)
    means = np.array([[0.0, 0.0, 1.0], [3.0, 1.0, -1.0], [-2.0, 4.0, 0.5]])
    covs = []
    for _ in range(3):
        a = rng.normal(size=(3, 3)) * 0.4
        covs.append(a @ a.T + 0.2 * np.eye(3))
    weights = np.array([0.5, 0.3, 0.2])
    z = rng.choice(3, n, p=weights)
    x = np.stack([rng.multivariate_normal(means[k], covs[k]) for k in z])
    return x, weights, means, np.array(covs)


def test_gmr_equals_gmr_package(x64):
    gmr = pytest.importorskip("gmr")
    _, w, m, c = _mixture(10)
    ref = gmr.GMM(3, priors=w, means=m, covariances=c)
    ours = G.GMM(jnp.asarray(w), jnp.asarray(m), jnp.asarray(c))
    xs = np.array([[0.3], [2.0], [-1.5], [5.0]])
    mean, cov = (np.asarray(a) for a in G.gmr(ours, xs, [0], [1, 2]))  # numpy: indexing JAX arrays compiles
    for i, x in enumerate(xs):
        mvn = ref.condition([0], x).to_mvn()
        np.testing.assert_allclose(mean[i], mvn.mean, rtol=1e-8, atol=1e-10)
        np.testing.assert_allclose(cov[i], mvn.covariance, rtol=1e-8, atol=1e-10)
    mean2, cov2 = G.gmr(ours, np.array([0.3, 1.0]), [0, 2], [1])
    mvn = ref.condition([0, 2], np.array([0.3, 1.0])).to_mvn()
    np.testing.assert_allclose(mean2, mvn.mean, rtol=1e-8)
    np.testing.assert_allclose(cov2, mvn.covariance, rtol=1e-8)


@pytest.mark.parametrize("init", ["kmeans++", "random", "time"])
def test_em_recovers_a_known_mixture_and_is_monotone(x64, init):
    x, w, m, c = _mixture()
    fit, info = G.fit_gmm(jax.random.PRNGKey(1), x, 3, n_iter=200, init=init, tol=1e-9)
    ll = np.asarray(info.log_likelihood)
    assert np.all(np.diff(ll) >= -1e-12)
    if init == "random":
        return  # random starts may land in a local optimum; monotonicity is what is guaranteed
    order = [int(np.argmin(np.sum((np.asarray(fit.means) - mu) ** 2, 1))) for mu in m]
    assert sorted(order) == [0, 1, 2]
    np.testing.assert_allclose(np.asarray(fit.means)[order], m, atol=0.1)
    np.testing.assert_allclose(np.asarray(fit.weights)[order], w, atol=0.03)
    np.testing.assert_allclose(np.asarray(fit.covariances)[order], c, atol=0.1)


def test_mask_equals_dropping_samples(x64):
    x, *_ = _mixture(600)
    pad = np.concatenate([x, np.full((50, 3), np.nan)])
    mask = np.arange(650) < 600
    a, _ = G.fit_gmm(jax.random.PRNGKey(0), pad, 3, mask=mask, init="time", n_iter=50)
    b, _ = G.fit_gmm(jax.random.PRNGKey(0), x, 3, init="time", n_iter=50)
    np.testing.assert_allclose(a.means, b.means, rtol=1e-8)


def test_jit_vmap_and_gmr_grad():
    x, *_ = _mixture(400)
    # inputs and reference math in numpy: eager jnp operations would each compile a program
    xs = np.stack([x, x[::-1]]).astype(np.float32)
    fit = jax.jit(jax.vmap(lambda d: G.fit_gmm(jax.random.PRNGKey(0), d, 3, n_iter=30, init="time")[0]))
    g = fit(xs)
    assert g.means.shape == (2, 3, 3) and np.all(np.isfinite(g.means))
    one = jax.tree.map(lambda a: jnp.asarray(np.asarray(a)[0]), g)
    mean, cov = jax.jit(lambda q: G.gmr(one, q, [0], [1, 2]))(np.linspace(-2, 3, 7, dtype=np.float32)[:, None])
    assert mean.shape == (7, 2) and cov.shape == (7, 2, 2)
    grad = jax.grad(lambda q: jnp.sum(G.gmr(one, q, [0], [1, 2])[0]))(jnp.array([0.5]))
    eps = 1e-2
    fd = (np.sum(np.asarray(G.gmr(one, jnp.array([0.5 + eps]), [0], [1, 2])[0]))
          - np.sum(np.asarray(G.gmr(one, jnp.array([0.5 - eps]), [0], [1, 2])[0]))) / (2 * eps)
    np.testing.assert_allclose(np.asarray(grad)[0], fd, rtol=2e-2)


def test_bad_input():
    x, w, m, c = _mixture(50)
    with pytest.raises(ValueError, match="fewer than n_components"):
        G.fit_gmm(jax.random.PRNGKey(0), x[:2], 3)
    bad = x.copy()
    bad[3, 1] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        G.fit_gmm(jax.random.PRNGKey(0), bad, 3)
    with pytest.raises(ValueError, match="init"):
        G.fit_gmm(jax.random.PRNGKey(0), x, 3, init="spectral")
    c_bad = c.copy()
    c_bad[1] = -np.eye(3)
    with pytest.raises(ValueError, match="not positive definite"):
        G.gmr(G.GMM(jnp.asarray(w), jnp.asarray(m), jnp.asarray(c_bad)), np.zeros((2, 1)), [0], [1])
    with pytest.raises(ValueError, match="overlap"):
        G.gmr(G.GMM(jnp.asarray(w), jnp.asarray(m), jnp.asarray(c)), np.zeros((2, 1)), [0], [0, 1])
