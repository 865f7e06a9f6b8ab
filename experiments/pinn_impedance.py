r"""Srivastava's impedance estimators on synthetic humans: the Table II and Table III analogs.

Windows from a synthetic population by the thesis's protocol (6 static poses x low/high co-contraction x
10/5 trials of 18 pulses, plus 5 dynamic trials; jaxskill.synth.pinn_windows), QC-gated. The training subjects'
windows are split 80/10/10 (train / validation / held-out windows); further subjects are held out
entirely. Table II: TCN-MLP, TCN-PINN (lambda = 0) and TCN-PINN (lambda = 0.4) trained on static trials
and on static + dynamic trials; Table III: TCN-MLP on input subsets (static trials). Each configuration is
trained on the true parameters and, for Table II, also on the OLS estimates the thesis used as targets;
metrics (eq. 9-11) are against the same kind of target, on held-out windows and on held-out subjects.

Every configuration is checkpointed (orbax) and recorded in OUT/results/<name>.json as it finishes, so an
interrupted run picks up where it stopped; OUT/results.json collects them with the run's sizes. The full
size trains 15 networks of up to 300 epochs: hours on a laptop CPU, minutes on a GPU; --quick is the CI
size. With --jobs N, N worker processes make the windows (subjects shared out), then train N
configurations at once.

    python experiments/pinn_impedance.py [--quick] [--subjects N] [--test-subjects M] [--jobs N] [--out DIR]
    python experiments/pinn_impedance.py --report --out DIR   # the tables of DIR/results (e.g. copied from a GPU)

The thesis's own regime (one subject, OLS targets; benchmarks/BENCHMARKS.md has three seeds of it):

    python experiments/pinn_impedance.py --subjects 1 --test-subjects 1 --targets ols --no-ablation \
        --configs pinn-all-ols pinn0-all-ols --jobs 2
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
from pathlib import Path

from jaxskill.platform import use_fast_cpu_flags

use_fast_cpu_flags(mjx=False)  # networks only: XLA's fusion emitters train them faster

import jax  # noqa: E402
import numpy as np

from jaxskill.pinn.models import TARGETS as ALL  # noqa: E402  (eq. 8 trains all three estimates)

# Srivastava 2025 Table II / III: (M nMAE, M R2, D nMAE, D R2, K nMAE, K R2, mean nMAE), one subject, OLS targets
PAPER_TABLE2 = {
    ("mlp", "static"): (0.380, 0.408, 0.355, 0.714, 0.339, 0.568, 0.358),
    ("mlp", "all"): (0.368, 0.438, 0.369, 0.672, 0.379, 0.437, 0.372),
    ("pinn0", "static"): (0.377, 0.410, 0.431, 0.444, 0.352, 0.495, 0.387),
    ("pinn", "static"): (0.387, 0.419, 0.351, 0.636, 0.246, 0.807, 0.328),
    ("pinn0", "all"): (0.388, 0.288, 0.444, 0.411, 0.377, 0.389, 0.403),
    ("pinn", "all"): (0.378, 0.451, 0.346, 0.725, 0.261, 0.747, 0.328),
}
PAPER_TABLE3 = {
    ("axis",): (0.572, -0.113, 0.621, 0.008, 0.560, -0.142, 0.584),
    ("emg", "axis"): (0.428, 0.287, 0.499, 0.384, 0.443, 0.336, 0.456),
    ("joints", "axis"): (0.344, 0.537, 0.358, 0.690, 0.413, 0.387, 0.372),
    ("emg", "joints", "axis"): (0.380, 0.408, 0.355, 0.714, 0.339, 0.568, 0.358),
}
# key -> (label, kind, lambda, physics form of eq. 8, the estimates eq. 8 trains). The thesis has neither of the
# last two rows: "pinnrow" reconstructs the force from the 3-D motion with predicted off-axis entries
# (jaxskill.pinn.models.reconstructed_force); "pinnmk" lets eq. 8 train M and K only (its optimum for D lies
# furthest from the true damping, benchmarks/BENCHMARKS.md)
MODELS = {"mlp": ("TCN-MLP", "mlp", 0.0, "axis", ALL), "pinn0": ("TCN-PINN (lambda = 0)", "pinn", 0.0, "axis", ALL),
          "pinn": ("TCN-PINN (lambda > 0)", "pinn", 0.4, "axis", ALL),
          "pinnrow": ("TCN-PINN (lambda > 0, row eq. 8)", "pinn", 0.4, "row", ALL),
          "pinnmk": ("TCN-PINN (lambda > 0, eq. 8 on M, K)", "pinn", 0.4, "axis", ("M", "K"))}
TRAIN_ORDER = ("pinn", "pinn0", "mlp", "pinnmk", "pinnrow")  # the headline comparison first
FULL_SIZE_ONLY = ("pinnmk", "pinnrow")  # not in --quick (CI): the thesis's Table II only


def configurations(targets, ablation: bool, *, extras: bool = True, **train):
    """name -> (TrainConfig, data, table key), in the order they are trained: Table II on the first target
    kind (static + dynamic first, so the headline comparison is done first), the Table III ablations, then
    Table II on the other target kinds."""
    from jaxskill.pinn.training import TrainConfig

    def table2(tgt):
        return {f"{key}-{data}-{tgt}": (TrainConfig(kind=MODELS[key][1], lam_max=MODELS[key][2],
                                                    physics=MODELS[key][3], physics_params=MODELS[key][4],
                                                    targets=tgt, **train), data, ("II", key, data))
                for data in ("all", "static") for key in TRAIN_ORDER if extras or key not in FULL_SIZE_ONLY}

    out = table2(targets[0])
    if ablation:
        for groups in list(PAPER_TABLE3)[:-1]:  # the complete input set is Table II's first row
            out[f"mlp-{'+'.join(groups)}-{targets[0]}"] = (
                TrainConfig(kind="mlp", groups=groups, lam_max=0.0, targets=targets[0], **train), "static",
                ("III", groups, "static"))
    for tgt in targets[1:]:
        out.update(table2(tgt))
    return out


def _population(args):
    from jaxskill.pinn import dataset
    from jaxskill.synth import human, pinn_windows

    proto = (pinn_windows.Protocol(poses=(0, 3), reps_low=3, reps_high=2, reps_dynamic=2) if args.quick
             else pinn_windows.Protocol())
    subjects = human.sample_population(jax.random.PRNGKey(args.seed), args.subjects + args.test_subjects,
                                       n_channels=dataset.N_EMG)
    return subjects, proto


def _make_windows(args, first: int, stop: int, path: Path):
    """Windows of subjects ``first .. stop - 1`` into ``path`` (a worker's share of the population)."""
    from jaxskill.pinn import dataset
    from jaxskill.synth import pinn_windows

    subjects, proto = _population(args)
    part = jax.tree.map(lambda a: a[first:stop], subjects)
    dataset.save(pinn_windows.make_dataset(jax.random.PRNGKey(args.seed + 1), part, proto, first_subject=first), path)


def build_windows(args, out: Path):
    """All windows (cached in OUT/windows.npz with the arguments that made them); with ``--jobs N`` the
    subjects are shared out to N worker processes (windows are keyed by subject id, so the set is the same)."""
    from jaxskill.io import atomic_write
    from jaxskill.pinn import dataset

    spec = {"subjects": args.subjects, "test_subjects": args.test_subjects, "seed": args.seed,
            "quick": args.quick}
    cache, meta = out / "windows.npz", out / "windows.json"
    if cache.is_file() and meta.is_file() and json.loads(meta.read_text()) == spec:
        return dataset.load(cache)
    n = args.subjects + args.test_subjects
    jobs = max(1, min(args.windows_jobs or args.jobs, n))
    if jobs == 1:
        _make_windows(args, 0, n, cache)
    else:
        bounds = np.linspace(0, n, jobs + 1).round().astype(int)
        parts = [out / f"windows-{a}-{b}.npz" for a, b in zip(bounds[:-1], bounds[1:])]
        env = dict(os.environ, **({"JAX_PLATFORMS": "cpu"} if args.windows_on_cpu else {}))
        _run_workers([[*_common_args(args), "--windows-worker", str(a), str(b), str(path)]
                      for a, b, path in zip(bounds[:-1], bounds[1:], parts)], jobs, env, "windows")
        dataset.save(dataset.concatenate([dataset.load(p) for p in parts]), cache)
        for p in parts:
            p.unlink()
    atomic_write(meta, lambda tmp: Path(tmp).write_text(json.dumps(spec)))
    return dataset.load(cache)


def splits(ws, n_train_subjects: int, seed: int):
    """QC-passed windows -> train / val / held-out windows of the training subjects, held-out subjects."""
    ok = ws.select(ws.qc)
    inside = ok.select(ok.subject < n_train_subjects)
    idx = np.random.default_rng(seed).permutation(len(inside))
    a, b = int(0.8 * len(idx)), int(0.9 * len(idx))
    return (inside.select(np.sort(idx[:a])), inside.select(np.sort(idx[a:b])), inside.select(np.sort(idx[b:])),
            ok.select(ok.subject >= n_train_subjects))


def _metrics_dict(m):
    mae, nmae, r2 = (np.asarray(v, float) for v in (m.mae, m.nmae, m.r2))
    return {"mae": mae.tolist(), "nmae": nmae.tolist(), "r2": r2.tolist(), "mean_nmae": float(nmae.mean())}


def _keep(data):
    return (lambda s: s.select(~s.dynamic)) if data == "static" else (lambda s: s)


def train_one(args, name, cfg, data, sets, out: Path):
    """Train one configuration, evaluate it and write OUT/results/<name>.json (atomically)."""
    from jaxskill.io import atomic_write
    from jaxskill.pinn import training

    train, val, test_windows, test_subjects = (_keep(data)(s) for s in sets)
    res = training.fit(train, val, cfg, checkpoint_dir=out / "checkpoints" / name,
                       checkpoint_every=args.checkpoint_every)
    m_win, _ = training.evaluate(res.model, res.state, res.norm, test_windows, cfg.targets)
    m_sub, _ = training.evaluate(res.model, res.state, res.norm, test_subjects, cfg.targets)
    result = {"config": dataclasses.asdict(cfg), "data": data, "epochs": res.epochs, "best_epoch": res.best_epoch,
              "seconds": res.seconds, "n_train": len(train), "device": str(jax.devices()[0]),
              "held_out_windows": _metrics_dict(m_win), "held_out_subjects": _metrics_dict(m_sub),
              "history": res.history}
    if name == args.estimator:
        training.save_estimator(out / "estimator", res, cfg, {"name": name, "results": result["held_out_subjects"]})
    path = out / "results" / f"{name}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(path, lambda tmp: Path(tmp).write_text(json.dumps(result, indent=1)))
    return result


def _read_results(out: Path) -> dict:
    return {p.stem: json.loads(p.read_text()) for p in sorted((out / "results").glob("*.json"))}


def _common_args(args):
    return [sys.executable, str(Path(__file__).resolve()), "--out", str(args.out), "--subjects", str(args.subjects),
            "--test-subjects", str(args.test_subjects), "--epochs", str(args.epochs), "--patience",
            str(args.patience), "--seed", str(args.seed), "--checkpoint-every", str(args.checkpoint_every),
            "--targets", *args.targets, "--estimator", args.estimator, *(["--quick"] if args.quick else []),
            *(["--no-ablation"] if args.no_ablation else [])]


def _run_workers(commands, jobs: int, env, what: str):
    """Run worker processes, ``jobs`` at a time; each one's output goes to OUT/logs; a failure is an error."""
    import subprocess
    from concurrent.futures import ThreadPoolExecutor

    from tqdm.auto import tqdm

    logs = Path(commands[0][commands[0].index("--out") + 1]) / "logs"
    logs.mkdir(parents=True, exist_ok=True)

    def one(i_cmd):
        i, cmd = i_cmd
        log = logs / f"{what}-{i}.log"
        with open(log, "w") as f:
            rc = subprocess.run(cmd, stdout=f, stderr=subprocess.STDOUT, env=env).returncode
        return rc, log

    failed = []
    with ThreadPoolExecutor(jobs) as pool, tqdm(total=len(commands), desc=f"{what} workers") as bar:
        for rc, log in pool.map(one, enumerate(commands)):
            bar.update(1)
            if rc:
                failed.append(str(log))
    if failed:
        raise RuntimeError(f"{len(failed)} {what} worker(s) failed; see {', '.join(failed)}.")


def run(args):
    from jaxskill import plot
    from jaxskill.pinn import training

    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    train_kw = dict(max_epochs=args.epochs, patience=args.patience, warmup_epochs=args.warmup, seed=args.seed)
    configs = configurations(args.targets, not args.no_ablation, extras=not args.quick, **train_kw)
    if args.estimator not in configs:
        raise SystemExit(f"--estimator {args.estimator}: not a configuration of this run; known: {list(configs)}")
    if args.configs:
        unknown = sorted(set(args.configs) - set(configs))
        if unknown:
            raise SystemExit(f"unknown configuration(s) {unknown}; known: {list(configs)}")
        configs = {k: v for k, v in configs.items() if k in args.configs}
    ws = build_windows(args, out)
    sets = splits(ws, args.subjects, args.seed)
    todo = [name for name in configs if name not in _read_results(out)]
    if args.jobs > 1 and len(todo) > 1:
        # one process per configuration, several at once: the small networks leave a GPU (or the cores) idle
        env = dict(os.environ, XLA_PYTHON_CLIENT_PREALLOCATE="false",
                   XLA_PYTHON_CLIENT_MEM_FRACTION=f"{0.9 / args.jobs:.3f}")
        _run_workers([[*_common_args(args), "--configs", name, "--worker"] for name in todo], args.jobs, env,
                     "training")
    else:
        for name in todo:
            cfg, data, _ = configs[name]
            train_one(args, name, cfg, data, sets, out)
    if args.worker:
        return None, None
    results = {k: v for k, v in _read_results(out).items() if k in configs}
    plot.loss_curves({k: r["history"] for k, r in results.items()}, path=out / "loss_curves.png")
    estimator = out / "estimator"
    if estimator.is_dir():
        model, state, norm, meta = training.load_estimator(estimator)
        held = sets[3]
        pred = training.predict(model, state, norm, held.x)
        plot.parity(pred, held.targets(meta["config"]["targets"]),
                    title=f"{meta.get('name', args.estimator)}, held-out subjects", path=out / "parity_pinn.png")
    train, val, test_windows, test_subjects = sets
    info = {"windows": len(ws), "qc_passed": int(ws.qc.sum()), "train": len(train), "val": len(val),
            "held_out_windows": len(test_windows), "held_out_subject_windows": len(test_subjects),
            "device": str(jax.devices()[0])}
    return results, info


def _row(label, vals):
    return f"{label:<34}" + "".join(f"{v:>7.3f} /{w:>7.3f}" for v, w in zip(vals[0:6:2], vals[1:6:2])) + \
        f"{vals[6]:>9.3f}"


def _ours(r, where):
    m = r[where]
    return [x for i in range(3) for x in (m["nmae"][i], m["r2"][i])] + [m["mean_nmae"]]


def tables(results, args):
    head = f"{'':<34}{'M nMAE / R2':>16}{'D nMAE / R2':>16}{'K nMAE / R2':>16}{'mean':>9}"
    lines = []
    for tgt in args.targets:
        lines += ["", f"Table II analog, targets = {tgt} parameters (thesis: one subject, OLS targets)", head]
        for data in ("static", "all"):
            for key, (label, *_) in MODELS.items():
                name = f"{key}-{data}-{tgt}"
                d = "static" if data == "static" else "static+dynamic"
                if (key, data) in PAPER_TABLE2:
                    lines.append(_row(f"paper {label}, {d}", PAPER_TABLE2[(key, data)]))
                elif name in results:
                    lines.append(f"{label}, {d}")
                if name in results:
                    lines.append(_row("  ours, held-out windows", _ours(results[name], "held_out_windows")))
                    lines.append(_row("  ours, held-out subjects", _ours(results[name], "held_out_subjects")))
    if not args.no_ablation:
        lines += ["", f"Table III analog, TCN-MLP on static trials, targets = {args.targets[0]}", head]
        for groups, paper in PAPER_TABLE3.items():
            name = (f"mlp-static-{args.targets[0]}" if len(groups) == 3
                    else f"mlp-{'+'.join(groups)}-{args.targets[0]}")
            lines.append(_row(f"paper {' + '.join(groups)}", paper))
            if name in results:
                lines.append(_row("  ours, held-out windows", _ours(results[name], "held_out_windows")))
                lines.append(_row("  ours, held-out subjects", _ours(results[name], "held_out_subjects")))
    return "\n".join(lines)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true",
                        help="CI size: 3 + 1 subjects, 2 poses x 5 trials + 2 dynamic, 6 epochs, true targets only")
    parser.add_argument("--subjects", type=int, default=None, help="training subjects (default 8; quick 3)")
    parser.add_argument("--test-subjects", type=int, default=None, help="held-out subjects (default 4; quick 1)")
    parser.add_argument("--epochs", type=int, default=None, help="maximum epochs (default 300; quick 6)")
    parser.add_argument("--patience", type=int, default=30, help="early-stopping patience in epochs")
    parser.add_argument("--targets", nargs="+", choices=("true", "ols"), default=None,
                        help="targets to train on (default: true ols; quick: true)")
    parser.add_argument("--no-ablation", action="store_true", help="skip the Table III input ablations")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("runs/pinn_impedance"), help="output folder")
    parser.add_argument("--configs", nargs="+", default=None, metavar="NAME",
                        help="train only these configurations (e.g. pinn-all-true mlp-static-ols)")
    parser.add_argument("--jobs", type=int, default=1,
                        help="worker processes: windows made N subjects at a time, N configurations trained at once "
                             "(they share the GPU or the cores)")
    parser.add_argument("--windows-jobs", type=int, default=None,
                        help="worker processes for the windows alone (default: --jobs); e.g. one per core")
    parser.add_argument("--windows-on-cpu", action="store_true",
                        help="make the windows on the CPU even where there is a GPU (with --jobs > 1)")
    parser.add_argument("--checkpoint-every", type=int, default=5, help="epochs between checkpoints")
    parser.add_argument("--report", action="store_true",
                        help="print the tables from OUT/results (a finished, interrupted or copied run); trains "
                             "nothing and makes no windows")
    parser.add_argument("--estimator", default=None, metavar="NAME",
                        help="the configuration whose trained network is saved as OUT/estimator, loadable with "
                             "jaxskill.pinn.load_estimator (default pinn-all-<first target>)")
    parser.add_argument("--windows-worker", nargs=3, default=None, help=argparse.SUPPRESS)
    parser.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    args.subjects = args.subjects or (3 if args.quick else 8)
    args.test_subjects = args.test_subjects or (1 if args.quick else 4)
    args.epochs = args.epochs or (6 if args.quick else 300)
    args.warmup = max(1, args.epochs // 10) if args.quick else 30
    args.targets = args.targets or (["true"] if args.quick else ["true", "ols"])
    args.estimator = args.estimator or f"pinn-all-{args.targets[0]}"
    from jaxskill.io import atomic_write

    if args.windows_worker:
        first, stop, path = args.windows_worker
        _make_windows(args, int(first), int(stop), Path(path))
        return None
    if args.report:
        results = _read_results(args.out)
        if not results:
            raise SystemExit(f"--report: no results in {args.out / 'results'} (expected <name>.json files).")
        print(f"{len(results)} configurations from {args.out / 'results'}: {', '.join(results)}")
        print(tables(results, args))
        return {"results": results}
    t0 = time.perf_counter()
    results, info = run(args)
    if info is None:  # a --worker: it trained its configuration; the parent makes the tables
        return None
    text = tables(results, args)
    summary = (f"{info['windows']} windows ({info['qc_passed']} pass QC); train {info['train']}, val {info['val']}, "
               f"held-out windows {info['held_out_windows']}, held-out subjects' windows "
               f"{info['held_out_subject_windows']}; {info['device']}; {time.perf_counter() - t0:.0f} s")
    print(summary)
    print(text)
    atomic_write(args.out / "tables.txt", lambda tmp: Path(tmp).write_text(summary + "\n" + text + "\n"))
    atomic_write(args.out / "results.json",
                 lambda tmp: Path(tmp).write_text(json.dumps({"info": info, "results": results}, indent=1)))
    return {"results": results, "info": info}


if __name__ == "__main__":
    main()
