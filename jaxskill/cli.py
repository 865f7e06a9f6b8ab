"""The ``jaxskill`` command.

Subcommands:
    pipeline     seed 000 end to end on the built-in synthetic human: identification, sEMG map, band
                 demonstration, DMP, MJX reproduction (10 lb) and generalization (20 lb: original, doubled,
                 tuned stiffness); writes report.md, results.json and the figures
    simulate     write a synthetic perturbation recording (.npz or .csv) of the built-in or a sampled human
    identify     identify per-axis endpoint impedance from a recording; writes a per-window CSV table
    fit-dmp      fit a DMP to a trajectory (.csv or .npz, a jaxskill recording or plain columns); writes .npz
    tune         tune the elastic-band stiffness profile for a heavier band by gradient through MJX
    train-pinn   train a TCN-PINN or TCN-MLP impedance estimator (seed 003) on windows; writes an orbax estimator
    experiments  run the experiments/*.py scripts and collect a summary table of their results.json
    bench        run the benchmarks/*.py scripts

Run `jaxskill COMMAND --help` for a command's options.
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


def _timestamped_out(out):
    import time

    return Path(out) if out else Path("runs") / time.strftime("%Y%m%d-%H%M%S")


def _pipeline(args) -> int:
    from jaxskill import pipeline

    out = _timestamped_out(args.out)
    print(f"jaxskill pipeline: seed {args.seed}, generalization band {args.band:g} lb"
          f"{', quick sizes' if args.quick else ''} -> {out}", flush=True)
    res = pipeline.run(out, seed=args.seed, band_lb=args.band, quick=args.quick)
    print("\n".join(pipeline.summary_lines(res)))
    print(f"report: {out / 'report.md'}; results: {out / 'results.json'}")
    return 0


def _read_trajectory(path, channels, dt):
    """``(y (T, D), dt, names)`` from a .csv (header ``name [unit]``) or .npz (a jaxskill recording, or
    arrays by name), ``channels`` a list of column / array names or None (position or every column)."""
    import csv

    import numpy as np

    from jaxskill import io

    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"trajectory file not found: {path}")
    suffix = path.suffix.lower()
    cols: dict[str, np.ndarray] = {}
    t = None
    if suffix == ".npz":
        try:
            npz = np.load(path, allow_pickle=False)
        except Exception as err:  # zip errors, truncated or pickled files
            raise ValueError(f"{path}: not a readable .npz file ({err}).") from err
        with npz as data:
            if "__meta__" in data.files:  # a jaxskill recording: its fields
                rec = io.load(path)
                t = np.asarray(rec.time)
                fields = {"position": rec.position, "force": rec.force, "joint_angles": rec.joint_angles,
                          "activation": rec.activation}
                cols = {k: np.asarray(v) for k, v in fields.items() if v is not None}
                channels = channels or ["position"]
            else:
                cols = {k: np.asarray(data[k], float) for k in data.files}
                t = cols.pop("time", cols.pop("t", None))
    elif suffix == ".csv":
        with open(path, newline="") as fh:
            rows = list(csv.reader(fh))
        if len(rows) < 3:
            raise ValueError(f"{path}: needs a header row and at least 2 data rows.")
        names = [h.split("[")[0].strip() for h in rows[0]]
        units = [h.split("[")[1].rstrip("] ") if "[" in h else "" for h in rows[0]]
        try:
            data = np.array([[float(v) for v in r] for r in rows[1:] if r], float)
        except ValueError as err:
            raise ValueError(f"{path}: non-numeric value ({err}).") from err
        if data.shape[1] != len(names):
            raise ValueError(f"{path}: {data.shape[1]} values per row but {len(names)} header names.")
        cols = dict(zip(names, data.T))
        if "time" in cols:
            t = cols.pop("time") * (1e-3 if units[names.index("time")] == "ms" else 1.0)
        if channels is None and all(c in cols for c in "xyz"):
            channels = ["x", "y", "z"]
    else:
        raise ValueError(f"{path}: unknown trajectory format '{suffix}'; expected .csv or .npz.")
    channels = channels or sorted(cols)
    missing = [c for c in channels if c not in cols]
    if missing:
        raise ValueError(f"{path}: missing channel(s) {missing}; available: {sorted(cols)}.")
    parts = [np.asarray(cols[c], float).reshape(len(cols[c]), -1) for c in channels]
    if len({p.shape[0] for p in parts}) != 1:
        raise ValueError(f"{path}: channels {channels} have different lengths {[p.shape[0] for p in parts]}.")
    y = np.concatenate(parts, axis=1)
    if y.shape[0] < 3:
        raise ValueError(f"{path}: needs at least 3 samples, got {y.shape[0]}.")
    if not np.all(np.isfinite(y)):
        raise ValueError(f"{path}: channels {channels} contain non-finite values.")
    if dt is None:
        if t is None:
            raise ValueError(f"{path}: no time column or array; pass --dt.")
        step = np.diff(np.asarray(t, float))
        if np.any(step <= 0) or np.ptp(step) > 1e-3 * np.mean(step):
            raise ValueError(f"{path}: time must be strictly increasing and uniformly sampled.")
        dt = float(np.mean(step))
    return y, float(dt), channels


def _fit_dmp(args) -> int:
    import jax.numpy as jnp
    import numpy as np

    from jaxskill import dmp

    channels = [c for c in args.channels.split(",") if c] if args.channels else None
    y, dt, names = _read_trajectory(args.trajectory, channels, args.dt)
    model = dmp.fit(jnp.asarray(y), dt, n_basis=args.n_basis, formulation=args.formulation, method=args.method,
                    reg=args.reg)
    x, _, _ = dmp.rollout(model, y.shape[0], dt)
    rmse = np.sqrt(np.mean((np.asarray(x) - y) ** 2, axis=0))
    out = Path(args.out) if args.out else Path(args.trajectory).with_suffix(".dmp.npz")
    dmp.save(model, out, channels=np.asarray(names), dt=np.asarray(dt), rmse=rmse)
    print(f"{args.trajectory}: {y.shape[0]} samples x {y.shape[1]} dims ({', '.join(names)}) at dt {dt:g} s; "
          f"{args.formulation} DMP, {args.n_basis} kernels ({args.method}), duration {float(model.tau):.3f} s")
    print("reproduction RMSE per dim: " + ", ".join(f"{v:.4g}" for v in rmse))
    print(f"model: {out} (jaxskill.dmp.load)")
    return 0


def _tune(args) -> int:
    import json

    import jax

    from jaxskill import io, pipeline, plot

    out = _timestamped_out(args.out)
    n_test, n_train, steps = (8, 2, 4) if args.quick else (args.test, args.train, args.steps)
    print(f"band skill (demonstration -> DMP), then tuning for the {args.band:g} lb band ...", flush=True)
    key = jax.random.PRNGKey(args.seed)
    sk = pipeline.band_skill(jax.random.fold_in(key, 1))
    runner = pipeline.BandRunner(sk)
    rows, runs, info = pipeline.band_generalization(runner, jax.random.fold_in(key, 2), pounds=args.band,
                                                    n_train=n_train, n_test=n_test, steps=steps,
                                                    learning_rate=args.lr)
    t = [i * sk.dt for i in range(sk.reference.shape[0])]
    plot.admittance_tracking(t, sk.path, runs, path=out / "generalization.png")
    res = {"band_lb": args.band, "seed": args.seed, "profiles": rows, "tuning": info}
    io.atomic_write(out / "results.json", lambda tmp: Path(tmp).write_text(json.dumps(res, indent=2)))
    print(f"{'profile':<22}{'success':>8}{'min margin mm':>15}{'peak F N':>10}{'mean K N/m':>12}{'zeta':>6}")
    for name, r in rows.items():
        print(f"{name:<22}{r['success_rate']:>8.0%}{r['margin_mm_min']:>15.1f}{r['peak_band_force_N']:>10.1f}"
              f"{r['mean_stiffness_N_per_m']:>12.0f}{r['damping_ratio']:>6.2f}")
    print(f"wrote {out / 'results.json'} and {out / 'generalization.png'}")
    return 0


_ROOT = Path(__file__).resolve().parents[1]


def _scripts(folder, only):
    d = _ROOT / folder
    found = sorted(p for p in d.glob("*.py") if not p.name.startswith("_")) if d.is_dir() else []
    if not found:
        raise FileNotFoundError(f"no {folder}/*.py scripts found under {_ROOT} (run from a source checkout).")
    if only:
        names = {p.stem: p for p in found}
        bad = [n for n in only if n not in names]
        if bad:
            raise ValueError(f"unknown {folder} script(s) {bad}; available: {sorted(names)}.")
        found = [names[n] for n in only]
    return found


def _run_script(cmd) -> tuple[int, float]:
    import os
    import subprocess
    import time

    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(_ROOT)] + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else []))
    t0 = time.perf_counter()
    rc = subprocess.call(cmd, cwd=_ROOT, env=env)
    return rc, time.perf_counter() - t0


def _leaves(d, prefix=""):
    """Numeric scalar leaves of a results dict, depth-first (for the summary table)."""
    for k, v in d.items():
        if isinstance(v, dict):
            yield from _leaves(v, f"{prefix}{k}.")
        elif isinstance(v, (int, float)) and not isinstance(v, bool):
            yield f"{prefix}{k}", v


def _experiments(args) -> int:
    import json

    from jaxskill import io

    out = Path(args.out)
    rows = []
    for script in _scripts("experiments", args.only):
        dest = out / script.stem
        cmd = [sys.executable, str(script), "--out", str(dest)] + (["--quick"] if args.quick else [])
        print(f"== {script.stem}: {' '.join(cmd[1:])}", flush=True)
        rc, secs = _run_script(cmd)
        res_file = dest / "results.json"
        summary = {}
        if rc == 0 and res_file.exists():
            try:
                summary = dict(list(_leaves(json.loads(res_file.read_text())))[: args.fields])
            except (ValueError, AttributeError) as err:
                summary = {"unreadable results.json": str(err)}
        rows.append({"experiment": script.stem, "rc": rc, "seconds": round(secs, 1),
                     "results": str(res_file) if res_file.exists() else None, "summary": summary})
    lines = ["| experiment | status | wall s | results.json | first numeric results |", "|---|---|---|---|---|"]
    for r in rows:
        first = "; ".join(f"{k} = {v:.4g}" if isinstance(v, float) else f"{k} = {v}" for k, v in r["summary"].items())
        status = "ok" if r["rc"] == 0 else f"failed (rc {r['rc']})"
        lines.append(f"| {r['experiment']} | {status} | "
                     f"{r['seconds']:.0f} | {r['results'] or '-'} | {first} |")
    table = "\n".join(lines)
    io.atomic_write(out / "summary.md", lambda tmp: Path(tmp).write_text(table + "\n"))
    io.atomic_write(out / "summary.json", lambda tmp: Path(tmp).write_text(json.dumps(rows, indent=2)))
    print(table)
    print(f"wrote {out / 'summary.md'} and {out / 'summary.json'}")
    return 0 if all(r["rc"] == 0 for r in rows) else 1


def _bench(args) -> int:
    rows = []
    extra = list(args.extra)[1:] if list(args.extra)[:1] == ["--"] else list(args.extra)
    for script in _scripts("benchmarks", args.only):
        print(f"== {script.stem} {' '.join(extra)}", flush=True)
        rc, secs = _run_script([sys.executable, str(script)] + extra)
        rows.append((script.stem, rc, secs))
    print(f"{'benchmark':<18}{'status':>10}{'wall s':>8}")
    for name, rc, secs in rows:
        status = "ok" if rc == 0 else f"rc {rc}"
        print(f"{name:<18}{status:>10}{secs:>8.0f}")
    return 0 if all(rc == 0 for _, rc, _ in rows) else 1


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

    pl = sub.add_parser("pipeline", help="seed 000 end to end on the built-in synthetic human",
                        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
                        description="Perturbation experiment -> endpoint impedance identification -> sEMG-to-"
                                    "stiffness map -> elastic-band demonstration (noisy camera path + sEMG) -> "
                                    "DMP of motion and stiffness -> reproduction on the UR5 in MJX with the 10 lb "
                                    "band -> generalization to a heavier band with the original, doubled and "
                                    "gradient-tuned stiffness. Writes OUT/report.md, OUT/results.json and the "
                                    "figures (jaxskill.pipeline).")
    pl.add_argument("--seed", type=int, default=0, help="PRNG seed of every random draw")
    pl.add_argument("--band", type=float, default=20.0, help="generalization band rating, pounds")
    pl.add_argument("--out", default=None, help="output folder (default runs/<timestamp>)")
    pl.add_argument("--quick", action="store_true",
                    help="small sizes: 1 trial of 15 s per level, 8 variations, 4 Adam steps on 2")
    pl.set_defaults(func=_pipeline)

    f = sub.add_parser("fit-dmp", help="fit a DMP to a trajectory and write it as .npz",
                       formatter_class=argparse.ArgumentDefaultsHelpFormatter,
                       description="Fit one DMP (jaxskill.dmp.fit) to a trajectory: a jaxskill recording (.npz or "
                                   ".csv; default channels: the endpoint position), a CSV with a header row "
                                   "('name [unit]', a 'time' column or --dt) or an .npz of named arrays (a 'time' "
                                   "array or --dt). Writes the model (jaxskill.dmp.load) with the channel names, "
                                   "dt and the reproduction RMSE.")
    f.add_argument("trajectory", help="a .csv or .npz file")
    f.add_argument("--channels", default=None,
                   help="comma-separated column / array names (default: x,y,z or position, else all)")
    f.add_argument("--dt", type=float, default=None, help="sample period, s (default: from the time column)")
    f.add_argument("--n-basis", type=int, default=50, help="kernels")
    f.add_argument("--formulation", choices=["park", "ijspeert", "movement_primitives"], default="park")
    f.add_argument("--method", choices=["ridge", "lwr"], default="ridge")
    f.add_argument("--reg", type=float, default=0.0, help="ridge regularization")
    f.add_argument("--out", default=None, help="output .npz (default TRAJECTORY.dmp.npz)")
    f.set_defaults(func=_fit_dmp)

    tu = sub.add_parser("tune", help="tune the elastic-band stiffness for a heavier band (MJX, Adam)",
                        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
                        description="Learn the band skill from a synthetic demonstration, then tune its stiffness "
                                    "DMP (per-axis scale, goal, forcing weights) and admittance damping by Adam "
                                    "through batched MJX rollouts (jaxskill.tune) on training variations of the "
                                    "heavier band; evaluate the original, doubled and tuned profiles on held-out "
                                    "variations. Writes OUT/results.json and OUT/generalization.png.")
    tu.add_argument("--band", type=float, default=20.0, help="band rating, pounds")
    tu.add_argument("--train", type=int, default=8, help="training variations")
    tu.add_argument("--test", type=int, default=32, help="held-out variations")
    tu.add_argument("--steps", type=int, default=20, help="Adam steps")
    tu.add_argument("--lr", type=float, default=0.1, help="Adam learning rate")
    tu.add_argument("--seed", type=int, default=0)
    tu.add_argument("--out", default=None, help="output folder (default runs/<timestamp>)")
    tu.add_argument("--quick", action="store_true", help="2 training, 8 held-out variations, 4 steps")
    tu.set_defaults(func=_tune)

    e = sub.add_parser("experiments", help="run experiments/*.py and summarize their results.json",
                       formatter_class=argparse.ArgumentDefaultsHelpFormatter,
                       description="Run each experiments/*.py script (or those named by --only) with --out "
                                   "OUT/<name> (and --quick), one after another, then write OUT/summary.md and "
                                   "OUT/summary.json: status, wall time and the first numeric entries of each "
                                   "one's results.json. Needs a source checkout.")
    e.add_argument("--out", default="runs/experiments", help="output folder")
    e.add_argument("--quick", action="store_true", help="pass --quick to every script (CI sizes)")
    e.add_argument("--only", nargs="+", default=None, metavar="NAME", help="run only these (script stems)")
    e.add_argument("--fields", type=int, default=6, help="numeric results shown per experiment")
    e.set_defaults(func=_experiments)

    bn = sub.add_parser("bench", help="run benchmarks/*.py",
                        description="Run each benchmarks/*.py script (or those named by --only) one after "
                                    "another and print a status table; arguments after -- go to every script. "
                                    "benchmarks/pinn.py needs the [bench] extra (PyTorch). Needs a source checkout.")
    bn.add_argument("--only", nargs="+", default=None, metavar="NAME", help="run only these (script stems)")
    bn.add_argument("extra", nargs=argparse.REMAINDER, help="arguments passed to each script (after --)")
    bn.set_defaults(func=_bench)
    return p


_SHARDED = {"pipeline", "tune"}  # batched MJX rollouts: one XLA:CPU device per core


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    use_fast_cpu_flags(host_devices=-1 if args.command in _SHARDED else None)
    try:
        return args.func(args)
    except (ValueError, FileNotFoundError, IsADirectoryError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
