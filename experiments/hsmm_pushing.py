"""The multimodal HSMM paper section IV: the push-push task reproduced under the three test conditions (Table 1, Fig.
8).

Demonstrations: 15 synthetic push-push demonstrations (position, velocity, sEMG stiffness and force
along the push). One HSMM (8 states) is fitted on [position, velocity, stiffness, force]; HSMM-GMR
(eq. 8-13) gives the stiffness k* and the force F* along a reference path (demonstration 0's). The arm
reproduces the task in MJX under the joint-space impedance controller of eq. 14-19 over a batch of
scene variations (object positions +-5 mm, bottle friction +-20 %, button spring +-10 %):

* condition 1: learned stiffness and force feed-forward;
* condition 2: learned stiffness, no force term;
* condition 3: force feed-forward with a constant stiffness along the push (twice the learned maximum).

Paper: condition 1 succeeds without obvious variance; condition 2 fails to push the objects;
condition 3 succeeds but with a large force variance.

Writes OUT/results.json, OUT/fig8_conditions.png and OUT/pushing.gif, condition 1's nominal reproduction
(the unvaried scene) rendered by :mod:`jaxskill.render`.

    python experiments/hsmm_pushing.py [--quick] [--out DIR] [--seed N] [--batch B]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from jaxskill.platform import use_fast_cpu_flags

use_fast_cpu_flags(host_devices=-1)  # one XLA:CPU device per core: batches are sharded

import jax  # noqa: E402
import jax.numpy as jnp
import numpy as np

PAPER = {"condition 1": "success, no obvious variance", "condition 2": "fails to push",
         "condition 3": "success, large force variance"}


def learn(key, n_demos, n_states, n_iter):
    """Demonstrations -> HSMM on [x, xd, k, F] -> k*, F* along demonstration 0 (sampled every dt_demo)."""
    from jaxskill import hsmm
    from jaxskill.synth import pushing as D

    k_demo, k_fit = jax.random.split(key)
    dm = D.pushing_demonstrations(k_demo, n_demos)
    data = jnp.concatenate([dm.position, dm.velocity, dm.stiffness, dm.force], axis=-1)
    model, _ = hsmm.fit_hsmm(k_fit, data, n_states, mask=dm.mask, n_iter=n_iter)
    n = int(dm.mask[0].sum())
    ref = jnp.concatenate([dm.position[0, :n], dm.velocity[0, :n]], axis=-1)
    mean, _, _ = hsmm.hsmm_gmr(model, ref, [0, 1, 2, 3], [4, 5])
    return dm, dm.position[0, :n], mean[:, 0], mean[:, 1]


def run(args):
    from jaxskill import signals
    from jaxskill.sim import engine, pushing

    key = jax.random.PRNGKey(args.seed)
    k_learn, k_var = jax.random.split(key)
    print(f"{args.demos} demonstrations, HSMM (8 states, {args.em_iter} EM iterations), HSMM-GMR ...", flush=True)
    dm, path, k_star, f_star = learn(k_learn, args.demos, 8, args.em_iter)
    arm = pushing.build()
    dt = float(arm.native.opt.timestep)
    path_s, k_s, f_s = (signals.resample(a, 1.0 / dm.dt, 1.0 / dt, axis=0) for a in (path, k_star, f_star))
    q_ref, reachable = jax.jit(lambda p: engine.ik_path(arm, pushing.to_world(p)))(path_s)
    b = args.batch
    keys = jax.random.split(k_var, 4)
    u = lambda k, lo, hi: jax.random.uniform(k, (b,), minval=lo, maxval=hi)  # noqa: E731
    scenes = pushing.PushScene(button_contact=0.20 + u(keys[0], -0.005, 0.005),
                               bottle_contact=0.35 + u(keys[1], -0.005, 0.005),
                               bottle_friction=2.5 * u(keys[2], 0.8, 1.2),
                               button_stiffness=400.0 * u(keys[3], 0.9, 1.1))
    scenes = jax.tree.map(lambda x: jnp.broadcast_to(x, (b,)), scenes)  # every field batched for vmap
    k_const = 2.0 * float(jnp.max(k_s))
    conditions = {"condition 1": (k_s, 1.0), "condition 2": (k_s, 0.0),
                  "condition 3": (jnp.full_like(k_s, k_const), 1.0)}

    def one(k, use_force, scene):
        return pushing.rollout(arm, arm.model, path_s, k, f_s, scene=scene, use_force=use_force, q_ref=q_ref)

    batched = engine.sharded_vmap(one, (None, None, 0))  # the batch split over the cores
    from tqdm import tqdm

    results, traces = {}, {}
    for name, (k, use_force) in tqdm(conditions.items(), desc=f"conditions x {b} variations", unit="cond"):
        r = batched(k, use_force, scenes)
        force = np.asarray(r.force)
        contact = np.mean(force, axis=0) > 0.5
        std = force.std(axis=0)
        results[name] = {
            "paper": PAPER[name], "uses_force_term": bool(use_force), "stiffness_N_per_m": (
                "learned" if name != "condition 3" else k_const),
            "success_rate": float(np.mean(np.all(np.asarray(r.pushed), axis=1))),
            "button_pushed_rate": float(np.mean(np.asarray(r.pushed)[:, 0])),
            "bottle_pushed_rate": float(np.mean(np.asarray(r.pushed)[:, 1])),
            "button_depth_mm": 1e3 * float(np.mean(np.max(np.asarray(r.depth), axis=1))),
            "bottle_travel_mm": 1e3 * float(np.mean(np.max(np.asarray(r.bottle), axis=1))),
            "force_std_in_contact_N": float(np.mean(std[contact])) if contact.any() else 0.0,
            "force_rms_vs_learned_N": float(np.sqrt(np.mean((force - np.asarray(f_s)[None]) ** 2))),
            "peak_force_N": float(np.mean(force.max(axis=1))),
        }
        traces[name] = {"force": force, "u": np.asarray(r.uv[..., 0]), "k": np.asarray(r.k[0])}
    info = {"batch": b, "demos": args.demos, "reference_reachable": bool(reachable), "k_const": k_const,
            "learned_k_range": [float(jnp.min(k_s)), float(jnp.max(k_s))],
            "learned_peak_force_N": float(jnp.max(f_s))}
    nominal = jax.jit(one)(k_s, 1.0, pushing.PushScene())
    info["animation"] = animation(args.out / "pushing.gif", arm, nominal, path_s)
    return results, info, traces, (np.arange(path_s.shape[0]) * dt, np.asarray(f_s), np.asarray(path_s[:, 0]))


def animation(path, arm, nominal, reference):
    """Render condition 1's nominal reproduction to ``path``; what drew it goes into results.json."""
    from jaxskill.sim import pushing

    shown = pushing.animate(path, nominal, arm=arm, reference_uv=np.asarray(reference))
    return {"file": path.name, "frames": int(shown.frames.frames.shape[0]), "fps": shown.frames.fps,
            "backend": shown.frames.backend, "skipped": shown.frames.skipped,
            "pushed": [bool(x) for x in np.asarray(nominal.pushed)],
            "ik_max_error_mm": 1e3 * float(shown.ik_error.max())}


def figure(t, traces, learned, path):
    from jaxskill import plot

    plt = plot.pyplot()
    fig, axes = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    _, f_star, u_star = learned
    axes[0].plot(t, f_star, "k--", label="learned F* (HSMM-GMR)")
    axes[2].plot(t, 1e3 * u_star, "k--", label="reference")
    for c, (name, tr) in enumerate(traces.items()):
        m, s = tr["force"].mean(0), tr["force"].std(0)
        axes[0].plot(t, m, color=f"C{c}", label=name)
        axes[0].fill_between(t, m - s, m + s, color=f"C{c}", alpha=0.25)
        axes[1].plot(t, tr["k"], color=f"C{c}", label=name)
        axes[2].plot(t, 1e3 * tr["u"].mean(0), color=f"C{c}", label=name)
    axes[0].set_ylabel("force along the push (N)\nmean +- std over variations")
    axes[1].set_ylabel("stiffness k (N/m)")
    axes[2].set_ylabel("tip position u (mm)")
    axes[2].set_xlabel("time (s)")
    for a in axes:
        a.grid(alpha=0.3)
        a.legend(fontsize=7)
    fig.tight_layout()
    plot.save(fig, path)


def table(results, info):
    lines = [f"Push-push on the arm (MJX), {info['batch']} variations, {info['demos']} demonstrations; learned k "
             f"{info['learned_k_range'][0]:.0f}..{info['learned_k_range'][1]:.0f} N/m, peak F* "
             f"{info['learned_peak_force_N']:.1f} N",
             f"{'':<13}{'paper':<31}{'success':>8}{'button mm':>10}{'bottle mm':>10}{'F std N':>9}{'F rms N':>9}"]
    for name, r in results.items():
        lines.append(f"{name:<13}{r['paper']:<31}{100 * r['success_rate']:>7.0f}%{r['button_depth_mm']:>10.1f}"
                     f"{r['bottle_travel_mm']:>10.1f}{r['force_std_in_contact_N']:>9.2f}{r['force_rms_vs_learned_N']:>9.2f}")
    lines.append("(demonstrated: button 25 mm, bottle 60 mm; pushed = at least 80 % of that)")
    return "\n".join(lines)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--batch", type=int, default=None, help="variations per condition (default 64; 16 quick)")
    parser.add_argument("--quick", action="store_true", help="CI size: 6 demonstrations, 16 variations")
    parser.add_argument("--out", type=Path, default=Path("runs/hsmm_pushing"))
    args = parser.parse_args(argv)
    args.batch = args.batch or (16 if args.quick else 64)
    args.demos = 6 if args.quick else 15
    args.em_iter = 20 if args.quick else 40
    from jaxskill.io import atomic_write

    results, info, traces, learned = run(args)
    figure(learned[0], traces, learned, args.out / "fig8_conditions.png")
    out = {"conditions": results, "info": info}
    atomic_write(args.out / "results.json", lambda tmp: Path(tmp).write_text(json.dumps(out, indent=2)))
    print(table(results, info))
    print(f"\nwrote {args.out / 'results.json'}, fig8_conditions.png and pushing.gif "
          f"({info['animation']['frames']} frames, drawn by {info['animation']['backend']})")
    return out


if __name__ == "__main__":
    main()
