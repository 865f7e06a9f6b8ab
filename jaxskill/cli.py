"""The ``jaxskill`` command.

Subcommands:
    simulate   write a synthetic perturbation recording (.npz or .csv) of the built-in or a sampled human
    identify   identify per-axis endpoint impedance from a recording; writes a per-window CSV table

More subcommands (pipeline, fit-dmp, train-pinn, tune) arrive with the issues that build them.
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
