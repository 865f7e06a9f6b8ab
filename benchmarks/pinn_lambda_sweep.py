"""TCN-PINN on true targets: held-out-subject nMAE for several physics weights, over seeds (CPU-sized).

Windows of a small synthetic population by ``experiments/pinn_impedance.py``'s ``--quick`` protocol (poses 0
and 3, 3 + 2 static and 2 dynamic trials per subject), its split (80/10/10 of the training subjects' windows,
further subjects held out), one TCN-PINN per (configuration, seed). Configurations: ``lam`` for each weight of
``--lams`` (eq. 8 on M, D and K) and ``lam-MK`` for each of ``--mk-lams`` (eq. 8 trains M and K only,
``TrainConfig(physics_params=("M", "K"))``) and ``lam-row`` for each of ``--row-lams`` (the row form of eq. 8,
``TrainConfig(physics="row")``). Prints one row per network and a summary table; ``--out`` keeps
the windows (reused on a rerun) and ``sweep.json``.

    PYTHONPATH=. python benchmarks/pinn_lambda_sweep.py [--subjects 4] [--test-subjects 2] [--epochs 30] [--seeds 3]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "experiments")]


def _weights(text: str) -> list[float]:
    """'0,0.4' -> [0.0, 0.4]; '' -> [] (no configuration of that kind)."""
    return [float(v) for v in text.split(",")] if text else []


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--subjects", type=int, default=4, help="training subjects")
    p.add_argument("--test-subjects", type=int, default=2, help="held-out subjects")
    p.add_argument("--epochs", type=int, default=30, help="epochs per network (no early stop)")
    p.add_argument("--seeds", type=int, default=3, help="networks per configuration (seeds 0 .. N-1)")
    p.add_argument("--lams", default="0,0.05,0.4", help="physics weights with eq. 8 on M, D, K")
    p.add_argument("--mk-lams", default="0.4", help="physics weights with eq. 8 on M and K only ('' for none)")
    p.add_argument("--row-lams", default="", help="physics weights with the row form of eq. 8 ('' for none)")
    p.add_argument("--out", default="runs/pinn_lambda_sweep", help="output folder")
    a = p.parse_args(argv)

    import numpy as np
    import pinn_impedance as exp  # pyright: ignore[reportMissingImports]  (on sys.path above; sets XLA's CPU flags)

    from jaxskill.io import atomic_write
    from jaxskill.pinn import training

    spec = argparse.Namespace(quick=True, subjects=a.subjects, test_subjects=a.test_subjects, seed=0, jobs=1,
                              windows_jobs=None, windows_on_cpu=False)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    sets = exp.splits(exp.build_windows(spec, out), a.subjects, 0)
    print("windows (train / val / held-out windows / held-out subjects):", [len(s) for s in sets], flush=True)
    configs = [(f"{lam:g}", lam, ("M", "D", "K"), "axis") for lam in _weights(a.lams)]
    configs += [(f"{lam:g}-MK", lam, ("M", "K"), "axis") for lam in _weights(a.mk_lams)]
    configs += [(f"{lam:g}-row", lam, ("M", "D", "K"), "row") for lam in _weights(a.row_lams)]
    results = {}
    for name, lam, params, physics in configs:
        for seed in range(a.seeds):
            cfg = training.TrainConfig(kind="pinn", lam_max=lam, physics_params=params, physics=physics, targets="true",
                                       max_epochs=a.epochs, patience=a.epochs, warmup_epochs=max(1, a.epochs // 10),
                                       seed=seed)
            t0 = time.perf_counter()
            res = training.fit(sets[0], sets[1], cfg, progress=False)
            m, _ = training.evaluate(res.model, res.state, res.norm, sets[3], "true")
            nmae = np.asarray(m.nmae, float)
            results.setdefault(name, []).append(nmae.tolist())
            print(f"lambda {name:>7s} seed {seed}: nMAE M/D/K {np.round(nmae, 3).tolist()} mean {nmae.mean():.3f}, "
                  f"K R^2 {float(np.asarray(m.r2)[2]):.3f} ({time.perf_counter() - t0:.0f} s)", flush=True)
            atomic_write(out / "sweep.json", lambda tmp: Path(tmp).write_text(json.dumps(results, indent=1)))
    print("\n| lambda | mean nMAE per seed | mean | M / D / K |\n|---|---|---|---|")
    for name, rows in results.items():
        v = np.asarray(rows)
        print(f"| {name} | {' / '.join(f'{x:.3f}' for x in v.mean(1))} | {v.mean():.3f} | "
              f"{' / '.join(f'{x:.3f}' for x in v.mean(0))} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
