"""Figures for demonstrations and learned skills (matplotlib; every function returns the figure and,
with ``path``, writes a PNG atomically).

* :func:`dmp_reproduction`: demonstrated vs reproduced channels of a DMP (Zhang et al. 2025 Fig. 10 a-b).
* :func:`gmm_ellipses`: data and the mixture's 1- and 2-sigma ellipses in two chosen dimensions.
* :func:`hsmm_states`: reference input, reproduced outputs against the demonstrations, and the state
  weights ``h_t`` over time (the multimodal HSMM paper Fig. 5-8).
* :func:`loss_curves`: training and validation losses per epoch of several runs (Srivastava 2025 training).
* :func:`parity`: predicted against reference M, D, K (Srivastava 2025 Fig. 11-14).
* :func:`segmentation`: every demonstration's channels over time with its segment labels as coloured
  bands, true and found (the adaptive-skills paper Fig. 5).
* :func:`alignment`: channels before and after time warping, with the mean (the adaptive-skills paper Fig. 6).
* :func:`stiffness_generalization`: demonstrated, reproduced and generalized stiffness profiles with the
  segment boundaries (the adaptive-skills paper Fig. 7(a)).
* :func:`stiffness_ellipsoids`: endpoint stiffness ellipsoids (3x3 K, eigen-decomposition of its symmetric
  part: :func:`stiffness_axes`, :func:`ellipsoid_surface`, :func:`ellipse_outline`) in 3-D and projected
  onto coordinate planes, along a trajectory or across poses (Srivastava 2025 Fig. 2).
"""

from __future__ import annotations

import numpy as np

__all__ = ["dmp_reproduction", "gmm_ellipses", "hsmm_states", "loss_curves", "parity", "segmentation", "alignment",
           "stiffness_generalization", "emg_stiffness", "stiffness_axes", "ellipsoid_surface", "ellipse_outline",
           "stiffness_ellipsoids", "save", "pyplot"]


def pyplot():
    """``matplotlib.pyplot`` on the non-interactive Agg backend (no display needed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save(fig, path) -> None:
    """Write ``fig`` as PNG to ``path`` through a temporary file."""
    from .io import atomic_write

    atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=120, format="png", bbox_inches="tight"))


def dmp_reproduction(demo, reproduced, dt: float, *, labels=None, generalized=None, path=None):
    """Demonstration ``(T, D)`` vs reproduction ``(T', D)`` (and optional generalizations, each
    ``(T'', D)`` with a label in the dict ``generalized``), one panel per channel."""
    plt = pyplot()
    demo, reproduced = np.asarray(demo), np.asarray(reproduced)
    d = demo.shape[1]
    labels = labels or [f"channel {i}" for i in range(d)]
    fig, axes = plt.subplots(d, 1, figsize=(7, 2.2 * d), sharex=True, squeeze=False)
    for i, ax in enumerate(axes[:, 0]):
        ax.plot(np.arange(len(demo)) * dt, demo[:, i], "k", lw=2, alpha=0.5, label="demonstration")
        ax.plot(np.arange(len(reproduced)) * dt, reproduced[:, i], "C0", label="DMP reproduction")
        for j, (name, traj) in enumerate((generalized or {}).items()):
            traj = np.asarray(traj)
            ax.plot(np.arange(len(traj)) * dt, traj[:, i], f"C{j + 1}--", label=name)
        ax.set_ylabel(labels[i])
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=8)
    axes[-1, 0].set_xlabel("time (s)")
    if path:
        save(fig, path)
    return fig


def _ellipse(mean, cov, n_sigma):
    vals, vecs = np.linalg.eigh(cov)
    t = np.linspace(0, 2 * np.pi, 100)
    circle = np.stack([np.cos(t), np.sin(t)])
    return (vecs @ (n_sigma * np.sqrt(np.maximum(vals, 0))[:, None] * circle)).T + mean


def gmm_ellipses(gmm, x, dims=(0, 1), *, labels=None, ax=None, path=None):
    """Scatter of ``x`` ``(N, D)`` in ``dims`` with each component's 1- and 2-sigma ellipse."""
    plt = pyplot()
    dims = list(dims)
    x = np.asarray(x)
    fig = None
    if ax is None:
        fig, ax = plt.subplots(figsize=(5, 4))
    ax.scatter(x[:, dims[0]], x[:, dims[1]], s=3, c="gray", alpha=0.4)
    means, covs = np.asarray(gmm.means), np.asarray(gmm.covariances)
    for k in range(means.shape[0]):
        m, c = means[k, dims], covs[k][np.ix_(dims, dims)]
        for n_sigma, alpha in ((1, 0.9), (2, 0.4)):
            e = _ellipse(m, c, n_sigma)
            ax.plot(e[:, 0], e[:, 1], color=f"C{k % 10}", alpha=alpha)
        ax.plot(*m, "o", color=f"C{k % 10}")
    if labels:
        ax.set_xlabel(labels[0])
        ax.set_ylabel(labels[1])
    ax.grid(alpha=0.3)
    fig = fig or ax.figure
    if path:
        save(fig, path)
    return fig


def hsmm_states(t, reference, outputs: dict, h, *, demos: dict | None = None, path=None):
    """Reference input ``(T, d)``, reproduced outputs (name -> ``(T,)``) over the demonstrations
    (name -> ``(M, T)``, optional), and the HSMM state weights ``h`` ``(T, K)`` as stacked areas."""
    plt = pyplot()
    t = np.asarray(t)
    n_out = len(outputs)
    fig, axes = plt.subplots(n_out + 2, 1, figsize=(8, 2.0 * (n_out + 2)), sharex=True)
    axes[0].plot(t, np.asarray(reference))
    axes[0].set_ylabel("reference")
    for ax, (name, y) in zip(axes[1:-1], outputs.items()):
        if demos and name in demos:
            d = np.asarray(demos[name])
            ax.plot(t, d[:, : len(t)].T, color="gray", alpha=0.3, lw=0.8)
        ax.plot(t, np.asarray(y), "C3", lw=2, label="HSMM-GMR")
        ax.set_ylabel(name)
        ax.grid(alpha=0.3)
    h = np.asarray(h)
    axes[-1].stackplot(t, h.T, colors=[f"C{k % 10}" for k in range(h.shape[1])], alpha=0.8)
    axes[-1].set_ylabel("state weight h")
    axes[-1].set_xlabel("time (s)")
    axes[-1].set_ylim(0, 1)
    if path:
        save(fig, path)
    return fig


def admittance_tracking(t, reference, runs: dict, *, demo=None, axes_idx=(0, 2), axis_names=("X", "Z"),
                        path=None):
    """Zhang et al. 2025 Fig. 10-11 analog: for each run (name -> dict with ``pos``, ``stiffness``, ``error``,
    ``force`` arrays over ``t``) the tool trajectory against the ``reference`` ``(T, 3)`` per axis, the
    admittance stiffness, the tracking error and the interaction force. ``demo`` optionally adds the
    demonstration ``(t_demo, position (T', 3), stiffness (T', 3))``."""
    plt = pyplot()
    t = np.asarray(t)
    n_ax = len(axes_idx)
    fig, axes = plt.subplots(3, n_ax, figsize=(5.5 * n_ax, 8), sharex=True, squeeze=False)
    for j, (i, name) in enumerate(zip(axes_idx, axis_names)):
        ax = axes[0, j]
        if demo is not None:
            ax.plot(demo[0], np.asarray(demo[1])[:, i], color="0.6", lw=1, label="demonstration (camera)")
        ax.plot(t, np.asarray(reference)[:, i], "k--", lw=1.5, label="DMP reference")
        ax2 = axes[1, j]
        if demo is not None:
            ax2.plot(demo[0], np.asarray(demo[2])[:, i], color="0.6", lw=1, label="demonstration (sEMG)")
        for c, (label, run) in enumerate(runs.items()):
            ax.plot(t, np.asarray(run["pos"])[:, i], color=f"C{c}", label=label)
            ax2.plot(t, np.asarray(run["stiffness"])[:, i], color=f"C{c}", label=label)
        ax.set_ylabel(f"{name} position (m)")
        ax2.set_ylabel(f"{name} stiffness (N/m)")
        for a in (ax, ax2):
            a.grid(alpha=0.3)
    for c, (label, run) in enumerate(runs.items()):
        axes[2, 0].plot(t, 1e3 * np.asarray(run["error"]), color=f"C{c}", label=label)
        if n_ax > 1:
            axes[2, 1].plot(t, np.linalg.norm(np.asarray(run["force"]), axis=-1), color=f"C{c}", label=label)
    axes[2, 0].set_ylabel("tracking error (mm)")
    if n_ax > 1:
        axes[2, 1].set_ylabel("band force (N)")
    for a in axes[2]:
        a.set_xlabel("time (s)")
        a.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=7)
    axes[1, 0].legend(fontsize=7)
    fig.tight_layout()
    if path:
        save(fig, path)
    return fig


def loss_curves(histories: dict, *, path=None):
    """One panel per run: train and validation total loss (eq. 6, log scale) per epoch, the physics part
    and lambda. ``histories``: name -> the ``history`` dict of :class:`jaxskill.pinn.training.TrainResult`."""
    plt = pyplot()
    n = len(histories)
    cols = min(n, 3)
    rows = int(np.ceil(n / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.0 * rows), squeeze=False)
    for ax, (name, h) in zip(axes.ravel(), histories.items()):
        ep = np.arange(1, len(h["train_total"]) + 1)
        ax.semilogy(ep, h["train_total"], label="train")
        ax.semilogy(ep, h["val_total"], label="validation")
        if max(h["lam"], default=0.0) > 0:
            ax.semilogy(ep, h["val_phys"], ":", label="validation physics (eq. 8)")
        ax.set_title(name, fontsize=9)
        ax.set_xlabel("epoch")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    for ax in axes.ravel()[n:]:
        ax.axis("off")
    fig.tight_layout()
    if path is not None:
        save(fig, path)
    return fig


def parity(pred, target, *, names=("M (kg)", "D (N·s/m)", "K (N/m)"), title: str = "", path=None):
    """Predicted ``(N, 3)`` against reference ``(N, 3)`` impedance, one panel per parameter, with R^2."""
    plt = pyplot()
    pred, target = np.asarray(pred), np.asarray(target)
    fig, axes = plt.subplots(1, 3, figsize=(11, 3.6))
    for i, ax in enumerate(axes):
        t, p = target[:, i], pred[:, i]
        r2 = 1.0 - np.sum((p - t) ** 2) / np.sum((t - t.mean()) ** 2)
        ax.scatter(t, p, s=4, alpha=0.4)
        lo, hi = float(min(t.min(), p.min())), float(max(t.max(), p.max()))
        ax.plot([lo, hi], [lo, hi], "k--", lw=1)
        ax.set_xlabel(f"reference {names[i]}")
        ax.set_ylabel(f"predicted {names[i]}")
        ax.set_title(f"R² = {r2:.3f}", fontsize=9)
        ax.grid(alpha=0.3)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    if path is not None:
        save(fig, path)
    return fig


def _label_bands(ax, labels, dt: float, alpha: float = 0.25):
    """Shade the runs of equal non-negative labels of ``(T,)`` along the time axis, colour = label."""
    labels = np.asarray(labels)
    edges = np.flatnonzero(np.diff(labels)) + 1
    for a, b in zip(np.r_[0, edges], np.r_[edges, len(labels)]):
        if labels[a] >= 0:
            ax.axvspan(a * dt, b * dt, color=f"C{int(labels[a]) % 10}", alpha=alpha, lw=0)


def segmentation(channels, lengths, labels, dt: float, *, true_labels=None, names=None, path=None):
    """One row per demonstration: its channels ``(N, T, D)`` (first ``lengths[i]`` samples, each channel
    scaled to [0, 1] for display) over the labels ``(N, T)`` found, as coloured bands; with
    ``true_labels`` a thin strip of the true ones under each row. Colours are the labels' indices."""
    plt = pyplot()
    x, lab = np.asarray(channels), np.asarray(labels)
    n, _, d = x.shape
    lo, hi = np.nanmin(x, axis=(0, 1)), np.nanmax(x, axis=(0, 1))
    fig, axes = plt.subplots(n, 1, figsize=(9, 1.5 * n), sharex=True, squeeze=False)
    for i, ax in enumerate(axes[:, 0]):
        m = int(lengths[i])
        t = np.arange(m) * dt
        _label_bands(ax, lab[i, :m], dt)
        if true_labels is not None:
            truth = np.asarray(true_labels)[i, :m]
            edges = np.flatnonzero(np.diff(truth)) + 1
            for a, b in zip(np.r_[0, edges], np.r_[edges, m]):
                ax.axvspan(a * dt, b * dt, ymin=0.0, ymax=0.08, color=f"C{int(truth[a]) % 10}", lw=0)
        for c in range(d):
            ax.plot(t, (x[i, :m, c] - lo[c]) / np.maximum(hi[c] - lo[c], 1e-12), lw=0.8,
                    color="k" if c == d - 1 else "0.45", label=(names[c] if names else None) if i == 0 else None)
        ax.set_ylabel(f"demo {i + 1}", fontsize=8)
        ax.set_yticks([])
    axes[-1, 0].set_xlabel("time (s)")
    axes[0, 0].set_title("bands: segments found (colour = feature); bottom strip: true primitive", fontsize=9)
    fig.tight_layout()
    if path is not None:
        save(fig, path)
    return fig


def alignment(before, lengths, after, mean, dt: float, *, channels=(0, -1), names=None, path=None):
    """Chosen channels of the demonstrations before (``(N, T, D)``, ``lengths``) and after time warping
    (``(N, L, D)`` on the common axis), with the aligned mean in black (the adaptive-skills paper Fig. 6)."""
    plt = pyplot()
    before, after, mean = np.asarray(before), np.asarray(after), np.asarray(mean)
    fig, axes = plt.subplots(len(channels), 2, figsize=(10, 2.4 * len(channels)), squeeze=False)
    for r, c in enumerate(channels):
        for i in range(before.shape[0]):
            m = int(lengths[i])
            axes[r, 0].plot(np.arange(m) * dt, before[i, :m, c], lw=0.9)
            axes[r, 1].plot(np.arange(after.shape[1]) * dt, after[i, :, c], lw=0.9)
        axes[r, 1].plot(np.arange(len(mean)) * dt, mean[:, c], "k", lw=2, label="aligned mean")
        label = names[r] if names else f"channel {c}"
        axes[r, 0].set_ylabel(label)
        for ax in axes[r]:
            ax.grid(alpha=0.3)
    axes[0, 0].set_title("before alignment", fontsize=9)
    axes[0, 1].set_title("after alignment (common time axis)", fontsize=9)
    axes[0, 1].legend(fontsize=7)
    axes[-1, 0].set_xlabel("time (s)")
    axes[-1, 1].set_xlabel("common time (s)")
    fig.tight_layout()
    if path is not None:
        save(fig, path)
    return fig


def stiffness_generalization(profiles: dict, boundaries, dt: float, *, ylabel="stiffness", path=None):
    """Stiffness profiles (name -> ``(L,)``) on one time axis with the segment ``boundaries`` (samples)
    as vertical lines (the adaptive-skills paper Fig. 7(a))."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(8, 3.2))
    for j, (name, k) in enumerate(profiles.items()):
        k = np.asarray(k)
        ax.plot(np.arange(len(k)) * dt, k, f"C{j}", lw=2 if j == 0 else 1.5, label=name,
                ls="-" if j < 2 else "--")
    for b in np.asarray(boundaries)[1:-1]:
        ax.axvline(b * dt, color="0.5", ls=":", lw=1)
    ax.set_xlabel("time (s)")
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    if path is not None:
        save(fig, path)
    return fig


def emg_stiffness(res, *, paper=None, path=None):
    """Zhang et al. 2025 Fig. 7 analog: per axis the identified K of each trial against its sEMG level ``S``, the
    fitted map ``K = T_K S + K0`` and the true one. ``res``: a :class:`jaxskill.synth.protocols.ProtocolResult`
    (numpy or JAX arrays); ``paper``: optionally ``{"T_K": (3,), "K0": (3,)}`` drawn dotted."""
    plt = pyplot()
    S, K = np.asarray(res.S), np.asarray(res.K)
    t_k, k0 = np.asarray(res.emg_map.T_K), np.asarray(res.emg_map.K0)
    true_t_k, true_k0 = np.asarray(res.true_T_K), np.asarray(res.true_K0)
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.6), sharey=False)
    s_line = np.linspace(0, 0.6, 50)
    for a, ax in enumerate(axes):
        ax.scatter(S.reshape(-1), K[..., a].reshape(-1), s=18, label="trials (identified K)")
        ax.plot(s_line, t_k[a] * s_line + k0[a], label="fit K = T_K S + K0")
        ax.plot(s_line, true_t_k[a] * s_line + true_k0[a], "--", label="ground truth")
        if paper is not None:
            ax.plot(s_line, paper["T_K"][a] * s_line + paper["K0"][a], ":", color="gray", label="paper (Table 2)")
        ax.set_title(f"{'XYZ'[a]} axis")
        ax.set_xlabel("normalized sEMG S")
        ax.set_ylabel("stiffness K (N/m)")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.suptitle("sEMG-to-endpoint-stiffness map (Zhang et al. 2025 Fig. 7 analog)")
    fig.tight_layout()
    if path:
        save(fig, path)
        plt.close(fig)
    return fig


# --------------------------------------------------------------------------- stiffness ellipsoids (Srivastava 2025
# Fig. 2)

_PLANES = {"xy": (0, 1), "xz": (0, 2), "yz": (1, 2)}


def stiffness_axes(K, *, symmetrize: bool = False, rtol: float = 1e-5):
    """Principal stiffnesses and directions of endpoint stiffness matrices ``K (..., 3, 3)`` (N/m).

    The stiffness ellipsoid of ``K`` has semi-axes along the eigenvectors of its symmetric part, with
    lengths proportional to the eigenvalues (Srivastava 2025 Fig. 2: the size is the stiffness magnitude).
    ``K`` must be symmetric up to round-off (relative Frobenius asymmetry ``<= rtol``) and positive
    definite; ``symmetrize=True`` uses the symmetric part of a non-symmetric estimate instead (a
    least-squares K has an antisymmetric, non-conservative part the ellipsoid cannot show).

    Returns:
        ``(lengths (..., 3), directions (..., 3, 3))`` in float64: eigenvalues in ascending order (N/m)
        and the unit eigenvectors as the columns of ``directions``.

    Raises:
        ValueError: wrong shape, non-finite, non-symmetric (without ``symmetrize``) or not positive definite.
    """
    K = np.asarray(K, dtype=np.float64)
    if K.ndim < 2 or K.shape[-2:] != (3, 3):
        raise ValueError(f"K must have shape (..., 3, 3), got {K.shape}.")
    if not np.all(np.isfinite(K)):
        raise ValueError("K must be finite; it has NaN or inf entries.")
    kt = np.swapaxes(K, -1, -2)
    norm = np.linalg.norm(K, axis=(-2, -1))
    asym = np.linalg.norm(K - kt, axis=(-2, -1)) / np.where(norm > 0, norm, 1.0)
    if not symmetrize and np.any(asym > rtol):
        raise ValueError(f"K must be symmetric: relative asymmetry ||K - K^T|| / ||K|| is {float(asym.max()):.3g} "
                         f"(tolerance {rtol:g}); pass symmetrize=True to draw its symmetric part.")
    vals, vecs = np.linalg.eigh(0.5 * (K + kt))
    if np.any(vals[..., 0] <= 0):
        raise ValueError("K must be positive definite: its smallest eigenvalue is "
                         f"{float(vals[..., 0].min()):.6g} N/m.")
    return vals, vecs


def ellipsoid_surface(K, center=(0.0, 0.0, 0.0), scale: float = 1e-3, n: int = 20, *, symmetrize: bool = False):
    """Surface points ``(3, n, n)`` (x, y, z grids, m) of the stiffness ellipsoid of one ``K (3, 3)`` at
    ``center``: semi-axes ``scale * eigenvalue`` (m per N/m) along the eigenvectors (:func:`stiffness_axes`)."""
    vals, vecs = stiffness_axes(K, symmetrize=symmetrize)
    if vals.shape != (3,):
        raise ValueError(f"K must be one (3, 3) matrix, got shape {np.shape(K)}.")
    if not scale > 0:
        raise ValueError(f"scale must be > 0 m per N/m, got {scale!r}.")
    u, v = np.meshgrid(np.linspace(0, 2 * np.pi, n), np.linspace(0, np.pi, n))
    sphere = np.stack([np.cos(u) * np.sin(v), np.sin(u) * np.sin(v), np.cos(v)])
    pts = np.einsum("ij,j,jkl->ikl", vecs, scale * vals, sphere)
    return pts + np.asarray(center, dtype=np.float64).reshape(3, 1, 1)


def ellipse_outline(K, dims=(0, 1), center=(0.0, 0.0, 0.0), scale: float = 1e-3, n: int = 100, *,
                    symmetrize: bool = False):
    """Outline ``(n, 2)`` (m) of the stiffness ellipsoid's projection (its shadow) onto the plane of the
    coordinates ``dims``: the ellipsoid ``{c + A^{1/2} u : |u| <= 1}`` with ``A = (scale K_s)^2`` projects
    onto the ellipse of ``P A P^T``, ``P`` selecting ``dims``."""
    vals, vecs = stiffness_axes(K, symmetrize=symmetrize)
    if vals.shape != (3,):
        raise ValueError(f"K must be one (3, 3) matrix, got shape {np.shape(K)}.")
    dims = list(dims)
    if len(dims) != 2 or len(set(dims)) != 2 or not all(d in (0, 1, 2) for d in dims):
        raise ValueError(f"dims must be two different axes out of 0, 1, 2, got {dims}.")
    shape = (vecs * (scale * vals) ** 2) @ vecs.T
    w, v = np.linalg.eigh(shape[np.ix_(dims, dims)])
    t = np.linspace(0, 2 * np.pi, n)
    circle = np.stack([np.cos(t), np.sin(t)])
    return (v @ (np.sqrt(np.maximum(w, 0))[:, None] * circle)).T + np.asarray(center, dtype=np.float64)[dims]


def _auto_scale(groups):
    """m per N/m such that the largest semi-axis is ~0.45 of the typical spacing of the centres (or 5 cm)."""
    centers = np.concatenate([c for _, c in groups.values()])
    k_max = max(float(stiffness_axes(k, symmetrize=True)[0].max()) for k, _ in groups.values())
    uniq = np.unique(np.round(centers, 6), axis=0)
    if len(uniq) > 1:
        dist = np.linalg.norm(uniq[:, None] - uniq[None], axis=-1)
        spacing = float(np.median(np.where(dist > 0, dist, np.inf).min(1)))
        return 0.45 * spacing / k_max
    return 0.05 / k_max


def stiffness_ellipsoids(groups: dict, *, scale: float | None = None, trajectory=None,
                         projections=("xy", "xz", "yz"), colors=None, symmetrize: bool = False, title: str = "",
                         show_3d: bool = True, path=None):
    """Stiffness ellipsoids (Srivastava 2025 Fig. 2) in 3-D and their projections onto coordinate planes.

    Args:
        groups: label -> ``(K (N, 3, 3) N/m, centers (N, 3) m)``: one ellipsoid per pose (along a
            trajectory or across poses); several groups are overlaid (e.g. low / high co-contraction,
            identified / true).
        scale: semi-axis length per unit stiffness (m per N/m); default: the largest ellipsoid spans
            ~0.45 of the typical spacing of the centres.
        trajectory: optional ``(T, 3)`` path drawn under the ellipsoids.
        projections: planes among ``"xy"``, ``"xz"``, ``"yz"`` (one 2-D panel each).
        colors: one matplotlib colour per group (default: blue, grey, then the colour cycle).
        symmetrize: draw the symmetric part of non-symmetric K (see :func:`stiffness_axes`).
    """
    plt = pyplot()
    if not groups:
        raise ValueError("groups must hold at least one label -> (K, centers) entry.")
    parsed = {}
    for label, (k, c) in groups.items():
        k, c = np.asarray(k, dtype=np.float64), np.asarray(c, dtype=np.float64)
        if k.ndim == 2:
            k, c = k[None], c.reshape(1, 3)
        if k.ndim != 3 or k.shape[1:] != (3, 3) or c.shape != (k.shape[0], 3):
            raise ValueError(f"groups[{label!r}] must be (K (N, 3, 3), centers (N, 3)), got {k.shape} and {c.shape}.")
        stiffness_axes(k, symmetrize=symmetrize)  # validates every matrix
        parsed[label] = (k, c)
    for p in projections:
        if p not in _PLANES:
            raise ValueError(f"projections must be among {sorted(_PLANES)}, got {p!r}.")
    scale = _auto_scale(parsed) if scale is None else float(scale)
    colors = colors or (["tab:blue", "0.45"] + [f"C{i}" for i in range(2, 10)])[: len(parsed)]
    n_panels = int(show_3d) + len(projections)
    fig = plt.figure(figsize=(4.2 * n_panels, 4.2))
    traj = None if trajectory is None else np.asarray(trajectory, dtype=np.float64)
    col = 1
    if show_3d:
        ax = fig.add_subplot(1, n_panels, col, projection="3d")
        col += 1
        for (label, (k, c)), color in zip(parsed.items(), colors):
            for i in range(k.shape[0]):
                x, y, z = ellipsoid_surface(k[i], c[i], scale, 16, symmetrize=symmetrize)
                ax.plot_surface(x, y, z, color=color, alpha=0.35, linewidth=0, shade=True,
                                label=label if i == 0 else None)
        if traj is not None:
            ax.plot(*traj.T, "k", lw=1)
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_zlabel("z (m)")
        ax.set_box_aspect((1, 1, 1))
        pts = np.concatenate([c for _, c in parsed.values()] + ([traj] if traj is not None else []))
        k_max = max(float(stiffness_axes(k, symmetrize=True)[0].max()) for k, _ in parsed.values())
        mid, half = 0.5 * (pts.min(0) + pts.max(0)), 0.5 * float(np.max(pts.max(0) - pts.min(0))) + scale * k_max
        for set_lim, m in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), mid):
            set_lim(m - half, m + half)
        ax.legend(fontsize=7, loc="upper left")
    for p in projections:
        ax = fig.add_subplot(1, n_panels, col)
        col += 1
        dims = _PLANES[p]
        if traj is not None:
            ax.plot(traj[:, dims[0]], traj[:, dims[1]], "k", lw=1, alpha=0.6)
        for (label, (k, c)), color in zip(parsed.items(), colors):
            for i in range(k.shape[0]):
                e = ellipse_outline(k[i], dims, c[i], scale, symmetrize=symmetrize)
                ax.fill(e[:, 0], e[:, 1], color=color, alpha=0.25, lw=0)
                ax.plot(e[:, 0], e[:, 1], color=color, lw=1.2, label=label if i == 0 else None)
            ax.plot(c[:, dims[0]], c[:, dims[1]], ".", color=color, ms=3)
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel(f"{p[0]} (m)")
        ax.set_ylabel(f"{p[1]} (m)")
        ax.set_title(f"{p} projection", fontsize=9)
        ax.grid(alpha=0.3)
    if not show_3d and projections:
        fig.axes[0].legend(fontsize=7)
    fig.suptitle((title + "  " if title else "") + f"(semi-axis 1 cm = {0.01 / scale:.0f} N/m)", fontsize=10)
    fig.tight_layout()
    if path is not None:
        save(fig, path)
        plt.close(fig)
    return fig
