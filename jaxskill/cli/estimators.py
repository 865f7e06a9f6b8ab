"""The ``train-pinn`` command: a window set (saved, or made from synthetic subjects by Srivastava 2025's protocol),
its QC-passed windows split 80/10/10, the TCN-PINN or TCN-MLP trained with checkpoints (a rerun resumes, only on
the same windows and settings, so the held-out windows are never ones it trained on; ``--restart`` starts
over), and the held-out MAE, nMAE and R2 of M, D, K written beside the estimator. OUT must be new, empty or an
earlier train-pinn folder (which is resumed, not replaced), and not the window set itself.
"""

from __future__ import annotations

from pathlib import Path


def _train_pinn(args) -> int:
    import dataclasses
    import json

    import jax
    import numpy as np

    from jaxskill import checkpoint, io, plot
    from jaxskill.io.outputs import write_marker
    from jaxskill.pinn import dataset, training
    from jaxskill.synth import human, pinn_windows

    from .common import own_run

    out = Path(args.out)
    # resumed, never replaced: an own earlier folder passes as if forced; anything else of the user's is refused
    io.check_output(out, kind="train-pinn", inputs=[args.windows], force=True,
                    own=own_run("train-pinn", "checkpoints", "estimator"), what="OUT")
    ws = dataset.load(args.windows) if args.windows is not None else None  # a bad set is refused before OUT exists
    out.mkdir(parents=True, exist_ok=True)
    write_marker(out, "train-pinn")
    if ws is None:
        proto = pinn_windows.Protocol(poses=(0, 3), reps_low=3, reps_high=2, reps_dynamic=2) if args.small \
            else pinn_windows.Protocol()
        subjects = human.sample_population(jax.random.PRNGKey(args.seed), args.subjects, n_channels=dataset.N_EMG)
        ws = pinn_windows.make_dataset(jax.random.PRNGKey(args.seed + 1), subjects, proto)
        dataset.save(ws, out / "windows.npz")
    if not args.dynamic:
        ws = ws.select(~ws.dynamic)
    ok = ws.select(ws.qc)
    print(f"{len(ws)} windows, {len(ok)} pass QC ({len(ws) - len(ok)} flagged and left out)")
    idx = np.random.default_rng(args.seed).permutation(len(ok))
    a, b = int(0.8 * len(idx)), int(0.9 * len(idx))
    train, val, test = (ok.select(np.sort(idx[s])) for s in (slice(0, a), slice(a, b), slice(b, None)))
    cfg = training.TrainConfig(kind=args.kind, lam_max=args.lam if args.kind == "pinn" else 0.0,
                               targets=args.targets, max_epochs=args.epochs, patience=args.patience,
                               warmup_epochs=min(30, max(1, args.epochs // 10)), batch_size=args.batch_size,
                               seed=args.seed, physics=args.physics)
    if args.restart:  # only the checkpoint module's own step folders: anything else in there is the user's
        gone = checkpoint.clear(out / "checkpoints")
        print(f"--restart: deleted {len(gone)} checkpoint folder(s) in {out / 'checkpoints'}")
    res = training.fit(train, val, cfg, checkpoint_dir=out / "checkpoints")
    m, _ = training.evaluate(res.model, res.state, res.norm, test, cfg.targets)
    scores = {"mae": np.asarray(m.mae).tolist(), "nmae": np.asarray(m.nmae).tolist(), "r2": np.asarray(m.r2).tolist()}
    training.save_estimator(out / "estimator", res, cfg, {"held_out_windows": scores})
    plot.loss_curves({f"{cfg.kind} lam={cfg.lam_max:g}": res.history}, path=out / "loss_curves.png")
    summary = {"config": dataclasses.asdict(cfg), "epochs": res.epochs, "best_epoch": res.best_epoch,
               "train": len(train), "val": len(val), "held_out_windows": len(test), "metrics": scores}
    io.atomic_write(out / "metrics.json", lambda tmp: Path(tmp).write_text(json.dumps(summary, indent=1)))
    print(f"{cfg.kind} (lambda {cfg.lam_max:g}), {cfg.targets} targets: {res.epochs} epochs, best {res.best_epoch}")
    print(f"{'':>4} {'MAE':>9} {'nMAE':>7} {'R2':>7}   (held-out windows, {len(test)})")
    for i, name in enumerate(("M", "D", "K")):
        print(f"{name:>4} {scores['mae'][i]:9.3f} {scores['nmae'][i]:7.3f} {scores['r2'][i]:7.3f}")
    print(f"estimator: {out / 'estimator'} (jaxskill.pinn.load_estimator); loss curves: {out / 'loss_curves.png'}")
    return 0
