"""The skill commands: ``fit-dmp`` (one DMP fitted to a trajectory, written with its reproduction plot) and ``tune``
(the elastic-band stiffness profile tuned for a heavier band by Adam through batched MJX rollouts; the original,
doubled and tuned profiles evaluated on held-out variations). Neither replaces what is not its own earlier output,
nor that without --force; the model and its plot, and tune's folder, are staged and renamed into place.
"""

from __future__ import annotations

from pathlib import Path

from .common import _default_out, _import_options, _timestamped_out, own_dmp, own_run


def _fit_dmp(args) -> int:
    import jax.numpy as jnp
    import numpy as np

    from jaxskill import dmp, io, plot

    channels = [c for c in args.channels.split(",") if c] if args.channels else None
    path = Path(args.trajectory)
    out = Path(args.out) if args.out else _default_out(path, ".dmp.npz")
    fig_path = out.with_suffix(".png")
    if fig_path == out:
        raise ValueError(f"{out}: --out names the model file; the plot goes beside it as .png, so give another "
                         f"suffix (e.g. .npz).")
    io.check_output(out, kind="DMP model", inputs=[path], force=args.force, own=own_dmp, members=[fig_path],
                    what="--out")
    traj = io.load_trajectory(path, channels, _import_options(args), dt=args.dt)
    if traj.report is not None:
        print(traj.report.summary())
    y, dt, names, labels = traj.y, traj.dt, traj.channels, traj.labels
    model = dmp.fit(jnp.asarray(y), dt, n_basis=args.n_basis, formulation=args.formulation, method=args.method,
                    reg=args.reg)
    x, _, _ = dmp.rollout(model, y.shape[0], dt)
    rmse = np.sqrt(np.mean((np.asarray(x) - y) ** 2, axis=0))
    fig = plot.dmp_reproduction(y, np.asarray(x), dt, labels=[str(s) for s in labels])
    try:
        # both staged, the plot renamed in first: a model in place has its plot beside it
        with io.staged_files([fig_path, out]) as (tmp_fig, tmp_model):
            plot.save(fig, tmp_fig)
            dmp.save(model, tmp_model, channels=np.asarray(names), dt=np.asarray(dt), rmse=rmse)
    finally:
        plot.pyplot().close(fig)
    print(f"{args.trajectory}: {y.shape[0]} samples x {y.shape[1]} dims ({', '.join(names)}) at dt {dt:g} s; "
          f"{args.formulation} DMP, {args.n_basis} kernels ({args.method}), duration {float(model.tau):.3f} s")
    print("reproduction RMSE per dim: " + ", ".join(f"{v:.4g}" for v in rmse))
    print(f"model: {out} (jaxskill.dmp.load); reproduction plot: {fig_path}")
    return 0


def _tune(args) -> int:
    import json

    import jax

    from jaxskill import io, plot
    from jaxskill.sim import band
    from jaxskill.synth import band as band_demo

    out = io.check_output(_timestamped_out(args.out), kind="tune", force=args.force, own=own_run("tune"),
                          what="--out")
    n_test, n_train, steps = (8, 2, 4) if args.quick else (args.test, args.train, args.steps)
    print(f"band skill (demonstration -> DMP), then tuning for the {args.band:g} lb band ...", flush=True)
    key = jax.random.PRNGKey(args.seed)
    sk = band.learn_skill(band_demo.demonstration(jax.random.fold_in(key, 1)))
    runner = band.BandRunner(sk)
    rows, runs, info = band.band_generalization(runner, jax.random.fold_in(key, 2), pounds=args.band,
                                                n_train=n_train, n_test=n_test, steps=steps, learning_rate=args.lr)
    t = [i * sk.dt for i in range(sk.reference.shape[0])]
    res = {"band_lb": args.band, "seed": args.seed, "profiles": rows, "tuning": info}
    with io.staged_dir(out, "tune") as new:
        plot.admittance_tracking(t, sk.path, runs, path=new / "generalization.png")
        (new / "results.json").write_text(json.dumps(res, indent=2))
    print(f"{'profile':<22}{'success':>8}{'min margin mm':>15}{'peak F N':>10}{'mean K N/m':>12}{'zeta':>6}")
    for name, r in rows.items():
        print(f"{name:<22}{r['success_rate']:>8.0%}{r['margin_mm_min']:>15.1f}{r['peak_band_force_N']:>10.1f}"
              f"{r['mean_stiffness_N_per_m']:>12.0f}{r['damping_ratio']:>6.2f}")
    print(f"wrote {out / 'results.json'} and {out / 'generalization.png'}")
    return 0
