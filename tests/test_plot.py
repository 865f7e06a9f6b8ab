import jax.numpy as jnp
import numpy as np
import pytest

from jaxskill import dmp, gmm, hsmm, plot


def test_plots_write_pngs(tmp_path):
    t = np.linspace(0, 1, 200)
    y = np.stack([np.sin(np.pi * t) ** 2, t], axis=1)
    m = dmp.fit(y, 0.005, n_basis=20)
    x, _, _ = dmp.rollout(m, 200, 0.005)
    g2, _, _ = dmp.rollout(dmp.scale_channels(m, 2.0, [1]), 200, 0.005)
    plot.dmp_reproduction(y, x, 0.005, labels=["x (m)", "K (N/m)"], generalized={"stiffness x2": g2},
                          path=tmp_path / "dmp.png")
    # models given, not fitted: the figures are under test here (the fits have tests of their own)
    centres = np.array([[0.0, 0.0], [4.0, 1.0], [1.0, 5.0]])
    data = np.random.default_rng(0).normal(size=(300, 2)) + np.repeat(centres, 100, 0)
    # built in NumPy and moved in their dtype: no conversion programs to compile
    dev = lambda a: jnp.asarray(np.asarray(a, np.float32), jnp.float32)  # noqa: E731
    fit = gmm.GMM(dev(np.full(3, 1 / 3)), dev(centres), dev(np.tile(np.eye(2), (3, 1, 1))))
    plot.gmm_ellipses(fit, data, labels=["a", "b"], path=tmp_path / "gmm.png")
    model = hsmm.HSMM(dev([1.0, 0.0, 0.0]), dev([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]]),
                      dev(np.full(3, 66.0)), dev(np.full(3, 10.0)), dev([[0.1, 0.2], [0.8, 0.5], [0.3, 0.8]]),
                      dev(np.tile(0.05 * np.eye(2), (3, 1, 1))), 120)
    mean, _, h = hsmm.hsmm_gmr(model, y[:, :1], [0], [1])
    plot.hsmm_states(t, y[:, :1], {"K": mean[:, 0]}, h, demos={"K": y[None, :, 1]}, path=tmp_path / "hsmm.png")
    for name in ("dmp", "gmm", "hsmm"):
        assert (tmp_path / f"{name}.png").stat().st_size > 5_000


def test_adaptive_skills_figures_write_pngs(tmp_path):
    rng = np.random.default_rng(0)
    x = rng.normal(size=(2, 50, 3)).cumsum(1)
    labels = np.repeat([[0, 1, 0, 2, 2]], 2, 0).repeat(10, 1)
    labels[1, 45:] = -1  # padding of a shorter demonstration
    plot.segmentation(x, [50, 45], labels, 0.01, true_labels=labels, names=["a", "b", "k"], path=tmp_path / "s.png")
    plot.alignment(x, [50, 45], x[:, :40], x[:, :40].mean(0), 0.01, channels=(0, -1), path=tmp_path / "a.png")
    plot.stiffness_generalization({"demo": x[0, :, 2], "general": x[0, :, 2] + 1}, [0, 20, 50], 0.01,
                                  path=tmp_path / "k.png")
    for name in ("s", "a", "k"):
        assert (tmp_path / f"{name}.png").stat().st_size > 5_000


def _rotation(rng):
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    return q * np.sign(np.diag(r))


def test_stiffness_axes_are_the_eigen_decomposition():
    rng = np.random.default_rng(0)
    rot = _rotation(rng)
    k = rot @ np.diag([150.0, 400.0, 900.0]) @ rot.T
    lengths, directions = plot.stiffness_axes(k)
    assert lengths.dtype == np.float64
    np.testing.assert_allclose(lengths, [150.0, 400.0, 900.0], rtol=1e-12)
    for i in range(3):  # K d_i = lambda_i d_i, and the directions are the rotation's columns up to sign
        np.testing.assert_allclose(k @ directions[:, i], lengths[i] * directions[:, i], rtol=1e-12, atol=1e-9)
        assert abs(abs(directions[:, i] @ rot[:, i]) - 1.0) < 1e-12
    batch = plot.stiffness_axes(np.stack([k, 2 * k]))[0]
    np.testing.assert_allclose(batch[1], 2 * batch[0], rtol=1e-12)


def test_ellipsoid_geometry():
    rng = np.random.default_rng(1)
    k = np.array([[500.0, 120.0, 30.0], [120.0, 300.0, -40.0], [30.0, -40.0, 200.0]])
    scale, center = 1e-4, np.array([0.3, -0.1, 0.2])
    vals, vecs = np.linalg.eigh(k)
    pts = plot.ellipsoid_surface(k, center, scale, n=60).reshape(3, -1).T - center
    # every surface point lies on the ellipsoid x^T (s K)^-2 x = 1 ...
    inv = np.linalg.inv((scale * k) @ (scale * k))
    np.testing.assert_allclose(np.einsum("ni,ij,nj->n", pts, inv, pts), 1.0, rtol=1e-10)
    # ... and the farthest points are +-s lambda_max along its eigenvector
    far = pts[np.argmax(np.linalg.norm(pts, axis=1))]
    np.testing.assert_allclose(np.linalg.norm(far), scale * vals[-1], rtol=2e-3)
    assert abs(abs(far @ vecs[:, -1]) / np.linalg.norm(far) - 1) < 1e-3
    # a rotated K gives the rotated ellipsoid: R x lies on the ellipsoid of R K R^T
    rot = _rotation(rng)
    inv_rot = np.linalg.inv((scale * rot @ k @ rot.T) @ (scale * rot @ k @ rot.T))
    rp = pts @ rot.T
    np.testing.assert_allclose(np.einsum("ni,ij,nj->n", rp, inv_rot, rp), 1.0, rtol=1e-10)
    pts_rot = plot.ellipsoid_surface(rot @ k @ rot.T, (0, 0, 0), scale, n=60).reshape(3, -1).T
    np.testing.assert_allclose(np.einsum("ni,ij,nj->n", pts_rot @ rot, inv, pts_rot @ rot), 1.0, rtol=1e-10)
    # the 2-D outline is the ellipsoid's shadow: same extent in every in-plane direction as the 3-D points
    dense = plot.ellipsoid_surface(k, center, scale, n=200).reshape(3, -1).T
    for dims in ((0, 1), (0, 2), (1, 2)):
        outline = plot.ellipse_outline(k, dims, center, scale, n=720)
        for ang in np.linspace(0, np.pi, 7):
            u = np.array([np.cos(ang), np.sin(ang)])
            assert np.max(outline @ u) == pytest.approx(np.max(dense[:, dims] @ u), rel=2e-3)


@pytest.mark.parametrize("k, match", [
    (np.array([[300.0, 50.0, 0.0], [0.0, 300.0, 0.0], [0.0, 0.0, 300.0]]), "must be symmetric"),
    (np.diag([300.0, -5.0, 200.0]), "positive definite"),
    (np.diag([300.0, 0.0, 200.0]), "positive definite"),
    (np.eye(2), r"shape \(\.\.\., 3, 3\)"),
    (np.diag([np.nan, 1.0, 1.0]), "finite"),
])
def test_stiffness_axes_rejects_bad_k(k, match):
    with pytest.raises(ValueError, match=match):
        plot.stiffness_axes(k)


def test_symmetrize_uses_the_symmetric_part():
    k = np.array([[300.0, 50.0, 0.0], [0.0, 300.0, 0.0], [0.0, 0.0, 200.0]])
    lengths, _ = plot.stiffness_axes(k, symmetrize=True)
    np.testing.assert_allclose(lengths, np.linalg.eigvalsh(0.5 * (k + k.T)), rtol=1e-12)


def test_stiffness_ellipsoid_figures(tmp_path):
    t = np.linspace(0, 1, 50)
    traj = np.stack([0.3 * t, 0.1 * np.sin(3 * t), 0.2 * t**2], axis=1)
    ks = np.stack([np.diag([300 + 500 * s, 400.0, 200 + 800 * s]) for s in t[::10]])
    plot.stiffness_ellipsoids({"along the path": (ks, traj[::10])}, trajectory=traj, path=tmp_path / "traj.png")
    rot = _rotation(np.random.default_rng(2))
    poses = {"low": (np.stack([rot @ np.diag([100.0, 200, 300]) @ rot.T] * 2), [[0, 0, 0], [0.3, 0, 0]]),
             "high": (np.stack([rot @ np.diag([300.0, 600, 900]) @ rot.T] * 2), [[0, 0, 0], [0.3, 0, 0]])}
    fig = plot.stiffness_ellipsoids(poses, projections=("xy",), path=tmp_path / "poses.png")
    assert len(fig.axes) == 2
    for name in ("traj", "poses"):
        assert (tmp_path / f"{name}.png").stat().st_size > 5_000
    with pytest.raises(ValueError, match="projections"):
        plot.stiffness_ellipsoids(poses, projections=("xw",))
    with pytest.raises(ValueError, match="positive definite"):
        plot.stiffness_ellipsoids({"bad": (np.diag([1.0, -1.0, 1.0]), [0, 0, 0])})
