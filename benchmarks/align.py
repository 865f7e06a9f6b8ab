"""Batched exact DTW: jaxskill (jit + vmap over pairs) against tslearn, in one run.

P pairs of random-walk sequences of T samples and D channels (squared Euclidean cost, the distance
``sqrt`` of the accumulated cost, as tslearn's ``dtw``). Contenders:

* jaxskill: ``jax.jit(jax.vmap(jaxskill.align.dtw))`` over the P pairs in one call (anti-diagonal
  ``lax.scan``, T + T - 1 sequential steps of P x T cells), float32 unless ``--x64``; and
  ``jax.jit(jaxskill.align.dtw)`` called on the (P, T, D) batches directly, whose kernel keeps the batch
  as the minor axis (``vmap`` of one pair puts it first, which XLA:CPU runs slower);
* tslearn: ``tslearn.metrics.dtw`` (numba, float64) in a Python loop over the pairs, which is what a
  user would write (``cdist_dtw`` computes all P x P cross pairs, not P given pairs), and the same loop
  spread over a thread pool of one thread per core (tslearn's kernel releases the GIL).

Every contender is called once first (compilation: XLA for jaxskill, numba for tslearn, on one
pair), then the repeats are interleaved so that all see the same machine load; medians are printed, and the ratios
tslearn / jaxskill are the medians of the per-round ratios.

    PYTHONPATH=. python benchmarks/align.py [--pairs 1000] [--length 500] [--dim 3] [--repeats 5]
                                            [--x64] [--json PATH]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
import warnings
from concurrent.futures import ThreadPoolExecutor

from jaxskill.platform import usable_cores, use_fast_cpu_flags

use_fast_cpu_flags()


def make_pairs(pairs, length, dim, seed=0):
    import numpy as np

    rng = np.random.default_rng(seed)
    x = np.cumsum(rng.standard_normal((pairs, length, dim)), axis=1)
    y = np.cumsum(rng.standard_normal((pairs, length, dim)), axis=1)
    return x, y


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--pairs", type=int, default=1000, help="number of sequence pairs (default 1000)")
    p.add_argument("--length", type=int, default=500, help="samples per sequence (default 500)")
    p.add_argument("--dim", type=int, default=3, help="channels (default 3)")
    p.add_argument("--repeats", type=int, default=5, help="timed rounds (default 5)")
    p.add_argument("--x64", action="store_true", help="run jaxskill in float64 (default float32)")
    p.add_argument("--json", type=str, default=None, metavar="PATH", help="write the figures to this file")
    args = p.parse_args(argv)
    if min(args.pairs, args.length, args.dim, args.repeats) < 1:
        p.error("--pairs, --length, --dim and --repeats must be positive")

    import jax

    if args.x64:
        jax.config.update("jax_enable_x64", True)
    import numpy as np

    from jaxskill import align

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # tslearn warns at import when h5py is missing
        try:
            from tslearn.metrics import dtw as ts_dtw
        except ImportError:
            sys.exit("tslearn is not installed: pip install -e '.[dev]'")

    x, y = make_pairs(args.pairs, args.length, args.dim)
    dtype = np.float64 if args.x64 else np.float32
    xj, yj = jax.device_put(x.astype(dtype)), jax.device_put(y.astype(dtype))
    kernel = jax.jit(jax.vmap(align.dtw))
    batched = jax.jit(align.dtw)
    threads = usable_cores()
    pool = ThreadPoolExecutor(max_workers=threads)

    def run_jax():
        return np.asarray(jax.block_until_ready(kernel(xj, yj)))

    def run_batched():
        return np.asarray(jax.block_until_ready(batched(xj, yj)))

    def run_loop():
        return np.array([ts_dtw(a, b) for a, b in zip(x, y)])

    def run_threads():
        return np.array(list(pool.map(ts_dtw, x, y)))

    calls = {"jaxskill": run_jax, "jaxskill_batched": run_batched, "tslearn_loop": run_loop,
             "tslearn_threads": run_threads}
    outs, times = {}, {name: [] for name in calls}
    t0 = time.perf_counter()
    run_jax()
    compile_s = time.perf_counter() - t0
    run_batched()
    ts_dtw(x[0], y[0])  # numba compiles on the first call; one pair is enough
    load0 = os.getloadavg()[0]
    for _ in range(args.repeats):
        for name, fn in calls.items():
            t0 = time.perf_counter()
            outs[name] = fn()
            times[name].append(time.perf_counter() - t0)
    load1 = os.getloadavg()[0]
    pool.shutdown()

    med = {name: statistics.median(t) for name, t in times.items()}
    ratio = {f"{ts}/{jx}": statistics.median(tn / tj for tj, tn in zip(times[jx], times[ts]))
             for jx in ("jaxskill", "jaxskill_batched") for ts in ("tslearn_loop", "tslearn_threads")}
    ref = outs["tslearn_loop"]
    diff = max(float(np.max(np.abs(outs[jx] - ref) / np.abs(ref))) for jx in ("jaxskill", "jaxskill_batched"))
    out = {"pairs": args.pairs, "length": args.length, "dim": args.dim, "repeats": args.repeats,
           "jax_dtype": np.dtype(dtype).name, "threads": threads, "median_s": med,
           "compile_s": max(compile_s - med["jaxskill"], 0.0),
           "ratio_tslearn_over_jaxskill": ratio, "max_rel_diff": diff, "load_average": [load0, load1],
           "device": str(jax.devices()[0]), "jax": jax.__version__}
    cells = args.pairs * args.length**2
    print(f"DTW of {args.pairs} pairs, {args.length} samples x {args.dim} channels "
          f"(median of {args.repeats} interleaved rounds; load average {load0:.2f} -> {load1:.2f})")
    rows = [("jaxskill", f"jaxskill jit(vmap(dtw)) ({out['jax_dtype']})"),
            ("jaxskill_batched", f"jaxskill jit(dtw) on the batch ({out['jax_dtype']})"),
            ("tslearn_loop", "tslearn dtw loop (float64)"),
            ("tslearn_threads", f"tslearn dtw, {threads} threads (float64)")]
    for name, label in rows:
        print(f"  {label:<44s} {med[name] * 1e3:9.1f} ms  ({cells / med[name] / 1e6:5.0f} Mcells/s)")
    print(f"  jaxskill compile: {out['compile_s']:.1f} s")
    for key, value in ratio.items():
        print(f"  ratio {key}: {value:.2f}x")
    print(f"  max relative difference of the distances: {diff:.1e}")
    if args.json:
        from pathlib import Path

        from jaxskill.io import atomic_write

        atomic_write(args.json, lambda tmp: Path(tmp).write_text(json.dumps(out, indent=2)))
    return out


if __name__ == "__main__":
    main()
