"""Zhang et al. 2025 section 3.2 / 4.2: the elastic-band skill reproduced and generalized on the UR5 in MJX.

Demonstration: the built-in synthetic human carries a 10 lb band over the pole; the hand path is seen by
a noisy camera and the endpoint stiffness comes from the synthesized sEMG through the subject's
K = T_K S + K0 map. One DMP encodes motion (X, Y, Z) and stiffness (X, Y, Z) together (eq. 1-4) and
generates the reference and K_d(t) at the robot's 2 ms step; the robot's stiffness is twice the
human's (as the paper sets it). The admittance law (eq. 10) drives the UR5's position servo.

Tasks, each over a batch of variations (band stiffness +-8 %, stiffness estimate +-8 %, pole height
+-3 mm): reproduction with the 10 lb band; subtask 1, original stiffness with a 20 lb band; subtask 2,
the stiffness DMP doubled with the 20 lb band. Paper (Fig. 9): success, failure, success.

"tuned" (not in the paper; :mod:`jaxskill.tune`): instead of doubling by hand, the stiffness DMP (per-axis
scale, goal, forcing weights) and the admittance damping ratio are tuned by Adam through the batched
MJX rollouts on a training batch of 20 lb variations, starting from the doubled profile, for a smooth
clearance margin, a low peak band force and a low mean stiffness. It is evaluated on held-out
variations beside the original and doubled profiles, a grid over one global scale and CMA-ES over the
same parameters (gradient free), with the rollouts each used.

    python experiments/elastic_band.py [--quick] [--out DIR] [--seed N] [--batch B] [--no-tune]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from jaxskill.platform import use_fast_cpu_flags

use_fast_cpu_flags(host_devices=-1)  # one XLA:CPU device per core: batches are sharded

import jax  # noqa: E402
import numpy as np

PAPER = {"reproduction": "success", "subtask 1": "failure", "subtask 2": "success"}
TASKS = {"reproduction": (10.0, 1.0), "subtask 1": (20.0, 1.0), "subtask 2": (20.0, 2.0)}
from jaxskill.sim.band import ROBOT_GAIN  # noqa: E402  (the robot's stiffness is twice the human's)


def skill(key, geometry, dt_demo=0.01):
    """Demonstration -> one DMP of motion and stiffness -> reference and human stiffness at the sim step."""
    from jaxskill.sim import band
    from jaxskill.synth import band as band_demo

    sk = band.learn_skill(band_demo.demonstration(key, geometry, dt=dt_demo))
    return sk.demo, sk.model, sk.reference, sk.dt


def run(args):
    from tqdm import tqdm

    from jaxskill import tune
    from jaxskill.sim import band
    from jaxskill.synth import band as band_demo

    geometry = band.BandGeometry()
    key = jax.random.PRNGKey(args.seed)
    k_demo, k_var = jax.random.split(key)
    print("demonstration (camera path + sEMG stiffness) -> DMP ...", flush=True)
    sk = band.learn_skill(band_demo.demonstration(k_demo, geometry))
    demo, model, x, dt = sk
    runner = band.BandRunner(sk, geometry)  # compiled once for every task (the band rating is traced)
    arm, path = runner.arm, sk.path
    b = args.batch
    var = tune.sample_variations(k_var, b, geometry)  # band stiffness, stiffness estimate +-8 %, pole +-3 mm

    results, runs = {}, {}
    for name, (pounds, gain) in tqdm(TASKS.items(), desc=f"band tasks x {b} variations", unit="task"):
        r, nom = runner.run(pounds, band.stiffness_trajectory(sk, gain * ROBOT_GAIN), var)
        runs[f"{name} ({pounds:g} lb, x{gain:g})"] = nom
        results[name] = {"band_lb": pounds, "stiffness_gain": gain * ROBOT_GAIN, "paper": PAPER[name], **r}
    demo_t = np.arange(demo.position.shape[1]) * demo.dt
    skill_fit = {"dmp_position_rmse_mm": band.position_rmse_mm(sk, geometry), "batch": b}
    tuning = None if args.no_tune else tuned_task(args, model, path, arm, geometry, jax.random.fold_in(key, 7))
    return (results, skill_fit, runs, (demo_t, demo.position[0], ROBOT_GAIN * demo.stiffness[0]), path, dt,
            tuning)


def tuned_task(args, model, path, arm, geometry, key):
    """The 20 lb band with a tuned stiffness profile vs the paper's doubling and two search baselines."""
    import time

    from jaxskill import dmp, tune

    stiff = dmp.select_channels(model, slice(3, 6))
    task = tune.make_task(path, stiff, pounds=20.0, geometry=geometry, robot_gain=ROBOT_GAIN, arm=arm)
    k_train, k_test = jax.random.split(key)
    train = tune.sample_variations(k_train, args.train, geometry)
    test = tune.sample_variations(k_test, args.batch, geometry)
    doubled = tune.init_params(task, scale=2.0)
    print(f"tuning the 20 lb profile: {args.steps} Adam steps x {args.train} training variations ...", flush=True)
    t0 = time.perf_counter()
    res = tune.tune(task, train, steps=args.steps, learning_rate=args.lr, init=doubled, progress=True)
    t_tune = time.perf_counter() - t0
    budget = res.rollouts
    t0 = time.perf_counter()
    grid = tune.grid_search(task, train, np.linspace(1.0, 2.5, max(2, budget // args.train)))
    t_grid = time.perf_counter() - t0
    t0 = time.perf_counter()
    pop = args.cma_popsize or 4 + int(3 * np.log(3 + 3 + stiff.weights.size + 1))  # CMA-ES's default
    cma = tune.cma_search(task, train, budget=max(args.cma_factor * budget, 2 * pop * args.train), init=doubled,
                          popsize=pop, progress=True)
    t_cma = time.perf_counter() - t0
    target = {"success": res.success_rate, "mean_stiffness": float(res.trace.mean_stiffness[-1])}
    methods = {
        "original (x1)": (tune.init_params(task, scale=1.0), 0, None, 0.0),
        "doubled (x2, paper)": (doubled, 0, None, 0.0),
        "tuned (Adam)": (res.params, res.rollouts, tune.rollouts_to_reach(res.trace, **target), t_tune),
        "grid (global scale)": (grid.params, grid.rollouts, tune.rollouts_to_reach(grid.trace, **target), t_grid),
        "CMA-ES (same params)": (cma.params, cma.rollouts, tune.rollouts_to_reach(cma.trace, **target), t_cma),
    }
    out = {}
    for name, (params, used, reach, secs) in methods.items():
        ev = tune.evaluate(task, params, test).summary()
        prof = tune.constrain(params, task)
        out[name] = {**ev, "rollouts": int(used), "rollouts_to_reach_tuned": reach, "search_seconds": round(secs, 1),
                     "scale_xyz": [round(float(v), 3) for v in prof.scale],
                     "damping_ratio": round(float(prof.damping_ratio), 3)}
    loss_reach = {name: tune.rollouts_to_reach(tr, loss=float(res.trace.loss[-1]))
                  for name, tr in (("grid (global scale)", grid.trace), ("CMA-ES (same params)", cma.trace))}
    for name, reach in loss_reach.items():
        out[name]["rollouts_to_reach_tuned_loss"] = reach
    train_loss = {"tuned (Adam)": res.trace.loss[-1], "grid (global scale)": grid.loss,
                  "CMA-ES (same params)": cma.loss}
    for name, v in train_loss.items():  # the training objective each search reached (the best it evaluated)
        out[name]["train_loss"] = float(v)
    return {"methods": out, "train_variations": args.train, "held_out_variations": args.batch,
            "steps": args.steps, "learning_rate": args.lr, "cma_budget_factor": args.cma_factor,
            "cma_popsize": pop,
            "criterion": {"train_success_rate": target["success"],
                          "train_mean_stiffness_N_per_m": target["mean_stiffness"],
                          "train_loss": float(res.trace.loss[-1])},
            "loss_history": [float(v) for v in res.loss], "grad_norm_history": [float(v) for v in res.grad_norm],
            "grad_all_finite": bool(np.all(res.grad_finite))}


def table(results, skill_fit):
    lines = [f"Elastic band on the UR5 (MJX), {skill_fit['batch']} variations per task; "
             f"DMP reference vs true path RMSE {skill_fit['dmp_position_rmse_mm']:.1f} mm",
             f"{'task':<14}{'band':>6}{'K gain':>8}{'paper':>9}{'ours: success':>15}{'margin mm (min..max)':>24}"
             f"{'max err mm':>12}{'peak F N':>10}"]
    for name, r in results.items():
        lines.append(f"{name:<14}{r['band_lb']:>4.0f}lb{r['stiffness_gain']:>8.0f}{r['paper']:>9}"
                     f"{100 * r['success_rate']:>14.0f}%{r['margin_mm_mean']:>10.1f} ({r['margin_mm_min']:5.1f}.."
                     f"{r['margin_mm_max']:5.1f}){r['max_tracking_error_mm']:>12.1f}{r['peak_band_force_N']:>10.1f}")
    return "\n".join(lines)


def tuning_table(tuning):
    c = tuning["criterion"]
    lines = [f"\n20 lb band, {tuning['held_out_variations']} held-out variations "
             f"(tuned on {tuning['train_variations']}); "
             f"'to reach' = rollouts until a candidate has training success >= {100 * c['train_success_rate']:.0f}% "
             f"at mean K <= {c['train_mean_stiffness_N_per_m']:.0f} N/m (the tuned profile's)",
             f"{'profile':<22}{'success':>9}{'mean K N/m':>12}{'peak F N':>10}{'min margin mm':>15}{'rollouts':>10}"
             f"{'to reach':>10}{'search s':>10}"]
    for name, r in tuning["methods"].items():
        reach = r["rollouts_to_reach_tuned"]
        lines.append(f"{name:<22}{100 * r['success_rate']:>8.0f}%{r['mean_stiffness_N_per_m']:>12.0f}"
                     f"{r['peak_force_N']:>10.1f}"
                     f"{r['margin_mm_min']:>15.1f}{r['rollouts']:>10}{'-' if reach is None else reach:>10}"
                     f"{r['search_seconds']:>10.0f}")
    lines.append("(one tuned rollout is a value-and-gradient pass, one search rollout a forward pass; 'search s' is "
                 "wall time including compilation)")
    return "\n".join(lines)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--batch", type=int, default=None, help="variations per task (default 64; 16 with --quick)")
    parser.add_argument("--quick", action="store_true", help="CI size: 16 variations per task")
    parser.add_argument("--out", type=Path, default=Path("runs/elastic_band"))
    parser.add_argument("--no-tune", action="store_true", help="skip the tuned 20 lb task and its baselines")
    parser.add_argument("--train", type=int, default=None, help="training variations (default 16; 4 with --quick)")
    parser.add_argument("--steps", type=int, default=None, help="Adam steps (default 30; 6 with --quick)")
    parser.add_argument("--lr", type=float, default=0.1, help="Adam learning rate")
    parser.add_argument("--cma-factor", type=int, default=None,
                        help="CMA-ES budget as a multiple of the tuned run's rollouts (default 4; 2 with --quick)")
    parser.add_argument("--cma-popsize", type=int, default=None,
                        help="CMA-ES population (default 4 + 3 ln n; 8 with --quick)")
    args = parser.parse_args(argv)
    args.batch = args.batch or (16 if args.quick else 64)
    args.train = args.train or (4 if args.quick else 16)
    args.steps = args.steps or (6 if args.quick else 30)
    args.cma_factor = args.cma_factor or (2 if args.quick else 4)
    args.cma_popsize = args.cma_popsize or (8 if args.quick else None)
    from jaxskill import plot
    from jaxskill.io import atomic_write

    results, skill_fit, runs, demo, path, dt, tuning = run(args)
    t = np.arange(path.shape[0]) * dt
    plot.admittance_tracking(t, path, {k: v for k, v in runs.items() if k.startswith("reproduction")}, demo=demo,
                             path=args.out / "fig10_reproduction.png")
    plot.admittance_tracking(t, path, {k: v for k, v in runs.items() if k.startswith("subtask")},
                             path=args.out / "fig11_generalization.png")
    out = {"tasks": results, "skill": skill_fit}
    if tuning is not None:
        out["tuning"] = tuning
    atomic_write(args.out / "results.json", lambda tmp: Path(tmp).write_text(json.dumps(out, indent=2)))
    print(table(results, skill_fit))
    if tuning is not None:
        print(tuning_table(tuning))
    print(f"\nwrote {args.out / 'results.json'} and the Fig. 10-11 analogs")
    return out


if __name__ == "__main__":
    main()
