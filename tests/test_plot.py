import jax
import jax.numpy as jnp
import numpy as np

from jaxskill import dmp, gmm, hsmm, plot


def test_plots_write_pngs(tmp_path):
    t = np.linspace(0, 1, 200)
    y = np.stack([np.sin(np.pi * t) ** 2, t], axis=1)
    m = dmp.fit(y, 0.005, n_basis=20)
    x, _, _ = dmp.rollout(m, 200, 0.005)
    g2, _, _ = dmp.rollout(dmp.scale_channels(m, 2.0, [1]), 200, 0.005)
    plot.dmp_reproduction(y, x, 0.005, labels=["x (m)", "K (N/m)"], generalized={"stiffness x2": g2},
                          path=tmp_path / "dmp.png")
    data = np.random.default_rng(0).normal(size=(300, 2)) + np.repeat([[0, 0], [4, 1], [1, 5]], 100, 0)
    fit, _ = gmm.fit_gmm(jax.random.PRNGKey(0), data, 3)
    plot.gmm_ellipses(fit, data, labels=["a", "b"], path=tmp_path / "gmm.png")
    model, _ = hsmm.fit_hsmm(jax.random.PRNGKey(0), jnp.asarray(y)[None], 3, n_iter=5)
    mean, _, h = hsmm.hsmm_gmr(model, y[:, :1], [0], [1])
    plot.hsmm_states(t, y[:, :1], {"K": mean[:, 0]}, h, demos={"K": y[None, :, 1]}, path=tmp_path / "hsmm.png")
    for name in ("dmp", "gmm", "hsmm"):
        assert (tmp_path / f"{name}.png").stat().st_size > 5_000


def test_seed_002_figures_write_pngs(tmp_path):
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
