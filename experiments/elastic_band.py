"""Seed 000 section 3.2 / 4.2: the elastic-band skill reproduced and generalized on the UR5 in MJX.

Demonstration: the built-in synthetic human carries a 10 lb band over the pole; the hand path is seen by
a noisy camera and the endpoint stiffness comes from the synthesized sEMG through the subject's
K = T_K S + K0 map. One DMP encodes motion (X, Y, Z) and stiffness (X, Y, Z) together (eq. 1-4) and
generates the reference and K_d(t) at the robot's 2 ms step; the robot's stiffness is twice the
human's (as the paper sets it). The admittance law (eq. 10) drives the UR5's position servo.

Tasks, each over a batch of variations (band stiffness +-8 %, stiffness estimate +-8 %, pole height
+-3 mm): reproduction with the 10 lb band; subtask 1, original stiffness with a 20 lb band; subtask 2,
the stiffness DMP doubled with the 20 lb band. Paper (Fig. 9): success, failure, success.

    python experiments/elastic_band.py [--quick] [--out DIR] [--seed N] [--batch B]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from jaxskill._platform import use_fast_cpu_flags

use_fast_cpu_flags(host_devices=-1)  # one XLA:CPU device per core: batches are sharded

import jax  # noqa: E402
import jax.numpy as jnp
import numpy as np

PAPER = {"reproduction": "success", "subtask 1": "failure", "subtask 2": "success"}
TASKS = {"reproduction": (10.0, 1.0), "subtask 1": (20.0, 1.0), "subtask 2": (20.0, 2.0)}
ROBOT_GAIN = 2.0  # the robot's stiffness is twice the human's (seed 000, section 3.2)


def skill(key, geometry, dt_demo=0.01):
    """Demonstration -> one DMP of motion and stiffness -> reference and human stiffness at the sim step."""
    from jaxskill import dmp
    from jaxskill.sim import band

    demo = band.demonstration(key, geometry, dt=dt_demo)
    y = jnp.concatenate(band.smooth_demonstration(demo), axis=1)
    model = dmp.fit(y, dt_demo, n_basis=50)
    dt = 0.002
    n = (y.shape[0] - 1) * int(round(dt_demo / dt)) + 1
    x, _, _ = dmp.rollout(model, n, dt)
    return demo, model, x, dt


def run(args):
    from jaxskill import dmp
    from jaxskill.sim import band, engine

    geometry = band.BandGeometry()
    key = jax.random.PRNGKey(args.seed)
    k_demo, k_var = jax.random.split(key)
    print("demonstration (camera path + sEMG stiffness) -> DMP ...", flush=True)
    demo, model, x, dt = skill(k_demo, geometry)
    arm = band.build(geometry)
    path = x[:, :3]
    d0 = band.initial_state(arm, path)
    b = args.batch
    ku, kk, kp = jax.random.split(k_var, 3)
    band_scale = jax.random.uniform(ku, (b,), minval=0.92, maxval=1.08)
    stiff_scale = jax.random.uniform(kk, (b,), minval=0.92, maxval=1.08)
    pole = geometry.pole_top + jax.random.uniform(kp, (b,), minval=-0.003, maxval=0.003)

    def one(pounds, gain, bs, ss, pole_top):
        scaled = dmp.scale_channels(model, gain * ROBOT_GAIN * ss, channels=[3, 4, 5])
        xs, _, _ = dmp.rollout(scaled, path.shape[0], dt)
        m = band.with_band(arm.model, band.band_stiffness(pounds, geometry) * bs)
        return band.rollout(arm, m, d0, path, xs[:, 3:], geometry=geometry, pole_top=pole_top)

    batched = engine.sharded_vmap(one, (None, None, 0, 0, 0))  # the batch split over the cores
    nominal = jax.jit(one)
    from tqdm import tqdm

    results, runs = {}, {}
    for name, (pounds, gain) in tqdm(TASKS.items(), desc=f"band tasks x {b} variations", unit="task"):
        r = batched(pounds, gain, band_scale, stiff_scale, pole)
        nom = nominal(pounds, gain, 1.0, 1.0, geometry.pole_top)
        runs[f"{name} ({pounds:g} lb, x{gain:g})"] = {"pos": nom.pos, "stiffness": nom.stiffness,
                                                      "error": nom.error, "force": nom.force}
        results[name] = {
            "band_lb": pounds, "stiffness_gain": gain * ROBOT_GAIN, "paper": PAPER[name],
            "success_rate": float(jnp.mean(r.success)), "margin_mm_mean": 1e3 * float(jnp.mean(r.margin)),
            "margin_mm_min": 1e3 * float(jnp.min(r.margin)), "margin_mm_max": 1e3 * float(jnp.max(r.margin)),
            "max_tracking_error_mm": 1e3 * float(jnp.mean(jnp.max(r.error, axis=1))),
            "peak_band_force_N": float(jnp.mean(jnp.max(jnp.linalg.norm(r.force, axis=-1), axis=1))),
            "peak_stiffness_z_N_per_m": float(jnp.max(nom.stiffness[:, 2])),
            "nominal_success": bool(nom.success),
        }
    demo_t = np.arange(demo.position.shape[1]) * demo.dt
    skill_fit = {"dmp_position_rmse_mm": 1e3 * float(jnp.sqrt(jnp.mean(
                     (x[:: int(round(demo.dt / dt)), :3] - band.reference_path(geometry, demo.dt)) ** 2))),
                 "batch": b}
    return results, skill_fit, runs, (demo_t, demo.position[0], ROBOT_GAIN * demo.stiffness[0]), path, dt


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


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--batch", type=int, default=None, help="variations per task (default 64; 16 with --quick)")
    parser.add_argument("--quick", action="store_true", help="CI size: 16 variations per task")
    parser.add_argument("--out", type=Path, default=Path("runs/elastic_band"))
    args = parser.parse_args(argv)
    args.batch = args.batch or (16 if args.quick else 64)
    from jaxskill import plot
    from jaxskill.io import atomic_write

    results, skill_fit, runs, demo, path, dt = run(args)
    t = np.arange(path.shape[0]) * dt
    plot.admittance_tracking(t, path, {k: v for k, v in runs.items() if k.startswith("reproduction")}, demo=demo,
                             path=args.out / "fig10_reproduction.png")
    plot.admittance_tracking(t, path, {k: v for k, v in runs.items() if k.startswith("subtask")},
                             path=args.out / "fig11_generalization.png")
    out = {"tasks": results, "skill": skill_fit}
    atomic_write(args.out / "results.json", lambda tmp: Path(tmp).write_text(json.dumps(out, indent=2)))
    print(table(results, skill_fit))
    print(f"\nwrote {args.out / 'results.json'} and the Fig. 10-11 analogs")
    return out


if __name__ == "__main__":
    main()
