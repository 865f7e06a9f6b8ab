"""Where eq. 8's optimum lies against the TCN-PINN's true-parameter targets (accuracy, not speed).

The physics loss of Srivastava 2025 eq. 8 is a per-window least-squares fit of ``F = M a + D v + K e`` along the
pulse axis, so at its optimum the network would output the window's OLS estimate. This script simulates
one trial of the dataset's protocol (90 s, 18 force pulses) per pose of ``human.POSES_SRIVASTAVA2025``
and co-contraction level on ``human.default_subject()`` (reflex, tremor and sensor noise on), cuts the
windows as ``jaxskill.synth.pinn_windows.make_dataset`` does, and prints the median over the pulses of the OLS estimate
divided by the training truth (the directional impedance ``1 / (X^-1)_ii``) and by the diagonal ``X_ii``.

    PYTHONPATH=. python benchmarks/pinn_physics_bias.py [--levels 0.05 0.3] [--seed 3]
"""

from __future__ import annotations

import argparse

from jaxskill.platform import use_fast_cpu_flags


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--levels", type=float, nargs="+", default=[0.05, 0.3], help="co-contraction levels")
    p.add_argument("--seed", type=int, default=3, help="PRNG seed of the trials")
    args = p.parse_args(argv)
    use_fast_cpu_flags()

    import jax
    import jax.numpy as jnp
    import numpy as np

    from jaxskill import identify
    from jaxskill.pinn.dataset import RATE, WINDOW
    from jaxskill.synth import human
    from jaxskill.synth.pinn_windows import Protocol, _simulate_trial

    proto, arm = Protocol(), human.default_subject()
    simulate = jax.jit(lambda k, q, level: _simulate_trial(k, arm, q, level, proto))
    print("| co-contraction | pose | OLS / directional M, D, K | OLS / diagonal M, D, K |\n|---|---|---|---|")
    for level in args.levels:
        for pose, q in enumerate(human.POSES_SRIVASTAVA2025):
            rec = simulate(jax.random.PRNGKey(args.seed), jnp.asarray(q), level)
            imp = human.Impedance(rec.truth_M, rec.truth_B, rec.truth_K)
            win = identify.perturbation_windows(rec, protocol="pulses", window=WINDOW / RATE)
            fit = identify.fit_impedance(win.force, win.acc, win.vel, win.disp, model="mbk")
            axis, ok = np.asarray(win.axis), np.asarray(win.valid)
            est = np.stack([np.asarray(fit.M), np.asarray(fit.B), np.asarray(fit.K)], axis=1)[ok]
            directional = np.stack([np.asarray(x)[axis] for x in human.directional_impedance(imp)], axis=1)[ok]
            diagonal = np.stack([np.diag(np.asarray(x))[axis] for x in (imp.M, imp.B, imp.K)], axis=1)[ok]
            fmt = lambda r: " / ".join(f"{v:.2f}" for v in np.median(r, axis=0))  # noqa: E731
            print(f"| {level:.2f} | {pose} | {fmt(est / directional)} | {fmt(est / diagonal)} |", flush=True)


if __name__ == "__main__":
    main()
