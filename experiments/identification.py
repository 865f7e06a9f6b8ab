"""Zhang et al.'s endpoint-impedance identification on the built-in synthetic human (Tables 1-2, Fig. 7).

3 activation levels (10/30/50 %) x 3 trials x 30 s of random sin^2 perturbations, first 5 s discarded;
B and K per axis by least squares on the first 200 ms of each cycle (eq. 7); the sEMG-to-stiffness map
K = T_K S + K0 (eq. 8). Prints the paper's tables beside ours and the ground truth, writes
OUT/results.json and OUT/emg_stiffness.png (the Figure 7 analog).

Srivastava 2025 Fig. 2 analog, OUT/stiffness_poses.png: the subject's endpoint stiffness ellipsoids at the six
static poses of :data:`jaxskill.synth.human.POSES_SRIVASTAVA2025` at low and high co-contraction
(:data:`POSE_LEVELS`), then, per level, the per-axis K identified from one perturbation trial at each pose
(an axis-aligned ellipsoid: the per-axis fit has no off-diagonal terms) against the true 3x3 K.

    python experiments/identification.py [--quick] [--seed N] [--out DIR]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import cast

from jaxskill.platform import use_fast_cpu_flags

use_fast_cpu_flags()

import jax  # noqa: E402
import numpy as np

PAPER_TABLE1 = {  # Zhang et al. 2025 Table 1: activation -> K_x K_y K_z B_x B_y B_z
    0.1: [214.07, 210.51, 92.59, 17.15, 47.64, 29.00],
    0.3: [429.63, 507.04, 228.04, 44.49, 49.10, 38.08],
    0.5: [649.51, 662.91, 395.34, 58.27, 58.13, 47.55],
}
PAPER_TABLE2 = {"T_K": [1107.05, 1162.90, 767.15], "K0": [113.00, 126.04, 18.24]}
POSE_LEVELS = (0.1, 0.6)  # low and high co-contraction of the pose study (Srivastava 2025 Fig. 2)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="1 trial of 15 s per level, 12 s per pose (CI size)")
    parser.add_argument("--seed", type=int, default=0, help="PRNG seed of the trials")
    parser.add_argument("--out", type=Path, default=Path("runs/identification"), help="output folder")
    args = parser.parse_args(argv)

    from tqdm import tqdm

    from jaxskill.io import atomic_write
    from jaxskill.synth import human, protocols

    n_trials, duration = (1, 15.0) if args.quick else (3, 30.0)
    arm = human.default_subject()
    bar = tqdm(total=3, desc="identification", unit="step")
    bar.set_postfix_str("compiling + simulating 9 trials" if not args.quick else "compiling + simulating")
    t0 = time.perf_counter()
    run = jax.jit(lambda k: protocols.zhang2025_protocol(k, arm, n_trials=n_trials, duration=duration))
    res = jax.tree.map(np.asarray, run(jax.random.PRNGKey(args.seed)))
    # The paper's final model, eq. 7 (no inertia), on the same trials (same key), for comparison.
    run_bk = jax.jit(lambda k: protocols.zhang2025_protocol(k, arm, n_trials=n_trials, duration=duration,
                                                            model="bk"))
    res_bk = jax.tree.map(np.asarray, run_bk(jax.random.PRNGKey(args.seed)))
    bar.update(1)
    bar.set_postfix_str("window-length study")
    ends = (0.1, 0.2, 0.4) if args.quick else (0.1, 0.15, 0.2, 0.25, 0.3, 0.35, 0.4)
    windows, window_err = _window_study(arm, args.seed, n_trials, duration, ends)
    bar.set_postfix_str("pose study")
    poses = _pose_study(arm, args.seed, 12.0 if args.quick else duration)
    bar.update(1)
    bar.set_postfix_str("plotting")
    levels = [0.1, 0.3, 0.5]
    K, B, S = res.K.mean(axis=1), res.B.mean(axis=1), res.S.mean(axis=1)

    lines = ["Table 1: endpoint impedance per activation level (K in N/m, B in N s/m);",
             "ours = M-B-K fit (eq. 6), eq7 = the paper's B-K fit on the same trials, truth = the subject",
             "(nan: no window of that axis passed the QC gates)",
             f"{'level':>6} {'source':>8} " + " ".join(f"{h:>8}" for h in ("K_x", "K_y", "K_z", "B_x", "B_y", "B_z"))]
    for i, lv in enumerate(levels):
        rows = {"paper": PAPER_TABLE1[lv], "ours": list(K[i]) + list(B[i]),
                "eq7": list(_trial_mean(res_bk.K)[i]) + list(_trial_mean(res_bk.B)[i]),
                "truth": list(res.true_K[i]) + list(res.true_B[i])}
        for name, vals in rows.items():
            lines.append(f"{int(lv * 100):>5}% {name:>8} " + " ".join(f"{v:8.2f}" for v in vals))
    lines += ["", "Table 2: sEMG-to-stiffness map K = T_K S + K0",
              f"{'axis':>5} {'T_K paper':>10} {'T_K ours':>10} {'T_K true':>10} {'K0 paper':>10} "
              f"{'K0 ours':>10} {'K0 true':>10}"]
    for a, ax in enumerate("XYZ"):
        lines.append(f"{ax:>5} {PAPER_TABLE2['T_K'][a]:10.2f} {res.emg_map.T_K[a]:10.2f} {res.true_T_K[a]:10.2f} "
                     f"{PAPER_TABLE2['K0'][a]:10.2f} {res.emg_map.K0[a]:10.2f} {res.true_K0[a]:10.2f}")
    rel = lambda e, t: float(np.max(np.abs(e / t - 1)))  # noqa: E731
    lines += ["", f"max relative error vs truth: K {rel(K, res.true_K):.2%}, B {rel(B, res.true_B):.2%}, "
                  f"T_K {rel(res.emg_map.T_K, res.true_T_K):.2%}, K0 {rel(res.emg_map.K0, res.true_K0):.2%}"]
    lines += ["", "Analysis window (30 % activation, M-B-K fit): median |relative error| vs window end",
              f"{'end [ms]':>9} {'K':>7} {'B':>7} {'M':>7}"]
    for wnd, err in zip(windows, window_err):
        lines.append(f"{wnd * 1000:9.0f} " + " ".join(f"{e:7.1%}" for e in err))
    lines += ["", "Stiffness across the Srivastava 2025 poses (one trial each): per-axis K identified vs the "
              "diagonal of "
                  "the true K (N/m); off-diag = largest |K_ij| / K_ii of the true K",
              f"{'pose':>5} {'level':>6} " + " ".join(f"{h:>8}" for h in ("K_x", "K_y", "K_z", "true_x", "true_y",
                                                                        "true_z", "off-diag"))]
    for li, lv in enumerate(POSE_LEVELS):
        for p in range(len(poses["centers"])):
            kt = np.asarray(poses["true_K"][li][p])
            off = np.max(np.abs(kt - np.diag(np.diag(kt))) / np.diag(kt)[:, None])
            lines.append(f"{p:>5} {int(lv * 100):>5}% " + " ".join(f"{v:8.1f}" for v in poses["K"][li][p])
                         + " " + " ".join(f"{v:8.1f}" for v in np.diag(kt)) + f" {off:8.2f}")
    lines.append(f"median |relative error| of the per-axis K vs diag(true K): {poses['median_rel_error']:.1%}")
    text = "\n".join(lines)

    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    _plot(out / "emg_stiffness.png", res, levels)
    _plot_windows(out / "window_length.png", windows, window_err)
    _plot_poses(out / "stiffness_poses.png", poses)
    results = {
        "levels": levels, "S": S.tolist(), "K": K.tolist(), "B": B.tolist(),
        "true_K": res.true_K.tolist(), "true_B": res.true_B.tolist(),
        "T_K": res.emg_map.T_K.tolist(), "K0": res.emg_map.K0.tolist(),
        "true_T_K": res.true_T_K.tolist(), "true_K0": res.true_K0.tolist(),
        "paper_table1": PAPER_TABLE1, "paper_table2": PAPER_TABLE2,
        "K_eq7": _trial_mean(res_bk.K).tolist(), "B_eq7": _trial_mean(res_bk.B).tolist(),
        "M": res.M.mean(axis=1).tolist(), "true_M": res.true_M.tolist(),
        "accepted_windows": res.count.tolist(), "seconds": time.perf_counter() - t0,
        "window_end_s": list(windows), "window_median_abs_rel_error_KBM": window_err,
        "poses": poses,
        "quick": args.quick, "seed": args.seed,
    }
    atomic_write(out / "results.json", lambda tmp: Path(tmp).write_text(json.dumps(results, indent=2)))
    bar.update(1)
    bar.close()
    print(text)
    print(f"\nwrote {out / 'results.json'}, {out / 'emg_stiffness.png'}, {out / 'window_length.png'} and "
          f"{out / 'stiffness_poses.png'}")
    return results


def _trial_mean(x):
    """Mean over trials, NaN where no trial had an accepted window (without numpy's warning)."""
    ok = np.isfinite(x)
    n = ok.sum(axis=1)
    return np.where(n > 0, np.where(ok, x, 0.0).sum(axis=1) / np.maximum(n, 1), np.nan)


def _window_study(arm, seed, n_trials, duration, ends, level=0.3):
    """Identify the same trials with analysis windows ending 100-400 ms after the onset.

    The voluntary correction starts ~100-140 ms after the onset, so longer windows mix it into the fit.
    """
    from jaxskill import identify
    from jaxskill.synth import human, perturb, trials

    q = jax.numpy.asarray(human.POSTURE_ZHANG2025)
    keys = jax.random.split(jax.random.PRNGKey(seed + 1000), n_trials)

    def trial(k):
        k_s, k_t = jax.random.split(k)
        return trials.simulate_perturbation_trial(k_t, arm, q, level, perturb.sin2_schedule(k_s, duration))

    recs = jax.jit(jax.vmap(trial))(keys)
    truth = [np.diag(np.asarray(getattr(recs, f"truth_{p}")[0])) for p in "KBM"]
    errors = []
    guard = identify.PROTOCOLS["sin2"]["guard"]
    for end in ends:
        fit = jax.jit(jax.vmap(lambda r, end=end: identify.identify(r, discard=5.0, window=end - guard)))(recs)
        est = [np.nanmean(np.asarray(getattr(fit, p)), axis=0) for p in "KBM"]
        errors.append([float(np.median(np.abs(e / t - 1))) for e, t in zip(est, truth)])
    return ends, errors


def _pose_study(arm, seed, duration, levels=POSE_LEVELS):
    """One sin^2 perturbation trial at each pose of :data:`jaxskill.synth.human.POSES_SRIVASTAVA2025` and each
    co-contraction level: the per-axis K (eq. 6 fit, NaN where no window of an axis passed QC), the true
    3x3 endpoint K and the grip points (m), as nested lists ``[level][pose]``."""
    from jaxskill import identify
    from jaxskill.synth import human, perturb, trials

    poses = jax.numpy.asarray(human.POSES_SRIVASTAVA2025)
    lv = jax.numpy.asarray(levels, poses.dtype)
    keys = jax.random.split(jax.random.PRNGKey(seed + 2000), len(levels) * poses.shape[0])
    keys = keys.reshape(len(levels), poses.shape[0], -1)

    def trial(k, q, level):
        k_s, k_t = jax.random.split(k)
        rec = trials.simulate_perturbation_trial(k_t, arm, q, level, perturb.sin2_schedule(k_s, duration))
        return identify.identify(rec, discard=5.0).K, rec.truth_K

    run = jax.jit(jax.vmap(lambda ks, c: jax.vmap(lambda k, q: trial(k, q, c))(ks, poses)))
    K, true_K = (np.asarray(a) for a in run(keys, lv))
    centers = np.asarray(jax.vmap(lambda q: human.forward_kinematics(arm, q))(poses))
    diag = np.diagonal(true_K, axis1=-2, axis2=-1)
    err = np.abs(K / diag - 1)
    return {"levels": list(levels), "poses": np.asarray(poses).tolist(), "centers": centers.tolist(),
            "K": K.tolist(), "true_K": true_K.tolist(),
            "median_rel_error": float(np.median(err[np.isfinite(err)])) if np.isfinite(err).any() else float("nan")}


def _plot_poses(path, poses):
    """Srivastava 2025 Fig. 2 analog: one row of the true ellipsoids at both levels and one row per level of the
    identified (per-axis, diagonal) vs true K, all at one scale, in one PNG."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from PIL import Image

    from jaxskill import plot
    from jaxskill.io import atomic_write

    plt = plot.pyplot()  # the Agg backend
    centers = np.asarray(poses["centers"])
    K, true_K = np.asarray(poses["K"]), np.asarray(poses["true_K"])
    levels = poses["levels"]
    truth = {f"co-contraction {lv:.0%}": (true_K[i], centers) for i, lv in enumerate(levels)}
    scale = plot._auto_scale(truth)  # the scale of the truth's row, shared by every row
    figs = [plot.stiffness_ellipsoids(truth, projections=("xy", "xz"), title="endpoint stiffness across poses")]
    for i, lv in enumerate(levels):
        # a pose whose per-axis fit failed QC on some axis (NaN) has no identified ellipsoid
        ok = np.all(np.isfinite(K[i]) & (K[i] > 0), axis=-1)
        groups = {"true K (3x3)": (true_K[i], centers)}
        if ok.any():
            groups = {"identified (per-axis)": (np.stack([np.diag(k) for k in K[i][ok]]), centers[ok]), **groups}
        missing = "" if ok.all() else f"; no identified K at pose(s) {np.flatnonzero(~ok).tolist()}"
        figs.append(plot.stiffness_ellipsoids(groups, scale=scale, projections=("xy", "xz"),
                                              colors=["tab:orange", "0.45"][-len(groups):],
                                              title=f"co-contraction {lv:.0%}: identified vs true K{missing}"))
    images = []
    for fig in figs:
        fig.set_dpi(100)
        fig.canvas.draw()
        rgba = cast(FigureCanvasAgg, fig.canvas).buffer_rgba()
        images.append(Image.fromarray(np.asarray(rgba)[..., :3].copy()))
        plt.close(fig)
    sheet = Image.new("RGB", (max(im.width for im in images), sum(im.height for im in images)), "white")
    y = 0
    for im in images:
        sheet.paste(im, (0, y))
        y += im.height
    atomic_write(path, lambda tmp: sheet.save(tmp, format="PNG"))


def _plot_windows(path, ends, errors):
    from jaxskill.plot import pyplot, save

    plt = pyplot()

    err = np.asarray(errors) * 100
    fig, ax = plt.subplots(figsize=(5.5, 3.6))
    for i, name in enumerate(("K", "B", "M")):
        ax.plot(np.asarray(ends) * 1000, err[:, i], "o-", label=name)
    ax.axvline(200, color="gray", ls=":", label="Zhang et al. 2025: first 200 ms")
    ax.set_xlabel("analysis window end after onset (ms)")
    ax.set_ylabel("median |relative error| (%)")
    ax.set_title("Short windows: ill-conditioned; long: voluntary correction", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    save(fig, path)
    plt.close(fig)


def _plot(path, res, levels):
    from jaxskill.plot import emg_stiffness

    emg_stiffness(res, paper=PAPER_TABLE2, path=path)


if __name__ == "__main__":
    main()
