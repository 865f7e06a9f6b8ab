"""Wall time of BP-AR-HMM segmentation: ``jaxskill.segment.segment`` with C chains x S sweeps on N demos.

The demonstrations are synthetic switching VAR(1) series of D = 8 channels (the adaptive-skills paper: 7
joint angles and a stiffness), five segments each from four behaviours (the first and third segments share
one), generated here at 20 Hz, the model rate, so ``--length`` is the number of samples the sampler sees (1000 = 50 s;
no subsampling happens). One call of ``segment`` runs preprocessing, the C vmapped chains in jitted
chunks of ``lax.scan`` sweeps, and the Viterbi decoding of the best chain.

The first call includes compilation (the jitted chunk, initialization and decoding); the repeats reuse
the compiled code. Printed: the first call, the median of the repeats (run time), their difference
(compile time), the time per sweep, and the segmentation's Hamming error and boundary F1 (+-0.25 s)
against the generating labels as a sanity check.

    PYTHONPATH=. python benchmarks/segment.py [--chains 10] [--sweeps 500] [--demos 6] [--length 1000]
                                              [--features 12] [--repeats 3] [--json PATH]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time

from jaxskill.platform import usable_cores, use_fast_cpu_flags

use_fast_cpu_flags()


def make_demos(n_demos, length, seed=0, d=8):
    """Switching VAR(1) around four attractors, segment order 0 1 0 2 3 with random durations. The
    contraction is strong (eigenvalues 0-0.4 per step): near a slowly contracting attractor a VAR(1)
    behaviour looks like a random walk, and the model would rightly merge such behaviours."""
    import numpy as np

    rng = np.random.default_rng(seed)
    a, c = [], []
    for _ in range(4):
        q, _ = np.linalg.qr(rng.normal(size=(d, d)))
        a.append(q @ np.diag(rng.uniform(0.0, 0.4, d)) @ q.T)
        c.append(rng.normal(0.0, 3.0, d))
    order = [0, 1, 0, 2, 3]
    demos, labels = [], []
    for _ in range(n_demos):
        w = rng.uniform(0.7, 1.3, len(order))
        cuts = np.round(np.cumsum(w) / w.sum() * length).astype(int)
        lab = np.repeat(order, np.diff(np.concatenate([[0], cuts])))
        y = np.empty((length, d))
        prev = c[lab[0]]
        for t in range(length):
            k = lab[t]
            prev = c[k] + a[k] @ (prev - c[k]) + 0.2 * rng.standard_normal(d)
            y[t] = prev
        demos.append(y)
        labels.append(lab)
    return demos, labels


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--chains", type=int, default=10, help="MCMC chains (default 10)")
    p.add_argument("--sweeps", type=int, default=500, help="sweeps per chain (default 500)")
    p.add_argument("--demos", type=int, default=6, help="demonstrations (default 6)")
    p.add_argument("--length", type=int, default=1000,
                   help="samples per demonstration at the model rate, 20 Hz, after preprocessing (default 1000)")
    p.add_argument("--features", type=int, default=12, help="beta-process truncation L (default 12)")
    p.add_argument("--repeats", type=int, default=3, help="timed calls after the first (default 3)")
    p.add_argument("--json", type=str, default=None, metavar="PATH", help="write the figures to this file")
    args = p.parse_args(argv)
    if min(args.chains, args.sweeps, args.demos, args.features, args.repeats) < 1 or args.length < 10:
        p.error("--chains, --sweeps, --demos, --features, --repeats must be positive and --length >= 10")

    import jax
    import numpy as np

    from jaxskill import segment as seg

    demos, labels = make_demos(args.demos, args.length)
    # stationary attractor data: the zero prior mean of the dynamics (the default random-walk mean suits
    # smooth motion data; the timing does not depend on it)
    config = seg.SegmentConfig(n_features=args.features, n_chains=args.chains, n_sweeps=args.sweeps, smooth=None,
                               random_walk=False)

    def call(seed):
        t0 = time.perf_counter()
        res = seg.segment(jax.random.PRNGKey(seed), demos, config, fs=20.0)
        jax.block_until_ready(res.log_score)
        return time.perf_counter() - t0, res

    first, res = call(0)
    runs = [call(1 + r)[0] for r in range(args.repeats)]
    run = statistics.median(runs)
    pred = [np.asarray(res.labels[i]) for i in range(args.demos)]
    ham = seg.hamming_error(labels, pred)
    f1 = seg.boundary_f1([seg.labels_to_boundaries(lab) / 20.0 for lab in labels], list(res.boundary_times), 0.25)
    out = {"chains": args.chains, "sweeps": args.sweeps, "demos": args.demos, "length": args.length,
           "features": args.features, "first_call_s": first, "run_s": run, "runs_s": runs,
           "compile_s": first - run, "per_sweep_ms": run / args.sweeps * 1e3, "hamming_error": ham,
           "boundary_f1": f1, "device": str(jax.devices()[0]), "cores": usable_cores(), "cpu_count": os.cpu_count()}
    print(f"BP-AR-HMM, {args.chains} chains x {args.sweeps} sweeps, {args.demos} demos x {args.length} samples, "
          f"L = {args.features}, D = 8 ({out['device']}, {out['cores']} cores)")
    print(f"  first call (compile + run):   {first:8.2f} s")
    per = out["per_sweep_ms"]
    print(f"  run (median of {args.repeats}):          {run:8.2f} s   ({per:.1f} ms per sweep of all chains)")
    print(f"  compile (first - run):        {first - run:8.2f} s")
    print(f"  segmentation: Hamming error {ham:.3f}, boundary F1 {f1:.3f} (+-0.25 s)")
    if args.json:
        from pathlib import Path

        from jaxskill.io import atomic_write

        atomic_write(args.json, lambda tmp: Path(tmp).write_text(json.dumps(out, indent=2)))
    return out


if __name__ == "__main__":
    main()
