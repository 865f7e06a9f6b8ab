"""The adaptive-skills paper: segment, align and encode the water-lifting skill, then lift a full bottle in MJX.

1. Six synthetic demonstrations (:func:`jaxskill.synth.water.water_lifting_demonstrations`: 7 joint angles and a
   stiffness indicator at 100 Hz, four with half a bottle and two with one third, as in the paper) are
   segmented by the BP-AR-HMM (:func:`jaxskill.segment.segment`, the adaptive-skills paper eq. 1-7) into sub-skills:
   Hamming error after Hungarian label matching, boundary F1 within +-0.25 s, whether reach and approach
   share a feature, how many distinct features there are (the adaptive-skills paper Fig. 5).
2. The demonstrations are aligned by generalized time warping (:func:`jaxskill.align.gtw`, eq. 9); the
   warps are scored against the true ones (mean absolute correspondence error, % of the length; Fig. 6).
3. Every segment of the aligned mean is encoded by DMPs (:mod:`jaxskill.skills`), and the goal of the
   approach's stiffness (the start of the lift) is generalized so the lift reaches the full bottle's
   stiffness while reach and pick keep the demonstrated low stiffness (Fig. 7(a)).
4. MJX: the UR5 carries a full bottle over the obstacle of :mod:`jaxskill.sim.lifting` under joint
   impedance whose vertical stiffness follows the approach and lift-and-place segments of the profile
   (the approach mapped onto the task's initial hold, lift and place onto the rest), the indicator scaled
   to N/m so that the demonstrated half-bottle profile carries a half bottle with its static sag at
   ``SAG_FRACTION`` of the planned clearance. The generalized profile must clear the obstacle with a full
   bottle and the demonstrated one must not (the arrival error at the goal is reported too).

Writes OUT/segmentation.png, OUT/alignment.png, OUT/stiffness.png, OUT/lift.png, OUT/lifting.gif (the
generalized full-bottle lift) and OUT/results.json.

    python experiments/water_lifting.py [--out runs/water_lifting] [--seed 0] [--chains 10] [--sweeps 500]
                                        [--quick] [--no-sim]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

from jaxskill.platform import use_fast_cpu_flags

use_fast_cpu_flags()

import jax  # noqa: E402
import jax.numpy as jnp
import numpy as np

SAG_FRACTION = 0.6  # the half bottle's static sag under the demonstrated lift stiffness / planned clearance
PAPER = {"segments": 4, "features": 3, "same_feature_phases": ("reach", "approach")}


def warp_error(warps, true_warps, lengths) -> float:
    """Mean error of the correspondences the warps induce, as a fraction of the canonical length.

    ``warps (m, L)`` and ``true_warps (m, L0)``: fractional sample index of each demonstration at each
    common / canonical sample. For every ordered pair (i, j) and every sample ``a`` of demonstration j,
    the matched sample of i is ``W_i(W_j^-1(a))``; the error is the difference of the true canonical times
    of the two, so any reparameterization of the common axis cancels."""
    w, tw = np.asarray(warps, float), np.asarray(true_warps, float)
    grid, canon = np.arange(w.shape[1], dtype=float), np.arange(tw.shape[1], dtype=float)
    errors = []
    for j in range(len(w)):
        samples = np.arange(int(lengths[j]), dtype=float)
        common = np.interp(samples, w[j], grid)
        tau_j = np.interp(samples, tw[j], canon)
        for i in range(len(w)):
            if i != j:
                matched = np.interp(common, grid, w[i])
                errors.append(np.mean(np.abs(np.interp(matched, tw[i], canon) - tau_j)))
    return float(np.mean(errors) / tw.shape[1])


def run_segmentation(args, demos):
    from jaxskill import segment

    t0 = time.perf_counter()
    config = segment.SegmentConfig(n_chains=args.chains, n_sweeps=args.sweeps, ar_order=args.ar_order,
                                   chain_batch=args.chain_batch)
    res = segment.segment(jax.random.PRNGKey(args.seed + 1), demos.observations(), config, lengths=demos.lengths,
                          fs=demos.fs, progress=True)
    seconds = time.perf_counter() - t0
    lengths = np.asarray(demos.lengths)
    true, found = np.asarray(demos.labels), np.asarray(res.labels)
    hamming = segment.hamming_error([true[i, :n] for i, n in enumerate(lengths)],
                                    [found[i, :n] for i, n in enumerate(lengths)])
    tol = int(round(0.25 * demos.fs))
    true_b = [np.asarray(demos.segment_boundaries()[i])[1:-1] for i in range(len(lengths))]
    found_b = [segment.labels_to_boundaries(found[i, : lengths[i]]) for i in range(len(lengths))]
    f1 = segment.boundary_f1(true_b, found_b, tol)
    # the feature most of each phase's samples carry, per demonstration
    phases = np.asarray(demos.phases)
    phase_feature = np.array([[np.bincount(found[i, :n][phases[i, :n] == p]).argmax() for p in range(5)]
                              for i, n in enumerate(lengths)])
    same_1_3 = bool(np.all(phase_feature[:, 0] == phase_feature[:, 2]))
    distinct = int(len(np.unique(np.concatenate([found[i, :n] for i, n in enumerate(lengths)]))))
    summary = {"hamming_error": float(hamming), "boundary_f1": float(f1), "tolerance_s": 0.25,
               "reach_and_approach_same_feature": same_1_3, "distinct_features": distinct,
               "phase_features": phase_feature.tolist(), "best_chain": int(res.best_chain),
               "seconds": seconds, "chains": args.chains, "sweeps": args.sweeps}
    return res, summary, found_b


def run_alignment(args, demos):
    from jaxskill import align

    obs = demos.observations()
    lengths = np.asarray(demos.lengths)
    seqs = [np.asarray(obs[i, : lengths[i]]) for i in range(len(lengths))]
    t0 = time.perf_counter()
    res = align.gtw(seqs, length=int(demos.warps.shape[1]), n_iter=args.gtw_iter)
    seconds = time.perf_counter() - t0
    linear = np.stack([np.linspace(0, n - 1, demos.warps.shape[1]) for n in lengths])
    summary = {"warp_error": warp_error(res.warps, demos.warps, lengths),
               "warp_error_linear": warp_error(linear, demos.warps, lengths), "seconds": seconds,
               "cost": float(res.cost)}
    return res, summary


def run_skill(demos, gtw_res, boundaries_per_demo):
    from jaxskill import skills
    from jaxskill.synth import water

    axis_b = skills.boundaries_on_axis(gtw_res.warps, boundaries_per_demo)
    skill = skills.build(gtw_res.mean, axis_b, demos.dt, smooth=3.0)
    original = skills.reproduce(skill)
    full_peak = water.lift_stiffness("full")
    lift = len(axis_b) - 2  # the last segment is lift-and-place; its start is the approach's goal
    goal = skills.goal_for_peak(skill, lift - 1, full_peak)
    general = skills.generalize(skill, lift - 1, goal[None], channels=[-1])
    k0, k1 = np.asarray(original.x[:, -1]), np.asarray(general.x[:, -1])
    first_two = slice(0, int(axis_b[2]))
    summary = {"boundaries_on_axis": np.asarray(axis_b).tolist(), "formulations": list(skill.formulations),
               "full_bottle_peak": full_peak, "demonstrated_peak": float(k0.max()),
               "generalized_peak": float(k1.max()), "generalized_goal": float(goal),
               "first_two_steps_max_change": float(np.max(np.abs(k1[first_two] - k0[first_two]))),
               "motion_max_change": float(np.max(np.abs(np.asarray(general.x[:, :-1] - original.x[:, :-1])))),
               "reproduction_rmse": float(np.sqrt(np.mean((np.asarray(original.x) - np.asarray(gtw_res.mean)) ** 2)))}
    return skill, axis_b, original, general, summary


def sim_profile(k_indicator, axis_b, n_steps: int, hold_steps: int, scale: float):
    """The approach + lift-and-place part of a stiffness-indicator profile on the MJX task's steps:
    approach onto the initial hold, lift and place onto the rest (piecewise-linear time), in N/m."""
    k = np.asarray(k_indicator, float)
    a, b = int(axis_b[-3]), len(k) - 1
    steps = np.arange(n_steps, dtype=float)
    src = np.interp(steps, [0, hold_steps, n_steps - 1], [a, int(axis_b[-2]), b])
    return scale * np.interp(src, np.arange(len(k)), k)


def run_sim(original, general, axis_b, out: Path):
    from jaxskill import plot
    from jaxskill.sim import engine, lifting
    from jaxskill.synth import water

    arm = lifting.build()
    g = lifting.LiftGeometry()
    path = lifting.reference_path(g)
    q_ref, ok = jax.jit(lambda p: engine.ik_path(arm, p))(path)
    if not bool(ok):
        raise RuntimeError("the lifting path is out of the UR5's reach")
    n = path.shape[0]
    hold = int(round(g.durations[0] / float(arm.native.opt.timestep)))
    k_demo = np.asarray(original.x[:, -1])
    # indicator -> N/m: the demonstrated (half-bottle) lift peak holds a half bottle with a static sag of
    # SAG_FRACTION of the planned clearance
    k_half = lifting.PAYLOADS["half"] * 9.81 / (SAG_FRACTION * g.clearance)
    scale = k_half / float(k_demo.max())
    profiles = {"demonstrated": sim_profile(k_demo, axis_b, n, hold, scale),
                "generalized": sim_profile(np.asarray(general.x[:, -1]), axis_b, n, hold, scale)}
    run = jax.jit(jax.vmap(lambda k, m: lifting.rollout(arm, arm.model, path, k, m, geometry=g, q_ref=q_ref)))
    cases = [("demonstrated", "half"), ("demonstrated", "full"), ("generalized", "full")]
    ks = jnp.asarray(np.stack([profiles[p] for p, _ in cases]))
    ms = jnp.asarray([lifting.PAYLOADS[m] for _, m in cases])
    t0 = time.perf_counter()
    r = run(ks, ms)
    seconds = time.perf_counter() - t0
    # the criterion is the obstacle (the adaptive-skills paper's failure mode); the arrival is reported, not required:
    # the
    # demonstrated release while placing leaves the payload sagging at the goal, where a table takes it
    summary: dict[str, Any] = {
        f"{p}-{m}": {"clears": bool(r.clearance[i] > 0), "clearance_mm": 1e3 * float(r.clearance[i]),
                     "arrival_mm": 1e3 * float(r.arrival[i]), "peak_k": float(ks[i].max())}
        for i, (p, m) in enumerate(cases)}
    summary["indicator_to_N_per_m"] = scale
    summary["seconds"] = seconds
    # the full-bottle lift with the generalized stiffness as an animation
    anim = lifting.animate(out / "lifting.gif", np.asarray(r.pos[2]), geometry=g, dt=float(arm.native.opt.timestep),
                           target=np.asarray(path))
    summary["animation"] = {"file": "lifting.gif", "frames": len(anim.index), "backend": anim.frames.backend}
    plt = plot.pyplot()
    dt = float(arm.native.opt.timestep)
    t = np.arange(n) * dt
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(8, 5.5), sharex=True)
    for i, (p, m) in enumerate(cases):
        a1.plot(t, np.asarray(r.bottom[i]), label=f"{p} stiffness, {m} bottle")
    for p, k in profiles.items():
        a2.plot(t, k, label=p)
    a2.legend(fontsize=7)
    a1.plot(t, np.asarray(path[:, 2]) - g.hang, "k:", lw=1, label="planned bottle bottom")
    x = np.asarray(path[:, 0])
    over = (x >= g.obstacle_x0) & (x <= g.obstacle_x1)
    a1.fill_between(t, 0, g.obstacle_top, where=over, color="0.8", label="obstacle")
    a1.set_ylabel("bottle bottom z (m)")
    a1.legend(fontsize=7)
    a2.set_ylabel("vertical stiffness (N/m)")
    a2.set_xlabel("time (s)")
    a1.set_title(f"full bottle {water.LOADS['full']:.2f} kg: generalized vs demonstrated stiffness", fontsize=9)
    for ax in (a1, a2):
        ax.grid(alpha=0.3)
    plot.save(fig, out / "lift.png")
    return summary


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=Path("runs/water_lifting"), help="output folder")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--chains", type=int, default=None, help="MCMC chains (default 10; quick 4)")
    parser.add_argument("--sweeps", type=int, default=None, help="MCMC sweeps per chain (default 500; quick 150)")
    parser.add_argument("--ar-order", type=int, default=1,
                        help="VAR order of the features (the adaptive-skills paper: 1; 2 scores the true labels "
                             "higher)")
    parser.add_argument("--chain-batch", type=int, default=None,
                        help="chains per vmapped call (default: all, or 5 at a time on the CPU at --ar-order 2, "
                             "where XLA:CPU wedges on >= 8)")
    parser.add_argument("--gtw-iter", type=int, default=10, help="GTW alternations")
    parser.add_argument("--quick", action="store_true", help="CI size: fewer chains and sweeps")
    parser.add_argument("--no-sim", action="store_true", help="skip the MJX lift")
    args = parser.parse_args(argv)
    args.chains = args.chains or (4 if args.quick else 10)
    args.sweeps = args.sweeps or (150 if args.quick else 500)
    from jaxskill import plot
    from jaxskill.io import atomic_write
    from jaxskill.synth import water

    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    demos = water.water_lifting_demonstrations(jax.random.PRNGKey(args.seed), 6, load=water.SEED_LOADS)
    names = [f"q{j + 1}" for j in range(7)] + ["stiffness"]
    results: dict[str, Any] = {"demos": {"lengths": np.asarray(demos.lengths).tolist(), "loads": list(demos.loads),
                                         "fs": demos.fs}}

    seg, results["segmentation"], found_b = run_segmentation(args, demos)
    plot.segmentation(demos.observations(), demos.lengths, seg.labels, demos.dt, true_labels=demos.labels,
                      names=names, path=out / "segmentation.png")
    print("segmentation:", json.dumps({k: v for k, v in results["segmentation"].items() if k != "phase_features"}))

    gtw_res, results["alignment"] = run_alignment(args, demos)
    plot.alignment(demos.observations(), demos.lengths, gtw_res.aligned, gtw_res.mean, demos.dt,
                   channels=(0, 1, -1), names=("q1 (rad)", "q2 (rad)", "stiffness"), path=out / "alignment.png")
    print("alignment:", json.dumps(results["alignment"]))

    # the segment boundaries found, per demonstration, where every demonstration has the paper's four
    # sequences (the generalization below moves the goal of the third); the true ones otherwise
    truth = np.asarray(demos.segment_boundaries())
    use_found = all(len(b) == truth.shape[1] - 2 for b in found_b)
    per_demo = np.stack([np.r_[0, b, n] for b, n in zip(found_b, np.asarray(demos.lengths))]) if use_found else truth
    results["skill_boundaries_from"] = "segmentation" if use_found else "truth"
    skill, axis_b, original, general, results["skill"] = run_skill(demos, gtw_res, per_demo)
    plot.stiffness_generalization({"aligned mean (demonstrated)": gtw_res.mean[:, -1],
                                   "DMP reproduction": original.x[:, -1],
                                   "generalized: full bottle": general.x[:, -1]}, axis_b, demos.dt,
                                  ylabel="stiffness indicator", path=out / "stiffness.png")
    print("skill:", json.dumps(results["skill"]))

    if not args.no_sim:
        results["sim"] = run_sim(original, general, axis_b, out)
        print("sim:", json.dumps(results["sim"]))
    atomic_write(out / "results.json", lambda tmp: Path(tmp).write_text(json.dumps(results, indent=1)))
    return results


if __name__ == "__main__":
    main()
