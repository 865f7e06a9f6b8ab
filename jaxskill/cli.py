"""The ``jaxskill`` command.

Subcommands:
    simulate   write a synthetic perturbation recording (.npz or .csv) of the built-in or a sampled human
    identify   identify per-axis endpoint impedance from a recording; writes a per-window CSV table
    train-pinn train a TCN-PINN or TCN-MLP impedance estimator (seed 003) on windows; writes an orbax estimator

More subcommands (pipeline, fit-dmp, tune) arrive with the issues that build them.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ._platform import use_fast_cpu_flags


def _simulate(args) -> int:
    import jax
    import jax.numpy as jnp

    from jaxskill import human, io, perturb

    key = jax.random.PRNGKey(args.seed)
    k_subj, k_sched, k_trial = jax.random.split(key, 3)
    arm = human.default_subject() if args.subject is None else jax.tree.map(
        lambda x: x[args.subject], human.sample_population(k_subj, args.subject + 1))
    if args.protocol == "sin2":
        sched = perturb.sin2_schedule(k_sched, args.duration, args.fs)
    else:
        sched = perturb.force_pulse_schedule(k_sched, args.duration, args.fs)
    rec = human.simulate_perturbation_trial(k_trial, arm, jnp.asarray(human.POSTURE_ZHANG2025),
                                            args.cocontraction, sched)
    out = Path(args.out)
    (io.save_csv if out.suffix.lower() == ".csv" else io.save_npz)(rec, out)
    print(f"wrote {out} ({args.protocol}, {args.duration:g} s at {args.fs:g} Hz, co-contraction "
          f"{args.cocontraction:g}); true diag K = {[round(float(k), 1) for k in rec.truth_K.diagonal()]} N/m")
    return 0


def _identify(args) -> int:
    import csv

    import numpy as np

    from jaxskill import identify, io

    rec = io.load(args.recording)
    protocol = args.protocol or rec.protocol
    if protocol not in identify.PROTOCOLS:
        print(f"error: {args.recording}: no protocol recorded; pass --protocol sin2 or pulses.", file=sys.stderr)
        return 2
    res = identify.identify(rec, protocol=protocol, model=args.model, discard=args.discard)
    fits = res.fits
    out = Path(args.out) if args.out else Path(args.recording).with_suffix(".impedance.csv")

    def write(tmp):
        with open(tmp, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["window", "onset [s]", "axis", "sign", "M [kg]", "B [N s/m]", "K [N/m]", "r2",
                        "cond", "accepted"])
            for i in range(len(res.axis)):
                w.writerow([i, float(rec.event_time[i]), "XYZ"[int(res.axis[i])], int(rec.event_sign[i]),
                            float(fits.M[i]), float(fits.B[i]), float(fits.K[i]), float(fits.r2[i]),
                            float(fits.cond[i]), bool(res.accepted[i])])

    io.atomic_write(out, write)
    print(f"{args.recording}: {protocol} protocol, model {args.model}, "
          f"{int(np.sum(res.accepted))}/{len(res.axis)} windows accepted")
    print(f"{'axis':>5} {'n':>4} {'M [kg]':>9} {'B [N s/m]':>10} {'K [N/m]':>9}" +
          (f" {'true K':>9}" if rec.has_truth else ""))
    for a in range(3):
        line = (f"{'XYZ'[a]:>5} {int(res.count[a]):>4} {float(res.M[a]):9.3f} {float(res.B[a]):10.2f} "
                f"{float(res.K[a]):9.1f}")
        if rec.has_truth:
            line += f" {float(rec.truth_K[a, a]):9.1f}"
        print(line)
    print(f"per-window table: {out}")
    return 0


def _train_pinn(args) -> int:
    import dataclasses
    import json

    import jax
    import numpy as np

    from jaxskill import human, io, plot
    from jaxskill.pinn import dataset, training

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.windows is not None:
        ws = dataset.load(args.windows)
    else:
        proto = dataset.Protocol(poses=(0, 3), reps_low=3, reps_high=2, reps_dynamic=2) if args.small \
            else dataset.Protocol()
        subjects = human.sample_population(jax.random.PRNGKey(args.seed), args.subjects, n_channels=dataset.N_EMG)
        ws = dataset.make_dataset(jax.random.PRNGKey(args.seed + 1), subjects, proto)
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
                               seed=args.seed)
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


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="jaxskill", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="command", required=True)

    s = sub.add_parser("simulate", help="write a synthetic perturbation recording",
                       description="Simulate one perturbation trial of a synthetic human holding the robot "
                                   "handle and write it as .npz or .csv (by the extension of OUT).")
    s.add_argument("out", help="output file, .npz or .csv")
    s.add_argument("--protocol", choices=["sin2", "pulses"], default="sin2",
                   help="sin2: seed 000's position perturbations; pulses: seed 003's 8 N force pulses")
    s.add_argument("--duration", type=float, default=30.0, help="trial length in s (default 30)")
    s.add_argument("--fs", type=float, default=1000.0, help="sample rate in Hz (default 1000)")
    s.add_argument("--cocontraction", type=float, default=0.3, help="held activation level in [0, 1]")
    s.add_argument("--subject", type=int, default=None,
                   help="index of a sampled subject (default: the built-in mean subject)")
    s.add_argument("--seed", type=int, default=0)
    s.set_defaults(func=_simulate)

    i = sub.add_parser("identify", help="identify endpoint impedance from a recording",
                       description="Window a perturbation recording (seed 000 or 003 protocol), fit "
                                   "f = M a + B v + K e per window, apply the QC gates and average per axis.")
    i.add_argument("recording", help="a .npz or .csv recording with perturbation events")
    i.add_argument("--protocol", choices=["sin2", "pulses"], default=None,
                   help="default: the protocol stored in the recording")
    i.add_argument("--model", choices=["mbk", "bk", "k"], default="mbk")
    i.add_argument("--discard", type=float, default=5.0, help="ignore onsets before this time, s (default 5)")
    i.add_argument("--out", default=None, help="per-window CSV (default RECORDING.impedance.csv)")
    i.set_defaults(func=_identify)

    t = sub.add_parser("train-pinn", help="train a TCN-PINN / TCN-MLP impedance estimator (seed 003)",
                       formatter_class=argparse.ArgumentDefaultsHelpFormatter,
                       description="Train seed 003's estimator of endpoint M, D, K from 245 ms windows of sEMG and "
                                   "kinematics after a force pulse: on a window set (jaxskill.pinn.dataset.save "
                                   "format) or on windows made from synthetic subjects by the thesis's protocol. "
                                   "QC-passed windows are split 80/10/10; every few epochs a checkpoint is written "
                                   "to OUT/checkpoints, and running the same command again resumes from it. Writes "
                                   "OUT/estimator (orbax; jaxskill.pinn.load_estimator), OUT/metrics.json and "
                                   "OUT/loss_curves.png.")
    t.add_argument("out", help="output folder")
    t.add_argument("--windows", default=None, help="a window set (.npz); default: make one from synthetic subjects")
    t.add_argument("--subjects", type=int, default=4, help="synthetic subjects to make windows from")
    t.add_argument("--small", action="store_true",
                   help="a small protocol (2 poses x 5 trials + 2 dynamic per subject) instead of seed 003's")
    t.add_argument("--kind", choices=["pinn", "mlp"], default="pinn", help="TCN-PINN (37 inputs) or TCN-MLP (25)")
    t.add_argument("--lam", type=float, default=0.4, help="final physics-loss weight lambda (eq. 6); pinn only")
    t.add_argument("--targets", choices=["true", "ols"], default="true",
                   help="train on the true impedance or on the per-window OLS estimates")
    t.add_argument("--no-dynamic", dest="dynamic", action="store_false", help="static trials only")
    t.add_argument("--epochs", type=int, default=300, help="maximum epochs")
    t.add_argument("--patience", type=int, default=30, help="early-stopping patience, epochs")
    t.add_argument("--batch-size", type=int, default=64)
    t.add_argument("--seed", type=int, default=0)
    t.set_defaults(func=_train_pinn)
    return p


def main(argv=None) -> int:
    use_fast_cpu_flags()
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (ValueError, FileNotFoundError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
