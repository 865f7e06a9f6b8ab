"""The ``jaxskill`` command.

Subcommands:
    pipeline     Zhang et al. 2025 end to end on the built-in synthetic human: identification, sEMG map, band
                 demonstration, DMP, MJX reproduction (10 lb) and generalization (20 lb: original, doubled,
                 tuned stiffness); writes report.md, results.json and the figures
    simulate     write a synthetic perturbation recording (.npz or .csv, and a ROS 2 bag with --bag) of the
                 built-in or a sampled human
    identify     identify per-axis endpoint impedance from a recording (jaxskill .npz/.csv, ROS bag, C3D, CSV
                 export); writes per-window and per-axis CSV tables, plots and the import report
    fit-dmp      fit a DMP to a trajectory (.csv/.npz, a ROS bag, C3D); writes .npz and the reproduction plot
    tune         tune the elastic-band stiffness profile for a heavier band by gradient through MJX
    train-pinn   train a TCN-PINN or TCN-MLP impedance estimator (Srivastava 2025) on windows; writes an orbax estimator
    experiments  run the experiments/*.py scripts and collect a summary table of their results.json
    bench        run the benchmarks/*.py scripts

Run `jaxskill COMMAND --help` for a command's options.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .platform import use_fast_cpu_flags


def _simulate(args) -> int:
    import jax
    import jax.numpy as jnp

    from jaxskill import io
    from jaxskill.synth import human, perturb, trials

    key = jax.random.PRNGKey(args.seed)
    k_subj, k_sched, k_trial = jax.random.split(key, 3)
    arm = human.default_subject() if args.subject is None else jax.tree.map(
        lambda x: x[args.subject], human.sample_population(k_subj, args.subject + 1))
    if args.protocol == "sin2":
        sched = perturb.sin2_schedule(k_sched, args.duration, args.fs)
    else:
        sched = perturb.force_pulse_schedule(k_sched, args.duration, args.fs)
    bag_rates = None
    if args.bag:
        from jaxskill.io import DEVICE_RATES

        bag_rates = {**DEVICE_RATES, **{k: float(v) for k, v in _kv_list(args.bag_rates or "", "bag-rates").items()}}
        bag_offsets = {k: float(v) for k, v in _kv_list(args.bag_offsets or "", "bag-offsets").items()}
    emg_fs = bag_rates["emg"] if bag_rates and bag_rates["emg"] != args.fs else None
    rec = trials.simulate_perturbation_trial(k_trial, arm, jnp.asarray(human.POSTURE_ZHANG2025),
                                             args.cocontraction, sched, emg_fs=emg_fs)
    out = Path(args.out)
    if args.bag:
        from jaxskill.io import to_rosbag

        to_rosbag(rec, args.bag, rates=bag_rates, offsets=bag_offsets, overwrite=True)
        print(f"wrote ROS 2 bag {args.bag}: " + ", ".join(f"{k} {v:g} Hz" for k, v in bag_rates.items())
              + "".join(f"; {k} clock {v * 1e3:+g} ms" for k, v in bag_offsets.items()))
    (io.save_csv if out.suffix.lower() == ".csv" else io.save_npz)(rec, out)
    print(f"wrote {out} ({args.protocol}, {args.duration:g} s at {args.fs:g} Hz, co-contraction "
          f"{args.cocontraction:g}); true diag K = {[round(float(k), 1) for k in rec.truth_K.diagonal()]} N/m")
    return 0


# ---- import sources shared by identify and fit-dmp

_IMPORT_HELP = """\
RECORDING may be:
  a jaxskill recording   .npz, or .csv in the jaxskill.io layout (events and protocol in <stem>.json)
  a ROS 1 / ROS 2 bag    a .bag file, a rosbag2 directory (or its .db3/.mcap file): WrenchStamped -> force,
                         PoseStamped -> position, JointState -> joint angles, Float32MultiArray -> sEMG,
                         Vector3Stamped command and events (one per onset, vector = signed direction).
                         Default topics: those `jaxskill simulate --bag` writes (/ft/wrench, /tool/pose,
                         /joint_states, /emg, /perturbation/command, /perturbation/events) where present,
                         else the bag's only topic of each type.
  a C3D file             .c3d: the endpoint marker (default: the only one) and analog force Fx, Fy, Fz
  a CSV export           .csv with --map naming its columns (and --units)

--map ROLE=SOURCE[+SOURCE...],...  (also --topics / --columns) says where each stream comes from:
  bag:  --map force=/ft,position=/tool_pose,emg=/emg,events=/perturbation/events
  C3D:  --map position=hand,force=Fx+Fy+Fz,emg=EMG1+EMG2
  CSV:  --map "time=Time [ms],force=Fx+Fy+Fz,position=X (mm)+Y (mm)+Z (mm)" --units time=ms,position=mm
  or a JSON object / .json file: --map '{"time": "t", "force": ["Fx", "Fy", "Fz"]}'
Roles: force, position, joint_angles, emg, command (and events for bags; time for CSV).
--offsets SOURCE=SECONDS,... corrects a device clock known to run ahead (e.g. --offsets /emg=0.05).
--events FILE attaches perturbation onsets (CSV: onset [s] on the source clock, axis X/Y/Z, sign +-1).
An import report (rates, offsets, gaps, duplicates, out-of-order stamps, NaN) is printed and written as
import.json beside the outputs. In Python: jaxskill.io.load(RECORDING, jaxskill.io.ImportOptions(sources=...)).
"""


def _kv_list(text: str, what: str) -> dict:
    """``a=b,c=d+e`` (or a JSON object, or a .json file) -> dict; ``+`` joins several sources."""
    import json

    text = text.strip()
    if text.endswith(".json") and Path(text).exists():
        text = Path(text).read_text()
    if text.startswith("{"):
        try:
            d = json.loads(text)
        except json.JSONDecodeError as err:
            raise ValueError(f"--{what}: not a JSON object ({err}).") from None
        if not isinstance(d, dict):
            raise ValueError(f"--{what}: expected a JSON object, got {type(d).__name__}.")
        return d
    out = {}
    for item in [x for x in text.split(",") if x.strip()]:
        if "=" not in item:
            raise ValueError(f"--{what}: expected KEY=VALUE entries separated by commas, got {item!r}.")
        k, v = item.split("=", 1)
        k, v = k.strip(), v.strip()
        if not k or not v:
            raise ValueError(f"--{what}: empty key or value in {item!r}.")
        out[k] = [p.strip() for p in v.split("+")] if "+" in v else v
    return out


def _import_options(args):
    """The :class:`jaxskill.io.ImportOptions` of the import flags (see _IMPORT_HELP)."""
    from jaxskill import io

    offsets = {}
    for k, v in (_kv_list(args.offsets, "offsets") if args.offsets else {}).items():
        try:
            offsets[k] = float(v)
        except (TypeError, ValueError):
            raise ValueError(f"--offsets: {k}={v!r} is not a number of seconds.") from None
    return io.ImportOptions(sources=_kv_list(args.map, "map") if args.map else None, offsets=offsets or None,
                            units=_kv_list(args.units, "units") if args.units else None, fs=args.fs,
                            on_nan=args.on_nan, protocol=getattr(args, "protocol", None) or "",
                            events=getattr(args, "events", None))


def _report_json(rep) -> str:
    import json

    return json.dumps(rep.to_dict(), indent=1, default=float)


def _add_import_options(p, events: bool = True):
    g = p.add_argument_group("import (ROS bags, C3D, CSV exports; see above)")
    g.add_argument("--map", "--topics", "--columns", dest="map", default=None, metavar="ROLE=SRC[+SRC],...",
                   help="where each stream comes from: bag topics, C3D marker/analog labels, CSV columns")
    g.add_argument("--units", default=None, metavar="ROLE=UNIT,...", help="CSV units, e.g. time=ms,position=mm,emg=mV")
    g.add_argument("--offsets", default=None, metavar="SRC=SECONDS,...",
                   help="known clock offsets to subtract (the device's clock runs ahead by SECONDS)")
    if events:
        g.add_argument("--events", default=None, metavar="FILE",
                       help="perturbation events CSV (onset [s] on the source clock, axis, sign)")
    g.add_argument("--fs", type=float, default=None, help="main clock rate, Hz (default: the fastest stream's)")
    g.add_argument("--on-nan", choices=["raise", "interpolate"], default="raise",
                   help="NaN samples (occluded markers): fail, or bridge linearly and report")


def _default_out(path, tag):
    path = Path(path)
    base = path.parent if path.is_file() and path.suffix.lower() in (".mcap", ".db3") else path
    return base.with_name(base.name.split(".")[0] + tag) if base.suffix else base.with_name(base.name + tag)


def _identify_figures(rec, res, win, protocol):
    """(per-window K figure, force vs fitted model figure)."""
    import numpy as np

    from jaxskill import plot

    plt = plot.pyplot()
    onset = np.asarray(rec.event_time)
    axis, ok = np.asarray(res.axis), np.asarray(res.accepted)
    k = np.asarray(res.fits.K)
    fig1, axes = plt.subplots(3, 1, figsize=(7, 6.5), sharex=True)
    for a, ax in enumerate(axes):
        sel = axis == a
        ax.plot(onset[sel & ok], k[sel & ok], "o", color=f"C{a}", label="accepted")
        ax.plot(onset[sel & ~ok], k[sel & ~ok], "x", color="0.5", label="rejected (QC)")
        if np.isfinite(float(res.K[a])):
            ax.axhline(float(res.K[a]), color=f"C{a}", lw=1, label=f"mean {float(res.K[a]):.0f} N/m")
        if rec.has_truth:
            ax.axhline(float(rec.truth_K[a, a]), color="k", ls="--", lw=1, label="true")
        ax.set_ylabel(f"K{'xyz'[a]} (N/m)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="best")
    axes[0].set_title(f"per-window stiffness ({protocol})")
    axes[-1].set_xlabel("onset (s)")
    fig2, axes = plt.subplots(1, 3, figsize=(10, 3), squeeze=False)
    t = np.arange(win.force.shape[1]) / win.fs
    for a, ax in enumerate(axes[0]):
        idx = np.flatnonzero((axis == a) & ok)
        ax.set_title(f"{'XYZ'[a]}: " + (f"window {idx[0]}" if idx.size else "no accepted window"), fontsize=9)
        if idx.size:
            i = int(idx[0])
            f = res.fits
            model = (float(f.M[i]) * np.asarray(win.acc[i]) + float(f.B[i]) * np.asarray(win.vel[i])
                     + float(f.K[i]) * np.asarray(win.disp[i]) + float(f.offset[i]))
            ax.plot(t, np.asarray(win.force[i]), "k", lw=2, alpha=0.5, label="measured")
            ax.plot(t, model, f"C{a}", label=f"M a + B v + K e (r2 {float(f.r2[i]):.3f})")
            ax.legend(fontsize=7)
        ax.set_xlabel("time after onset + guard (s)")
        ax.grid(alpha=0.3)
    axes[0, 0].set_ylabel("force along the perturbation (N)")
    return fig1, fig2


def _identify(args) -> int:
    import csv
    import io as _io

    import numpy as np

    from jaxskill import identify, io, plot

    rec, rep = io.load_with_report(args.recording, _import_options(args))
    if rep is not None:
        print(rep.summary())
    protocol = args.protocol or rec.protocol
    if protocol not in identify.PROTOCOLS:
        raise ValueError(f"{args.recording}: no protocol recorded; pass --protocol sin2 or pulses.")
    if rec.event_time is None:
        raise ValueError(f"{args.recording}: no perturbation events; give an events topic (--map events=TOPIC, "
                         f"geometry_msgs/Vector3Stamped per onset) or --events FILE.")
    res = identify.identify(rec, protocol=protocol, model=args.model, discard=args.discard)
    win = identify.perturbation_windows(rec, protocol=protocol, discard=args.discard)
    fits = res.fits
    out = Path(args.out) if args.out else _default_out(args.recording, ".identify")

    def table(header, rows):
        buf = _io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(header)
        w.writerows(rows)
        return buf.getvalue()

    windows = table(["window", "onset [s]", "axis", "sign", "M [kg]", "B [N s/m]", "K [N/m]", "r2", "cond",
                     "accepted"],
                    [[i, float(rec.event_time[i]), "XYZ"[int(res.axis[i])], int(rec.event_sign[i]), float(fits.M[i]),
                      float(fits.B[i]), float(fits.K[i]), float(fits.r2[i]), float(fits.cond[i]), bool(res.accepted[i])]
                     for i in range(len(res.axis))])
    truth = ["true M [kg]", "true B [N s/m]", "true K [N/m]"] if rec.has_truth else []
    n_win = np.bincount(np.asarray(res.axis), minlength=3)
    axes = table(["axis", "n accepted", "n windows", "M [kg]", "B [N s/m]", "K [N/m]"] + truth,
                 [["XYZ"[a], int(res.count[a]), int(n_win[a]), float(res.M[a]), float(res.B[a]), float(res.K[a])]
                  + ([float(rec.truth_M[a, a]), float(rec.truth_B[a, a]), float(rec.truth_K[a, a])] if truth else [])
                  for a in range(3)])
    fig_k, fig_fit = _identify_figures(rec, res, win, protocol)
    # Everything is computed: only now is anything written (each file atomically).
    out.mkdir(parents=True, exist_ok=True)
    io.atomic_write(out / "windows.csv", lambda tmp: Path(tmp).write_text(windows))
    io.atomic_write(out / "axes.csv", lambda tmp: Path(tmp).write_text(axes))
    plot.save(fig_k, out / "k_windows.png")
    plot.save(fig_fit, out / "fits.png")
    plot.pyplot().close(fig_k)
    plot.pyplot().close(fig_fit)
    written = ["windows.csv", "axes.csv", "k_windows.png", "fits.png"]
    if rep is not None:
        text = _report_json(rep)
        io.atomic_write(out / "import.json", lambda tmp: Path(tmp).write_text(text))
        written.append("import.json")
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
    print(f"wrote {out}/: {', '.join(written)}")
    return 0


def _train_pinn(args) -> int:
    import dataclasses
    import json

    import jax
    import numpy as np

    from jaxskill import io, plot
    from jaxskill.pinn import dataset, training
    from jaxskill.synth import human, pinn_windows

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.windows is not None:
        ws = dataset.load(args.windows)
    else:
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
    print(f"report: {out / 'report.html'} (and report.md); results: {out / 'results.json'}")
    return 0


def _fit_dmp(args) -> int:
    import jax.numpy as jnp
    import numpy as np

    from jaxskill import dmp, io, plot

    channels = [c for c in args.channels.split(",") if c] if args.channels else None
    path = Path(args.trajectory)
    traj = io.load_trajectory(path, channels, _import_options(args), dt=args.dt)
    if traj.report is not None:
        print(traj.report.summary())
    y, dt, names, labels = traj.y, traj.dt, traj.channels, traj.labels
    imported = traj.report is not None
    model = dmp.fit(jnp.asarray(y), dt, n_basis=args.n_basis, formulation=args.formulation, method=args.method,
                    reg=args.reg)
    x, _, _ = dmp.rollout(model, y.shape[0], dt)
    rmse = np.sqrt(np.mean((np.asarray(x) - y) ** 2, axis=0))
    default = _default_out(path, ".dmp.npz") if imported else Path(args.trajectory).with_suffix(".dmp.npz")
    out = Path(args.out) if args.out else default
    fig_path = out.with_suffix(".png")
    fig = plot.dmp_reproduction(y, np.asarray(x), dt, labels=[str(s) for s in labels])
    dmp.save(model, out, channels=np.asarray(names), dt=np.asarray(dt), rmse=rmse)
    plot.save(fig, fig_path)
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

    out = _timestamped_out(args.out)
    n_test, n_train, steps = (8, 2, 4) if args.quick else (args.test, args.train, args.steps)
    print(f"band skill (demonstration -> DMP), then tuning for the {args.band:g} lb band ...", flush=True)
    key = jax.random.PRNGKey(args.seed)
    sk = band.learn_skill(band_demo.demonstration(jax.random.fold_in(key, 1)))
    runner = band.BandRunner(sk)
    rows, runs, info = band.band_generalization(runner, jax.random.fold_in(key, 2), pounds=args.band,
                                                n_train=n_train, n_test=n_test, steps=steps, learning_rate=args.lr)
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
    import textwrap

    p = argparse.ArgumentParser(prog="jaxskill", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="command", required=True)

    s = sub.add_parser("simulate", help="write a synthetic perturbation recording",
                       description="Simulate one perturbation trial of a synthetic human holding the robot "
                                   "handle and write it as .npz or .csv (by the extension of OUT).")
    s.add_argument("out", help="output file, .npz or .csv")
    s.add_argument("--protocol", choices=["sin2", "pulses"], default="sin2",
                   help="sin2: Zhang et al.'s position perturbations; pulses: Srivastava's 8 N force pulses")
    s.add_argument("--duration", type=float, default=30.0, help="trial length in s (default 30)")
    s.add_argument("--fs", type=float, default=1000.0, help="sample rate in Hz (default 1000)")
    s.add_argument("--cocontraction", type=float, default=0.3, help="held activation level in [0, 1]")
    s.add_argument("--subject", type=int, default=None,
                   help="index of a sampled subject (default: the built-in mean subject)")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--bag", default=None, metavar="DIR",
                   help="also write the trial as a ROS 2 bag directory, each device at its own rate "
                        "(jaxskill.io.to_rosbag; read it back with `jaxskill identify DIR`)")
    s.add_argument("--bag-rates", default=None, metavar="ROLE=HZ,...",
                   help="device rates (default force=1000,position=240,joint_angles=200,emg=2000,command=200)")
    s.add_argument("--bag-offsets", default=None, metavar="ROLE=S,...",
                   help="devices whose clock runs ahead, e.g. emg=0.05 (correct with identify --offsets /emg=0.05)")
    s.set_defaults(func=_simulate)

    i = sub.add_parser("identify", help="identify endpoint impedance from a recording",
                       formatter_class=argparse.RawDescriptionHelpFormatter,
                       description=textwrap.fill(
                                   "Window a perturbation recording (the protocol of Zhang et al. 2025 or Srivastava "
                                   "2025), fit "
                                   "f = M a + B v + K e per window, apply the QC gates and average per axis. "
                                   "Writes into OUT/: windows.csv (per window: onset, axis, sign, M, B, K, r2, "
                                   "cond, accepted), axes.csv (per axis: accepted windows, M, B, K, and the true "
                                   "values when the recording has them), k_windows.png (K per window, accepted "
                                   "and rejected), fits.png (measured force vs the fitted model, one window per "
                                   "axis) and, for imported sources, import.json (the import report). On an "
                                   "error nothing is written.", 100) + "\n\n" + _IMPORT_HELP)
    i.add_argument("recording", help="a recording: .npz/.csv (jaxskill), a ROS bag, a .c3d or a CSV export")
    i.add_argument("--protocol", choices=["sin2", "pulses"], default=None,
                   help="default: the protocol stored in the recording")
    i.add_argument("--model", choices=["mbk", "bk", "k"], default="mbk")
    i.add_argument("--discard", type=float, default=5.0, help="ignore onsets before this time, s (default 5)")
    i.add_argument("--out", default=None, help="output folder (default RECORDING.identify beside it)")
    _add_import_options(i)
    i.set_defaults(func=_identify)

    t = sub.add_parser("train-pinn", help="train a TCN-PINN / TCN-MLP impedance estimator (Srivastava 2025)",
                       formatter_class=argparse.ArgumentDefaultsHelpFormatter,
                       description="Train Srivastava's estimator of endpoint M, D, K from 245 ms windows of sEMG and "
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
                   help="a small protocol (2 poses x 5 trials + 2 dynamic per subject) instead of Srivastava's")
    t.add_argument("--kind", choices=["pinn", "mlp"], default="pinn", help="TCN-PINN (37 inputs) or TCN-MLP (25)")
    t.add_argument("--lam", type=float, default=0.4, help="final physics-loss weight lambda (eq. 6); pinn only")
    t.add_argument("--physics", choices=["axis", "row"], default="axis",
                   help="eq. 8 along the pulse axis (Srivastava 2025) or its row form from the 3-D motion (the "
                        "one that beat lambda = 0 at full size on true targets); pinn only")
    t.add_argument("--targets", choices=["true", "ols"], default="true",
                   help="train on the true impedance or on the per-window OLS estimates")
    t.add_argument("--no-dynamic", dest="dynamic", action="store_false", help="static trials only")
    t.add_argument("--epochs", type=int, default=300, help="maximum epochs")
    t.add_argument("--patience", type=int, default=30, help="early-stopping patience, epochs")
    t.add_argument("--batch-size", type=int, default=64)
    t.add_argument("--seed", type=int, default=0)
    t.set_defaults(func=_train_pinn)

    pl = sub.add_parser("pipeline", help="Zhang et al. 2025 end to end on the built-in synthetic human",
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
                                   "array or --dt), or an imported recording (a ROS bag, a .c3d, a CSV export with "
                                   "--map; the import options are those of `jaxskill identify`, see its --help; "
                                   "channels: position, force, joint_angles, command). Writes the model "
                                   "(jaxskill.dmp.load) with the channel names, dt and the reproduction RMSE, and "
                                   "the reproduction plot (demonstration vs DMP rollout) beside it as OUT.png.")
    f.add_argument("trajectory", help="a .csv or .npz file, a ROS bag, a .c3d")
    f.add_argument("--channels", default=None,
                   help="comma-separated column / array / field names (default: x,y,z or position, else all)")
    f.add_argument("--dt", type=float, default=None, help="sample period, s (default: from the time column)")
    f.add_argument("--n-basis", type=int, default=50, help="kernels")
    f.add_argument("--formulation", choices=["park", "ijspeert", "movement_primitives"], default="park")
    f.add_argument("--method", choices=["ridge", "lwr"], default="ridge")
    f.add_argument("--reg", type=float, default=0.0, help="ridge regularization")
    f.add_argument("--out", default=None, help="output .npz (default TRAJECTORY.dmp.npz); the plot goes to OUT.png")
    _add_import_options(f, events=False)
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
_NETWORKS_ONLY = {"train-pinn"}  # no MJX: XLA's fusion emitters stay on (faster for the TCN)


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    use_fast_cpu_flags(host_devices=-1 if args.command in _SHARDED else None, mjx=args.command not in _NETWORKS_ONLY)
    try:
        return args.func(args)
    except (ValueError, TypeError, FileNotFoundError, IsADirectoryError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
