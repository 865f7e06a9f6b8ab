import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxskill import align

with warnings.catch_warnings():
    warnings.simplefilter("ignore")  # tslearn warns at import when h5py is missing
    ts_metrics = pytest.importorskip("tslearn.metrics")
    ts_bary = pytest.importorskip("tslearn.barycenters")


@pytest.fixture(autouse=True)
def _strict(x64):
    with jax.numpy_dtype_promotion("strict"), jax.numpy_rank_promotion("raise"):
        yield


PAIRS = [(1, 1, 1), (1, 7, 2), (9, 1, 3), (12, 17, 1), (23, 15, 3), (40, 41, 7)]


def _pair(n, m, d, seed):
    rng = np.random.default_rng(seed)
    return rng.normal(size=(n, d)), rng.normal(size=(m, d)).cumsum(axis=0) * 0.3


@pytest.mark.parametrize("n,m,d", PAIRS)
def test_dtw_distance_and_path_match_tslearn(n, m, d):
    for seed in range(3):
        x, y = _pair(n, m, d, seed)
        ref_path, ref_dist = ts_metrics.dtw_path(x, y)
        assert abs(float(align.dtw(x, y)) - ts_metrics.dtw(x, y)) <= 1e-6
        res = align.dtw_path(x, y)
        assert abs(float(res.distance) - ref_dist) <= 1e-6
        assert align.path_to_list(res) == ref_path
        assert int(res.length) == len(ref_path)
        assert np.all(np.asarray(res.path)[len(ref_path):] == -1)


def test_dtw_path_breaks_ties_as_tslearn():
    # small integers: many equal accumulated costs, so the path depends on the tie-breaking order
    # (one padded batch with random lengths, so one compilation)
    rng = np.random.default_rng(3)
    b, n = 40, 12
    xs, ys = rng.integers(0, 3, (b, n, 2)).astype(float), rng.integers(0, 3, (b, n, 2)).astype(float)
    xl, yl = rng.integers(1, n + 1, b), rng.integers(1, n + 1, b)
    res = jax.jit(jax.vmap(lambda x, y, nx, ny: align.dtw_path(x, y, x_len=nx, y_len=ny)))(xs, ys, xl, yl)
    for k in range(b):
        ref = ts_metrics.dtw_path(xs[k, : xl[k]], ys[k, : yl[k]])[0]
        assert align.path_to_list(res.path[k], res.length[k]) == ref


def test_dtw_univariate_and_euclidean_metric():
    x, y = np.array([1.0, 2.0, 3.0]), np.array([1.0, 2.0, 2.0, 3.0, 4.0])
    assert float(align.dtw(x, y)) == pytest.approx(ts_metrics.dtw(x, y))  # 1.0
    a, b = _pair(10, 14, 3, 0)
    cost = np.sqrt(((a[:, None] - b[None]) ** 2).sum(-1))
    acc = np.full((11, 15), np.inf)
    acc[0, 0] = 0
    for i in range(10):
        for j in range(14):
            acc[i + 1, j + 1] = cost[i, j] + min(acc[i, j], acc[i, j + 1], acc[i + 1, j])
    assert float(align.dtw(a, b, metric="euclidean")) == pytest.approx(acc[-1, -1], rel=1e-12)


@pytest.mark.parametrize("gamma", [0.01, 0.1, 1.0, 10.0])
def test_soft_dtw_matches_tslearn(gamma):
    for n, m, d in [(1, 4, 2), (8, 11, 2), (20, 15, 3)]:
        x, y = _pair(n, m, d, 1)
        ref = ts_metrics.soft_dtw(x, y, gamma=gamma)
        assert abs(float(align.soft_dtw(x, y, gamma)) - ref) <= 1e-5 * max(1.0, abs(ref))


def test_soft_dtw_gradient_matches_finite_differences():
    x, y = _pair(7, 9, 2, 2)
    gamma = 0.5
    f = jax.jit(lambda a, b: align.soft_dtw(a, b, gamma))
    gx, gy = jax.grad(f, argnums=(0, 1))(x, y)
    eps = 1e-6
    for arr, grad, which in ((x, gx, 0), (y, gy, 1)):
        fd = np.zeros_like(arr)
        for idx in np.ndindex(arr.shape):
            e = np.zeros_like(arr)
            e[idx] = eps
            args_p = (arr + e, y) if which == 0 else (x, arr + e)
            args_m = (arr - e, y) if which == 0 else (x, arr - e)
            fd[idx] = (float(f(*args_p)) - float(f(*args_m))) / (2 * eps)
        np.testing.assert_allclose(np.asarray(grad), fd, rtol=1e-6, atol=1e-7)
    # the divergence is zero at x = y and positive elsewhere
    assert abs(float(align.soft_dtw_divergence(x, x, gamma))) < 1e-10
    assert float(align.soft_dtw_divergence(x, y, gamma)) > 0


def test_jit_vmap_over_padded_batch_equals_unbatched():
    rng = np.random.default_rng(4)
    b, n, m, d = 4, 18, 23, 3
    xs, ys = rng.normal(size=(b, n, d)), rng.normal(size=(b, m, d))
    xl, yl = rng.integers(1, n + 1, b).astype(np.int32), rng.integers(1, m + 1, b).astype(np.int32)
    xs[np.arange(n)[None, :] >= xl[:, None]] = np.nan  # NaN padding is ignored
    batched = jax.jit(jax.vmap(lambda a, c, na, nc: (align.dtw(a, c, x_len=na, y_len=nc),
                                                       align.dtw_path(a, c, x_len=na, y_len=nc),
                                                       align.soft_dtw(a, c, 0.3, x_len=na, y_len=nc))))
    dist, paths, soft = batched(xs, ys, xl, yl)
    for k in range(b):
        x, y = xs[k, : xl[k]], ys[k, : yl[k]]
        assert float(dist[k]) == pytest.approx(ts_metrics.dtw(x, y), rel=1e-9, abs=1e-12)
        assert align.path_to_list(paths.path[k], paths.length[k]) == ts_metrics.dtw_path(x, y)[0]
        assert float(soft[k]) == pytest.approx(ts_metrics.soft_dtw(x, y, gamma=0.3), rel=1e-9, abs=1e-9)
        if k < 2:  # and the unbatched, unpadded call
            assert float(dist[k]) == pytest.approx(float(align.dtw(x, y)), rel=1e-12, abs=1e-12)
            assert align.path_to_list(paths.path[k], paths.length[k]) == align.path_to_list(align.dtw_path(x, y))
            assert float(soft[k]) == pytest.approx(float(align.soft_dtw(x, y, 0.3)), rel=1e-10, abs=1e-10)
    # one call on the whole batch (batch-minor kernel) gives the same, with broadcasting of x and lengths
    direct = align.dtw_path(xs, ys, x_len=xl, y_len=yl)
    np.testing.assert_allclose(np.asarray(direct.distance), np.asarray(dist), rtol=1e-12)
    np.testing.assert_array_equal(np.asarray(direct.path), np.asarray(paths.path))
    np.testing.assert_allclose(np.asarray(align.soft_dtw(xs, ys, 0.3, x_len=xl, y_len=yl)), np.asarray(soft),
                               rtol=1e-12)
    grid = align.dtw(xs[:, None, :, :], ys[None, :, :, :], x_len=xl[:, None], y_len=yl[None, :])
    assert grid.shape == (b, b)
    assert float(grid[1, 2]) == pytest.approx(ts_metrics.dtw(xs[1, : xl[1]], ys[2, : yl[2]]), rel=1e-9)
    # the gradient through padded entries is exactly zero and finite elsewhere
    g = jax.grad(lambda a: align.soft_dtw(a, ys[0], 0.3, x_len=xl[0], y_len=yl[0]))(xs[0])
    assert np.all(np.isfinite(np.asarray(g)))
    assert np.all(np.asarray(g)[xl[0]:] == 0)
    # dtype is kept
    x32 = jnp.asarray(xs[0, : xl[0]], jnp.float32)
    assert align.dtw(x32, x32).dtype == jnp.float32
    assert align.soft_dtw(x32, x32, 1.0).dtype == jnp.float32


def _template(u):
    """A smooth three-channel template on normalized time ``u`` in [0, 1]."""
    c1 = np.exp(-0.5 * ((u - 0.3) / 0.06) ** 2) - 0.7 * np.exp(-0.5 * ((u - 0.7) / 0.08) ** 2)
    c2 = np.sin(2 * np.pi * u) + 0.5 * np.sin(5 * np.pi * u)
    c3 = np.tanh(8 * (u - 0.5)) + 0.8 * np.exp(-0.5 * ((u - 0.85) / 0.05) ** 2)
    return np.stack([c1, c2, c3], axis=-1)


def _warped_copies(m, low, high, amplitude, noise, seed):
    """Noisy copies of the template, copy i having ``n_i`` samples and showing at sample ``a`` the template
    at ``tau_i(a / (n_i - 1))``, a random monotone map of [0, 1] onto itself (slope >= 1 - amplitude)."""
    rng = np.random.default_rng(seed)
    seqs, taus = [], []
    k = np.arange(1, 4)[:, None]
    for _ in range(m):
        n = int(rng.integers(low, high + 1))
        v = np.linspace(0.0, 1.0, n)
        c = rng.uniform(-1, 1, (3, 1))
        c *= amplitude / np.sum(np.abs(c))
        tau = v + np.sum(c * np.sin(k * np.pi * v) / (k * np.pi), axis=0)
        seqs.append(_template(tau) + noise * rng.normal(size=(n, 3)))
        taus.append(tau)
    return seqs, taus


def test_dba_matches_tslearn_and_decreases_the_cost():
    rng = np.random.default_rng(5)
    seqs = [rng.normal(size=(int(n), 2)).cumsum(axis=0) for n in rng.integers(15, 30, 5)]
    res = align.dba(seqs, init=seqs[1], n_iter=6)
    ref = ts_bary.dtw_barycenter_averaging(seqs, init_barycenter=seqs[1], max_iter=6, tol=-1.0)
    np.testing.assert_allclose(np.asarray(res.barycenter), ref, rtol=1e-10, atol=1e-10)
    cost = np.asarray(res.cost)
    assert np.all(np.diff(cost) <= 1e-9 * cost[0])
    init_cost = sum(ts_metrics.dtw(seqs[1], s) ** 2 for s in seqs)
    assert cost[0] == pytest.approx(init_cost, rel=1e-10)
    assert cost[-1] < 0.9 * init_cost
    # a padded array with lengths gives the same barycenter
    n_max = max(len(s) for s in seqs)
    padded = np.stack([np.pad(s, ((0, n_max - len(s)), (0, 0)), constant_values=np.nan) for s in seqs])
    again = align.dba(padded, np.array([len(s) for s in seqs]), init=1, n_iter=6)
    np.testing.assert_allclose(np.asarray(again.barycenter), np.asarray(res.barycenter), rtol=1e-12)


def test_dba_recovers_a_template_from_warped_noisy_copies():
    seqs, _ = _warped_copies(8, 50, 80, 0.5, 0.1, seed=0)
    template = _template(np.linspace(0, 1, 60))
    res = align.dba(seqs, n_iter=10)  # medoid start
    to_template = float(align.dtw(res.barycenter, template))
    n_max = max(len(s) for s in seqs)
    padded = np.stack([np.pad(s, ((0, n_max - len(s)), (0, 0))) for s in seqs])
    lens = np.array([len(s) for s in seqs])
    best_copy = float(jnp.min(align.dtw(padded, template, x_len=lens)))
    assert to_template < 0.75 * best_copy


def _warp_error(warps, taus):
    """Mean template-time error (fraction of its length) of the correspondences the warps induce.

    For every ordered pair (i, j) and every sample ``a`` of sequence j: its common time is
    ``W_j^{-1}(a)``, the matched (fractional) sample of i is ``W_i(W_j^{-1}(a))``, and the error is the
    difference of the true template times of the two. Any common reparameterization of the warps
    cancels, and each sequence's samples are weighted uniformly whatever the common axis does.
    """
    warps = np.asarray(warps)
    grid = np.arange(warps.shape[1], dtype=float)
    errors = []
    for j, tau_j in enumerate(taus):
        common = np.interp(np.arange(len(tau_j), dtype=float), warps[j], grid)
        for i, tau_i in enumerate(taus):
            if i != j:
                matched = np.interp(common, grid, warps[i])
                errors.append(np.mean(np.abs(np.interp(matched, np.arange(len(tau_i)), tau_i) - tau_j)))
    return float(np.mean(errors))


@pytest.mark.parametrize("projection,dim", [("pca", None), ("pca", 2), ("mcca", 2)])
def test_gtw_recovers_known_warps(projection, dim):
    seqs, taus = _warped_copies(6, 150, 300, 0.8, 0.02, seed=2)
    linear = np.stack([np.linspace(0, len(s) - 1, 200) for s in seqs])
    assert _warp_error(linear, taus) > 0.05  # the warps are far from uniform
    res = align.gtw(seqs, length=200, projection=projection, dim=dim)
    assert _warp_error(res.warps, taus) < 0.02
    assert float(res.cost) <= float(res.history[0])


def test_gtw_output_length_warp_properties_and_padded_input():
    seqs, taus = _warped_copies(4, 60, 90, 0.6, 0.01, seed=1)
    lens = np.array([len(s) for s in seqs])
    res = align.gtw(seqs, length=70, n_iter=6)
    w = np.asarray(res.warps)
    assert w.shape == (4, 70) and res.aligned.shape == (4, 70, 3) and res.mean.shape == (70, 3)
    assert res.projections.shape == (4, 3, 3) and res.history.shape == (6,)
    np.testing.assert_allclose(w[:, 0], 0.0, atol=1e-12)
    np.testing.assert_allclose(w[:, -1], lens - 1, rtol=1e-12)
    assert np.all(np.diff(w, axis=1) > 0)
    aligned = np.asarray(res.aligned)  # indexed in numpy (indexing the jax array compiled a program per index)
    np.testing.assert_allclose(np.asarray(res.mean), aligned.mean(axis=0), rtol=1e-12)
    for i, s in enumerate(seqs):
        np.testing.assert_allclose(np.asarray(align.apply_warp(s, w[i])), aligned[i], rtol=1e-12)
        np.testing.assert_allclose(aligned[i, -1], s[-1], rtol=1e-12)
    assert _warp_error(w, taus) < 0.02
    # the same sequences as a NaN-padded array, and vmapped over two sets (traced lengths), agree
    n_max = lens.max()
    padded = np.stack([np.pad(s, ((0, n_max - len(s)), (0, 0)), constant_values=np.nan) for s in seqs])
    again = align.gtw(padded, lens, length=70, n_iter=6)
    np.testing.assert_allclose(np.asarray(again.warps), w, rtol=1e-9, atol=1e-9)
    many = jax.vmap(lambda p, n: align.gtw(p, n, length=70, n_iter=6).warps)(
        np.stack([padded, padded[::-1]]), np.stack([lens, lens[::-1]]))
    # batched float64 reductions sum in another order, and six GTW iterations carry that on (3e-9 on AMD EPYC)
    np.testing.assert_allclose(np.asarray(many[0]), w, rtol=1e-7, atol=1e-7)
    np.testing.assert_allclose(np.asarray(many[1]), w[::-1], rtol=1e-6, atol=1e-6)


def test_bad_input_names_the_argument():
    x, y = np.zeros((5, 2)), np.zeros((6, 3))
    with pytest.raises(ValueError, match="same number of channels"):
        align.dtw(x, y)
    with pytest.raises(ValueError, match="x must have at least 1 dimension"):
        align.dtw(np.float64(1.0), x)
    with pytest.raises(ValueError, match="batch shapes of x"):
        align.dtw(np.zeros((2, 5, 2)), np.zeros((3, 5, 2)))
    with pytest.raises(ValueError, match="path must have shape"):
        align.path_to_list(np.zeros((2, 5, 2)))
    with pytest.raises(ValueError, match="y must have at least one sample"):
        align.soft_dtw(x, np.zeros((0, 2)))
    with pytest.raises(ValueError, match="y contains 2 non-finite"):
        align.dtw_path(x, np.where(np.arange(6)[:, None] == 2, np.nan, np.zeros((6, 2))))
    with pytest.raises(ValueError, match="x_len must lie in"):
        align.dtw(x, x, x_len=9)
    with pytest.raises(TypeError, match="y_len must be an integer"):
        align.dtw(x, x, y_len=2.0)
    with pytest.raises(ValueError, match="gamma"):
        align.soft_dtw(x, x, 0.0)
    with pytest.raises(ValueError, match="metric"):
        align.dtw(x, x, metric="cosine")
    seqs, _ = _warped_copies(3, 20, 30, 0.3, 0.0, seed=0)
    with pytest.raises(ValueError, match=r"sequences\[1\] has 2 channel"):
        align.gtw([seqs[0], seqs[1][:, :2], seqs[2]])
    with pytest.raises(ValueError, match=r"sequences\[2\] contains 3 non-finite"):
        align.gtw([seqs[0], seqs[1], np.where(np.arange(len(seqs[2]))[:, None] == 3, np.nan, seqs[2])])
    with pytest.raises(ValueError, match=r"sequences\[1\] has 3 samples"):
        align.gtw([seqs[0], seqs[1][:3]])
    with pytest.raises(ValueError, match=r"sequences\[0\] must be one sequence"):
        align.gtw([seqs[0][None], seqs[1]])
    with pytest.raises(ValueError, match="sequences must be a list"):
        align.gtw(np.zeros((2, 3, 4, 5)))
    with pytest.raises(ValueError, match="at least 2 sequences"):
        align.gtw([seqs[0]])
    with pytest.raises(ValueError, match="dim must be at most"):
        align.gtw(seqs, dim=4)
    with pytest.raises(ValueError, match="projection"):
        align.gtw(seqs, projection="cca")
    with pytest.raises(ValueError, match="lengths must have shape"):
        align.gtw(np.zeros((3, 30, 2)), np.array([30, 30]))
    with pytest.raises(ValueError, match=r"init has 2 channel"):
        align.dba(seqs, init=np.zeros((10, 2)))
    with pytest.raises(ValueError, match="n_iter"):
        align.dba(seqs, n_iter=0)
